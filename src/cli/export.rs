//! `layup export PLAN.json --stage i --obj FILE`: the predicted sheet at a stage as Wavefront OBJ.

use std::path::PathBuf;

use serde::Deserialize;

use super::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// PLAN.json written by `layup plan`.
    plan: PathBuf,
    /// 0-based stage.
    #[arg(long)]
    stage: usize,
    /// Output OBJ file.
    #[arg(long)]
    obj: PathBuf,
}

#[derive(Deserialize)]
struct PlanFile {
    stages: Vec<StageFile>,
    mesh: MeshFile,
}

#[derive(Deserialize)]
struct StageFile {
    vertices: Vec<[f64; 3]>,
}

#[derive(Deserialize)]
struct MeshFile {
    triangles: Vec<[usize; 3]>,
}

pub fn run(args: Args) -> Result<(), Failure> {
    let text = std::fs::read_to_string(&args.plan)
        .map_err(|e| Failure::input(format!("{}: {e}", args.plan.display())))?;
    let plan: PlanFile = crate::input::error::parse_json(&text)
        .map_err(|e| Failure::input(format!("{}: {e}", args.plan.display())))?;
    let Some(stage) = plan.stages.get(args.stage) else {
        return Err(Failure::input(format!(
            "--stage: the plan has stages 0..{}, got {}",
            plan.stages.len(),
            args.stage
        )));
    };
    let n = stage.vertices.len();
    if let Some((i, t)) = plan
        .mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&v| v >= n))
    {
        return Err(Failure::input(format!(
            "mesh.triangles[{i}]: index {t:?} out of range ({n} vertices)"
        )));
    }
    let mut obj = String::with_capacity(40 * (n + plan.mesh.triangles.len()));
    obj.push_str(&format!(
        "# layup-planner predicted sheet, stage {}\n",
        args.stage
    ));
    for v in &stage.vertices {
        obj.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2]));
    }
    for t in &plan.mesh.triangles {
        obj.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    std::fs::write(&args.obj, obj)
        .map_err(|e| Failure::other(format!("{}: {e}", args.obj.display())))
}
