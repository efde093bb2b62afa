//! Prometheus metrics (`GET /metrics`): queue depth and jobs by state (read from the store at
//! scrape time), plan and state-solve durations, jobs submitted and finished, monitoring
//! decisions and their latency, HTTP requests, what automatic retention deleted.

use std::sync::OnceLock;

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

/// Handle to the process-wide recorder (installed once, shared by every `App` in the process).
#[derive(Clone)]
pub struct Metrics {
    handle: PrometheusHandle,
}

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

impl Metrics {
    pub fn get() -> Metrics {
        let handle = HANDLE
            .get_or_init(|| {
                let recorder = PrometheusBuilder::new()
                    .set_buckets_for_metric(
                        Matcher::Full("layup_plan_duration_seconds".into()),
                        &[
                            1.0, 5.0, 15.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0,
                        ],
                    )
                    .and_then(|b| {
                        b.set_buckets_for_metric(
                            Matcher::Full("layup_state_solve_seconds".into()),
                            &[0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0],
                        )
                    })
                    .and_then(|b| {
                        b.set_buckets_for_metric(
                            Matcher::Full("layup_monitor_decision_seconds".into()),
                            &[0.01, 0.025, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 5.0],
                        )
                    })
                    .and_then(|b| {
                        b.set_buckets_for_metric(
                            Matcher::Full("layup_http_request_duration_seconds".into()),
                            &[0.001, 0.005, 0.01, 0.02, 0.05, 0.1, 0.5, 1.0, 5.0],
                        )
                    })
                    .expect("bucket lists are non-empty")
                    .build_recorder();
                let handle = recorder.handle();
                // Another recorder may already be installed (embedding); then metrics go there.
                let _ = metrics::set_global_recorder(recorder);
                handle
            })
            .clone();
        Metrics { handle }
    }

    /// The text exposition, with the store gauges set just before.
    pub fn render(&self, queue_depth: i64, by_status: &[(String, i64)], busy: usize) -> String {
        metrics::gauge!("layup_queue_depth").set(queue_depth as f64);
        metrics::gauge!("layup_workers_busy").set(busy as f64);
        for (status, n) in by_status {
            metrics::gauge!("layup_jobs", "status" => status.clone()).set(*n as f64);
        }
        self.handle.render()
    }

    pub fn job_submitted(&self) {
        metrics::counter!("layup_jobs_submitted_total").increment(1);
    }

    pub fn job_started(&self) {
        metrics::counter!("layup_job_attempts_total").increment(1);
    }

    /// A planning run ended with `outcome` (succeeded, no_plan, cancelled) after `seconds`.
    pub fn plan_finished(&self, outcome: &'static str, seconds: f64) {
        metrics::histogram!("layup_plan_duration_seconds", "outcome" => outcome).record(seconds);
        metrics::counter!("layup_plans_finished_total", "outcome" => outcome).increment(1);
    }

    /// One planner state solved in `seconds` (0: the first report, not a solve).
    pub fn state_solved(&self, seconds: f64) {
        if seconds > 0.0 {
            metrics::histogram!("layup_state_solve_seconds").record(seconds);
        }
    }

    /// A monitoring observation answered with `case` (continue, correct, halt, rejected),
    /// `seconds` after it was received.
    pub fn monitor_decision(&self, case: &'static str, seconds: f64) {
        metrics::counter!("layup_monitor_decisions_total", "case" => case).increment(1);
        metrics::histogram!("layup_monitor_decision_seconds", "case" => case).record(seconds);
    }

    /// Automatic retention deleted `jobs` jobs and `batches` batches.
    pub fn retention_deleted(&self, jobs: i64, batches: i64) {
        metrics::counter!("layup_retention_deleted_total", "kind" => "job").increment(jobs as u64);
        metrics::counter!("layup_retention_deleted_total", "kind" => "batch")
            .increment(batches as u64);
    }

    pub fn http_request(&self, method: &str, status: u16, seconds: f64) {
        metrics::histogram!(
            "layup_http_request_duration_seconds",
            "method" => method.to_string(),
            "status" => status.to_string()
        )
        .record(seconds);
    }
}
