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
pub use body::{Capsule, body_capsules};
pub use cell::{Jaw, RobotSetup};
pub use ik::{IkParams, IkPreference, IkSolution, solve_ik};
pub use kinematics::{forward, jacobian, joint_frames};
pub use manipulability::manipulability;
pub use pose::{Pose, rotation_angle, rotation_log};
