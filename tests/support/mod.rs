//! Black-box harness for the service tests: start the real `layup serve` binary on port 0 with a
//! temporary SQLite database, learn its addresses from its first stdout line, talk HTTP and gRPC,
//! kill it (SIGKILL) and restart it on the same database.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use layup::service::proto::planner_client::PlannerClient;
use serde_json::Value;

pub struct Server {
    pub dir: tempfile::TempDir,
    pub http: String,
    pub grpc: String,
    child: Option<Child>,
    env: Vec<(String, String)>,
    pub workers: usize,
}

impl Server {
    /// Starts a server with `workers` workers and extra environment.
    pub fn start(workers: usize, env: &[(&str, &str)]) -> Server {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut s = Server {
            dir,
            http: String::new(),
            grpc: String::new(),
            child: None,
            env: env
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
            workers,
        };
        s.spawn();
        s
    }

    /// Sets an environment variable for the next (re)start.
    pub fn set_env(&mut self, key: &str, value: &str) {
        self.env.retain(|(k, _)| k != key);
        self.env.push((key.to_string(), value.to_string()));
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().expect("running").id()
    }

    pub fn db_path(&self) -> PathBuf {
        self.dir.path().join("layup.db")
    }

    fn spawn(&mut self) {
        let db = format!("sqlite://{}", self.db_path().display());
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_layup"));
        cmd.args([
            "serve",
            "--http",
            "127.0.0.1:0",
            "--grpc",
            "127.0.0.1:0",
            "--db",
            &db,
            "--workers",
            &self.workers.to_string(),
        ])
        .env("LAYUP_LOG", "warn")
        // Short leases so a killed server's job comes back quickly.
        .env("LAYUP_LEASE_S", "2")
        .env("LAYUP_HEARTBEAT_S", "0.2")
        .env("LAYUP_POLL_S", "0.1")
        .env("LAYUP_BACKOFF_BASE_S", "0.2")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
        for (k, v) in &self.env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("start layup serve");
        let stdout = child.stdout.take().expect("stdout");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("first stdout line");
        let v: Value = serde_json::from_str(&line)
            .unwrap_or_else(|e| panic!("server did not announce its addresses ({e}): {line:?}"));
        self.http = format!("http://{}", v["http"].as_str().expect("http"));
        self.grpc = format!("http://{}", v["grpc"].as_str().expect("grpc"));
        self.child = Some(child);
    }

    /// SIGKILL, no chance to clean up.
    pub fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().expect("kill -9");
            c.wait().expect("reap");
        }
    }

    /// SIGTERM and wait for the exit status.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        let c = self.child.take().expect("running");
        let pid = c.id().to_string();
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill -TERM");
        let mut c = c;
        let t = Instant::now();
        loop {
            if let Some(s) = c.try_wait().expect("wait") {
                return s;
            }
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "server did not stop on SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn restart(&mut self) {
        self.kill9();
        self.spawn();
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.http, path)
    }

    pub async fn grpc_client(&self) -> PlannerClient<tonic::transport::Channel> {
        PlannerClient::connect(self.grpc.clone())
            .await
            .expect("gRPC connect")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// The example table job (plans in well under a second).
pub fn table_job() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .expect("examples/table_job.json");
    serde_json::from_str(&text).expect("job JSON")
}

/// The table job on a fine mesh: a few seconds of planning in a debug build.
pub fn slow_job(name: &str) -> Value {
    let mut j = table_job();
    j["name"] = Value::from(name);
    j["ply"]["edge_length"] = Value::from(0.008);
    j["draping"]["cell"] = Value::from(0.01);
    j["search"] =
        serde_json::json!({"fraction": 0.04, "lift_fractions": [0.2, 0.3, 0.4, 0.5, 0.6]});
    j
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(30))
        .build()
        .expect("client")
}

/// POSTs a job, returns (status, body).
pub async fn submit(s: &Server, job: &Value, key: Option<&str>) -> (u16, Value) {
    let mut r = client().post(s.url("/v1/jobs")).json(job);
    if let Some(k) = key {
        r = r.header("Idempotency-Key", k);
    }
    let resp = r.send().await.expect("submit");
    let code = resp.status().as_u16();
    (code, resp.json().await.expect("JSON body"))
}

pub async fn get_json(s: &Server, path: &str) -> (u16, Value) {
    let resp = client().get(s.url(path)).send().await.expect("GET");
    let code = resp.status().as_u16();
    let text = resp.text().await.expect("body");
    (
        code,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

/// Polls the job until `pred` holds (panics after `timeout`).
pub async fn wait_job(
    s: &Server,
    id: &str,
    timeout: Duration,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    let t = Instant::now();
    loop {
        if let Ok(resp) = client().get(s.url(&format!("/v1/jobs/{id}"))).send().await
            && resp.status().is_success()
        {
            let v: Value = resp.json().await.expect("job JSON");
            if pred(&v) {
                return v;
            }
            assert!(
                t.elapsed() < timeout,
                "job {id} did not reach the expected state in {timeout:?}: {v}"
            );
        } else {
            assert!(t.elapsed() < timeout, "job {id} unreadable for {timeout:?}");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub fn status_is(st: &'static str) -> impl Fn(&Value) -> bool {
    move |v| v["status"] == st
}

/// Running and past preparation (the planner is solving states).
pub fn planning(v: &Value) -> bool {
    v["status"] == "running" && v["progress"]["phase"] == "planning"
}

/// An ASCII STL of the triangles (m).
pub fn ascii_stl(tris: &[[[f64; 3]; 3]]) -> String {
    let mut s = String::from("solid t\n");
    for t in tris {
        s.push_str(" facet normal 0 0 1\n  outer loop\n");
        for p in t {
            s.push_str(&format!("   vertex {} {} {}\n", p[0], p[1], p[2]));
        }
        s.push_str("  endloop\n endfacet\n");
    }
    s.push_str("endsolid t\n");
    s
}

/// A flat square table split into `n` × `n` × 2 triangles (m).
pub fn table_tris(n: usize) -> Vec<[[f64; 3]; 3]> {
    let (x0, y0, w) = (-0.3, -0.3, 1.2);
    let h = w / n as f64;
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let (x, y) = (x0 + i as f64 * h, y0 + j as f64 * h);
            out.push([[x, y, 0.0], [x + h, y, 0.0], [x + h, y + h, 0.0]]);
            out.push([[x, y, 0.0], [x + h, y + h, 0.0], [x, y + h, 0.0]]);
        }
    }
    out
}
