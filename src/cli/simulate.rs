//! `layup simulate SCENARIO.json [--obj FILE]`: one static solve, JSON report on stdout.

use std::path::PathBuf;

use serde_json::json;

use super::Failure;
use crate::geometry::obj::to_obj;
use crate::input::Scenario;
use crate::shell::{
    ROUND_OFF_LOAD_SHARE, ShellModel, SolveStatus, coordinate_reach_m, forced_stretch,
    round_off_from_bending, solve, unresolvable_round_off,
};

/// Forced strains below this (−) are not worth naming (round-off of rigid clamps).
const FORCED_STRAIN: f64 = 1e-4;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario JSON file (SPEC §8).
    scenario: PathBuf,
    /// Also write the deformed mesh as Wavefront OBJ (only when the solve converged).
    #[arg(long)]
    obj: Option<PathBuf>,
}

fn v3(p: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

pub fn run(args: Args) -> Result<(), Failure> {
    let text = std::fs::read_to_string(&args.scenario)
        .map_err(|e| Failure::input(format!("{}: {e}", args.scenario.display())))?;
    let sc = Scenario::from_json(&text).map_err(|e| Failure::input(e.to_string()))?;
    let model = ShellModel::with_bending(sc.mesh.clone(), sc.material.clone(), sc.bending)
        .map_err(|e| Failure::input(format!("ply: {e}")))?;
    let report = solve(&model, &sc.clamps, &sc.gravity, None, &sc.solver);
    let converged = report.converged();
    let vertices: Vec<[f64; 3]> = report.positions.iter().map(v3).collect();
    let out = json!({
        "converged": converged,
        "status": report.status.as_str(),
        "iterations": report.iterations,
        "bending_model": model.bending_model().as_str(),
        "load_steps": report.load_steps,
        "residual": report.residual_n,
        "tolerance": report.tolerance_n,
        "energy": {
            "membrane": report.energies.membrane_j,
            "bending": report.energies.bending_j,
            "gravity": report.energies.gravity_j,
            "elastic": report.energies.elastic_j(),
        },
        "clamps": report.reactions.iter().zip(&sc.clamps).map(|(r, c)| json!({
            "force": v3(&r.force_n),
            "moment": v3(&r.moment_nm),
            "point": v3(&r.point_m),
            "vertex_count": c.vertices.len(),
        })).collect::<Vec<_>>(),
        "rest": model.mesh().rest.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
        "vertices": if converged { json!(vertices) } else { serde_json::Value::Null },
        "last_iterate": if converged { serde_json::Value::Null } else { json!(vertices) },
        "triangles": model.mesh().triangles,
        "seconds": report.seconds,
        "units": {"length": "m", "force": "N", "moment": "N·m", "energy": "J", "time": "s"},
    });
    let text = serde_json::to_string(&out).map_err(|e| Failure::other(e.to_string()))?;
    super::print_stdout(&text)?;
    if !converged {
        let mut hint = unconverged_hints(&model, &sc);
        if report.status == SolveStatus::MaxIterations {
            hint += &format!(
                "; it used its whole budget of {} Newton iterations: a sheet that swings far from its flat start, or a very stiff membrane, can need more (solver.max_iterations)",
                sc.solver.max_iterations
            );
        }
        return Err(Failure::other(format!(
            "the solve did not converge ({} after {} iterations, residual {:.3e} N > {:.3e} N); no valid shape{hint}",
            report.status.as_str(),
            report.iterations,
            report.residual_n,
            report.tolerance_n
        )));
    }
    if let Some(path) = args.obj {
        std::fs::write(&path, to_obj(&report.positions, &model.mesh().triangles))
            .map_err(|e| Failure::other(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

/// What a failed solve's message should add: clamps farther apart than the sheet reaches (no
/// inextensible equilibrium exists), a mesh coarser than the sheet's bending length (it cannot
/// resolve the shape the sheet bends into), a ply only a couple of edges across. Each as "; …",
/// empty when none applies.
fn unconverged_hints(model: &ShellModel, sc: &Scenario) -> String {
    let mut hint = String::new();
    if let Some(f) = forced_stretch(model.mesh(), &sc.clamps, FORCED_STRAIN) {
        hint += &format!(
            "; clamps[{}] and clamps[{}] hold vertices {:.4} m apart that lie at most {:.4} m apart along the ply: the sheet must stretch by at least {:.2} %",
            f.sets.0,
            f.sets.1,
            f.target_distance_m,
            f.sheet_distance_m,
            100.0 * f.strain()
        );
    }
    let reach_m = coordinate_reach_m(model, &sc.clamps);
    if let Some((floor_n, weight_n)) = unresolvable_round_off(model, reach_m, &sc.gravity) {
        if round_off_from_bending(model) {
            hint += &format!(
                "; the round-off of the forces in double precision (about {floor_n:.3e} N, from a bending rigidity of {:.3e} N·m on this mesh over coordinates of up to {reach_m:.3e} m) is above {ROUND_OFF_LOAD_SHARE} of the sheet's weight ({weight_n:.3e} N): a plate this stiff for its load and mesh cannot be balanced to that accuracy (check material.bending_rigidity, in N·m)",
                sc.material.bending_rigidity_nm(),
            );
        } else {
            hint += &format!(
                "; the round-off of the forces in double precision (about {floor_n:.3e} N, from an in-plane stiffness of {:.3e} N/m, the largest plane-stress modulus times the thickness, over coordinates of up to {:.3e} m) is above {} of the sheet's weight ({weight_n:.3e} N): a membrane this stiff for its load cannot be balanced to that accuracy (check material.membrane and material.thickness, or hold the sheet nearer the origin)",
                sc.material.membrane_scale_n_m(),
                reach_m,
                ROUND_OFF_LOAD_SHARE
            );
        }
    }
    let edge_m = model.mesh().mean_edge_length();
    let bending_m = sc.material.bending_length_m(sc.gravity.norm());
    if edge_m > bending_m {
        hint += &format!(
            "; the mesh's edges (mean {edge_m:.4} m) are longer than the sheet's bending length (B / (areal density · g))^(1/3) = {bending_m:.4} m, over which its shape bends, so a mesh this coarse cannot resolve it: try ply.edge_length ≤ {:.4} m",
            0.5 * bending_m
        );
    }
    // A ply only a couple of edges across (its width 2·area/perimeter, m) cannot bend without
    // stretching its few triangles (membrane locking): nearly inextensible sheets then crawl.
    let mesh = model.mesh();
    if let Ok(topo) = mesh.edge_topology() {
        let area = mesh.area();
        let perimeter: f64 = (0..topo.edges.len())
            .filter(|&e| topo.is_boundary(e))
            .map(|e| {
                let [a, b] = topo.edges[e];
                (mesh.rest[a] - mesh.rest[b]).norm()
            })
            .sum();
        let width_m = 2.0 * area / perimeter.max(f64::MIN_POSITIVE);
        if edge_m > 0.5 * width_m {
            hint += &format!(
                "; the ply is only about {:.1} edges across (width 2·area/perimeter = {width_m:.4} m, mean edge {edge_m:.4} m), too few to bend without stretching: try ply.edge_length ≤ {:.4} m",
                width_m / edge_m,
                0.25 * width_m
            );
        }
    }
    hint
}
