//! Limits of the eight constraints, every one a job parameter with a default.

use serde::{Deserialize, Serialize};

/// Constraint limits (SPEC §4). Distances in metres, energy in joules.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// 1. Largest elastic energy E_membrane + E_bending of the undraped sheet (J). Default 2.0 J.
    pub max_elastic_energy_j: f64,
    /// 2. Smallest gap between the undraped sheet and the mold (m). Default: the ply thickness h.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_margin_m: Option<f64>,
    /// 2. Sheet within this rest distance (m) of the draped region is next to the drape line by
    ///    construction and not checked for contact. Default: 2 mean mesh edge lengths.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_exclusion_m: Option<f64>,
    /// 3. Smallest gap between two non-adjacent sheet triangles (m). Default: the thickness h.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub self_margin_m: Option<f64>,
    /// 4. Largest distance of a vertex of the zone being draped from its target (m). Default 0.15 m.
    pub max_draping_distance_m: f64,
    /// 5. Smallest distance of a vertex of a later zone from the mold (m), not counting the
    ///    band `contact_exclusion_m` next to the drape line. Default 0.01 m.
    pub min_undraped_distance_m: f64,
    /// 6. Droop weight c1 of d1 (free extremities below the grasps). Default 1.
    pub droop_c1: f64,
    /// 6. Droop weight c2 of d2 (grasped edge below the grasps). Default 1.
    pub droop_c2: f64,
    /// 6. Largest droop factor f = c1·d1 + c2·d2 (m). Default 0.6 m.
    pub max_droop_m: f64,
    /// 7. Largest |over/undershoot| of the zone's ply edge against the mold demarcation (m).
    ///    Default 0.05 m.
    pub max_alignment_m: f64,
    /// 8. Smallest Yoshikawa manipulability of every robot. Default 0.01.
    pub min_manipulability: f64,
    /// 8. Smallest gap (m) between each robot's links (capsules of the robot's `link_radius`
    ///    around its DH links) and the mold, the sheet (beyond its own jaw) and the other
    ///    robots' bodies; the wrist (last link and tool), which the grasp pose alone places,
    ///    must only not touch (`constraints::arm_clearance`); the same along the moves between
    ///    stages against the mold and the other robots (`planner::check_move`). Default 0.01 m
    ///    (on top of radii a little larger than the arms').
    pub min_arm_clearance_m: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_elastic_energy_j: 2.0,
            contact_margin_m: None,
            contact_exclusion_m: None,
            self_margin_m: None,
            max_draping_distance_m: 0.15,
            min_undraped_distance_m: 0.01,
            droop_c1: 1.0,
            droop_c2: 1.0,
            max_droop_m: 0.6,
            max_alignment_m: 0.05,
            min_manipulability: 0.01,
            min_arm_clearance_m: 0.01,
        }
    }
}

impl Limits {
    /// The first limit that is not a finite, non-negative number, as (field, value).
    pub fn invalid(&self) -> Option<(&'static str, f64)> {
        let opt = |v: Option<f64>| v.unwrap_or(0.0);
        [
            ("max_elastic_energy_j", self.max_elastic_energy_j),
            ("contact_margin_m", opt(self.contact_margin_m)),
            ("contact_exclusion_m", opt(self.contact_exclusion_m)),
            ("self_margin_m", opt(self.self_margin_m)),
            ("max_draping_distance_m", self.max_draping_distance_m),
            ("min_undraped_distance_m", self.min_undraped_distance_m),
            ("droop_c1", self.droop_c1),
            ("droop_c2", self.droop_c2),
            ("max_droop_m", self.max_droop_m),
            ("max_alignment_m", self.max_alignment_m),
            ("min_manipulability", self.min_manipulability),
            ("min_arm_clearance_m", self.min_arm_clearance_m),
        ]
        .into_iter()
        .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
    }
}
