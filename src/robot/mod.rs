//! Robot arms: DH chains of real industrial models, forward kinematics, the geometric Jacobian,
//! Yoshikawa manipulability, damped-least-squares inverse kinematics and the arm's body as
//! capsules. Pure numerics.

mod arm;
mod body;
mod cell;
mod ik;
mod kinematics;
mod manipulability;
mod pose;

pub use arm::{ArmModel, DhJoint, UnknownModel};
pub use body::{BodyPart, Capsule, body_capsules, body_parts};
pub use cell::{ArmBody, Jaw, RobotSetup};
pub use ik::{IkParams, IkPreference, IkSolution, solve_ik, solve_ik_all};
pub use kinematics::{forward, jacobian, joint_frames};
pub use manipulability::manipulability;
pub use pose::{Pose, rotation_angle, rotation_log};
