//! `layup validate JOB.json`: load and prepare a job without planning; a JSON summary of the part
//! (mesh, zones and their images on the mold, draping shear, robots) on stdout.

use std::path::PathBuf;

use serde_json::json;

use super::job_file::load_job;
use super::{Failure, print_stdout};
use crate::geometry::Point3;

#[derive(clap::Args)]
pub struct Args {
    /// JOB JSON file.
    job: PathBuf,
}

fn v3(p: &Point3) -> [f64; 3] {
    [p.x, p.y, p.z]
}

pub fn run(args: Args) -> Result<(), Failure> {
    let (_, job) = load_job(&args.job)?;
    let part = &job.part;
    let mesh = part.model.mesh();
    let (lo, hi) = part.mold.bounds();
    let zones: Vec<_> = part
        .zones
        .iter()
        .enumerate()
        .map(|(i, z)| {
            let image = part.zone_image(i);
            let c = image.iter().sum::<Point3>() / image.len().max(1) as f64;
            json!({
                "index": i,
                "area_m2": z.region.area(),
                "direction": [z.direction.x, z.direction.y],
                "vertices": part.assignment.vertices[i].len(),
                "mold_centroid": v3(&c),
            })
        })
        .collect();
    let out = json!({
        "name": job.name,
        "mold": {
            "vertices": part.mold.vertices().len(),
            "triangles": part.mold.triangles().len(),
            // `_m` as in the API's mold view; the unsuffixed names stay for older scripts.
            "bounds_min_m": v3(&lo),
            "bounds_max_m": v3(&hi),
            "bounds_min": v3(&lo),
            "bounds_max": v3(&hi),
            "area_m2": part.mold.area_m2(),
            "reoriented_triangles": part.mold.reoriented_triangles(),
        },
        "ply": {
            "area_m2": part.outline.area(),
            "perimeter_m": part.outline.perimeter(),
            "vertices": mesh.rest.len(),
            "triangles": mesh.triangles.len(),
            "mean_edge_m": part.model.mean_edge_m(),
        },
        "draping": {
            "max_shear_deg": part.draping.max_shear_rad().to_degrees(),
            "max_edge_strain": part.draping.max_edge_strain(mesh),
        },
        "zones": zones,
        "robots": job
            .robots
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let mut v = json!({"model": r.arm.name, "dof": r.arm.dof()});
                if let Some(q) = job.homes.as_ref().and_then(|h| h.get(k)) {
                    let t = r.tcp_pose(q).translation;
                    v["home_joints"] = json!(q);
                    v["home_tcp_m"] = json!([t.x, t.y, t.z]);
                }
                v
            })
            .collect::<Vec<_>>(),
        "limits": job.limits,
    });
    print_stdout(&serde_json::to_string_pretty(&out).expect("json"))
}
