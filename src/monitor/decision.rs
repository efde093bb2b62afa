//! The intervention decision (paper §V, SPEC §6). Error = observed − reference per quantity: the
//! measured constraint values (from the cloud's observed shape, or reported by the cell), each
//! gripper's force against its simulated reaction (the elastic-energy proxy), and the cloud's
//! deviation from the predicted surface. Case 1: every error within its tolerance and every
//! limit held → continue. Case 3: an error beyond its halt limit, the sheet not seen, or no
//! correction that validates → halt. Otherwise case 2: corrective grasps by rule — a material
//! error or forces off → the caller's force-restoring grasps (moves along the pulls); droop → move
//! the grippers towards the extremities of the grasped edge by gain × error (inwards when the
//! sheet droops less than predicted); sheet too close to the mold → raise the grippers by
//! gain × error — each validated by the caller's re-simulation before it is proposed.

use nalgebra::Vector3;

use crate::constraints::{ConstraintKind, ConstraintReport};
use crate::part::{BoundaryLoop, Grasp};

/// Tolerances, halt limits and gains (lengths in m). The JOB's `monitor` section; every field
/// has the default below.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MonitorParams {
    /// Continue band per constraint: |observed − reference| up to this is normal.
    pub tolerance_mold_collision_m: f64,
    pub tolerance_draping_distance_m: f64,
    pub tolerance_undraped_distance_m: f64,
    pub tolerance_droop_m: f64,
    pub tolerance_alignment_m: f64,
    /// Halt when an error exceeds `halt_factor` × its tolerance (default 3).
    pub halt_factor: f64,
    /// The material error the gripper forces imply (relative error of bending rigidity and
    /// areal density in the shape-changing directions, estimated from the forces' sensitivity):
    /// tolerance 5 %, halt 15 %.
    pub material_tolerance_rel: f64,
    pub material_halt_rel: f64,
    /// The part of each gripper's force error no material error explains, relative to the
    /// simulated reaction (its norm, at least `force_floor_n` = 0.2 N): tolerance 20 %, halt 50 %.
    pub force_tolerance_rel: f64,
    pub force_halt_rel: f64,
    pub force_floor_n: f64,
    /// How far a gripper may really be from where it was commanded, m (default 0: the commanded
    /// poses are taken as exact; a cell sets its robots' repeatability, e.g. 1e-4). The monitor
    /// re-simulates the grippers this far apart along their pulls and widens the material and
    /// force bands by twice the force change it sees, so that a reading where the forces say
    /// more about the grippers' position than about the material neither halts nor corrects.
    /// A nearly inextensible sheet held on a near-taut chord changes its pull by tens of
    /// newtons per 0.1 mm (the table job: ~55 N), a material error of 10 % by tenths of a
    /// newton: there, a nonzero setting leaves the forces no say on the material.
    pub grasp_position_uncertainty_m: f64,
    /// Cloud-to-predicted-surface deviation, 95th percentile: tolerance 0.02 m, halt 0.06 m.
    pub deviation_tolerance_m: f64,
    pub deviation_halt_m: f64,
    /// Fewest of the free vertices that must be seen (default 0.2).
    pub min_coverage: f64,
    /// Correction gains: grasp shift along the edge per metre of droop error (default 1.0) and
    /// lift per metre of proximity error (default 1.0); scales tried in order until one
    /// validates; largest move of a gripper, m (default 0.1).
    pub droop_gain: f64,
    pub raise_gain: f64,
    pub gain_scales: Vec<f64>,
    pub max_correction_m: f64,
    /// The robots are taken out of the clouds before the sheet is looked for in them: every
    /// point within `robot_mask_link_radius_m` of an arm link (default 0.08 m) or within
    /// `robot_mask_tool_radius_m` of the tool, flange to TCP (default 0.05 m; the tool's capsule
    /// stops that far short of the TCP, so the sheet in the jaw stays), at the joint angles
    /// that put each TCP where it is commanded. 0 turns that part of the mask off.
    pub robot_mask_link_radius_m: f64,
    pub robot_mask_tool_radius_m: f64,
    /// How far an observation's commanded TCP pose may be from the stage's grasp — the plan's,
    /// or the last validated correction's — before the monitor halts instead of judging: a
    /// robot commanded elsewhere is not executing this stage's grasps (default 0.1 m, the
    /// largest correction's move, and 0.35 rad).
    pub max_commanded_offset_m: f64,
    pub max_commanded_rotation_rad: f64,
}

impl Default for MonitorParams {
    fn default() -> Self {
        Self {
            tolerance_mold_collision_m: 0.005,
            tolerance_draping_distance_m: 0.02,
            tolerance_undraped_distance_m: 0.01,
            tolerance_droop_m: 0.02,
            tolerance_alignment_m: 0.01,
            halt_factor: 3.0,
            material_tolerance_rel: 0.05,
            material_halt_rel: 0.15,
            force_tolerance_rel: 0.2,
            force_halt_rel: 0.5,
            force_floor_n: 0.2,
            grasp_position_uncertainty_m: 0.0,
            deviation_tolerance_m: 0.02,
            deviation_halt_m: 0.06,
            min_coverage: 0.2,
            droop_gain: 1.0,
            raise_gain: 1.0,
            gain_scales: vec![1.0, 0.5, 1.5, 2.0],
            max_correction_m: 0.1,
            robot_mask_link_radius_m: 0.08,
            robot_mask_tool_radius_m: 0.05,
            max_commanded_offset_m: 0.1,
            max_commanded_rotation_rad: 0.35,
        }
    }
}

impl MonitorParams {
    /// The first setting out of range, with why (for the JOB's `monitor` section).
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        let positive = [
            (
                "tolerance_mold_collision_m",
                self.tolerance_mold_collision_m,
            ),
            (
                "tolerance_draping_distance_m",
                self.tolerance_draping_distance_m,
            ),
            (
                "tolerance_undraped_distance_m",
                self.tolerance_undraped_distance_m,
            ),
            ("tolerance_droop_m", self.tolerance_droop_m),
            ("tolerance_alignment_m", self.tolerance_alignment_m),
            ("material_tolerance_rel", self.material_tolerance_rel),
            ("force_tolerance_rel", self.force_tolerance_rel),
            ("force_floor_n", self.force_floor_n),
            ("deviation_tolerance_m", self.deviation_tolerance_m),
            ("droop_gain", self.droop_gain),
            ("raise_gain", self.raise_gain),
            ("max_correction_m", self.max_correction_m),
            ("max_commanded_offset_m", self.max_commanded_offset_m),
            (
                "max_commanded_rotation_rad",
                self.max_commanded_rotation_rad,
            ),
        ];
        if let Some((k, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Some((k, format!("must be a positive number, got {v}")));
        }
        let u = self.grasp_position_uncertainty_m;
        if !(u.is_finite() && (0.0..=0.01).contains(&u)) {
            return Some((
                "grasp_position_uncertainty_m",
                format!("must be a number in [0, 0.01], got {u}"),
            ));
        }
        if !(self.halt_factor.is_finite() && self.halt_factor >= 1.0) {
            return Some((
                "halt_factor",
                format!("must be at least 1, got {}", self.halt_factor),
            ));
        }
        for (k, halt, tol) in [
            (
                "material_halt_rel",
                self.material_halt_rel,
                self.material_tolerance_rel,
            ),
            (
                "force_halt_rel",
                self.force_halt_rel,
                self.force_tolerance_rel,
            ),
            (
                "deviation_halt_m",
                self.deviation_halt_m,
                self.deviation_tolerance_m,
            ),
        ] {
            if !(halt.is_finite() && halt >= tol) {
                return Some((
                    k,
                    format!("must be a number at least its tolerance {tol}, got {halt}"),
                ));
            }
        }
        for (k, r) in [
            ("robot_mask_link_radius_m", self.robot_mask_link_radius_m),
            ("robot_mask_tool_radius_m", self.robot_mask_tool_radius_m),
        ] {
            if !(0.0..=0.5).contains(&r) {
                return Some((k, format!("must be a number in [0, 0.5], got {r}")));
            }
        }
        if !(0.0..=1.0).contains(&self.min_coverage) {
            return Some((
                "min_coverage",
                format!("must be in [0, 1], got {}", self.min_coverage),
            ));
        }
        if self.gain_scales.is_empty()
            || self
                .gain_scales
                .iter()
                .any(|g| !(g.is_finite() && *g > 0.0))
        {
            return Some(("gain_scales", "give one or more positive numbers".into()));
        }
        None
    }

    /// The continue band of a constraint the monitor measures (None: not judged by error).
    pub fn tolerance(&self, k: ConstraintKind) -> Option<f64> {
        match k {
            ConstraintKind::MoldCollision => Some(self.tolerance_mold_collision_m),
            ConstraintKind::DrapingDistance => Some(self.tolerance_draping_distance_m),
            ConstraintKind::UndrapedDistance => Some(self.tolerance_undraped_distance_m),
            ConstraintKind::Droop => Some(self.tolerance_droop_m),
            ConstraintKind::Alignment => Some(self.tolerance_alignment_m),
            _ => None,
        }
    }
}

/// The three cases.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Case {
    Continue,
    Correct,
    Halt,
}

/// How one error compares with its bands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Band {
    Within,
    Beyond,
    Halt,
}

/// One quantity's error.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantityError {
    /// A constraint name, `force[r]` (N, norm of the difference) or `deviation_p95` (m).
    pub name: String,
    pub observed: f64,
    pub reference: f64,
    /// What the error is measured against: the reference, except for a force, where it is
    /// the force the model expects at the executed grasps with the material as read (N, norm).
    pub expected: f64,
    /// observed − expected (for forces: the norm of the vector difference).
    pub error: f64,
    pub tolerance: f64,
    pub halt: f64,
    /// Whether the observed value satisfies the constraint's limit (true for forces and
    /// deviation).
    pub within_limit: bool,
    pub band: Band,
}

/// What the reference (the plan's archive, or a validated correction) says of a stage.
#[derive(Clone, Debug)]
pub struct Reference {
    /// The simulated constraint report of the state being executed.
    pub report: ConstraintReport,
    /// Simulated force of each gripper on the sheet (N).
    pub forces: Vec<Vector3<f64>>,
}

/// What was observed.
#[derive(Clone, Debug, Default)]
pub struct Observed {
    /// Measured constraint values (cloud or cell report).
    pub values: Vec<(ConstraintKind, f64)>,
    /// Measured force on the sheet per gripper (N), where reported.
    pub forces: Vec<Option<Vector3<f64>>>,
    /// The material error the forces imply, when estimated (signed: + softer and heavier,
    /// − stiffer and lighter), and the force each gripper would feel with it (N): the residual
    /// force errors are judged against these instead of the reference.
    pub material_error: Option<f64>,
    pub explained_forces: Option<Vec<Vector3<f64>>>,
    /// What the grasp position uncertainty alone makes of the readings: the standard uncertainty
    /// of the material error (relative) and of each gripper's force (N), when estimated.
    pub material_uncertainty: Option<f64>,
    pub force_uncertainty_n: Option<Vec<f64>>,
    /// From a cloud: the deviation's 95th percentile (m) and the coverage of the free sheet.
    pub deviation_p95_m: Option<f64>,
    pub coverage: Option<f64>,
}

/// A decision with the errors that caused it (the default: halt, no reason yet).
#[derive(Clone, Debug)]
pub struct Intervention {
    pub case: Case,
    pub errors: Vec<QuantityError>,
    /// Case 2: the validated grasps (one per robot).
    pub corrected: Option<Vec<Grasp>>,
    /// Case 2: the re-simulation of the corrected state.
    pub resim: Option<Resim>,
    pub reason: String,
    /// Case 3 only because no correction rule applied or none was validated by re-simulation
    /// (every error was within its halt limit).
    pub uncorrectable: bool,
}

impl Default for Intervention {
    fn default() -> Self {
        Self {
            case: Case::Halt,
            errors: Vec::new(),
            corrected: None,
            resim: None,
            reason: String::new(),
            uncorrectable: false,
        }
    }
}

/// A re-simulated state: its constraint report (from the model, all eight constraints), the
/// simulated force of each gripper on the sheet (N), the shape (m) and the joint angles the
/// robots take to its grasps (rad per robot; `None` where unreachable, empty where not looked
/// at).
#[derive(Clone, Debug)]
pub struct Resim {
    pub report: ConstraintReport,
    pub forces: Vec<Vector3<f64>>,
    pub positions: Vec<crate::geometry::Point3>,
    pub joints: Vec<Option<Vec<f64>>>,
}

/// Re-simulates candidate grasps; `None` when the state does not solve.
pub type Validate<'a> = dyn Fn(&[Grasp]) -> Option<Resim> + 'a;

fn satisfies(kind: ConstraintKind, value: f64, limit: f64) -> bool {
    let v = if kind == ConstraintKind::Alignment {
        value.abs()
    } else {
        value
    };
    v.is_finite()
        && if kind.upper_bound() {
            v <= limit
        } else {
            v >= limit
        }
}

/// Compares observed and reference quantities.
pub fn errors(reference: &Reference, observed: &Observed, p: &MonitorParams) -> Vec<QuantityError> {
    let mut out = Vec::new();
    for &(kind, value) in &observed.values {
        let (Some(tol), Some(r)) = (p.tolerance(kind), reference.report.get(kind)) else {
            continue;
        };
        let Some(rv) = r.value else { continue };
        let e = value - rv;
        let ok = satisfies(kind, value, r.limit);
        let halt = p.halt_factor * tol;
        let band = if e.abs() > halt {
            Band::Halt
        } else if e.abs() > tol || !ok {
            Band::Beyond
        } else {
            Band::Within
        };
        out.push(QuantityError {
            name: kind.name().into(),
            observed: value,
            reference: rv,
            expected: rv,
            error: e,
            tolerance: tol,
            halt,
            within_limit: ok,
            band,
        });
    }
    // Two standard uncertainties widen a band: an error that large is not evidence.
    let allowance = |u: Option<f64>| 2.0 * u.filter(|u| u.is_finite()).unwrap_or(0.0);
    if let Some(m) = observed.material_error {
        let widen = allowance(observed.material_uncertainty);
        let (tol, halt) = (
            p.material_tolerance_rel + widen,
            p.material_halt_rel + widen,
        );
        out.push(QuantityError {
            name: "material_error".into(),
            observed: m,
            reference: 0.0,
            expected: 0.0,
            error: m,
            tolerance: tol,
            halt,
            within_limit: true,
            band: if !m.is_finite() || m.abs() > halt {
                Band::Halt
            } else if m.abs() > tol {
                Band::Beyond
            } else {
                Band::Within
            },
        });
    }
    for (r, f) in observed.forces.iter().enumerate() {
        let (Some(f), Some(fr)) = (f, reference.forces.get(r)) else {
            continue;
        };
        let scale = fr.norm().max(p.force_floor_n);
        let expected = observed
            .explained_forces
            .as_ref()
            .and_then(|x| x.get(r))
            .unwrap_or(fr);
        let e = (f - expected).norm();
        let widen = allowance(
            observed
                .force_uncertainty_n
                .as_ref()
                .and_then(|u| u.get(r).copied()),
        );
        let (tol, halt) = (
            p.force_tolerance_rel * scale + widen,
            p.force_halt_rel * scale + widen,
        );
        out.push(QuantityError {
            name: format!("force[{r}]"),
            observed: f.norm(),
            reference: fr.norm(),
            expected: expected.norm(),
            error: e,
            tolerance: tol,
            halt,
            within_limit: true,
            band: if e > halt {
                Band::Halt
            } else if e > tol {
                Band::Beyond
            } else {
                Band::Within
            },
        });
    }
    if let Some(d) = observed.deviation_p95_m {
        out.push(QuantityError {
            name: "deviation_p95".into(),
            observed: d,
            reference: 0.0,
            expected: 0.0,
            error: d,
            tolerance: p.deviation_tolerance_m,
            halt: p.deviation_halt_m,
            within_limit: true,
            band: if !d.is_finite() || d > p.deviation_halt_m {
                Band::Halt
            } else if d > p.deviation_tolerance_m {
                Band::Beyond
            } else {
                Band::Within
            },
        });
    }
    out
}

/// Candidate corrections of `grasps` for the errors, at gain scale `scale`.
fn corrections(
    grasps: &[Grasp],
    material_fix: Option<&[Grasp]>,
    boundary: &BoundaryLoop,
    errs: &[QuantityError],
    p: &MonitorParams,
    scale: f64,
) -> Option<Vec<Grasp>> {
    // A material error beyond tolerance: start from the grasps that restore the planned forces.
    // Or forces off that no material error explains: from the grasps that restore them.
    let material = errs.iter().any(|e| {
        (e.name == "material_error" || e.name.starts_with("force[")) && e.band != Band::Within
    });
    let base: &[Grasp] = match (material, material_fix) {
        (true, Some(m)) => m,
        _ => grasps,
    };
    let grasps = base;
    let get = |name: &str| {
        errs.iter()
            .find(|e| e.name == name && e.band != Band::Within)
    };
    let mut shift_along = 0.0; // outward along the edge, m
    let mut lift = 0.0f64; // up, m
    if let Some(e) = get("droop") {
        shift_along = p.droop_gain * scale * e.error;
    }
    for name in ["undraped_distance", "mold_collision"] {
        if let Some(e) = get(name)
            && e.error < 0.0
        {
            lift = lift.max(p.raise_gain * scale * -e.error);
        }
    }
    if shift_along == 0.0 && lift == 0.0 {
        return (material && material_fix.is_some()).then(|| base.to_vec());
    }
    shift_along = shift_along.clamp(-p.max_correction_m, p.max_correction_m);
    lift = lift.min(p.max_correction_m);
    let perimeter = boundary.perimeter_m();
    let mean_s = grasps.iter().map(|g| g.at.s_m).sum::<f64>() / grasps.len().max(1) as f64;
    Some(
        grasps
            .iter()
            .map(|g| {
                // Outward: away from the grasps' mean position along the boundary.
                let dir = if g.at.s_m >= mean_s { 1.0 } else { -1.0 };
                let ds = dir * shift_along;
                let s = (g.at.s_m + ds).rem_euclid(perimeter);
                let at = boundary.at(s);
                let mut pose = g.pose;
                // The TCP frame's x axis runs along the edge (increasing s).
                pose.translation += pose.rotation * Vector3::new(ds, 0.0, 0.0);
                pose.translation.z += lift;
                Grasp { at, pose }
            })
            .collect(),
    )
}

/// Decides on one observation. `material_fix`: grasps that restore the planned gripper forces
/// under the estimated material error (from the caller's re-simulation); `validate`
/// re-simulates candidate grasps (with the material as estimated).
pub fn decide(
    reference: &Reference,
    observed: &Observed,
    grasps: &[Grasp],
    boundary: &BoundaryLoop,
    p: &MonitorParams,
    material_fix: Option<&[Grasp]>,
    validate: &Validate,
) -> Intervention {
    let errs = errors(reference, observed, p);
    let halt = |reason: String, errs: Vec<QuantityError>| Intervention {
        case: Case::Halt,
        errors: errs,
        corrected: None,
        resim: None,
        reason,
        uncorrectable: false,
    };
    if let Some(c) = observed.coverage
        && c < p.min_coverage
    {
        return halt(
            format!(
                "the sensors saw {:.0} % of the free sheet (at least {:.0} % needed)",
                100.0 * c,
                100.0 * p.min_coverage
            ),
            errs,
        );
    }
    let describe = |e: &QuantityError| {
        format!(
            "{} error {:+.4} (observed {:.4}, expected {:.4}{}; tolerance {:.4}, halt {:.4})",
            e.name,
            e.error,
            e.observed,
            e.expected,
            if e.expected == e.reference {
                String::new()
            } else {
                format!(" at the executed grasps, {:.4} in the plan", e.reference)
            },
            e.tolerance,
            e.halt
        )
    };
    let halting: Vec<String> = errs
        .iter()
        .filter(|e| e.band == Band::Halt)
        .map(describe)
        .collect();
    if !halting.is_empty() {
        return halt(
            format!("beyond the halt limit: {}", halting.join("; ")),
            errs,
        );
    }
    let beyond: Vec<&QuantityError> = errs.iter().filter(|e| e.band == Band::Beyond).collect();
    if beyond.is_empty() {
        return Intervention {
            case: Case::Continue,
            errors: errs,
            corrected: None,
            resim: None,
            reason: "every error within its tolerance".into(),
            uncorrectable: false,
        };
    }
    let what: Vec<String> = beyond.iter().map(|e| describe(e)).collect();
    // Bias of the real sheet against the model, carried over to the corrected state.
    let bias = |k: ConstraintKind| {
        errs.iter()
            .find(|e| e.name == k.name())
            .map_or(0.0, |e| e.error)
    };
    // Why the last candidate re-simulated was not validated (its failing constraints).
    let mut last_failed: Option<String> = None;
    for &scale in &p.gain_scales {
        let Some(candidate) = corrections(grasps, material_fix, boundary, &errs, p, scale) else {
            break;
        };
        let Some(resim) = validate(&candidate) else {
            continue;
        };
        let failed: Vec<String> = ConstraintKind::ALL
            .iter()
            .filter(|&&k| {
                let Some(v) = resim.report.get(k) else {
                    return true;
                };
                !match (v.value, p.tolerance(k).is_some()) {
                    // A measured constraint: the corrected prediction plus the observed bias.
                    (Some(x), true) => satisfies(k, x + bias(k), v.limit),
                    _ => v.satisfied,
                }
            })
            .map(
                |&k| match resim.report.get(k).and_then(|v| v.detail.as_deref()) {
                    Some(d) => format!("{} ({d})", k.name()),
                    None => k.name().to_string(),
                },
            )
            .collect();
        if !failed.is_empty() {
            last_failed = Some(format!("gain scale {scale}: {}", failed.join(", ")));
            continue;
        }
        return Intervention {
            case: Case::Correct,
            errors: errs,
            corrected: Some(candidate),
            resim: Some(resim),
            reason: format!(
                "corrected (gain scale {scale}) for: {}; the corrected state re-simulated \
                 and every constraint holds with the observed bias",
                what.join("; ")
            ),
            uncorrectable: false,
        };
    }
    let why = if corrections(grasps, material_fix, boundary, &errs, p, 1.0).is_none() {
        "no correction rule applies"
    } else {
        "no correction validated by re-simulation"
    };
    let last = last_failed.map_or(String::new(), |f| {
        format!(" (the last candidate re-simulated, {f}, fails there)")
    });
    Intervention {
        uncorrectable: true,
        ..halt(format!("{why} for: {}{last}", what.join("; ")), errs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constraints::ConstraintValue;

    fn reference() -> Reference {
        let mut r = ConstraintReport::default();
        r.set(
            ConstraintKind::Droop,
            ConstraintValue::judge(ConstraintKind::Droop, 0.2, 0.6),
        );
        r.set(
            ConstraintKind::UndrapedDistance,
            ConstraintValue::judge(ConstraintKind::UndrapedDistance, 0.05, 0.01),
        );
        Reference {
            report: r,
            forces: vec![Vector3::new(0.0, 0.0, 2.0)],
        }
    }

    #[test]
    fn bands_of_constraint_force_and_deviation_errors() {
        let p = MonitorParams::default();
        let obs = Observed {
            values: vec![
                (ConstraintKind::Droop, 0.21),
                (ConstraintKind::UndrapedDistance, 0.03),
            ],
            forces: vec![Some(Vector3::new(0.0, 0.0, 2.6))],
            material_error: Some(0.08),
            explained_forces: Some(vec![Vector3::new(0.0, 0.0, 2.1)]),
            deviation_p95_m: Some(0.07),
            coverage: Some(0.9),
            ..Observed::default()
        };
        let e = errors(&reference(), &obs, &p);
        assert_eq!(e.len(), 5);
        assert_eq!(e[0].band, Band::Within); // droop +0.01 ≤ 0.02
        assert!((e[0].error - 0.01).abs() < 1e-12);
        assert_eq!(e[1].band, Band::Beyond); // undraped −0.02: > 0.01, ≤ 0.03
        assert_eq!(e[2].name, "material_error");
        assert_eq!(e[2].band, Band::Beyond); // 8 %: > 5 %, ≤ 15 %
        // The force residual against the explained 2.1 N: 0.5 N of 2 N = 25 % > 20 %.
        assert_eq!(e[3].band, Band::Beyond);
        assert!((e[3].error - 0.5).abs() < 1e-12);
        // It says what it was measured against: 2.1 N expected, 2 N in the plan.
        assert_eq!((e[3].expected, e[3].reference), (2.1, 2.0));
        assert_eq!(e[0].expected, e[0].reference);
        assert_eq!(e[4].band, Band::Halt); // deviation 0.07 > 0.06
    }

    #[test]
    fn uncertain_readings_widen_their_bands_by_two_standard_uncertainties() {
        let p = MonitorParams::default();
        let obs = |mu: Option<f64>, fu: Option<Vec<f64>>| Observed {
            forces: vec![Some(Vector3::new(0.0, 0.0, 2.55))],
            material_error: Some(0.2),
            explained_forces: Some(vec![Vector3::new(0.0, 0.0, 2.0)]),
            material_uncertainty: mu,
            force_uncertainty_n: fu,
            ..Observed::default()
        };
        // Certain: 20 % > the 15 % halt; 0.55 N of 2 N = 27.5 % > 20 %.
        let e = errors(&reference(), &obs(None, None), &p);
        assert_eq!((e[0].band, e[1].band), (Band::Halt, Band::Beyond));
        // σ = 3 %: bands 5 + 6 = 11 % and 15 + 6 = 21 % → beyond, not halt.
        let e = errors(&reference(), &obs(Some(0.03), None), &p);
        assert_eq!(e[0].band, Band::Beyond);
        assert!((e[0].tolerance - 0.11).abs() < 1e-12 && (e[0].halt - 0.21).abs() < 1e-12);
        // σ = 8 %: tolerance 21 % → within. Forces σ = 0.1 N: 0.55 N ≤ 0.4 + 0.2 N → within.
        let e = errors(&reference(), &obs(Some(0.08), Some(vec![0.1])), &p);
        assert_eq!((e[0].band, e[1].band), (Band::Within, Band::Within));
        assert!((e[1].tolerance - 0.6).abs() < 1e-12);
        // An unknown (infinite) uncertainty widens nothing rather than everything.
        let e = errors(&reference(), &obs(Some(f64::INFINITY), None), &p);
        assert_eq!(e[0].band, Band::Halt);
    }

    #[test]
    fn a_limit_violated_within_tolerance_is_still_beyond() {
        let p = MonitorParams::default();
        let mut r = reference();
        r.report.set(
            ConstraintKind::Droop,
            ConstraintValue::judge(ConstraintKind::Droop, 0.59, 0.6),
        );
        let obs = Observed {
            values: vec![(ConstraintKind::Droop, 0.605)],
            ..Observed::default()
        };
        let e = errors(&r, &obs, &p);
        assert_eq!(e[0].band, Band::Beyond);
        assert!(!e[0].within_limit);
    }
}
