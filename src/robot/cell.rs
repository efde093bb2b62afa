//! A robot in the cell: its arm model, base pose in the cell frame, TCP offset on the flange and
//! gripper jaw. Maps a TCP pose Ψ in the cell frame to a flange target in the base frame.

use super::{ArmModel, IkParams, IkPreference, IkSolution, Pose, solve_ik};

/// The gripper jaw: the patch of sheet it clamps around the grasp point Φ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jaw {
    /// Jaw width along the grasped edge (m). Default 0.06 m.
    pub width_m: f64,
    /// How far the jaw reaches into the sheet from the edge (m). Default 0.03 m.
    pub depth_m: f64,
}

impl Default for Jaw {
    fn default() -> Self {
        Self {
            width_m: 0.06,
            depth_m: 0.03,
        }
    }
}

/// The arm's body for collision checks: capsules of these radii around its DH links and its
/// tool (`robot::body_capsules`). A radius of 0 leaves that part out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmBody {
    /// Radius (m) of the capsule around every DH link piece. Default
    /// [`ArmBody::for_arm`]: 0.05 m for a UR10 (its wrist and forearm are ~0.09–0.1 m
    /// across), 0.065 m for an iiwa 7 (~0.12–0.13 m).
    pub link_radius_m: f64,
    /// Radius (m) of the capsule from the flange towards the TCP, stopping this radius short of
    /// it (the gripper's body). Default 0.04 m.
    pub tool_radius_m: f64,
}

impl ArmBody {
    /// The default body of an arm model (by [`ArmModel::name`]); 0.06 m links for other models.
    pub fn for_arm(arm: &ArmModel) -> Self {
        let link_radius_m = match arm.name.as_str() {
            "ur10" => 0.05,
            "kuka-iiwa7" => 0.065,
            _ => 0.06,
        };
        Self {
            link_radius_m,
            tool_radius_m: 0.04,
        }
    }
}

/// One arm installed in the cell.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotSetup {
    pub arm: ArmModel,
    /// The robot base frame in the cell frame.
    pub base: Pose,
    /// The TCP frame in the flange frame. The TCP frame of a grasp has x along the grasped edge,
    /// y into the sheet and z along the sheet normal (up for a sheet held flat).
    pub tcp: Pose,
    pub jaw: Jaw,
    pub body: ArmBody,
}

impl RobotSetup {
    /// The flange pose, in the base frame, that puts the TCP at `tcp_in_cell`.
    pub fn flange_target(&self, tcp_in_cell: &Pose) -> Pose {
        self.base
            .inverse()
            .compose(tcp_in_cell)
            .compose(&self.tcp.inverse())
    }

    /// The TCP pose in the cell frame at joint angles `q` (rad).
    pub fn tcp_pose(&self, q: &[f64]) -> Pose {
        self.base
            .compose(&super::forward(&self.arm, q))
            .compose(&self.tcp)
    }

    /// Inverse kinematics for a TCP pose in the cell frame; `None` when unreachable.
    pub fn reach(&self, tcp_in_cell: &Pose, params: &IkParams) -> Option<IkSolution> {
        solve_ik(&self.arm, &self.flange_target(tcp_in_cell), params)
    }

    /// The joint angles (rad) a cell running `planned` (a plan's angles for a nearby pose)
    /// takes to `tcp_in_cell`: `planned` itself where it puts the TCP there (within 1e-5 m and
    /// rad: the plan's angles are solved to 1e-6), else the inverse kinematics nearest to it
    /// (best manipulability without it); `None` when unreachable.
    pub fn joints_near(&self, tcp_in_cell: &Pose, planned: Option<&[f64]>) -> Option<Vec<f64>> {
        let planned = planned.filter(|q| q.len() == self.arm.dof());
        if let Some(q) = planned {
            let (dp, dr) = self.tcp_pose(q).error_to(tcp_in_cell);
            if dp <= 1e-5 && dr <= 1e-5 {
                return Some(q.to_vec());
            }
        }
        let params = IkParams {
            start: planned.map(<[f64]>::to_vec),
            preference: planned.map_or(IkPreference::Manipulability, |q| {
                IkPreference::Nearest(q.to_vec())
            }),
            ..IkParams::default()
        };
        self.reach(tcp_in_cell, &params).map(|s| s.q)
    }
}
