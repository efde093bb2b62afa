//! Forward kinematics and the geometric Jacobian of a DH chain, in the robot's base frame at the
//! flange.

use super::{ArmModel, Pose};
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};

/// Frames 0..=n (base, after joint 1, …, flange) at joint angles `q` (rad).
pub fn joint_frames(arm: &ArmModel, q: &[f64]) -> Vec<Pose> {
    assert_eq!(
        q.len(),
        arm.dof(),
        "joint vector length must equal the arm's DOF"
    );
    let mut frames = Vec::with_capacity(q.len() + 1);
    let mut t = Pose::identity();
    frames.push(t);
    for (j, &qi) in arm.joints.iter().zip(q) {
        let th = qi + j.offset_rad;
        let (st, ct) = th.sin_cos();
        let (sa, ca) = j.alpha_rad.sin_cos();
        let r = Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca);
        let link = Pose {
            rotation: Rotation3::from_matrix_unchecked(r),
            translation: Vector3::new(j.a_m * ct, j.a_m * st, j.d_m),
        };
        t = t.compose(&link);
        frames.push(t);
    }
    frames
}

/// The flange pose in the base frame at joint angles `q` (rad).
pub fn forward(arm: &ArmModel, q: &[f64]) -> Pose {
    *joint_frames(arm, q)
        .last()
        .expect("at least the base frame")
}

/// The 6×n geometric Jacobian at the flange in the base frame: rows 0..3 linear velocity (m/rad),
/// rows 3..6 angular velocity (rad/rad).
pub fn jacobian(arm: &ArmModel, q: &[f64]) -> DMatrix<f64> {
    let frames = joint_frames(arm, q);
    let n = q.len();
    let o_n = frames[n].translation;
    let mut jac = DMatrix::zeros(6, n);
    for i in 0..n {
        let z = frames[i].rotation * Vector3::z();
        let v = z.cross(&(o_n - frames[i].translation));
        for r in 0..3 {
            jac[(r, i)] = v[r];
            jac[(r + 3, i)] = z[r];
        }
    }
    jac
}
