//! Service benchmark (figures for BENCHMARKS.md): `cargo bench --bench service [-- --parts]`.
//!
//! Starts the release `layup serve` with 2 workers on a temporary database and measures
//! 1. `GET /v1/jobs/{id}` latency p50/p99 at 500 requests/s (open loop) while both workers plan;
//! 2. submit-to-first-progress-event latency (REST submit → first `WatchJob` event showing the
//!    planner's candidate counts), idle workers, median of 20;
//! 3. jobs per hour: the table job ×40; with `--parts` the example parts A, B, C (minutes).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use layup::service::proto::planner_client::PlannerClient;
use layup::service::proto::{self, WatchJobRequest};
use serde_json::Value;

struct Server {
    child: Child,
    http: String,
    grpc: String,
    _dir: tempfile::TempDir,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(workers: usize, mold_dir: &str) -> Server {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/bench.db", dir.path().display());
    let mut child = Command::new(env!("CARGO_BIN_EXE_layup"))
        .args([
            "serve",
            "--http",
            "127.0.0.1:0",
            "--grpc",
            "127.0.0.1:0",
            "--db",
            &db,
        ])
        .args(["--workers", &workers.to_string(), "--mold-dir", mold_dir])
        .env("LAYUP_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .expect("start layup serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let v: Value = serde_json::from_str(&line).expect("address line");
    Server {
        child,
        http: format!("http://{}", v["http"].as_str().unwrap()),
        grpc: format!("http://{}", v["grpc"].as_str().unwrap()),
        _dir: dir,
    }
}

fn job(name: &str) -> Value {
    let text =
        std::fs::read_to_string(format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

async fn submit(c: &reqwest::Client, s: &Server, j: &Value) -> String {
    let r: Value = c
        .post(format!("{}/v1/jobs", s.http))
        .json(j)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    r["id"]
        .as_str()
        .unwrap_or_else(|| panic!("{r}"))
        .to_string()
}

async fn status(c: &reqwest::Client, s: &Server, id: &str) -> Value {
    c.get(format!("{}/v1/jobs/{id}", s.http))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn wait_all(c: &reqwest::Client, s: &Server, ids: &[String]) -> Vec<Value> {
    let mut out = Vec::new();
    for id in ids {
        loop {
            let v = status(c, s, id).await;
            let st = v["status"].as_str().unwrap().to_string();
            if st != "queued" && st != "running" {
                out.push(v);
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
    out
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i]
}

#[tokio::main]
async fn main() {
    let parts = std::env::args().any(|a| a == "--parts");
    let mold_dir = format!("{}/examples/parts", env!("CARGO_MANIFEST_DIR"));
    let s = start(2, &mold_dir);
    let c = reqwest::Client::builder()
        .pool_max_idle_per_host(64)
        .build()
        .unwrap();
    println!(
        "machine: {} cores; server: release `layup serve --workers 2`",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );

    // 1. Read latency while both workers plan part A (minutes each).
    let a = job("parts/part_a.json");
    let busy = [submit(&c, &s, &a).await, submit(&c, &s, &a).await];
    loop {
        let b0 = status(&c, &s, &busy[0]).await;
        let b1 = status(&c, &s, &busy[1]).await;
        if b0["progress"]["phase"] == "planning" && b1["progress"]["phase"] == "planning" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let target = busy[0].clone();
    let rate = 500.0;
    let n = 5000;
    let lat = Arc::new(std::sync::Mutex::new(Vec::with_capacity(n)));
    let errors = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let t_all = Instant::now();
    let mut handles = Vec::with_capacity(n);
    for _ in 0..n {
        tick.tick().await;
        let (c, url, lat, errors) = (
            c.clone(),
            format!("{}/v1/jobs/{target}", s.http),
            lat.clone(),
            errors.clone(),
        );
        handles.push(tokio::spawn(async move {
            let t = Instant::now();
            match c.get(url).send().await {
                Ok(r) if r.status().is_success() => {
                    let _ = r.bytes().await;
                    lat.lock().unwrap().push(t.elapsed().as_secs_f64() * 1e3);
                }
                _ => {
                    errors.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            }
        }));
    }
    for h in handles {
        let _ = h.await;
    }
    let wall = t_all.elapsed().as_secs_f64();
    let mut l = lat.lock().unwrap().clone();
    println!(
        "GET /v1/jobs/{{id}} at {rate} req/s ({n} requests in {wall:.1} s, both workers planning part A): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms, errors {}",
        pct(&mut l, 0.5),
        pct(&mut l, 0.99),
        pct(&mut l, 1.0),
        errors.load(std::sync::atomic::Ordering::Relaxed)
    );
    for id in &busy {
        c.post(format!("{}/v1/jobs/{id}/cancel", s.http))
            .send()
            .await
            .unwrap();
    }
    wait_all(&c, &s, &busy).await;

    // 2. Submit → first progress event.
    let mut g = PlannerClient::connect(s.grpc.clone()).await.unwrap();
    let table = job("table_job.json");
    let mut first = Vec::new();
    for _ in 0..20 {
        let t = Instant::now();
        let id = submit(&c, &s, &table).await;
        let mut w = g
            .watch_job(WatchJobRequest { job_id: id })
            .await
            .unwrap()
            .into_inner();
        while let Some(e) = w.message().await.unwrap() {
            let j = e.job.unwrap();
            if j.progress.as_ref().is_some_and(|p| p.states_total > 0)
                || j.status == proto::JobStatus::Succeeded as i32
            {
                first.push(t.elapsed().as_secs_f64() * 1e3);
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    println!(
        "submit → first progress event (table job, idle workers, 20 runs): median {:.1} ms, max {:.1} ms",
        pct(&mut first, 0.5),
        pct(&mut first, 1.0)
    );

    // 3. Throughput.
    let t = Instant::now();
    let mut ids = Vec::new();
    for _ in 0..40 {
        ids.push(submit(&c, &s, &table).await);
    }
    let done = wait_all(&c, &s, &ids).await;
    let secs = t.elapsed().as_secs_f64();
    let ok = done.iter().filter(|v| v["status"] == "succeeded").count();
    println!(
        "table job x40 with 2 workers: {secs:.1} s, {ok} succeeded, {:.0} jobs/hour",
        40.0 * 3600.0 / secs
    );
    if parts {
        let t = Instant::now();
        let mut ids = Vec::new();
        for p in [
            "parts/part_a.json",
            "parts/part_b.json",
            "parts/part_c.json",
        ] {
            ids.push(submit(&c, &s, &job(p)).await);
        }
        let done = wait_all(&c, &s, &ids).await;
        let secs = t.elapsed().as_secs_f64();
        for v in &done {
            println!(
                "  {}: {} in {:.0} s{}",
                v["name"].as_str().unwrap_or(""),
                v["status"],
                v["timings"]["running_s"].as_f64().unwrap_or(0.0),
                v["error"]["kind"]
                    .as_str()
                    .map(|k| format!(" ({k})"))
                    .unwrap_or_default()
            );
        }
        println!(
            "example parts A, B, C with 2 workers: {secs:.0} s, {:.1} jobs/hour",
            3.0 * 3600.0 / secs
        );
    }
}
