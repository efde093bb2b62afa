//! Monitoring benchmark (figures for BENCHMARKS.md): `cargo bench --bench monitor`.
//!
//! Decision latency per observation — from the received message (packed clouds, wrenches) to the
//! decision message, i.e. decode + cloud pipeline + observed shape + constraints + decision —
//! for 3 simulated depth sensors of 1024 × 768 (about 3 × 300k points) on the example table job:
//! 1. the sheet as predicted (no re-simulation; force sensitivities cached after the first);
//! 2. a 10 % material error (softer + heavier): a correction searched and validated by
//!    re-simulation.
//!
//! `-- --under-load`: the same while planning jobs run back to back on the planner pool (at the
//! service's default `planner_nice` of 10), as in a service that plans and monitors at once.

use std::sync::Arc;
use std::time::Instant;

use layup::geometry::MoldLimits;
use layup::input::{JobDoc, mold_inline};
use layup::monitor::experiment::{
    MaterialError, default_sensors, noisy_forces, observe_clouds, real_job, robot_bodies,
    simulate_real,
};
use layup::monitor::sensor_sim::Rng;
use layup::monitor::{Case, MonitorSession, StageArchive};
use layup::service::monitor::{decision, observation, observation_message};
use layup::service::proto;

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let under_load = std::env::args().any(|a| a == "--under-load");
    layup::service::threads::init_planner_pool(10);
    layup::service::memory::keep_freed_memory();
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    let doc = JobDoc::from_json(&text).unwrap();
    let mold = mold_inline(&doc.mold, &MoldLimits::default())
        .unwrap()
        .unwrap();
    let job = doc.build(mold).unwrap();
    let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let plan = layup::planner::plan(&job, &|_| {}, &cancel).unwrap();
    let archive = StageArchive::from_plan(&job.part, &plan);
    let job = Arc::new(job);
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let load = under_load.then(|| {
        let (job, stop) = (Arc::clone(&job), Arc::clone(&stop));
        std::thread::spawn(move || {
            let mut plans = 0;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if layup::planner::plan(&job, &|_| {}, &stop).is_ok() {
                    plans += 1;
                }
            }
            plans
        })
    });
    let sensors = default_sensors(&job, 1024, 768);
    let mut rng = Rng::new(11);
    let stage = 1;
    // The robots in view at the stage's planned grasps (every observation below is of those).
    let robots = robot_bodies(&job, &archive[stage].grasps, &archive[stage].joints);
    let make_obs =
        |sheet: &[layup::geometry::Point3], forces: &[nalgebra::Vector3<f64>], rng: &mut Rng| {
            let clouds = observe_clouds(&job, sheet, &robots, &sensors, rng);
            let forces = noisy_forces(forces, 0.01, rng);
            observation_message("bench", stage, 1, &clouds, &forces, &[])
        };
    let pool = layup::service::threads::monitor_pool();
    let judge = |s: &mut MonitorSession, o: &proto::Observation| {
        let t = Instant::now();
        let out = pool
            .install(|| {
                let input = observation(o, s.robots(), s.cloud.max_points).unwrap();
                s.observe(&input)
            })
            .unwrap();
        let d = decision(o, &out, t.elapsed().as_secs_f64());
        (t.elapsed().as_secs_f64() * 1e3, out, d)
    };

    // 1. As predicted.
    let predicted = &archive[stage];
    let obs: Vec<_> = (0..12)
        .map(|_| make_obs(&predicted.positions, &predicted.forces, &mut rng))
        .collect();
    let points: usize = obs[0].clouds.iter().map(|c| c.xyz_f32.len() / 12).sum();
    let mut session = MonitorSession::new(Arc::clone(&job), archive.clone());
    let (first, _, _) = judge(&mut session, &obs[0]);
    let mut lat = Vec::new();
    let mut kept = 0;
    // `LAYUP_BENCH_REPEAT=N`: judge N times instead of 55 (for profiling the pipeline).
    let repeat = std::env::var("LAYUP_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(55);
    for o in obs[1..].iter().cycle().take(repeat) {
        let (ms, out, d) = judge(&mut session, o);
        assert_eq!(out.intervention.case, Case::Continue, "{}", d.reason);
        kept = out.cloud.as_ref().map_or(0, |c| c.kept);
        lat.push(ms);
    }
    println!(
        "machine: {} cores; table job, stage {stage}, 3 sensors x 1024x768: {points} points per observation, {kept} sheet points kept",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    println!(
        "no re-simulation (continue), {} runs: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (first observation, force sensitivities simulated: {first:.1} ms)",
        lat.len(),
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.99),
        pct(&mut lat, 1.0)
    );

    // The platform's own jitter: a fixed computation as long as the median observation, on the
    // same pool, timed as often. Whatever it shows at p99 beyond its p50 is the machine (VM
    // preemption), not the monitor.
    let work = |n: u64| {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..n {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
        }
        x
    };
    let p50 = pct(&mut lat, 0.5);
    let timed = |n: u64| {
        let t = Instant::now();
        let x: u64 = pool.install(|| {
            use rayon::prelude::*;
            (0..2u64).into_par_iter().map(|k| work(n + k)).sum()
        });
        std::hint::black_box(x);
        t.elapsed().as_secs_f64() * 1e3
    };
    let mut n = 1_000_000u64;
    while timed(n) < p50 / 2.0 {
        n *= 2;
    }
    let n = (n as f64 * p50 / timed(n)) as u64;
    let mut base: Vec<f64> = (0..repeat).map(|_| timed(n)).collect();
    println!(
        "platform baseline (fixed computation on the same pool), {} runs: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        base.len(),
        pct(&mut base, 0.5),
        pct(&mut base, 0.99),
        pct(&mut base, 1.0)
    );

    // 2. A 10 % material error: corrected, validated by re-simulation.
    let real = real_job(
        &doc,
        &job,
        MaterialError {
            bending: -0.1,
            density: 0.1,
        },
    )
    .unwrap();
    let (sheet, forces) = simulate_real(
        &real,
        stage,
        &predicted.grasps,
        Some(&predicted.positions),
        Some(&predicted.positions),
    )
    .unwrap();
    let real_obs: Vec<_> = (0..5)
        .map(|_| make_obs(&sheet, &forces, &mut rng))
        .collect();
    let mut lat = Vec::new();
    for o in real_obs.iter().cycle().take(20) {
        let mut s = MonitorSession::new(Arc::clone(&job), archive.clone());
        judge(&mut s, &obs[0]); // warm the sensitivity cache (not timed)
        let (ms, out, d) = judge(&mut s, o);
        assert_eq!(out.intervention.case, Case::Correct, "{}", d.reason);
        lat.push(ms);
    }
    println!(
        "10 % material error (correct, re-simulated and validated), {} runs: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        lat.len(),
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.99),
        pct(&mut lat, 1.0)
    );
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    if let Some(h) = load {
        println!(
            "under load: {} table-job plans completed on the planner pool meanwhile",
            h.join().unwrap()
        );
    }
}
