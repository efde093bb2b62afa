//! A rigid pose (rotation + translation, metres) in a right-handed frame, with the rotation-vector
//! (axis × angle, radians) conversions the wire formats use.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// A rigid transform x ↦ R·x + t; `translation` in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    pub fn identity() -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// From a translation (m) and a rotation vector (axis × angle, rad).
    pub fn from_vectors(translation: Vector3<f64>, rotation_vector: Vector3<f64>) -> Self {
        Self {
            rotation: Rotation3::new(rotation_vector),
            translation,
        }
    }

    /// From a translation (m) and a rotation matrix that must be orthonormal (re-orthonormalised).
    pub fn from_matrix(translation: Vector3<f64>, rotation: Matrix3<f64>) -> Self {
        Self {
            rotation: Rotation3::from_matrix(&rotation),
            translation,
        }
    }

    /// The rotation vector (axis × angle, rad) of this pose's rotation.
    pub fn rotation_vector(&self) -> Vector3<f64> {
        rotation_log(&self.rotation)
    }

    /// self ∘ other: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    pub fn inverse(&self) -> Pose {
        let r = self.rotation.inverse();
        Pose {
            rotation: r,
            translation: -(r * self.translation),
        }
    }

    /// Applies the pose to a point.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// The rotation as a row-major 3×3 array.
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        let m = self.rotation.matrix();
        [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ]
    }

    /// Position error (m) and orientation error (rad, the angle of R_selfᵀ·R_other) to `other`.
    pub fn error_to(&self, other: &Pose) -> (f64, f64) {
        let dp = (other.translation - self.translation).norm();
        (
            dp,
            rotation_angle(&(self.rotation.inverse() * other.rotation)),
        )
    }
}

/// The rotation angle (rad, in [0, π]) computed with atan2, robust near 0 and π where acos of the
/// trace loses precision or returns NaN.
pub fn rotation_angle(r: &Rotation3<f64>) -> f64 {
    let m = r.matrix();
    let s = 0.5
        * Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        )
        .norm();
    let c = 0.5 * (m.trace() - 1.0);
    s.atan2(c)
}

/// The rotation vector (axis × angle, rad) of `r`, accurate for tiny angles (where nalgebra's
/// acos-based axis–angle loses half the digits).
pub fn rotation_log(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    let v = 0.5
        * Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        );
    let angle = rotation_angle(r);
    if angle < 1e-4 {
        v * (1.0 + angle * angle / 6.0)
    } else if angle < std::f64::consts::PI - 1e-4 {
        v * (angle / angle.sin())
    } else {
        r.scaled_axis()
    }
}
