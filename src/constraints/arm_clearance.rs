//! Constraint 8's collision half: a robot reaches its grasp only with a body that clears the
//! mold, the sheet and the other robots. Each body is the capsules of `robot::body_capsules` at
//! the robot's joint angles, of the radii its `ArmBody` gives, split in two:
//! - the **links** the joint angles place (all but the last): they must keep
//!   `min_arm_clearance_m`;
//! - the **wrist**: the last link and the tool (flange to TCP), which the grasp pose alone
//!   places (every inverse-kinematics solution puts them in the same spot): they must not touch
//!   (gap ≥ 0). Against another robot only wrist against wrist counts as the wrist's gap; a
//!   wrist against another robot's links is the links' gap (their angles can move them).
//!
//! The base column (the first link's offset d1, which stands where the base is whatever the
//! angles) is the cell's layout, not the plan's choice, and is left out.

use super::{ConstraintKind, ConstraintValue, Limits};
use crate::geometry::{MoldQuery, Point3};
use crate::part::Grasp;
use crate::robot::{BodyPart, Capsule, RobotSetup, body_parts, manipulability};

/// What a robot's body comes closest to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Obstacle {
    Mold,
    Sheet,
    /// Another robot's body (its index).
    Robot(usize),
}

impl Obstacle {
    /// The wire name: `mold`, `sheet`, `robot k`.
    pub fn name(self) -> String {
        match self {
            Self::Mold => "mold".into(),
            Self::Sheet => "sheet".into(),
            Self::Robot(k) => format!("robot {k}"),
        }
    }

    /// How a message names it ("the mold", "the sheet", "robot 1").
    pub fn describe(self) -> String {
        match self {
            Self::Robot(k) => format!("robot {k}"),
            other => format!("the {}", other.name()),
        }
    }
}

/// The smallest gap of one part of a body and what it is to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gap {
    /// Gap (m) between the capsules' surface and the obstacle; negative where they overlap. At
    /// most the horizon of [`Surroundings`] (then `against` is the mold); infinite for a part
    /// without capsules.
    pub gap_m: f64,
    pub against: Obstacle,
}

impl Gap {
    /// Nothing found yet: an infinite gap.
    pub fn none() -> Self {
        Self {
            gap_m: f64::INFINITY,
            against: Obstacle::Mold,
        }
    }

    /// Keeps the smaller of this gap and `gap_m` to `against`.
    pub fn consider(&mut self, gap_m: f64, against: Obstacle) {
        if gap_m < self.gap_m {
            *self = Self { gap_m, against };
        }
    }
}

/// How far one robot's body clears what it must.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmClearance {
    pub links: Gap,
    pub wrist: Gap,
}

impl ArmClearance {
    /// Whether the links keep `min_clearance_m` and the wrist touches nothing.
    pub fn holds(&self, min_clearance_m: f64) -> bool {
        self.links.gap_m >= min_clearance_m && self.wrist.gap_m >= 0.0
    }

    /// How far the body is from holding (m; ≤ 0 when it holds): the larger of the shortfalls.
    pub fn shortfall_m(&self, min_clearance_m: f64) -> f64 {
        (min_clearance_m - self.links.gap_m).max(-self.wrist.gap_m)
    }
}

/// A robot's body at some joint angles: the capsules the angles place and the wrist's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArmBodyCapsules {
    pub links: Vec<Capsule>,
    /// The last link's pieces and the tool.
    pub wrist: Vec<Capsule>,
}

impl ArmBodyCapsules {
    /// Every capsule, each with whether it is the wrist's.
    fn all(&self) -> impl Iterator<Item = (bool, &Capsule)> {
        self.links
            .iter()
            .map(|c| (false, c))
            .chain(self.wrist.iter().map(|c| (true, c)))
    }

    pub fn is_empty(&self) -> bool {
        self.links.is_empty() && self.wrist.is_empty()
    }
}

/// What the robots' bodies must clear.
pub struct Surroundings<'a> {
    pub mold: &'a MoldQuery,
    /// The sheet's vertex positions (m); `None` before the FEM (then only the mold and the
    /// other robots count).
    pub sheet: Option<&'a [Point3]>,
    /// Gaps to the mold beyond this (m) are not looked for.
    pub horizon_m: f64,
}

/// A robot's body at joint angles `q` (rad), with the robot's own radii, less the base column.
pub fn arm_capsules(robot: &RobotSetup, q: &[f64]) -> ArmBodyCapsules {
    let last = robot.arm.joints.len().saturating_sub(1);
    let mut body = ArmBodyCapsules::default();
    let parts = body_parts(robot, q, robot.body.link_radius_m, robot.body.tool_radius_m);
    for (k, (part, capsule)) in parts.into_iter().enumerate() {
        match part {
            BodyPart::Link(0) if k == 0 && capsule.a == robot.base.translation => {}
            BodyPart::Link(i) if i < last => body.links.push(capsule),
            _ => body.wrist.push(capsule),
        }
    }
    body
}

/// The sheet a robot's body is not checked against: within this distance (m) of its own TCP,
/// where its jaw holds the sheet and its tool stands on it (the tool radius plus the larger
/// jaw side).
pub fn jaw_exemption_m(robot: &RobotSetup) -> f64 {
    robot.body.tool_radius_m + robot.jaw.width_m.max(robot.jaw.depth_m)
}

/// The clearance of `body` (robot `robot`'s capsules, its TCP at `tcp`, m) from the mold, the
/// sheet beyond [`jaw_exemption_m`] of the TCP, and the bodies of the other robots in `others`
/// (robot index, body).
pub fn arm_clearance(
    robot: &RobotSetup,
    body: &ArmBodyCapsules,
    tcp: &Point3,
    around: &Surroundings,
    others: &[(usize, &ArmBodyCapsules)],
) -> ArmClearance {
    let mut out = ArmClearance {
        links: Gap::none(),
        wrist: Gap::none(),
    };
    let (horizon, mold) = (around.horizon_m, around.mold);
    for (gap, capsules) in [(&mut out.links, &body.links), (&mut out.wrist, &body.wrist)] {
        if !capsules.is_empty() {
            gap.consider(mold_gap_m(capsules, mold, horizon), Obstacle::Mold);
        }
    }
    if let Some(sheet) = around.sheet {
        let exempt = jaw_exemption_m(robot);
        for (in_wrist, c) in body.all() {
            let gap = if in_wrist {
                &mut out.wrist
            } else {
                &mut out.links
            };
            let (lo, hi) = c.bounds();
            for p in sheet {
                let far = gap.gap_m;
                let outside = (0..3).any(|i| p[i] < lo[i] - far || p[i] > hi[i] + far);
                if outside || (p - tcp).norm() <= exempt {
                    continue;
                }
                gap.consider(c.axis_distance_m(p) - c.radius_m, Obstacle::Sheet);
            }
        }
    }
    for &(k, other) in others {
        for (mine, c) in body.all() {
            for (theirs, o) in other.all() {
                let gap = if mine && theirs {
                    &mut out.wrist
                } else {
                    &mut out.links
                };
                gap.consider(c.gap_to(o), Obstacle::Robot(k));
            }
        }
    }
    out
}

/// The smallest gap (m) between the capsules and the mold, at most `horizon_m`: each capsule's
/// axis against the mold triangles within the search radius, the radius doubled from 5 cm until
/// something is found (a capsule found within r + reach has a gap ≤ reach, one not found a
/// larger gap, so the first round that finds any has the smallest).
fn mold_gap_m(body: &[Capsule], mold: &MoldQuery, horizon_m: f64) -> f64 {
    let mut reach = 0.05f64.min(horizon_m);
    loop {
        let found = body
            .iter()
            .filter_map(|c| {
                mold.segment_distance(&c.a, &c.b, reach + c.radius_m)
                    .map(|d| d - c.radius_m)
            })
            .fold(f64::INFINITY, f64::min);
        if found.is_finite() || reach >= horizon_m {
            return found.min(horizon_m);
        }
        reach = (reach * 2.0).min(horizon_m);
    }
}

/// Gaps to the mold beyond this (m) are not looked for where the plan reports them (a solved
/// state, a re-simulation).
pub const ARM_HORIZON_M: f64 = 0.5;

/// The clearance of robot `r` with `body` (holding `grasps[r]`) against the surroundings and
/// the other robots' `bodies` (robot `r`'s own entry and empty ones left out).
pub fn clearance_among(
    robots: &[RobotSetup],
    grasps: &[Grasp],
    r: usize,
    body: &ArmBodyCapsules,
    bodies: &[ArmBodyCapsules],
    around: &Surroundings,
) -> ArmClearance {
    let others: Vec<(usize, &ArmBodyCapsules)> = bodies
        .iter()
        .enumerate()
        .filter(|&(k, b)| k != r && !b.is_empty())
        .collect();
    arm_clearance(
        &robots[r],
        body,
        &grasps[r].pose.translation,
        around,
        &others,
    )
}

/// The robots' joint angles for one state and how far each body clears.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmChoice {
    /// Joint angles (rad) per robot; `None` where unreachable.
    pub joints: Vec<Option<Vec<f64>>>,
    /// Each robot's clearance at those angles (against every other robot's chosen body);
    /// `None` where unreachable.
    pub clearances: Vec<Option<ArmClearance>>,
}

impl ArmChoice {
    /// The robots at `joints` (robot k holding `grasps[k]`), each body's clearance taken
    /// against the other robots' bodies at their angles.
    pub fn at(
        robots: &[RobotSetup],
        grasps: &[Grasp],
        joints: Vec<Option<Vec<f64>>>,
        around: &Surroundings,
    ) -> ArmChoice {
        let n = robots.len().min(grasps.len()).min(joints.len());
        let bodies: Vec<ArmBodyCapsules> = (0..n)
            .map(|r| {
                joints[r]
                    .as_ref()
                    .map(|q| arm_capsules(&robots[r], q))
                    .unwrap_or_default()
            })
            .collect();
        let clearances = (0..n)
            .map(|r| {
                joints[r].as_ref()?;
                Some(clearance_among(
                    robots, grasps, r, &bodies[r], &bodies, around,
                ))
            })
            .collect();
        ArmChoice { joints, clearances }
    }
}

/// Constraint 8 with the choice folded in: the worst manipulability of the chosen angles, and
/// failed — naming the robot, the part of its body and what it comes too close to — where a
/// robot's links clear less than `limits.min_arm_clearance_m` or its wrist touches something. A
/// `reach` that already fails (unreachable, singular) is kept.
pub fn with_clearance(
    reach: &ConstraintValue,
    robots: &[RobotSetup],
    choice: &ArmChoice,
    limits: &Limits,
) -> ConstraintValue {
    if !reach.satisfied {
        return reach.clone();
    }
    let worst = robots
        .iter()
        .zip(&choice.joints)
        .filter_map(|(r, q)| q.as_ref().map(|q| manipulability(&r.arm, q)))
        .fold(f64::INFINITY, f64::min);
    let mut value = ConstraintValue::judge(
        ConstraintKind::Manipulability,
        worst,
        limits.min_manipulability,
    );
    let limit = limits.min_arm_clearance_m;
    let tightest = choice
        .clearances
        .iter()
        .enumerate()
        .filter_map(|(k, c)| c.map(|c| (k, c)))
        .filter(|(_, c)| !c.holds(limit))
        .max_by(|a, b| a.1.shortfall_m(limit).total_cmp(&b.1.shortfall_m(limit)));
    if let Some((k, c)) = tightest {
        value.satisfied = false;
        let (part, gap, need) = if limit - c.links.gap_m >= -c.wrist.gap_m {
            (
                "links",
                c.links,
                format!("at least {limit} m, min_arm_clearance_m"),
            )
        } else {
            ("wrist", c.wrist, "no contact".to_string())
        };
        value = value.with_detail(format!(
            "robot {k} ({}) reaches its grasp only with its {part} {:.3} m from {} (needs {need})",
            robots[k].arm.name,
            gap.gap_m,
            gap.against.describe(),
        ));
    }
    value
}
