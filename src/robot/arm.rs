//! Arm models: standard (distal) Denavit–Hartenberg chains with joint limits. The two shipped
//! models use their manufacturers' published parameters.

use std::f64::consts::PI;

/// One revolute joint in standard DH convention: T = Rz(θ + offset)·Tz(d)·Tx(a)·Rx(alpha).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhJoint {
    /// Link length a (m).
    pub a_m: f64,
    /// Link offset d (m).
    pub d_m: f64,
    /// Link twist alpha (rad).
    pub alpha_rad: f64,
    /// Joint angle offset added to q (rad).
    pub offset_rad: f64,
    /// Lower joint limit (rad).
    pub min_rad: f64,
    /// Upper joint limit (rad).
    pub max_rad: f64,
    /// Largest joint speed (rad/s), as the manufacturer publishes it.
    pub max_speed_rad_s: f64,
}

/// A serial arm of revolute joints.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmModel {
    /// The model name as the CLI and job files spell it (`kuka-iiwa7`, `ur10`).
    pub name: String,
    pub joints: Vec<DhJoint>,
}

/// A model name that is not shipped.
#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown robot model `{0}` (known: kuka-iiwa7, ur10)")]
pub struct UnknownModel(pub String);

fn joint(a_m: f64, d_m: f64, alpha_rad: f64, limit_deg: f64, speed_deg_s: f64) -> DhJoint {
    let lim = limit_deg.to_radians();
    DhJoint {
        a_m,
        d_m,
        alpha_rad,
        offset_rad: 0.0,
        min_rad: -lim,
        max_rad: lim,
        max_speed_rad_s: speed_deg_s.to_radians(),
    }
}

impl ArmModel {
    /// KUKA LBR iiwa 7 R800 (7 DOF): d = 0.34, 0, 0.40, 0, 0.40, 0, 0.126 m (flange), a = 0,
    /// alpha = −π/2, π/2, π/2, −π/2, −π/2, π/2, 0; limits ±170, ±120, ±170, ±120, ±170, ±120,
    /// ±175° (KUKA LBR iiwa specification; the DH table of Corke's Robotics Toolbox `LBR`);
    /// joint speeds 98, 98, 100, 130, 140, 180, 180 °/s (the R800's specification).
    pub fn kuka_iiwa7() -> Self {
        let h = PI / 2.0;
        Self {
            name: "kuka-iiwa7".into(),
            joints: vec![
                joint(0.0, 0.34, -h, 170.0, 98.0),
                joint(0.0, 0.0, h, 120.0, 98.0),
                joint(0.0, 0.40, h, 170.0, 100.0),
                joint(0.0, 0.0, -h, 120.0, 130.0),
                joint(0.0, 0.40, -h, 170.0, 140.0),
                joint(0.0, 0.0, h, 120.0, 180.0),
                joint(0.0, 0.126, 0.0, 175.0, 180.0),
            ],
        }
    }

    /// Universal Robots UR10 (6 DOF), the published DH table: d1 = 0.1273, a2 = −0.612,
    /// a3 = −0.5723, d4 = 0.163941, d5 = 0.1157, d6 = 0.0922 m, alpha = π/2, 0, 0, π/2, −π/2, 0;
    /// every joint ±360°; joint speeds 120 °/s (base, shoulder) and 180 °/s (elbow, wrists),
    /// the UR10's technical specification.
    pub fn ur10() -> Self {
        let h = PI / 2.0;
        Self {
            name: "ur10".into(),
            joints: vec![
                joint(0.0, 0.1273, h, 360.0, 120.0),
                joint(-0.612, 0.0, 0.0, 360.0, 120.0),
                joint(-0.5723, 0.0, 0.0, 360.0, 180.0),
                joint(0.0, 0.163941, h, 360.0, 180.0),
                joint(0.0, 0.1157, -h, 360.0, 180.0),
                joint(0.0, 0.0922, 0.0, 360.0, 180.0),
            ],
        }
    }

    /// The shipped model of that name.
    pub fn by_name(name: &str) -> Result<Self, UnknownModel> {
        match name {
            "kuka-iiwa7" | "iiwa7" | "kuka_iiwa7" => Ok(Self::kuka_iiwa7()),
            "ur10" => Ok(Self::ur10()),
            other => Err(UnknownModel(other.to_string())),
        }
    }

    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The time (s) of a synchronised joint-by-joint (PTP) move from `from` to `to` (rad) with
    /// every joint at most `speed_fraction` of its largest speed: the slowest joint's
    /// |Δq| / (fraction · q̇_max), the others slowed to arrive with it. Acceleration is not
    /// modelled (as the constant TCP speed between stages).
    pub fn ptp_time_s(&self, from: &[f64], to: &[f64], speed_fraction: f64) -> f64 {
        self.joints
            .iter()
            .zip(from.iter().zip(to))
            .map(|(j, (a, b))| (b - a).abs() / (speed_fraction * j.max_speed_rad_s))
            .fold(0.0, f64::max)
    }

    /// Upper bound on the distance from the base origin to the flange (m): Σ (|a| + |d|).
    pub fn reach_m(&self) -> f64 {
        self.joints.iter().map(|j| j.a_m.abs() + j.d_m.abs()).sum()
    }

    /// Whether every joint angle is finite and within its limits (tolerance 1e-9 rad).
    pub fn within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.dof()
            && q.iter()
                .zip(&self.joints)
                .all(|(&qi, j)| qi.is_finite() && qi >= j.min_rad - 1e-9 && qi <= j.max_rad + 1e-9)
    }

    /// The first joint index whose angle is outside its limits, if any.
    pub fn limit_violation(&self, q: &[f64]) -> Option<usize> {
        q.iter().zip(&self.joints).position(|(&qi, j)| {
            !(qi.is_finite() && qi >= j.min_rad - 1e-9 && qi <= j.max_rad + 1e-9)
        })
    }
}
