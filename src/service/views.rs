//! The JSON shapes of jobs, batches and errors as the REST API returns them (and the source of
//! the gRPC `Job` message), built from store rows.

use serde::Serialize;

use super::progress::ProgressView;
use super::store::JobRow;

/// A job's failure (or the last failed attempt of a job waiting for its retry).
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct JobErrorView {
    /// `no_feasible_plan`, `time_limit` (the job's `search.time_limit` ran out with some stage
    /// still without a feasible state), `invalid_job`, `internal`, `lease_expired`.
    pub kind: String,
    pub message: String,
    /// Machine-readable detail: for `no_feasible_plan` and `time_limit` the report of every blocking stage, how
    /// many states each constraint rejected and the closest-to-feasible state.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub detail: Option<serde_json::Value>,
}

/// Timings of a job (s).
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct TimingsView {
    /// From submit to the first claim (or until now while queued).
    pub queued_s: f64,
    /// From the first claim to the end (or until now while running); absent before.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub running_s: Option<f64>,
}

/// A job as `GET /v1/jobs/{id}` shows it.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct JobView {
    pub id: String,
    pub name: String,
    /// `queued | running | succeeded | failed | cancelled`.
    pub status: String,
    pub priority: i64,
    pub exhaustive: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_id: Option<String>,
    /// Attempts started so far, and allowed.
    pub attempts: i64,
    pub max_attempts: i64,
    /// How often the job's worker died with the server process (`kill -9`, power loss) and the
    /// job was run again; these cost no attempt.
    pub lease_expiries: i64,
    pub cancel_requested: bool,
    /// Kept out of automatic retention (`retain_finished_s`; `PUT /v1/jobs/{id}/keep`).
    pub keep: bool,
    pub progress: Option<ProgressView>,
    pub error: Option<JobErrorView>,
    /// Unix time, ms.
    pub created_at_ms: i64,
    pub started_at_ms: Option<i64>,
    pub finished_at_ms: Option<i64>,
    pub updated_at_ms: i64,
    /// Not claimed before this time (retry backoff), Unix ms; only while queued.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retry_at_ms: Option<i64>,
    pub timings: TimingsView,
    /// Where the plan is once the job succeeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_url: Option<String>,
}

impl JobView {
    /// The view of `row`, with `live` progress (from this process's worker) preferred.
    pub fn from_row(row: &JobRow, live: Option<ProgressView>, now_ms: i64) -> JobView {
        let progress = live.or_else(|| {
            row.progress
                .as_deref()
                .and_then(|p| serde_json::from_str(p).ok())
        });
        let error = row.error_kind.as_ref().map(|kind| JobErrorView {
            kind: kind.clone(),
            message: row.error.clone().unwrap_or_default(),
            detail: row
                .error_detail
                .as_deref()
                .and_then(|d| serde_json::from_str(d).ok()),
        });
        let end = row.finished_at.unwrap_or(now_ms);
        let queued_end = row.started_at.unwrap_or(end);
        JobView {
            id: row.id.clone(),
            name: row.name.clone(),
            status: row.status.clone(),
            priority: row.priority,
            exhaustive: row.exhaustive,
            batch_id: row.batch_id.clone(),
            attempts: row.attempts,
            max_attempts: row.max_attempts,
            lease_expiries: row.lease_expiries,
            cancel_requested: row.cancel_requested,
            keep: row.keep,
            progress,
            error,
            created_at_ms: row.created_at,
            started_at_ms: row.started_at,
            finished_at_ms: row.finished_at,
            updated_at_ms: row.updated_at,
            retry_at_ms: (row.status == "queued" && row.run_after > now_ms)
                .then_some(row.run_after),
            timings: TimingsView {
                queued_s: (queued_end - row.created_at).max(0) as f64 / 1000.0,
                running_s: row.started_at.map(|s| (end - s).max(0) as f64 / 1000.0),
            },
            plan_url: (row.status == "succeeded").then(|| format!("/v1/jobs/{}/plan", row.id)),
        }
    }
}

/// What a `DELETE` removed.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct DeletedView {
    /// `job`, `batch`, `execution` or `mold`.
    pub deleted: &'static str,
    /// The id of what was deleted (a job's, a mold's, or an execution's own id).
    pub id: String,
    /// The job an execution belonged to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub job_id: Option<String>,
    /// Jobs deleted with it (a batch).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jobs: Option<i64>,
    /// Monitoring decisions deleted with it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decisions: Option<i64>,
    /// Executions deleted with it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub executions: Option<i64>,
}
