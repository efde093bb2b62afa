//! Tack: sheet that comes down onto the mold next to the draped region sticks there, and a
//! settled state's tack is recovered from its shape alone.

mod common;

use common::{flat_part, grasp_at, ur10_pair};
use layup::part::{Part, SettleParams, StageSupports, settle, stage_supports, with_tack_of};
use layup::shell::Workspace;
use nalgebra::Vector3;

/// The flat part at stage 1 with its far edge held low and pushed in, so the free sheet sags
/// onto the table past the drape line: the part, the stage and its supports.
fn held_low_at_stage_1() -> (Part, usize, StageSupports) {
    let part = flat_part(0.04);
    let stage = 1;
    let grasps: Vec<_> = [0.65, 0.85]
        .into_iter()
        .map(|s| grasp_at(&part, s, Vector3::new(-0.12, 0.0, 0.03), 0.0))
        .collect();
    let jaws: Vec<_> = ur10_pair().iter().map(|r| r.jaw).collect();
    let sup = stage_supports(&part, stage, &grasps, &jaws).unwrap();
    (part, stage, sup)
}

#[test]
fn a_settled_states_tack_is_recovered_from_its_shape_and_re_settling_there_stays() {
    let (part, _, sup) = held_low_at_stage_1();
    let draped = sup.draped.iter().filter(|&&d| d).count();
    let params = SettleParams::default();
    let mut ws = Workspace::new(&part.model);
    let first = settle(&part, &mut ws, sup.clone(), None, &params);
    assert!(first.report.converged(), "{:?}", first.report.status);
    eprintln!("tacked {} solves {}", first.tacked.len(), first.solves);
    assert!(!first.tacked.is_empty(), "the state tacks nothing");
    assert!(
        first.solves <= params.max_passes,
        "the tack loop did not finish"
    );
    let shape = &first.report.positions;
    // The tack from the shape: exactly the vertices the settle tacked.
    let rebuilt = with_tack_of(&part, sup.clone(), shape);
    let tacked: Vec<usize> = (0..shape.len())
        .filter(|&v| rebuilt.draped[v] && !sup.draped[v])
        .collect();
    assert_eq!(tacked, first.tacked);
    assert_eq!(
        rebuilt.draped.iter().filter(|&&d| d).count(),
        draped + tacked.len()
    );
    // Re-settled from the shape with that tack: already in equilibrium, nothing more tacks, the
    // same gripper forces.
    let again = settle(&part, &mut ws, rebuilt, Some(shape), &params);
    assert!(again.report.converged());
    assert!(again.tacked.is_empty(), "{:?}", again.tacked);
    assert!(again.iterations <= 1, "{} iterations", again.iterations);
    let forces = |s: &layup::part::Settled| -> Vec<Vector3<f64>> {
        s.report.reactions[s.supports.first_grasp_set..]
            .iter()
            .map(|r| r.force_n)
            .collect()
    };
    for (a, b) in forces(&again).iter().zip(&forces(&first)) {
        assert!(
            (a - b).norm() <= 1e-6 * b.norm().max(1e-3),
            "{a:?} vs {b:?}"
        );
    }
    // Without it, the first solve frees the tacked sheet and the state moves.
    let freed = settle(&part, &mut ws, sup, Some(shape), &params);
    assert!(freed.iterations > again.iterations);
}

#[test]
fn sheet_within_the_thickness_above_the_mold_is_tacked_where_it_is_sheet_through_it_on_the_surface()
{
    let (part, stage, sup) = held_low_at_stage_1();
    let h = part.model.material().thickness_m();
    let zone = &part.assignment.zone_of_vertex;
    let rest = &part.model.mesh().rest;
    // The table is the plane z = 0 and the ply's draped targets are (u, v, 0). Every free vertex
    // of the zones draped so far hovers 0.4 h above it; one next to the draped region went
    // through it (2 h deep); the later zones are 5 cm up.
    let free_here = |v: usize| zone[v] <= stage && !sup.draped[v] && !sup.held[v];
    let adj = |v: usize| {
        part.model
            .mesh()
            .triangles
            .iter()
            .filter(|t| t.contains(&v))
            .flat_map(|t| t.iter().copied())
            .collect::<Vec<_>>()
    };
    let through = (0..rest.len())
        .find(|&v| free_here(v) && adj(v).iter().any(|&w| sup.draped[w]))
        .expect("a free vertex next to the draped region");
    let shape: Vec<_> = (0..rest.len())
        .map(|v| {
            let z = if v == through {
                -2.0 * h
            } else if free_here(v) {
                0.4 * h
            } else if sup.draped[v] {
                0.0
            } else {
                0.05
            };
            layup::geometry::Point3::new(rest[v][0], rest[v][1], z)
        })
        .collect();
    let tacked = with_tack_of(&part, sup.clone(), &shape);
    let set = &tacked.sets[0];
    let target_of = |v: usize| {
        let k = set.vertices.iter().position(|&w| w == v).expect("tacked");
        set.targets[k]
    };
    let mut hovering = 0;
    for v in (0..rest.len()).filter(|&v| free_here(v)) {
        assert!(
            tacked.draped[v],
            "vertex {v} within the thickness is not tacked"
        );
        let t = target_of(v);
        if v == through {
            // Put back on the table, straight above where it went through.
            assert!(((t - shape[v]).norm() - 2.0 * h).abs() < 1e-12, "{t:?}");
            assert!(t[2].abs() < 1e-12, "{t:?}");
        } else {
            assert_eq!(t, shape[v], "vertex {v} moved when tacked");
            hovering += 1;
        }
    }
    assert!(hovering > 0);
}
