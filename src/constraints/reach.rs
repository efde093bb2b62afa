//! Constraint 8 before any FEM solve: every robot reaches its grasp pose within joint limits, with
//! Yoshikawa manipulability at least the limit.

use super::{ConstraintKind, ConstraintValue, Limits};
use crate::part::Grasp;
use crate::robot::{IkParams, IkSolution, RobotSetup};

/// Reachability of a set of grasps: the constraint value and each robot's IK solution.
#[derive(Clone, Debug, PartialEq)]
pub struct Reachability {
    pub manipulability: ConstraintValue,
    /// One entry per robot; `None` where the pose is out of reach.
    pub solutions: Vec<Option<IkSolution>>,
}

/// Solves IK for every robot (robot k holds grasp k). `starts` optionally gives each robot's
/// previous joint angles (rad) as the first seed and preferred neighbourhood.
pub fn reachability(
    robots: &[RobotSetup],
    grasps: &[Grasp],
    limits: &Limits,
    ik: &IkParams,
    starts: Option<&[Vec<f64>]>,
) -> Reachability {
    let mut solutions = Vec::with_capacity(robots.len());
    let mut worst = f64::INFINITY;
    let mut detail = None;
    for (k, (robot, grasp)) in robots.iter().zip(grasps).enumerate() {
        let mut p = ik.clone();
        if let Some(s) = starts.and_then(|s| s.get(k)) {
            p.start = Some(s.clone());
        }
        let sol = robot.reach(&grasp.pose, &p);
        match &sol {
            Some(s) => {
                if s.manipulability < worst {
                    worst = s.manipulability;
                    if s.manipulability < limits.min_manipulability {
                        detail = Some(format!(
                            "robot {k} ({}) is near a singularity",
                            robot.arm.name
                        ));
                    }
                }
            }
            None => {
                worst = 0.0;
                detail = Some(format!(
                    "robot {k} ({}) cannot reach its grasp pose",
                    robot.arm.name
                ));
            }
        }
        solutions.push(sol);
    }
    if robots.len() != grasps.len() {
        worst = 0.0;
        detail = Some(format!(
            "{} robots for {} grasps",
            robots.len(),
            grasps.len()
        ));
    }
    let mut value = ConstraintValue::judge(
        ConstraintKind::Manipulability,
        worst,
        limits.min_manipulability,
    );
    if solutions.iter().any(Option::is_none) || robots.len() != grasps.len() {
        value.satisfied = false;
    }
    if let Some(d) = detail {
        value = value.with_detail(d);
    }
    Reachability {
        manipulability: value,
        solutions,
    }
}
