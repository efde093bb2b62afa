//! `layup experiment material-error JOB.json`: the paper's §V experiment end to end. An
//! in-process `layup serve` (temporary database, loopback, port 0) plans the job; then, for each
//! material error (bending rigidity and areal density off in both shape-changing directions:
//! softer + heavier, stiffer + lighter), the "real" sheet is simulated at the grasps being
//! executed, seen by three simulated depth sensors (σ = 2 mm at 1 m, dropouts) with noisy gripper
//! forces, and streamed over the gRPC `Monitor` stream stage by stage; a correction is executed
//! and observed again, a halt stops the run. Prints a per-stage table (or JSON with `--json`).

use std::path::PathBuf;
use std::time::Duration;

use serde_json::json;

use super::Failure;
use super::job_file::load_job;
use crate::input::{Job, JobDoc};
use crate::monitor::Case;
use crate::monitor::experiment::{
    MaterialError, default_sensors, noisy_forces, observe_clouds, real_job, robot_bodies,
    simulate_real,
};
use crate::monitor::sensor_sim::Rng;
use crate::part::Grasp;
use crate::robot::Pose;
use crate::service::monitor::observation_message;
use crate::service::proto::planner_client::PlannerClient;
use crate::service::proto::{self, DecisionCase};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(clap::Subcommand)]
enum Which {
    /// Material parameters off by 0 %, 10 %, 20 % (default): case 1, 2, 3 expected.
    MaterialError(MaterialArgs),
}

#[derive(clap::Args)]
struct MaterialArgs {
    /// The job (its mold file resolves next to it).
    job: PathBuf,
    /// Relative errors to try, comma-separated.
    #[arg(long, default_value = "0,0.1,0.2", value_delimiter = ',')]
    errors: Vec<f64>,
    /// Depth-sensor resolution, width x height.
    #[arg(long, default_value = "320x240")]
    pixels: String,
    /// Gripper force/torque-sensor noise, N (σ per component).
    #[arg(long, default_value_t = 0.01)]
    force_noise: f64,
    /// Corrections executed and re-observed per stage before giving up.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// JSON on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Keep the in-process server's database here (e.g. `sqlite://experiment.db`) instead of a
    /// temporary one: a later run with the same job text reuses the plan stored there.
    #[arg(long)]
    db: Option<String>,
}

pub fn run(args: Args) -> Result<(), Failure> {
    let Which::MaterialError(a) = args.which;
    let (w, h) = a
        .pixels
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<usize>().ok()?, h.parse::<usize>().ok()?)))
        .filter(|&(w, h)| w > 0 && h > 0 && w * h <= 4_000_000)
        .ok_or_else(|| Failure::input(format!("--pixels: expected WxH, got `{}`", a.pixels)))?;
    if a.errors
        .iter()
        .any(|e| !e.is_finite() || *e < 0.0 || *e >= 0.9)
    {
        return Err(Failure::input("--errors: each must be in [0, 0.9)"));
    }
    let (doc, job) = load_job(&a.job)?;
    let text = std::fs::read_to_string(&a.job)
        .map_err(|e| Failure::input(format!("{}: {e}", a.job.display())))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::other(e.to_string()))?;
    let rows = rt.block_on(experiment(&a, &doc, &job, &text, (w, h)))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows).expect("json"));
    } else {
        println!(
            "{:>7} {:<16} {:>5} {:>5} {:<8} {:>10} {:>10} {:>9}  reason",
            "error", "direction", "stage", "round", "decision", "droop err", "material", "dev p95"
        );
        // A quantity not measured in a round (e.g. no material reading: a probe re-simulation
        // did not settle) prints as "-".
        let cell = |v: Option<f64>, scale: f64, digits: usize, unit: &str, width: usize| match v {
            Some(x) if x.is_finite() => format!("{:>w$.digits$}{unit}", scale * x, w = width),
            _ => format!("{:>w$}{unit}", "-", w = width),
        };
        for r in &rows {
            println!(
                "{:>6.0}% {:<16} {:>5} {:>5} {:<8} {} {} {}  {}",
                100.0 * r["error"].as_f64().unwrap_or(0.0),
                r["direction"].as_str().unwrap_or(""),
                r["stage"],
                r["round"],
                r["decision"].as_str().unwrap_or(""),
                cell(r["droop_error_m"].as_f64(), 1.0, 4, "m", 9),
                cell(r["material_error_estimate"].as_f64(), 100.0, 1, "%", 9),
                cell(r["deviation_p95_m"].as_f64(), 1.0, 4, "m", 8),
                r["reason"].as_str().unwrap_or("")
            );
        }
    }
    Ok(())
}

/// FNV-1a, 64 bit: a stable fingerprint of the job text (std's hasher is not stable across
/// releases).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn grasps_of(job: &Job, s: &[f64], poses: &[proto::Pose]) -> Result<Vec<Grasp>, Failure> {
    s.iter()
        .zip(poses)
        .enumerate()
        .map(|(i, (s, p))| {
            let pose = crate::service::monitor::pose(&format!("grasps[{i}]"), p)
                .map_err(|e| Failure::other(e.detail))?;
            Ok(Grasp {
                at: job.part.boundary.at(*s),
                pose,
            })
        })
        .collect()
}

async fn experiment(
    a: &MaterialArgs,
    doc: &JobDoc,
    job: &Job,
    text: &str,
    (w, h): (usize, usize),
) -> Result<Vec<serde_json::Value>, Failure> {
    let dir = std::env::temp_dir().join(format!("layup-experiment-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Failure::other(e.to_string()))?;
    let config = crate::service::config::Config {
        http: "127.0.0.1:0".parse().expect("address"),
        grpc: "127.0.0.1:0".parse().expect("address"),
        db: a
            .db
            .clone()
            .unwrap_or_else(|| format!("sqlite://{}/experiment.db", dir.display())),
        workers: 1,
        mold_dir: a.job.parent().map(|p| {
            if p.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                p.to_path_buf()
            }
        }),
        log: "warn".into(),
        ..crate::service::config::Config::default()
    };
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(crate::service::server::run(
        config,
        async {
            let _ = stop_rx.await;
        },
        move |b| {
            let _ = bound_tx.send(b);
        },
    ));
    let bound = bound_rx
        .await
        .map_err(|_| Failure::other("the in-process server did not start"))?;
    let result = drive(a, doc, job, text, (w, h), &format!("http://{}", bound.grpc)).await;
    let _ = stop_tx.send(());
    let _ = tokio::time::timeout(Duration::from_secs(30), server).await;
    let _ = std::fs::remove_dir_all(&dir);
    result
}

async fn drive(
    a: &MaterialArgs,
    doc: &JobDoc,
    job: &Job,
    text: &str,
    (w, h): (usize, usize),
    addr: &str,
) -> Result<Vec<serde_json::Value>, Failure> {
    let err = |e: tonic::Status| Failure::other(format!("gRPC: {}", e.message()));
    let mut c = PlannerClient::connect(addr.to_string())
        .await
        .map_err(|e| Failure::other(e.to_string()))?;
    let submitted = c
        .submit_job(proto::SubmitJobRequest {
            job_json: text.to_string(),
            // With a kept database, the same job text finds its stored job (and plan) again.
            idempotency_key: if a.db.is_some() {
                format!("experiment-{:016x}", fnv1a(text.as_bytes()))
            } else {
                String::new()
            },
            priority: 0,
            keep: false,
        })
        .await
        .map_err(err)?
        .into_inner();
    let mut events = c
        .watch_job(proto::WatchJobRequest {
            job_id: submitted.id.clone(),
        })
        .await
        .map_err(err)?
        .into_inner();
    while let Some(e) = events.message().await.map_err(err)? {
        if e.terminal {
            let j = e.job.unwrap_or_default();
            if j.status != proto::JobStatus::Succeeded as i32 {
                return Err(Failure::other(format!("planning failed: {}", j.error)));
            }
            break;
        }
    }
    let plan = c
        .get_plan(proto::GetPlanRequest {
            job_id: submitted.id.clone(),
        })
        .await
        .map_err(err)?
        .into_inner();
    // The predicted sheets: the real sheet evolves from the planned shape (warm start).
    let mut predicted = Vec::new();
    let mut cmds = c
        .stream_stages(proto::StreamStagesRequest {
            job_id: submitted.id.clone(),
            from_stage: 0,
            include_sheet: true,
        })
        .await
        .map_err(err)?
        .into_inner();
    while let Some(cmd) = cmds.message().await.map_err(err)? {
        let v = cmd.predicted_sheet.unwrap_or_default().vertices;
        predicted.push(
            v.chunks_exact(3)
                .map(|p| crate::geometry::Point3::new(p[0], p[1], p[2]))
                .collect::<Vec<_>>(),
        );
    }
    let sensors = default_sensors(job, w, h);
    let mut runs = Vec::new();
    for &e in &a.errors {
        if e == 0.0 {
            runs.push((
                e,
                "exact",
                MaterialError {
                    bending: 0.0,
                    density: 0.0,
                },
            ));
        } else {
            runs.push((
                e,
                "softer+heavier",
                MaterialError {
                    bending: -e,
                    density: e,
                },
            ));
            runs.push((
                e,
                "stiffer+lighter",
                MaterialError {
                    bending: e,
                    density: -e,
                },
            ));
        }
    }
    let mut rows = Vec::new();
    let mut rng = Rng::new(a.seed);
    for (level, direction, me) in runs {
        let real = real_job(doc, job, me).map_err(|e| Failure::other(e.to_string()))?;
        let (tx, rx) = tokio::sync::mpsc::channel::<proto::Observation>(4);
        let mut decisions = c
            .monitor(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .map_err(err)?
            .into_inner();
        let mut seq = 0u64;
        let mut last_real: Option<Vec<crate::geometry::Point3>> = None;
        'stages: for st in &plan.stages {
            let stage = st.stage as usize;
            let s: Vec<f64> = st.grasps.iter().map(|g| g.boundary_s_m).collect();
            let poses: Vec<proto::Pose> = st
                .grasps
                .iter()
                .map(|g| g.tcp.clone().unwrap_or_default())
                .collect();
            let mut grasps = grasps_of(job, &s, &poses)?;
            // The robots reach the executed grasps from the plan's joint angles.
            let planned: Vec<Vec<f64>> = st.grasps.iter().map(|g| g.joints_rad.clone()).collect();
            let mut warm: Option<Vec<crate::geometry::Point3>> = predicted.get(stage).cloned();
            for round in 0..a.rounds.max(1) {
                // From the expected shape, else from the flat sheet (a cold solve), else from
                // where the real sheet was last (the way a real sheet gets there).
                // Tacked where the plan has the sheet tacked, and further where it comes down.
                let tacked = predicted.get(stage).map(Vec::as_slice);
                let Some((sheet, forces)) =
                    simulate_real(&real, stage, &grasps, warm.as_deref(), tacked)
                        .or_else(|| simulate_real(&real, stage, &grasps, None, tacked))
                        .or_else(|| {
                            last_real
                                .as_deref()
                                .and_then(|x| simulate_real(&real, stage, &grasps, Some(x), tacked))
                        })
                else {
                    rows.push(
                        json!({"error": level, "direction": direction, "stage": stage,
                        "round": round, "decision": "-", "reason": "the real sheet did not solve"}),
                    );
                    break 'stages;
                };
                last_real = Some(sheet.clone());
                let robots = robot_bodies(job, &grasps, &planned);
                let clouds = observe_clouds(job, &sheet, &robots, &sensors, &mut rng);
                let forces = noisy_forces(&forces, a.force_noise, &mut rng);
                seq += 1;
                let poses: Vec<Pose> = grasps.iter().map(|g| g.pose).collect();
                let obs = observation_message(&submitted.id, stage, seq, &clouds, &forces, &poses);
                tx.send(obs)
                    .await
                    .map_err(|_| Failure::other("the monitor stream closed"))?;
                let d = decisions
                    .message()
                    .await
                    .map_err(err)?
                    .ok_or_else(|| Failure::other("the monitor stream ended"))?;
                let case = match DecisionCase::try_from(d.case) {
                    Ok(DecisionCase::Continue) => Case::Continue,
                    Ok(DecisionCase::Correct) => Case::Correct,
                    Ok(DecisionCase::Rejected) => {
                        return Err(Failure::other(format!(
                            "stage {stage}: the observation was refused: {}",
                            d.reason
                        )));
                    }
                    _ => Case::Halt,
                };
                let find = |n: &str| d.errors.iter().find(|e| e.name == n);
                let force_rel = d
                    .errors
                    .iter()
                    .filter(|e| e.name.starts_with("force["))
                    .map(|e| e.error / e.archived.max(1e-9))
                    .fold(0.0f64, f64::max);
                rows.push(json!({
                    "error": level, "direction": direction, "stage": stage, "round": round,
                    "decision": match case { Case::Continue => "continue", Case::Correct => "correct", Case::Halt => "halt" },
                    "droop_error_m": find("droop").map(|e| e.error),
                    "undraped_error_m": find("undraped_distance").map(|e| e.error),
                    "force_error_rel": force_rel,
                    "material_error_estimate": find("material_error").map(|e| e.observed),
                    "deviation_p95_m": d.cloud.map(|c| c.deviation_p95_m),
                    "coverage": d.cloud.map(|c| c.coverage),
                    "on_robots": d.cloud.map(|c| c.on_robots),
                    "latency_s": d.latency_s,
                    "reason": d.reason,
                }));
                match case {
                    Case::Continue => break,
                    Case::Halt => break 'stages,
                    Case::Correct => {
                        grasps = grasps_of(job, &d.corrected_boundary_s_m, &d.corrected_poses)?;
                        warm = Some(sheet);
                    }
                }
            }
        }
        drop(tx);
    }
    Ok(rows)
}
