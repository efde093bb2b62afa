//! Discretisation and bounding of the grasps of one stage (SPEC §5, paper §IV-A/B).
//!
//! Bounded (default): grasp along the outline edge most nearly orthogonal to the zone's draping
//! direction and farthest downstream of it; the edge is split between the robots; grasp points Φ
//! at the discretisation step Δ = fraction × ply size, mirrored about the edge midpoint when the
//! draping axis runs through it (symmetry). Ψ: the TCP on the near-taut arc above the drape line,
//! chord = a chord ratio × the free sheet length ℓ (the search widens a stage to lower ratios
//! only when the higher ones give no feasible state: `SearchParams::chord_ratios`), at heights
//! `lift_fractions` × ℓ (along +z; on the ladder's last rung along the mold's normal at the
//! drape line), the jaw turned so the sheet leaves it along the chord, its x axis along the edge.
//! Exhaustive: every outline edge, every combination of grasp points, no symmetry.

use nalgebra::{Matrix3, Vector3};

use super::SearchParams;
use super::params::Tier;
use crate::geometry::{Point2, Point3};
use crate::part::{BoundaryPoint, Grasp, Part};
use crate::robot::{Pose, RobotSetup};

/// The normal rung (`Tier::along_normal`) places a candidate only where the mold's normal at the
/// drape line behind one of its grasps is tilted more than this from +z (rad): on flatter ground
/// its holds are the first rung's.
pub const NORMAL_RUNG_MIN_TILT_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// What the candidates of a stage were built from.
#[derive(Clone, Debug, PartialEq)]
pub struct StageFrame {
    pub stage: usize,
    /// Outline edges grasped.
    pub edges: Vec<usize>,
    /// Whether the symmetric placement was used.
    pub symmetric: bool,
    /// Discretisation step (m).
    pub step_m: f64,
    /// Height fractions of the free length used for Ψ.
    pub lift_fractions: Vec<f64>,
    /// The chord ratio of these candidates (`SearchParams::tier`).
    pub chord_ratio: f64,
    /// Heights along the mold's normal at the drape line instead of +z (`Tier::along_normal`).
    pub along_normal: bool,
}

/// One candidate state's grasps (robot k holds `grasps[k]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub grasps: Vec<Grasp>,
    /// TCP positions after the impedance displacement δ towards the drape line (layer i', m).
    pub after_impedance: Vec<Point3>,
    /// Index of the height fraction used.
    pub lift_index: usize,
    /// Where each grasp's chord starts: the draped point of the drape line behind it (m).
    pub chord_start: Vec<Point3>,
    /// The chord ratio Ψ was placed at.
    pub chord_ratio: f64,
    /// The height fraction Ψ was placed at (`StageFrame::lift_fractions[lift_index]`).
    pub lift_fraction: f64,
    /// Whether that height is along the mold's normal at the drape line (else along +z).
    pub along_normal: bool,
}

/// The ply size used for the discretisation: the longest side of the outline's bounding box (m).
pub fn ply_size_m(part: &Part) -> f64 {
    let (lo, hi) = part.outline.bounds();
    (hi.x - lo.x).max(hi.y - lo.y)
}

/// Candidate grasp states of `stage` for `robots` at widening rung `tier`
/// ([`SearchParams::tier`]: its chord ratio and heights). Panics when `tier` is out of range.
pub fn stage_candidates(
    part: &Part,
    robots: &[RobotSetup],
    stage: usize,
    params: &SearchParams,
    tier: usize,
) -> (StageFrame, Vec<Candidate>) {
    let Tier {
        chord_ratio,
        steep,
        along_normal,
    } = params.tier(tier);
    let v = part.zones[stage].direction;
    let line = part.drape_line_position(stage);
    let outline = &part.outline;
    let step = (params.fraction * ply_size_m(part)).max(1e-3);
    let k = robots.len();
    let jaw_w = robots.iter().map(|r| r.jaw.width_m).fold(0.0, f64::max);

    // Edges: every edge (exhaustive) or the downstream edge most orthogonal to v.
    let edges: Vec<usize> = if params.exhaustive {
        (0..outline.len()).collect()
    } else {
        let mut best: Option<(f64, usize)> = None;
        for e in 0..outline.len() {
            let (a, b) = outline.edge(e);
            let t = (b - a).normalize();
            let ortho = t.dot(&v).abs();
            let mid = (0.5 * (a + b)).dot(&v);
            // Prefer orthogonal edges (|cos| < 0.2), then the farthest downstream.
            let score = if ortho < 0.2 { mid } else { mid - 1e3 * ortho };
            if best.is_none_or(|(s, _)| score > s + 1e-12) {
                best = Some((score, e));
            }
        }
        vec![best.expect("outline has edges").1]
    };

    // Ψ heights.
    let fractions: Vec<f64> = match &params.lift_fractions {
        Some(f) => f.clone(),
        None => {
            // From 0.2ℓ to 0.6ℓ (steep rung: 0.65ℓ to 0.9ℓ) at the step Δ for the longest free
            // length, at most 5 values.
            let free_max = edges
                .iter()
                .map(|&e| {
                    let (a, b) = outline.edge(e);
                    a.dot(&v).max(b.dot(&v)) - line
                })
                .fold(0.0f64, f64::max);
            let n = ((0.4 * free_max / step).round() as usize + 1).clamp(1, 5);
            let (lo, hi) = if steep { (0.65, 0.9) } else { (0.2, 0.6) };
            if n == 1 {
                vec![0.5 * (lo + hi)]
            } else {
                (0..n)
                    .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
                    .collect()
            }
        }
    };

    let mut symmetric_used = false;
    let mut out = Vec::new();
    for &e in &edges {
        let (s0, s1) = part.boundary.edge_span(e);
        let len = s1 - s0;
        let section = len / k as f64;
        if section < jaw_w {
            continue;
        }
        // Grasp points per section at the step, at least half a jaw from the section ends.
        let mut per_section: Vec<Vec<f64>> = Vec::with_capacity(k);
        for j in 0..k {
            let lo = s0 + j as f64 * section + 0.5 * jaw_w;
            let hi = s0 + (j + 1) as f64 * section - 0.5 * jaw_w;
            let mut pts = Vec::new();
            let n = ((hi - lo) / step).floor() as usize;
            let offset = 0.5 * ((hi - lo) - n as f64 * step);
            for i in 0..=n {
                pts.push(lo + offset + i as f64 * step);
            }
            per_section.push(pts);
        }
        // Symmetry: two robots, draping axis through the edge midpoint.
        let (a, b) = outline.edge(e);
        let mid = 0.5 * (a + b);
        let zone_c = part.zones[stage].region.points().iter().sum::<Point2>()
            / part.zones[stage].region.len() as f64;
        let vperp = Point2::new(-v.y, v.x);
        let symmetric =
            !params.exhaustive && k == 2 && ((mid - zone_c).dot(&vperp)).abs() < 0.5 * step;
        let combos: Vec<Vec<f64>> = if symmetric {
            symmetric_used = true;
            per_section[1]
                .iter()
                .rev()
                .map(|&sb| vec![s0 + s1 - sb, sb])
                .collect()
        } else {
            let mut combos: Vec<Vec<f64>> = vec![vec![]];
            for pts in &per_section {
                combos = combos
                    .into_iter()
                    .flat_map(|c| {
                        pts.iter().map(move |&s| {
                            let mut c = c.clone();
                            c.push(s);
                            c
                        })
                    })
                    .collect();
            }
            combos
        };
        // Robot j takes section order[j]: the assignment with the smallest summed base distance.
        let order = assign_sections(part, robots, &per_section);
        for combo in &combos {
            for (li, &f) in fractions.iter().enumerate() {
                let mut grasps = Vec::with_capacity(k);
                let mut after = Vec::with_capacity(k);
                let mut starts = Vec::with_capacity(k);
                let mut ok = true;
                for j in 0..k {
                    let at = part.boundary.at(combo[order[j]]);
                    match grasp_pose(part, &at, v, line, f, chord_ratio, along_normal, params) {
                        Some((pose, toward_line, start)) => {
                            after.push(pose.translation + toward_line * params.compliance_m());
                            starts.push(start);
                            grasps.push(Grasp { at, pose });
                        }
                        None => ok = false,
                    }
                }
                // The normal rung adds only holds the +z rungs do not already cover: where the
                // mold behind some grasp tilts away from +z.
                let tilted = || {
                    starts.iter().any(|p| {
                        part.mold_query.closest(p).normal.z < NORMAL_RUNG_MIN_TILT_RAD.cos()
                    })
                };
                if ok && (!along_normal || tilted()) {
                    out.push(Candidate {
                        grasps,
                        after_impedance: after,
                        lift_index: li,
                        chord_start: starts,
                        chord_ratio,
                        lift_fraction: f,
                        along_normal,
                    });
                }
            }
        }
    }
    (
        StageFrame {
            stage,
            edges,
            symmetric: symmetric_used,
            step_m: step,
            lift_fractions: fractions,
            chord_ratio,
            along_normal,
        },
        out,
    )
}

/// Section index per robot minimising the summed distance from each robot base to its section's
/// draped midpoint (brute force over permutations; k is small).
fn assign_sections(part: &Part, robots: &[RobotSetup], sections: &[Vec<f64>]) -> Vec<usize> {
    let k = robots.len();
    let centre: Vec<Point3> = sections
        .iter()
        .map(|pts| {
            let s = pts.iter().sum::<f64>() / pts.len().max(1) as f64;
            part.target_of(&part.boundary.at(s).point)
        })
        .collect();
    let mut perm: Vec<usize> = (0..k).collect();
    let mut best = (f64::INFINITY, perm.clone());
    permute(&mut perm, 0, &mut |p| {
        let cost: f64 = (0..k)
            .map(|j| (robots[j].base.translation - centre[p[j]]).norm())
            .sum();
        if cost < best.0 - 1e-12 {
            best = (cost, p.to_vec());
        }
    });
    best.1
}

fn permute(p: &mut Vec<usize>, i: usize, f: &mut impl FnMut(&[usize])) {
    if i == p.len() {
        f(p);
        return;
    }
    for j in i..p.len() {
        p.swap(i, j);
        permute(p, i + 1, f);
        p.swap(i, j);
    }
}

/// Where the impedance displacement δ (`compliance_m`, m) takes a TCP at `position` (m) holding
/// the sheet at `at` during the draping of `stage` (layer i'): δ along the unit direction from
/// the TCP to the draped point of the drape line behind the grasp point — for the planner's own
/// poses, back along their chord. `position` itself where the grasp point has no free length
/// behind the line or the TCP sits on it.
pub fn impedance_point(
    part: &Part,
    stage: usize,
    at: &BoundaryPoint,
    position: &Point3,
    compliance_m: f64,
) -> Point3 {
    let v = part.zones[stage].direction;
    let free = at.point.dot(&v) - part.drape_line_position(stage);
    if free <= 1e-3 {
        return *position;
    }
    let towards = part.target_of(&(at.point - v * free)) - position;
    let n = towards.norm();
    if n < 1e-9 {
        return *position;
    }
    position + towards * (compliance_m / n)
}

/// The TCP pose for grasp point `at` at height fraction `f` and chord ratio `chord_ratio`, the
/// unit direction from the TCP towards the drape line and the drape-line point the chord starts
/// from. The height is along +z and the chord's run horizontal, or (`along_normal`) along the
/// mold's normal at the drape-line point and the run along the mold there. `None` when the point
/// has no free length to hang from.
#[allow(clippy::too_many_arguments)]
fn grasp_pose(
    part: &Part,
    at: &BoundaryPoint,
    v: Point2,
    line: f64,
    f: f64,
    chord_ratio: f64,
    along_normal: bool,
    params: &SearchParams,
) -> Option<(Pose, Vector3<f64>, Point3)> {
    let free = at.point.dot(&v) - line;
    if free <= 1e-3 {
        return None;
    }
    let line_point = at.point - v * free;
    let l_world = part.target_of(&line_point);
    let g_world = part.target_of(&at.point);
    let (w, up) = if along_normal {
        // The run: towards the grasp point's draped target, in the mold's tangent plane.
        let n = part.mold_query.closest(&l_world).normal;
        let d = g_world - l_world;
        let run = d - n * d.dot(&n);
        if n.norm().is_nan() || n.norm() <= 0.5 || run.norm() < 1e-9 {
            return None;
        }
        (run.normalize(), n.normalize())
    } else {
        let mut w = g_world - l_world;
        w.z = 0.0;
        if w.norm() < 1e-9 {
            w = Vector3::new(v.x, v.y, 0.0);
        }
        (w.normalize(), Vector3::z())
    };
    let c = chord_ratio * free;
    let b = f * free;
    let a = (c * c - b * b).max(0.0).sqrt();
    let chord = w * a + up * b;
    let position = l_world + chord;
    // The jaw follows the draped edge: x along the image of the edge tangent on the mold (its
    // slope included, so a jaw on a wall is tilted like the wall), y back along the chord.
    let e = 0.5 * params.jaw_span_m;
    let x3 =
        part.target_of(&(at.point + at.tangent * e)) - part.target_of(&(at.point - at.tangent * e));
    if x3.norm() < 1e-9 {
        return None;
    }
    let x = x3.normalize();
    let y = -chord / chord.norm();
    let y = y - x * y.dot(&x);
    if y.norm() < 1e-9 {
        return None;
    }
    let y = y.normalize();
    let z = x.cross(&y);
    Some((
        Pose::from_matrix(position, Matrix3::from_columns(&[x, y, z])),
        -chord / chord.norm(),
        l_world,
    ))
}
