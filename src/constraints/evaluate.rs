//! Constraints 1–7 on a solved state S(α¹, α², i) (SPEC §4), plus constraint 8 carried over from
//! the reachability check.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::{ConstraintKind as K, ConstraintReport, ConstraintValue, Limits};
use crate::geometry::{Point3, self_contact};
use crate::part::{Grasp, Part, StageSupports};
use crate::shell::Energies;

/// A solved state, as the constraints see it.
pub struct SolvedState<'a> {
    pub part: &'a Part,
    /// 0-based stage: zones 0..stage are draped, zone `stage` is being draped.
    pub stage: usize,
    pub supports: &'a StageSupports,
    pub grasps: &'a [Grasp],
    /// Equilibrium positions (m).
    pub positions: &'a [Point3],
    /// Energies of the whole sheet (J), as the solver reports them.
    pub energies: Energies,
}

/// Evaluates constraints 1–7; `manipulability` (constraint 8, from [`super::reachability`]) is
/// copied into the report.
pub fn evaluate(
    state: &SolvedState,
    limits: &Limits,
    manipulability: &ConstraintValue,
) -> ConstraintReport {
    let part = state.part;
    let mesh = part.model.mesh();
    let x = state.positions;
    let h = part.model.material().thickness_m();
    let n = mesh.rest.len();
    let sup = state.supports;
    let zone = &part.assignment.zone_of_vertex;
    let i = state.stage;
    let free = |v: usize| !sup.draped[v] && !sup.held[v];
    let mut r = ConstraintReport::default();

    // 1. Elastic energy of the undraped sheet P (the paper's P_{α¹,α²}): elements touching a
    // vertex that is not on the mold (the draped part's energy of lying on a curved mold is not
    // a deformation the grasp causes).
    let undraped: Vec<bool> = sup.draped.iter().map(|d| !d).collect();
    let (em, eb) = part
        .model
        .elastic_energy_of(x, &undraped, &part.model.supports_for(&sup.sets));
    r.set(
        K::ElasticEnergy,
        ConstraintValue::judge(K::ElasticEnergy, em + eb, limits.max_elastic_energy_j)
            .with_detail(format!("membrane {em:.4} J, bending {eb:.4} J")),
    );

    // 2. Sheet–mold: free triangles away from the drape line.
    let margin = limits.contact_margin_m.unwrap_or(h);
    let band = limits
        .contact_exclusion_m
        .unwrap_or(2.0 * part.model.mean_edge_m());
    let from_drape = rest_distance_from(mesh, &sup.draped);
    let considered: Vec<usize> = (0..mesh.triangles.len())
        .filter(|&t| {
            mesh.triangles[t]
                .iter()
                .all(|&v| free(v) && from_drape[v] >= band)
        })
        .collect();
    let c2 = if considered.is_empty() {
        ConstraintValue::not_applicable(margin, "no free sheet away from the drape line")
    } else {
        let contact = part
            .mold_query
            .sheet_contact(x, &mesh.triangles, &considered);
        let mut v = ConstraintValue::judge(K::MoldCollision, contact.min_distance_m, margin);
        if !contact.intersecting.is_empty() {
            v.satisfied = false;
            v = v.with_detail(format!(
                "{} sheet triangles intersect the mold",
                contact.intersecting.len()
            ));
        } else if !contact.behind.is_empty() {
            // Through a thin tool surface whole: no triangle crosses it beyond the band.
            v.satisfied = false;
            v = v.with_detail(format!(
                "{} sheet vertices{} lie behind the mold's surface (through it)",
                contact.behind.len(),
                if contact.behind.len() >= 64 {
                    " or more"
                } else {
                    ""
                }
            ));
        }
        v
    };
    r.set(K::MoldCollision, c2);

    // 3. Self-collision between non-adjacent triangles.
    let self_margin = limits.self_margin_m.unwrap_or(h);
    let sc = self_contact(x, &mesh.triangles, 4.0 * self_margin.max(1e-6));
    r.set(
        K::SelfCollision,
        ConstraintValue::judge(K::SelfCollision, sc.min_distance_m, self_margin),
    );

    // 4. The zone being draped: farthest vertex from its target.
    let d4 = (0..n)
        .filter(|&v| zone[v] == i && !sup.held[v])
        .map(|v| (x[v] - part.draping.targets[v]).norm())
        .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.max(d))));
    r.set(
        K::DrapingDistance,
        match d4 {
            Some(d) => ConstraintValue::judge(K::DrapingDistance, d, limits.max_draping_distance_m),
            None => ConstraintValue::not_applicable(
                limits.max_draping_distance_m,
                "zone has no vertex of its own",
            ),
        },
    );

    // 5. Later zones stay off the mold.
    let d5 = (0..n)
        .filter(|&v| zone[v] > i && from_drape[v] >= band)
        .map(|v| part.mold_query.distance(&x[v]))
        .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.min(d))));
    r.set(
        K::UndrapedDistance,
        match d5 {
            Some(d) => {
                ConstraintValue::judge(K::UndrapedDistance, d, limits.min_undraped_distance_m)
            }
            None => ConstraintValue::not_applicable(
                limits.min_undraped_distance_m,
                "last stage: no later zone",
            ),
        },
    );

    // 6. Droop: free extremities (boundary vertices of later zones) and the grasped edge below the
    // lowest grasp point.
    let z_grasp = state
        .grasps
        .iter()
        .map(|g| g.pose.translation.z)
        .fold(f64::INFINITY, f64::min);
    let boundary: Vec<usize> = part.boundary.vertices.iter().map(|&(v, _)| v).collect();
    let d1 = boundary
        .iter()
        .filter(|&&v| free(v) && zone[v] > i)
        .map(|&v| z_grasp - x[v].z)
        .fold(0.0f64, f64::max);
    let mut edges: Vec<usize> = state.grasps.iter().map(|g| g.at.edge).collect();
    edges.sort_unstable();
    edges.dedup();
    let d2 = edges
        .iter()
        .flat_map(|&e| {
            let (s0, s1) = part.boundary.edge_span(e);
            part.boundary.vertices_between(s0, s1)
        })
        .filter(|&v| !sup.held[v] && !sup.draped[v])
        .map(|v| z_grasp - x[v].z)
        .fold(0.0f64, f64::max);
    let f = limits.droop_c1 * d1 + limits.droop_c2 * d2;
    r.set(
        K::Droop,
        ConstraintValue::judge(K::Droop, f, limits.max_droop_m)
            .with_detail(format!("d1 = {d1:.4} m, d2 = {d2:.4} m")),
    );

    // 7. Alignment of the zone's ply edge against the demarcation: signed offset along the mold's
    // outward direction at the target (positive = overshoot beyond the demarcation).
    let bl = &part.boundary.vertices;
    let m = bl.len();
    let mut worst: Option<f64> = None;
    for k in 0..m {
        let v = bl[k].0;
        if zone[v] != i || sup.held[v] {
            continue;
        }
        let prev = part.draping.targets[bl[(k + m - 1) % m].0];
        let next = part.draping.targets[bl[(k + 1) % m].0];
        let t = part.draping.targets[v];
        let normal = part.mold_query.closest(&t).normal;
        let out = (next - prev).cross(&normal);
        if out.norm() < 1e-12 {
            continue;
        }
        let off = (x[v] - t).dot(&out.normalize());
        if worst.is_none_or(|w| off.abs() > w.abs()) {
            worst = Some(off);
        }
    }
    r.set(
        K::Alignment,
        match worst {
            Some(a) => ConstraintValue::judge(K::Alignment, a, limits.max_alignment_m),
            None => {
                ConstraintValue::not_applicable(limits.max_alignment_m, "zone has no free ply edge")
            }
        },
    );

    r.set(K::Manipulability, manipulability.clone());
    r
}

/// Shortest rest-state path length (m) along mesh edges from any `source` vertex; infinity where
/// there is no source.
fn rest_distance_from(mesh: &crate::geometry::PlyMesh, source: &[bool]) -> Vec<f64> {
    let n = mesh.rest.len();
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            adj[a].push(b);
            adj[b].push(a);
        }
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    for v in 0..n {
        if source[v] {
            dist[v] = 0.0;
            heap.push(Reverse((ordered(0.0), v)));
        }
    }
    while let Some(Reverse((d, v))) = heap.pop() {
        let d = f64::from_bits(d);
        if d > dist[v] {
            continue;
        }
        for &w in &adj[v] {
            let nd = d + (mesh.rest[v] - mesh.rest[w]).norm();
            if nd < dist[w] {
                dist[w] = nd;
                heap.push(Reverse((ordered(nd), w)));
            }
        }
    }
    dist
}

/// Non-negative f64 as order-preserving bits.
fn ordered(x: f64) -> u64 {
    x.to_bits()
}
