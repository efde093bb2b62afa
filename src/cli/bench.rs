//! `layup bench fem`: the FEM speed benchmark of issue 2 (figures go to BENCHMARKS.md).
//! A 1.0 m × 0.6 m prepreg ply, the strip u ≤ 0.1 m draped onto a cylinder (R = 0.5 m), two
//! grippers on the far edge; cold solve, warm solve after moving one gripper 3 cm, and scaling.

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};

use super::Failure;
use crate::geometry::{MeshOptions, Point3, Polygon, mesh_ply};
use crate::shell::newton::Workspace;
use crate::shell::{
    BendingModel, FixedSet, Material, Membrane, NewtonParams, ShellModel, solve_with,
};

#[derive(clap::Args)]
pub struct Args {
    /// What to measure: `fem`.
    what: String,
    /// Repetitions per figure (the median is reported).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Skip the scaling table.
    #[arg(long)]
    quick: bool,
    /// The bending discretisation: `hhj` (the default, as in jobs and scenarios) or `edge`.
    #[arg(long, default_value = "hhj")]
    bending: String,
}

fn rect(u0: f64, v0: f64, u1: f64, v1: f64) -> Polygon {
    Polygon::rectangle(u0, v0, u1, v1).expect("valid rectangle")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

struct Case {
    model: ShellModel,
    sets: Vec<FixedSet>,
}

fn case(edge_length_m: f64, bending: BendingModel) -> Case {
    let outline = rect(0.0, 0.0, 1.0, 0.6);
    let drape = rect(-0.01, -0.01, 0.1, 0.61);
    let g1 = rect(0.97, 0.08, 1.01, 0.14);
    let g2 = rect(0.97, 0.46, 1.01, 0.52);
    let mesh = mesh_ply(
        &outline,
        &[drape.clone(), g1.clone(), g2.clone()],
        &MeshOptions {
            edge_length_m,
            ..Default::default()
        },
    )
    .expect("bench mesh");
    let material = Material::new(
        0.3,
        2.5e-4,
        Membrane::Isotropic {
            young_pa: 4e9,
            poisson: 0.3,
        },
        1e-3,
    )
    .expect("material");
    let tol = 1e-9;
    let r = 0.5;
    let dv = mesh.vertices_in(&drape, tol);
    let targets: Vec<Point3> = dv
        .iter()
        .map(|&i| {
            let p = mesh.rest[i];
            Point3::new(r * (p.x / r).sin(), p.y, -r * (1.0 - (p.x / r).cos()))
        })
        .collect();
    let draped = FixedSet::at(dv, targets);
    let lift = Vector3::new(-0.15, 0.0, 0.25);
    let s1 = FixedSet::rigid(
        &mesh,
        mesh.vertices_in(&g1, tol),
        &Rotation3::identity(),
        &lift,
    );
    let s2 = FixedSet::rigid(
        &mesh,
        mesh.vertices_in(&g2, tol),
        &Rotation3::identity(),
        &lift,
    );
    let model = ShellModel::with_bending(mesh, material, bending).expect("model");
    Case {
        model,
        sets: vec![draped, s1, s2],
    }
}

pub fn run(args: Args) -> Result<(), Failure> {
    if args.what != "fem" {
        return Err(Failure::input(format!(
            "bench: unknown benchmark '{}' (known: fem)",
            args.what
        )));
    }
    let bending = BendingModel::parse(Some(&args.bending))
        .map_err(|e| Failure::input(format!("bench: --bending {e}")))?;
    let g = Vector3::new(0.0, 0.0, -9.81);
    let params = NewtonParams::default();
    let runs = args.runs.max(1);
    println!(
        "# layup bench fem ({} runs per figure, median; {} bending)",
        runs,
        bending.as_str()
    );
    let h0: f64 = std::env::var("LAYUP_BENCH_H")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.019);
    let c = case(h0, bending);
    let n = c.model.vertex_count();
    println!(
        "mesh: {n} vertices, {} triangles, L nnz {}",
        c.model.mesh().triangles.len(),
        c.model.symbolic().factor_nnz()
    );
    let mut cold = Vec::new();
    let mut cold_report = None;
    for _ in 0..runs {
        let mut ws = Workspace::new(&c.model);
        let t = Instant::now();
        let r = solve_with(&c.model, &mut ws, &c.sets, &g, None, &params);
        cold.push(t.elapsed().as_secs_f64());
        cold_report = Some((r, ws.factorisations, ws.extrapolations));
    }
    let (cr, cf, cx) = cold_report.expect("at least one run");
    println!(
        "cold solve: {:.1} ms median; status {}, {} Newton iterations, {} factorisations, {} extrapolated steps, residual {:.2e} N",
        1e3 * median(cold),
        cr.status.as_str(),
        cr.iterations,
        cf,
        cx,
        cr.residual_n
    );
    let mut moved = c.sets.clone();
    for t in &mut moved[1].targets {
        t.x += 0.03;
    }
    moved[1].reference_point.x += 0.03;
    let mut warm = Vec::new();
    let mut warm_report = None;
    let mut ws = Workspace::new(&c.model);
    for _ in 0..runs {
        ws.factorisations = 0;
        ws.extrapolations = 0;
        let t = Instant::now();
        let r = solve_with(&c.model, &mut ws, &moved, &g, Some(&cr.positions), &params);
        warm.push(t.elapsed().as_secs_f64());
        warm_report = Some((r, ws.factorisations, ws.extrapolations));
    }
    let (wr, wf, wx) = warm_report.expect("at least one run");
    println!(
        "warm solve (gripper moved 3 cm): {:.1} ms median; status {}, {} Newton iterations, {} factorisations, {} extrapolated steps",
        1e3 * median(warm),
        wr.status.as_str(),
        wr.iterations,
        wf,
        wx
    );
    if let Some(mb) = peak_rss_mb() {
        println!("peak memory (VmHWM): {mb:.0} MB");
    }
    if !args.quick {
        println!("\n| edge length (m) | vertices | cold solve (ms) | Newton iterations | status |");
        println!("|---|---|---|---|---|");
        for h in [0.037, 0.026, 0.0165, 0.0116, 0.0082] {
            let c = case(h, bending);
            let mut times = Vec::new();
            let mut last = None;
            for _ in 0..runs.min(3) {
                let mut ws = Workspace::new(&c.model);
                let t = Instant::now();
                let r = solve_with(&c.model, &mut ws, &c.sets, &g, None, &params);
                times.push(t.elapsed().as_secs_f64());
                last = Some(r);
            }
            let r = last.expect("run");
            println!(
                "| {h} | {} | {:.0} | {} | {} |",
                c.model.vertex_count(),
                1e3 * median(times),
                r.iterations,
                r.status.as_str()
            );
        }
    }
    Ok(())
}
