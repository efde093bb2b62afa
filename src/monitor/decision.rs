//! The decision from a monitoring-error report: the cell measured some of the eight constraint
//! values itself; error = observed − archived per constraint (SPEC §6). A measured value that
//! still satisfies its limit is within tolerance (case 1); one beyond its limit halts (case 3).
//! Corrective grasps (case 2) need the point-cloud pipeline and re-simulation of the
//! intervention controller; without them a violated limit halts.

use crate::constraints::ConstraintKind;

/// What the plan archived for one constraint at a stage.
#[derive(Clone, Debug, PartialEq)]
pub struct ArchivedConstraint {
    pub kind: ConstraintKind,
    /// The simulated value (unit of the kind); `None` where it did not apply.
    pub value: Option<f64>,
    pub limit: f64,
}

/// The three cases of the paper's §V.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Case {
    Continue,
    Correct,
    Halt,
}

/// One constraint's error.
#[derive(Clone, Debug, PartialEq)]
pub struct ConstraintError {
    pub kind: ConstraintKind,
    pub observed: f64,
    pub archived: f64,
    /// observed − archived.
    pub error: f64,
    /// How far the value may move from the archived one before its limit is crossed (≥ 0).
    pub tolerance: f64,
    pub within_tolerance: bool,
}

/// A decision with the errors that caused it.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    pub case: Case,
    pub errors: Vec<ConstraintError>,
    pub reason: String,
}

/// Why a report could not be judged.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReportError {
    #[error("measured[{0}].name: unknown constraint `{1}`")]
    UnknownConstraint(usize, String),
    #[error("measured[{0}].value: must be finite")]
    NotFinite(usize),
    #[error("measured[{0}]: `{1}` given twice")]
    Duplicate(usize, String),
}

/// Judges measured constraint values against the archive of the stage.
pub fn decide_from_measured(
    archived: &[ArchivedConstraint],
    measured: &[(String, f64)],
) -> Result<Decision, ReportError> {
    let mut errors = Vec::with_capacity(measured.len());
    for (i, (name, value)) in measured.iter().enumerate() {
        let kind = ConstraintKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| ReportError::UnknownConstraint(i, name.clone()))?;
        if !value.is_finite() {
            return Err(ReportError::NotFinite(i));
        }
        if errors.iter().any(|e: &ConstraintError| e.kind == kind) {
            return Err(ReportError::Duplicate(i, name.clone()));
        }
        let a = archived.iter().find(|a| a.kind == kind);
        let limit = a.map_or(f64::NAN, |a| a.limit);
        let archived_value = a.and_then(|a| a.value).unwrap_or(f64::NAN);
        let signed = |v: f64| {
            if kind == ConstraintKind::Alignment {
                v.abs()
            } else {
                v
            }
        };
        let ok = |v: f64| {
            let v = signed(v);
            if kind.upper_bound() {
                v <= limit
            } else {
                v >= limit
            }
        };
        let tolerance = if archived_value.is_finite() {
            (limit - signed(archived_value)).abs()
        } else {
            f64::NAN
        };
        errors.push(ConstraintError {
            kind,
            observed: *value,
            archived: archived_value,
            error: value - archived_value,
            tolerance,
            within_tolerance: limit.is_finite() && ok(*value),
        });
    }
    let bad: Vec<String> = errors
        .iter()
        .filter(|e| !e.within_tolerance)
        .map(|e| format!("{} = {} beyond its limit", e.kind.name(), e.observed))
        .collect();
    Ok(if bad.is_empty() {
        Decision {
            case: Case::Continue,
            errors,
            reason: "every measured constraint within its limit".into(),
        }
    } else {
        Decision {
            case: Case::Halt,
            errors,
            reason: format!(
                "{}; no validated correction is available from a monitoring-error report",
                bad.join("; ")
            ),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn archive() -> Vec<ArchivedConstraint> {
        vec![
            ArchivedConstraint {
                kind: ConstraintKind::Droop,
                value: Some(0.2),
                limit: 0.6,
            },
            ArchivedConstraint {
                kind: ConstraintKind::UndrapedDistance,
                value: Some(0.05),
                limit: 0.01,
            },
        ]
    }

    #[test]
    fn within_limits_continues_beyond_halts() {
        let d = decide_from_measured(&archive(), &[("droop".into(), 0.3)]).unwrap();
        assert_eq!(d.case, Case::Continue);
        assert!((d.errors[0].error - 0.1).abs() < 1e-12);
        assert!((d.errors[0].tolerance - 0.4).abs() < 1e-12);
        // A lower bound: the undraped sheet 5 mm from the mold is closer than the 10 mm limit.
        let d = decide_from_measured(&archive(), &[("undraped_distance".into(), 0.005)]).unwrap();
        assert_eq!(d.case, Case::Halt);
        assert!(d.reason.contains("undraped_distance"));
        assert!(matches!(
            decide_from_measured(&archive(), &[("sag".into(), 0.1)]),
            Err(ReportError::UnknownConstraint(0, _))
        ));
        assert!(matches!(
            decide_from_measured(&archive(), &[("droop".into(), f64::NAN)]),
            Err(ReportError::NotFinite(0))
        ));
    }
}
