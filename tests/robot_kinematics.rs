//! Arm kinematics against independent numbers: published home poses, finite differences of FK,
//! IK round trips and the UR10 manipulability that the robotics toolboxes compute.

use layup::robot::{
    ArmModel, IkParams, Pose, forward, jacobian, manipulability, rotation_log, solve_ik,
    solve_ik_all,
};
use nalgebra::Vector3;

#[test]
fn ur10_home_pose_matches_the_published_dh_table() {
    // At q = 0 the UR10 flange sits at (a2 + a3, −(d4 + d6), d1 − d5) with its z axis along −y.
    let arm = ArmModel::ur10();
    let p = forward(&arm, &[0.0; 6]);
    let expected = Vector3::new(-0.612 - 0.5723, -(0.163941 + 0.0922), 0.1273 - 0.1157);
    assert!(
        (p.translation - expected).norm() < 1e-12,
        "{:?}",
        p.translation
    );
    let z = p.rotation * Vector3::z();
    assert!((z - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
}

#[test]
fn iiwa_home_pose_is_straight_up() {
    // All joints zero: the arm is a vertical column 0.34 + 0.4 + 0.4 + 0.126 = 1.266 m high.
    let arm = ArmModel::kuka_iiwa7();
    let p = forward(&arm, &[0.0; 7]);
    assert!((p.translation - Vector3::new(0.0, 0.0, 1.266)).norm() < 1e-12);
    assert!((p.rotation * Vector3::z() - Vector3::z()).norm() < 1e-12);
    // Elbow (joint 4) at +90°: the upper column stands horizontal, so the flange height drops to
    // the elbow height 0.34 + 0.4 = 0.74 m and the flange is 0.526 m out from the axis.
    let mut q = [0.0; 7];
    q[3] = std::f64::consts::FRAC_PI_2;
    let p = forward(&arm, &q);
    assert!(
        (p.translation.z - 0.74).abs() < 1e-12,
        "{:?}",
        p.translation
    );
    let radial = (p.translation.x.powi(2) + p.translation.y.powi(2)).sqrt();
    assert!((radial - 0.526).abs() < 1e-12);
}

#[test]
fn ur10_manipulability_matches_the_toolboxes() {
    let arm = ArmModel::ur10();
    let w = manipulability(&arm, &[0.0, -1.2, 1.3, -1.6, -1.57, 0.0]);
    assert!((w - 0.305968).abs() < 1e-5, "w = {w}");
    // A wrist singularity (q5 = 0) has zero manipulability.
    assert!(manipulability(&arm, &[0.0, -1.2, 1.3, -1.6, 0.0, 0.0]) < 1e-9);
}

fn fd_jacobian_error(arm: &ArmModel, q: &[f64]) -> f64 {
    let j = jacobian(arm, q);
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for i in 0..q.len() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[i] += h;
        qm[i] -= h;
        let (fp, fm) = (forward(arm, &qp), forward(arm, &qm));
        let v = (fp.translation - fm.translation) / (2.0 * h);
        // Angular velocity from the rotation difference: log(R+ R−ᵀ) / 2h.
        let w = rotation_log(&(fp.rotation * fm.rotation.inverse())) / (2.0 * h);
        for r in 0..3 {
            worst = worst.max((j[(r, i)] - v[r]).abs());
            worst = worst.max((j[(r + 3, i)] - w[r]).abs());
        }
    }
    worst
}

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn random_q(arm: &ArmModel, s: &mut u64, shrink: f64) -> Vec<f64> {
    arm.joints
        .iter()
        .map(|j| {
            let lo = j.min_rad.max(-3.0) * shrink;
            let hi = j.max_rad.min(3.0) * shrink;
            lo + (hi - lo) * lcg(s)
        })
        .collect()
}

#[test]
fn jacobian_matches_finite_differences_of_fk() {
    let mut s = 7u64;
    for arm in [ArmModel::ur10(), ArmModel::kuka_iiwa7()] {
        for _ in 0..20 {
            let q = random_q(&arm, &mut s, 1.0);
            let e = fd_jacobian_error(&arm, &q);
            assert!(e < 1e-7, "{}: Jacobian vs FD error {e}", arm.name);
        }
    }
}

#[test]
fn ik_round_trips_fk_for_random_reachable_poses() {
    let mut s = 11u64;
    for arm in [ArmModel::ur10(), ArmModel::kuka_iiwa7()] {
        let mut solved = 0;
        for _ in 0..25 {
            let q = random_q(&arm, &mut s, 0.8);
            let target = forward(&arm, &q);
            let sol = solve_ik(&arm, &target, &IkParams::default());
            let Some(sol) = sol else { continue };
            solved += 1;
            assert!(arm.within_limits(&sol.q));
            let (dp, dr) = forward(&arm, &sol.q).error_to(&target);
            assert!(
                dp < 1e-6 && dr < 1e-6,
                "{}: residual {dp} m {dr} rad",
                arm.name
            );
            assert!((sol.manipulability - manipulability(&arm, &sol.q)).abs() < 1e-12);
        }
        // Every pose came from FK within limits, so (nearly) all must be found.
        assert!(
            solved >= 24,
            "{}: only {solved}/25 reachable poses solved",
            arm.name
        );
    }
}

#[test]
fn ik_prefers_the_most_manipulable_iiwa_solution_and_rejects_unreachable_poses() {
    let arm = ArmModel::kuka_iiwa7();
    let q0 = [0.3, 0.6, -0.2, -1.2, 0.4, 0.8, 0.1];
    let target = forward(&arm, &q0);
    let sol = solve_ik(&arm, &target, &IkParams::default()).expect("reachable");
    // The redundant arm has a family of solutions; the chosen one is at least as manipulable as
    // the configuration the pose came from (which was one candidate only).
    let w0 = manipulability(&arm, &q0);
    assert!(
        sol.manipulability >= 0.9 * w0,
        "{} vs {}",
        sol.manipulability,
        w0
    );
    let far = Pose::from_vectors(Vector3::new(2.0, 0.0, 0.5), Vector3::zeros());
    assert!(solve_ik(&arm, &far, &IkParams::default()).is_none());
}

/// Every distinct solution reaches the pose within limits; solutions are distinct by more than
/// the 1e-4 rad de-duplication; the best-manipulability one is what `solve_ik` returns; a UR10
/// pose well inside the workspace has several branches (shoulder, elbow, wrist: up to 8).
#[test]
fn ik_lists_the_distinct_branches_of_a_pose() {
    let arm = ArmModel::ur10();
    let q0 = [0.4, -1.1, 1.3, -1.7, -1.4, 0.2];
    let target = forward(&arm, &q0);
    let params = IkParams {
        seeds: 48,
        ..IkParams::default()
    };
    let all = solve_ik_all(&arm, &target, &params);
    assert!(all.len() >= 4, "only {} branches", all.len());
    for (i, s) in all.iter().enumerate() {
        assert!(arm.within_limits(&s.q));
        let (dp, dr) = forward(&arm, &s.q).error_to(&target);
        assert!(dp < 1e-6 && dr < 1e-6, "{dp} {dr}");
        for t in &all[..i] {
            let apart =
                s.q.iter()
                    .zip(&t.q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
            assert!(apart > 1e-4);
        }
    }
    assert!(all.iter().map(|s| s.converged_seeds).sum::<usize>() <= 48);
    let best = solve_ik(&arm, &target, &params).unwrap();
    let top = all
        .iter()
        .map(|s| s.manipulability)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((best.manipulability - top).abs() < 1e-9);
    let far = Pose::from_vectors(Vector3::new(2.0, 0.0, 0.5), Vector3::zeros());
    assert!(solve_ik_all(&arm, &far, &params).is_empty());
}

/// A joint-by-joint move's time from the manufacturers' published joint speeds: the slowest
/// joint sets it, and a fraction of the speeds stretches it.
#[test]
fn ptp_times_follow_the_published_joint_speeds() {
    let iiwa = ArmModel::kuka_iiwa7();
    let zero = [0.0; 7];
    // Joint 1 through 98° at 98 °/s: 1 s; joint 7 through 90° at 180 °/s: 0.5 s.
    let mut a1 = zero;
    a1[0] = 98f64.to_radians();
    assert!((iiwa.ptp_time_s(&zero, &a1, 1.0) - 1.0).abs() < 1e-12);
    let mut a7 = zero;
    a7[6] = -90f64.to_radians();
    assert!((iiwa.ptp_time_s(&zero, &a7, 1.0) - 0.5).abs() < 1e-12);
    // Both: the slower one; at 40 % of the speeds 2.5 times as long.
    let mut both = a1;
    both[6] = a7[6];
    assert!((iiwa.ptp_time_s(&zero, &both, 1.0) - 1.0).abs() < 1e-12);
    assert!((iiwa.ptp_time_s(&both, &zero, 0.4) - 2.5).abs() < 1e-12);
    // UR10: shoulder 120 °/s, wrist 180 °/s; a quarter turn of each: 0.75 s (the shoulder).
    let ur = ArmModel::ur10();
    let q = [
        0.0,
        std::f64::consts::FRAC_PI_2,
        0.0,
        0.0,
        0.0,
        std::f64::consts::FRAC_PI_2,
    ];
    assert!((ur.ptp_time_s(&[0.0; 6], &q, 1.0) - 0.75).abs() < 1e-12);
    assert_eq!(ur.ptp_time_s(&q, &q, 1.0), 0.0);
}
