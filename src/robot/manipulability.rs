//! Yoshikawa's manipulability index w = sqrt(det(J·Jᵀ)) of the full 6×n geometric Jacobian
//! (T. Yoshikawa, "Manipulability of robotic mechanisms", IJRR 1985).

use super::{ArmModel, jacobian};

/// w = sqrt(det(J·Jᵀ)) at joint angles `q` (rad); 0 at a singularity. Units mix m and rad as the
/// Jacobian does (the convention of the common robotics toolboxes).
pub fn manipulability(arm: &ArmModel, q: &[f64]) -> f64 {
    let j = jacobian(arm, q);
    let jjt = &j * j.transpose();
    jjt.determinant().max(0.0).sqrt()
}
