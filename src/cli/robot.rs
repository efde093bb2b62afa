//! `layup robot fk MODEL q1 q2 …` and `layup robot ik MODEL --pose X Y Z RX RY RZ` (SPEC §8):
//! flange poses in the robot's base frame, JSON on stdout.

use clap::Subcommand;
use nalgebra::{Matrix3, Vector3};
use serde_json::json;

use super::{Failure, print_stdout};
use crate::robot::{ArmModel, IkParams, IkPreference, Pose, forward, manipulability, solve_ik};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: RobotCommand,
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Forward kinematics: flange pose and Yoshikawa manipulability at joint angles (rad).
    Fk {
        /// `kuka-iiwa7` or `ur10`.
        model: String,
        /// One joint angle per joint, radians.
        #[arg(allow_negative_numbers = true, required = true)]
        q: Vec<f64>,
    },
    /// Inverse kinematics: joint angles (rad) that put the flange at a pose, within joint limits.
    Ik {
        /// `kuka-iiwa7` or `ur10`.
        model: String,
        /// Target as position (m) and rotation vector (axis × angle, rad): X Y Z RX RY RZ.
        #[arg(long, num_args = 6, allow_negative_numbers = true, value_names = ["X", "Y", "Z", "RX", "RY", "RZ"])]
        pose: Option<Vec<f64>>,
        /// Target position (m), used with --rotation (a row-major 3×3 matrix as `fk` prints it).
        #[arg(
            long,
            num_args = 3,
            allow_negative_numbers = true,
            conflicts_with = "pose"
        )]
        position: Option<Vec<f64>>,
        /// Target rotation matrix, 9 numbers row-major.
        #[arg(
            long,
            num_args = 9,
            allow_negative_numbers = true,
            requires = "position"
        )]
        rotation: Option<Vec<f64>>,
        /// Prefer the solution nearest to these joint angles (rad) instead of the most manipulable.
        #[arg(long, num_args = 1.., allow_negative_numbers = true)]
        near: Option<Vec<f64>>,
    },
}

fn model(name: &str) -> Result<ArmModel, Failure> {
    ArmModel::by_name(name).map_err(|e| Failure::input(format!("model: {e}")))
}

fn finite(name: &str, values: &[f64]) -> Result<(), Failure> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Failure::input(format!(
            "{name}[{i}]: must be a finite number"
        ))),
        None => Ok(()),
    }
}

/// Joint angles given for `arm`: one per joint, all finite.
fn joint_args(arm: &ArmModel, field: &str, q: &[f64]) -> Result<(), Failure> {
    if q.len() != arm.dof() {
        return Err(Failure::input(format!(
            "{field}: {} has {} joints, got {} angles",
            arm.name,
            arm.dof(),
            q.len()
        )));
    }
    finite(field, q)
}

fn pose_json(p: &Pose) -> serde_json::Value {
    let r = p.rotation_vector();
    json!({
        "position": [p.translation.x, p.translation.y, p.translation.z],
        "rotation": p.rotation_rows(),
        "rotation_vector": [r.x, r.y, r.z],
    })
}

pub fn run(args: Args) -> Result<(), Failure> {
    match args.command {
        RobotCommand::Fk { model: name, q } => {
            let arm = model(&name)?;
            joint_args(&arm, "q", &q)?;
            let p = forward(&arm, &q);
            let mut out = pose_json(&p);
            out["model"] = json!(arm.name);
            out["joints"] = json!(q);
            out["manipulability"] = json!(manipulability(&arm, &q));
            out["within_limits"] = json!(arm.within_limits(&q));
            print_stdout(&serde_json::to_string_pretty(&out).expect("json"))
        }
        RobotCommand::Ik {
            model: name,
            pose,
            position,
            rotation,
            near,
        } => {
            let arm = model(&name)?;
            let target = match (pose, position, rotation) {
                (Some(p), _, _) => {
                    finite("pose", &p)?;
                    Pose::from_vectors(
                        Vector3::new(p[0], p[1], p[2]),
                        Vector3::new(p[3], p[4], p[5]),
                    )
                }
                (None, Some(p), Some(r)) => {
                    finite("position", &p)?;
                    finite("rotation", &r)?;
                    let m = Matrix3::from_row_slice(&r);
                    let orth = (m.transpose() * m - Matrix3::identity()).norm();
                    if orth > 1e-6 || m.determinant() < 0.0 {
                        return Err(Failure::input(format!(
                            "rotation: not a rotation matrix (‖RᵀR − I‖ = {orth:.2e}, det = {:.6})",
                            m.determinant()
                        )));
                    }
                    Pose::from_matrix(Vector3::new(p[0], p[1], p[2]), m)
                }
                _ => {
                    return Err(Failure::input(
                        "pose: give --pose X Y Z RX RY RZ, or --position X Y Z --rotation R00 … R22",
                    ));
                }
            };
            let mut params = IkParams::default();
            if let Some(n) = near {
                joint_args(&arm, "near", &n)?;
                params.start = Some(n.clone());
                params.preference = IkPreference::Nearest(n);
            }
            match solve_ik(&arm, &target, &params) {
                Some(sol) => {
                    let mut out = pose_json(&forward(&arm, &sol.q));
                    out["model"] = json!(arm.name);
                    out["reachable"] = json!(true);
                    out["joints"] = json!(sol.q);
                    out["manipulability"] = json!(sol.manipulability);
                    out["position_error_m"] = json!(sol.position_error_m);
                    out["orientation_error_rad"] = json!(sol.orientation_error_rad);
                    out["converged_seeds"] = json!(sol.converged_seeds);
                    print_stdout(&serde_json::to_string_pretty(&out).expect("json"))
                }
                None => {
                    let out = json!({"model": arm.name, "reachable": false});
                    print_stdout(&serde_json::to_string_pretty(&out).expect("json"))?;
                    Err(Failure::other(format!(
                        "{}: no joint configuration within limits reaches the pose",
                        arm.name
                    )))
                }
            }
        }
    }
}
