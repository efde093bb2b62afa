//! Solving a stage state with tack contact: prepreg is tacky, so sheet that comes down onto the
//! mold next to the draped region sticks there. After each equilibrium, the free vertices that
//! touch or pass through the mold (signed distance below the thickness) and connect to the draped
//! region through such vertices are fixed where they touch — where they are when they lie within
//! the thickness above the mold, on their closest mold point when the contact-free solve took
//! them through it — and the state is solved again from the previous shape. Those solves stop at
//! a loose tolerance (they only decide what lands next); the shape the loop ends with is solved
//! once more to the full tolerance. Only the zone being draped is tacked: a later zone touching
//! the mold, or touching anywhere else, is a real collision and is left to constraints 2 and 5.

use nalgebra::Vector3;

use super::{Part, StageSupports};
use crate::shell::{FixedSet, NewtonParams, SolveReport, Workspace, solve_with};

/// The residual tolerance of the tack loop's intermediate solves, as a multiple of the solve's
/// own (as the cold continuation's intermediate stages): they place the sheet to well within
/// the thickness that decides what touches, and their last quadratic steps buy nothing. The
/// solve's own tolerance is usually its round-off floor, 32 ε · E·h · reach (~1e-8 N for the
/// example parts), so this stops the loose solves at ~0.1 N, where a membrane of E·h = 1e6 N/m is
/// within ~0.1 µm of its equilibrium in-plane. 1e6 before session 18: part A 26.3 → 20.8 Newton
/// iterations per solve, the same plans for parts A / B / C; at 1e8 the final solves of two
/// part A states, started from shapes that loose, ran out of iterations (BENCHMARKS.md).
pub const LOOSE_TOLERANCE: f64 = 1e7;

/// Settings of the tack loop.
#[derive(Clone, Debug, PartialEq)]
pub struct SettleParams {
    pub newton: NewtonParams,
    /// Most re-solves after tacking (default 8), not counting the final full-tolerance solve.
    pub max_passes: usize,
    /// Gravity (m/s²). Default (0, 0, −9.81).
    pub gravity: Vector3<f64>,
}

impl Default for SettleParams {
    fn default() -> Self {
        Self {
            newton: NewtonParams::default(),
            max_passes: 8,
            gravity: Vector3::new(0.0, 0.0, -9.81),
        }
    }
}

/// A settled stage state.
#[derive(Clone, Debug)]
pub struct Settled {
    /// The final solve (its positions are the state's shape).
    pub report: SolveReport,
    /// The supports including the tacked vertices (added to `draped`).
    pub supports: StageSupports,
    /// Vertices tacked onto the mold beyond the draped zones.
    pub tacked: Vec<usize>,
    /// Solves done (1 + tack passes + the final full-tolerance solve).
    pub solves: usize,
    /// Newton iterations over all solves.
    pub iterations: usize,
}

/// Solves the state held by `supports`, tacking sheet that lands next to the drape line.
pub fn settle(
    part: &Part,
    ws: &mut Workspace,
    mut supports: StageSupports,
    initial: Option<&[crate::geometry::Point3]>,
    params: &SettleParams,
) -> Settled {
    let model = &part.model;
    let adj = adjacency(part);
    // While sheet may still land, a solve only decides what to tack next: a loose tolerance;
    // the state the loop ends in is settled fully.
    let loose = NewtonParams {
        tolerance_factor: LOOSE_TOLERANCE,
        ..params.newton.clone()
    };
    let has_draped = supports.draped.iter().any(|&d| d);
    let mut is_loose = has_draped;
    let first = if is_loose { &loose } else { &params.newton };
    let mut report = solve_with(model, ws, &supports.sets, &params.gravity, initial, first);
    let debug = std::env::var_os("LAYUP_DEBUG_SETTLE").is_some();
    if debug {
        eprintln!(
            "settle: first solve {:?} after {} iterations (warm {})",
            report.status,
            report.iterations,
            initial.is_some()
        );
    }
    let mut tacked = Vec::new();
    let mut solves = 1;
    let mut iterations = report.iterations;
    while has_draped && report.converged() {
        let h = model.material().thickness_m();
        let new = if solves <= params.max_passes {
            touching(part, &supports, &adj, &report.positions, |d| d < h)
        } else {
            Vec::new()
        };
        let final_solve = new.is_empty();
        let newton = if final_solve {
            if !is_loose {
                break;
            }
            // The loose solves only decided what to tack: settle the last shape fully.
            is_loose = false;
            &params.newton
        } else {
            add_tacked(part, &mut supports, &new, &report.positions);
            tacked.extend_from_slice(&new);
            if is_loose { &loose } else { &params.newton }
        };
        let previous = report.positions.clone();
        report = solve_with(
            model,
            ws,
            &supports.sets,
            &params.gravity,
            Some(&previous),
            newton,
        );
        solves += 1;
        iterations += report.iterations;
        if debug {
            eprintln!(
                "settle: {} {solves} tacked {} (+{}) {:?} after {} iterations",
                if final_solve { "final" } else { "pass" },
                tacked.len(),
                new.len(),
                report.status,
                report.iterations
            );
        }
    }
    tacked.sort_unstable();
    Settled {
        report,
        supports,
        tacked,
        solves,
        iterations,
    }
}

/// `supports` with the sheet that `shape` (a settled state of the same stage, e.g. the plan's
/// archived one) has tacked onto the mold fixed where it lies: re-settling the stage from that
/// shape then starts from the tack the state was found with instead of freeing it and tacking
/// again, which lands wherever the first solve drops the sheet (and makes the state jump with
/// small changes of the material or the grasps). The tacked sheet is recognised as the loop
/// tacks it: the vertices of the zones draped so far within the thickness of the mold (tacked
/// vertices lie on it or at most that far above it) connected to the draped region through such
/// vertices; a settled state has no others unless its loop ran out of passes.
pub fn with_tack_of(
    part: &Part,
    mut supports: StageSupports,
    shape: &[crate::geometry::Point3],
) -> StageSupports {
    if shape.len() != part.model.mesh().rest.len() || !supports.draped.iter().any(|&d| d) {
        return supports;
    }
    let h = part.model.material().thickness_m();
    let new = touching(part, &supports, &adjacency(part), shape, |d| d < h);
    if !new.is_empty() {
        add_tacked(part, &mut supports, &new, shape);
    }
    supports
}

/// Vertex adjacency of the part's mesh.
fn adjacency(part: &Part) -> Vec<Vec<usize>> {
    let mesh = part.model.mesh();
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); mesh.rest.len()];
    for t in &mesh.triangles {
        for k in 0..3 {
            adj[t[k]].push(t[(k + 1) % 3]);
            adj[t[(k + 1) % 3]].push(t[k]);
        }
    }
    adj
}

/// The free vertices of the zones draped so far whose signed distance to the mold at `x` is
/// `near` and that connect to the draped region through such vertices, sorted.
fn touching(
    part: &Part,
    supports: &StageSupports,
    adj: &[Vec<usize>],
    x: &[crate::geometry::Point3],
    near: impl Fn(f64) -> bool,
) -> Vec<usize> {
    let n = x.len();
    let zone = &part.assignment.zone_of_vertex;
    let stage = supports.stage;
    let touching: Vec<bool> = (0..n)
        .map(|v| {
            zone[v] <= stage
                && !supports.draped[v]
                && !supports.held[v]
                && near(part.mold_query.closest(&x[v]).signed_distance_m)
        })
        .collect();
    // Flood from the draped region through touching vertices.
    let mut stack: Vec<usize> = (0..n).filter(|&v| supports.draped[v]).collect();
    let mut reached = vec![false; n];
    let mut new = Vec::new();
    while let Some(v) = stack.pop() {
        for &w in &adj[v] {
            if touching[w] && !reached[w] {
                reached[w] = true;
                new.push(w);
                stack.push(w);
            }
        }
    }
    new.sort_unstable();
    new
}

/// Fixes `new` where they touch (prepreg sticks where it lands, not necessarily on its draped
/// target): where they are when they lie above the mold (within the thickness, as `touching`
/// found them), on their closest mold point when they passed through it. Pulling a vertex that
/// hovers within the thickness down onto the surface would drag its free neighbours down too,
/// into the next pass's reach, and so creep the contact line forward one ring per pass with no
/// load doing it: part A's tack loops mostly ended that way at their pass cap, 56 late passes
/// tacking 1–5 vertices each (84 of the 93 logged 0.1–0.3 mm above the mold), and the low
/// holds at stages 0 and 1 failed the undraped-region distance on the dragged sheet; tacked in
/// place they are feasible (`BENCHMARKS.md`, session 21).
fn add_tacked(
    part: &Part,
    supports: &mut StageSupports,
    new: &[usize],
    x: &[crate::geometry::Point3],
) {
    for &v in new {
        supports.draped[v] = true;
    }
    let targets: Vec<_> = new
        .iter()
        .map(|&v| {
            let closest = part.mold_query.closest(&x[v]);
            if closest.signed_distance_m >= 0.0 {
                x[v]
            } else {
                closest.point
            }
        })
        .collect();
    if supports.first_grasp_set == 0 {
        supports
            .sets
            .insert(0, FixedSet::at(new.to_vec(), targets).laid_on_targets());
        supports.first_grasp_set = 1;
    } else {
        let set = &mut supports.sets[0];
        set.vertices.extend_from_slice(new);
        set.targets.extend(targets);
    }
}
