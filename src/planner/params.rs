//! Planner settings with their defaults (SPEC §5); `input::job` builds them from the JOB's
//! `search` section.

use crate::robot::IkParams;

/// Search settings.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchParams {
    /// Discretisation step as a fraction of the ply size (its bounding-box longest side).
    /// Default 0.04 (the paper uses 3–5 %).
    pub fraction: f64,
    /// TCP speed during transitions (m/s). Default 0.25.
    pub tcp_speed_m_s: f64,
    /// Release + re-grasp time when a grasp point changes (s). Default 3.
    pub regrasp_time_s: f64,
    /// The fraction of each joint's published largest speed the moves from and to the home
    /// angles run at (joint by joint, synchronised): their times in the plan. Default 1 (the
    /// published speeds: the shortest such moves can take).
    pub joint_speed_fraction: f64,
    /// Draping force (N). Default 10.
    pub drape_force_n: f64,
    /// Impedance stiffness of the arms (N/m). Default 1000: δ = F/K = 1 cm.
    pub impedance_n_m: f64,
    /// Grasp heights above the drape line as fractions of the free sheet length. Default: from
    /// 0.2 to 0.6 at the discretisation step, at most 5 values, and a widening tier (after
    /// every chord ratio) at the first chord ratio with steep heights from 0.65 to 0.9 — for a
    /// drape line on a wall that faces the mold ahead, where every lower chord runs into it. The
    /// last tier takes the heights along the mold's normal instead of +z ([`Tier::along_normal`]).
    pub lift_fractions: Option<Vec<f64>>,
    /// Chords from the drape line to the grasp as fractions of the free length, tried in order:
    /// a stage's candidates at `chord_ratios[t + 1]` are generated only once every state of that
    /// stage at the ratios before is shown infeasible (progressive widening). Default 0.995
    /// (near-taut), then 0.98 and 0.95: a sheet that keeps a curved section between the drape line
    /// and the grippers (hat stringers, domes) is stretched when held near-taut.
    pub chord_ratios: Vec<f64>,
    /// Span along the edge over which the jaw's orientation follows the draped edge (m). Default
    /// 0.06 (the default jaw width).
    pub jaw_span_m: f64,
    /// Smallest clearance (m) between the mold and the straight chord from the drape line to a
    /// grasp; closer candidates are rejected before the FEM. Default 0.01.
    pub chord_clearance_m: f64,
    /// Newton iterations allowed per FEM solve of a state; a state that does not converge is
    /// rejected. Default 250.
    pub max_newton_iterations: usize,
    /// A state is warm-started from the nearest solved state of its stage only when no robot's
    /// TCP is farther than this from its position there (m); otherwise it is solved cold. Default
    /// 0.02: a neighbour one discretisation step away (4 cm on a 1 m ply) is a worse start than
    /// the flat sheet (part A: 73 vs 60 Newton iterations per solve, BENCHMARKS.md) — the held
    /// vertices move at most 5 mm per Newton iteration and the sheet crawls after them.
    pub warm_start_within_m: f64,
    /// Planning time budget (s): when it runs out the search stops and returns the cheapest plan
    /// through the states shown feasible so far (not proven optimal), or, when some stage has
    /// none yet, what it learned. Checked between states and at every Newton iteration. Default
    /// none (the search runs until it has the optimum or has shown that no plan exists).
    pub time_limit_s: Option<f64>,
    /// The material-branch check (`branch.rs`): every state of the plan must keep its
    /// equilibrium with the bending rigidity and areal density off by this relative error both
    /// ways (softer and heavier, stiffer and lighter). None (default): the monitor's halt limit
    /// `monitor.material_halt_rel` (0.15), so a material error the monitor corrects instead of
    /// halting does not move the sheet into another equilibrium; 0: no check.
    pub material_branch_rel: Option<f64>,
    /// Drop the bounding heuristic: every outline edge, every pair of grasp points, no symmetry.
    pub exhaustive: bool,
    pub ik: IkParams,
}

impl Default for SearchParams {
    fn default() -> Self {
        Self {
            fraction: 0.04,
            tcp_speed_m_s: 0.25,
            regrasp_time_s: 3.0,
            joint_speed_fraction: 1.0,
            drape_force_n: 10.0,
            impedance_n_m: 1000.0,
            lift_fractions: None,
            chord_ratios: vec![0.995, 0.98, 0.95],
            jaw_span_m: 0.06,
            chord_clearance_m: 0.01,
            max_newton_iterations: 250,
            warm_start_within_m: 0.02,
            time_limit_s: None,
            material_branch_rel: None,
            exhaustive: false,
            ik: IkParams::default(),
        }
    }
}

/// One rung of a stage's widening ladder (`SearchParams::tier`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tier {
    /// Chord from the drape line to the grasp as a fraction of the free length.
    pub chord_ratio: f64,
    /// The default heights' steep set (0.65 … 0.9 of the free length) instead of 0.2 … 0.6;
    /// never set when the job gives `lift_fractions`.
    pub steep: bool,
    /// Heights measured along the mold's normal at the drape line and the chord's run along the
    /// mold there (towards the grasp point's draped target), instead of along +z and
    /// horizontally: for a drape line on a steep flank that falls away ahead (the far side of a
    /// cylinder or a dome), where every grasp above the drape line holds the zone far from its
    /// target.
    pub along_normal: bool,
}

impl SearchParams {
    /// Rungs of the widening ladder: one per chord ratio, the steep-height rung when the
    /// heights are the defaults, and last the rung along the mold's normal.
    pub fn tier_count(&self) -> usize {
        self.chord_ratios.len() + usize::from(self.lift_fractions.is_none()) + 1
    }

    /// Rung `t` (< [`Self::tier_count`]): the chord ratios in order, then the first ratio with
    /// steep heights (default heights only), then the first ratio with the heights (not steep)
    /// along the mold's normal. Panics when `t` is out of range or there is no chord ratio (the
    /// job validation ensures at least one).
    pub fn tier(&self, t: usize) -> Tier {
        assert!(t < self.tier_count(), "tier {t} out of range");
        let first = self.chord_ratios[0];
        match self.chord_ratios.get(t) {
            Some(&chord_ratio) => Tier {
                chord_ratio,
                steep: false,
                along_normal: false,
            },
            None if t + 1 < self.tier_count() => Tier {
                chord_ratio: first,
                steep: true,
                along_normal: false,
            },
            None => Tier {
                chord_ratio: first,
                steep: false,
                along_normal: true,
            },
        }
    }

    /// δ = F_drape / K_impedance (m).
    pub fn compliance_m(&self) -> f64 {
        self.drape_force_n / self.impedance_n_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ladder_is_the_chord_ratios_then_the_steep_rung_then_the_normal_rung() {
        let p = SearchParams::default();
        assert_eq!(p.tier_count(), 5);
        let rungs: Vec<Tier> = (0..p.tier_count()).map(|t| p.tier(t)).collect();
        assert_eq!(
            rungs.iter().map(|r| r.chord_ratio).collect::<Vec<_>>(),
            vec![0.995, 0.98, 0.95, 0.995, 0.995]
        );
        assert_eq!(
            rungs.iter().map(|r| r.steep).collect::<Vec<_>>(),
            vec![false, false, false, true, false]
        );
        assert_eq!(
            rungs.iter().map(|r| r.along_normal).collect::<Vec<_>>(),
            vec![false, false, false, false, true]
        );
        let given = SearchParams {
            lift_fractions: Some(vec![0.3]),
            ..SearchParams::default()
        };
        assert_eq!(given.tier_count(), 4);
        assert!((0..4).all(|t| !given.tier(t).steep));
        assert!((0..3).all(|t| !given.tier(t).along_normal));
        assert!(given.tier(3).along_normal);
    }
}
