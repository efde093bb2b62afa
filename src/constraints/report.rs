//! The constraint report: the eight values with their limits and whether each holds.

use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};

/// The eight constraints, in SPEC order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ConstraintKind {
    ElasticEnergy,
    MoldCollision,
    SelfCollision,
    DrapingDistance,
    UndrapedDistance,
    Droop,
    Alignment,
    Manipulability,
}

impl ConstraintKind {
    pub const ALL: [ConstraintKind; 8] = [
        Self::ElasticEnergy,
        Self::MoldCollision,
        Self::SelfCollision,
        Self::DrapingDistance,
        Self::UndrapedDistance,
        Self::Droop,
        Self::Alignment,
        Self::Manipulability,
    ];

    /// The wire name (`elastic_energy`, `mold_collision`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::ElasticEnergy => "elastic_energy",
            Self::MoldCollision => "mold_collision",
            Self::SelfCollision => "self_collision",
            Self::DrapingDistance => "draping_distance",
            Self::UndrapedDistance => "undraped_distance",
            Self::Droop => "droop",
            Self::Alignment => "alignment",
            Self::Manipulability => "manipulability",
        }
    }

    /// The unit of the value.
    pub fn unit(self) -> &'static str {
        match self {
            Self::ElasticEnergy => "J",
            Self::Manipulability => "1",
            _ => "m",
        }
    }

    /// Whether the value must be at most (true) or at least (false) the limit.
    pub fn upper_bound(self) -> bool {
        matches!(
            self,
            Self::ElasticEnergy | Self::DrapingDistance | Self::Droop | Self::Alignment
        )
    }

    fn index(self) -> usize {
        Self::ALL.iter().position(|&k| k == self).expect("listed")
    }
}

/// One constraint's value against its limit.
#[derive(Clone, Debug, PartialEq)]
pub struct ConstraintValue {
    /// The measured value (unit per [`ConstraintKind::unit`]); `None` when the constraint does
    /// not apply to this state (e.g. no later zone at the last stage) — then it holds.
    pub value: Option<f64>,
    pub limit: f64,
    pub satisfied: bool,
    /// Why, when the number alone does not say (e.g. which robot cannot reach).
    pub detail: Option<String>,
}

impl ConstraintValue {
    /// A value judged against its limit in the direction of `kind`. Alignment compares |value|.
    pub fn judge(kind: ConstraintKind, value: f64, limit: f64) -> Self {
        let v = if kind == ConstraintKind::Alignment {
            value.abs()
        } else {
            value
        };
        let satisfied = v.is_finite()
            && if kind.upper_bound() {
                v <= limit
            } else {
                v >= limit
            };
        Self {
            value: Some(value),
            limit,
            satisfied,
            detail: None,
        }
    }

    /// A constraint that does not apply here (it holds).
    pub fn not_applicable(limit: f64, why: &str) -> Self {
        Self {
            value: None,
            limit,
            satisfied: true,
            detail: Some(why.to_string()),
        }
    }

    pub fn with_detail(mut self, detail: impl Into<String>) -> Self {
        self.detail = Some(detail.into());
        self
    }

    /// How far beyond its limit the value is, relative to the limit scale (0 when satisfied):
    /// the measure of "closest to feasible".
    pub fn violation(&self, kind: ConstraintKind) -> f64 {
        if self.satisfied {
            return 0.0;
        }
        let Some(v) = self.value else { return 1.0 };
        let v = if kind == ConstraintKind::Alignment {
            v.abs()
        } else {
            v
        };
        if !v.is_finite() {
            return f64::MAX;
        }
        let scale = self.limit.abs().max(1e-9);
        let excess = if kind.upper_bound() {
            v - self.limit
        } else {
            self.limit - v
        };
        let r = excess / scale;
        // A failure not explained by the number (e.g. an intersection) counts as 1.
        if r > 0.0 { r } else { 1.0 }
    }
}

impl Serialize for ConstraintValue {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("value", &self.value)?;
        m.serialize_entry("limit", &self.limit)?;
        m.serialize_entry("satisfied", &self.satisfied)?;
        if let Some(d) = &self.detail {
            m.serialize_entry("detail", d)?;
        }
        m.end()
    }
}

/// The eight constraints of a state; entries not yet evaluated (cheap checks only) are `None`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ConstraintReport {
    values: [Option<ConstraintValue>; 8],
}

impl ConstraintReport {
    pub fn set(&mut self, kind: ConstraintKind, value: ConstraintValue) {
        self.values[kind.index()] = Some(value);
    }

    pub fn get(&self, kind: ConstraintKind) -> Option<&ConstraintValue> {
        self.values[kind.index()].as_ref()
    }

    /// Whether all eight are evaluated and hold.
    pub fn feasible(&self) -> bool {
        self.values
            .iter()
            .all(|v| v.as_ref().is_some_and(|v| v.satisfied))
    }

    /// Whether every evaluated constraint holds.
    pub fn none_violated(&self) -> bool {
        self.values.iter().flatten().all(|v| v.satisfied)
    }

    /// The evaluated constraints that fail.
    pub fn violated(&self) -> Vec<ConstraintKind> {
        ConstraintKind::ALL
            .into_iter()
            .filter(|&k| self.get(k).is_some_and(|v| !v.satisfied))
            .collect()
    }

    /// Sum of normalised violations (0 when feasible).
    pub fn total_violation(&self) -> f64 {
        ConstraintKind::ALL
            .into_iter()
            .filter_map(|k| self.get(k).map(|v| v.violation(k)))
            .sum()
    }

    /// (kind, value) of the evaluated constraints in SPEC order.
    pub fn iter(&self) -> impl Iterator<Item = (ConstraintKind, &ConstraintValue)> {
        ConstraintKind::ALL
            .into_iter()
            .filter_map(|k| self.get(k).map(|v| (k, v)))
    }
}

impl Serialize for ConstraintReport {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        for (k, v) in self.iter() {
            m.serialize_entry(k.name(), v)?;
        }
        m.end()
    }
}
