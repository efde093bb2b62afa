//! Job operations shared by REST and gRPC: submit (validated, durable before it answers), get,
//! cancel, delete, and the plan of a finished job. Both front ends call these, so they agree.

use axum::http::StatusCode;

use super::api_error::ApiError;
use super::app::App;
use super::job_input::prepare;
use super::retention::JobDeletion;
use super::store::{NewJob, now_ms};
use super::views::JobView;

/// Submit options besides the body.
#[derive(Clone, Debug, Default)]
pub struct SubmitOptions {
    pub idempotency_key: Option<String>,
    /// Higher runs first (−1000..=1000, default 0).
    pub priority: i64,
    /// Plan without the bounding heuristic (`layup plan --exhaustive`).
    pub exhaustive: bool,
    /// Keep the job out of automatic retention (`retain_finished_s`).
    pub keep: bool,
}

/// Checks the options.
pub fn check_options(o: &SubmitOptions) -> Result<(), ApiError> {
    if !(-1000..=1000).contains(&o.priority) {
        return Err(ApiError::bad_request(
            "priority",
            format!("must be in -1000..=1000, got {}", o.priority),
        ));
    }
    if let Some(k) = &o.idempotency_key
        && (k.is_empty() || k.len() > 200)
    {
        return Err(ApiError::bad_request(
            "Idempotency-Key",
            "must be 1 to 200 characters",
        ));
    }
    Ok(())
}

/// Validates a JOB text into the row to insert (nothing is stored).
pub async fn validate(app: &App, text: &str, o: &SubmitOptions) -> Result<NewJob, ApiError> {
    check_options(o)?;
    let (doc, _job) = prepare(app, text).await?;
    Ok(NewJob {
        name: doc.name.clone().unwrap_or_default(),
        spec: text.to_string(),
        priority: o.priority,
        exhaustive: o.exhaustive,
        idempotency_key: o.idempotency_key.clone(),
        max_attempts: app.config.max_attempts as i64,
        keep: o.keep,
    })
}

/// Submits one job. Returns the job and whether it is new (false: an idempotent re-submit).
pub async fn submit(app: &App, text: &str, o: &SubmitOptions) -> Result<(JobView, bool), ApiError> {
    // A re-submit with a known key answers without re-validating.
    if let Some(k) = &o.idempotency_key {
        check_options(o)?;
        if let Some(existing) = existing_for_key(app, o, k, text).await? {
            return Ok((existing, false));
        }
    }
    let new = validate(app, text, o).await?;
    let (row, created) = app.store.insert_job(&new, None).await?;
    if created {
        app.metrics.job_submitted();
        app.wake.notify_waiters();
        app.changed(&row.id);
    }
    Ok((JobView::from_row(&row, None, now_ms()), created))
}

async fn existing_for_key(
    app: &App,
    o: &SubmitOptions,
    key: &str,
    text: &str,
) -> Result<Option<JobView>, ApiError> {
    let probe = NewJob {
        name: String::new(),
        spec: text.to_string(),
        priority: o.priority,
        exhaustive: o.exhaustive,
        idempotency_key: Some(key.to_string()),
        max_attempts: 1,
        keep: o.keep,
    };
    match app.store.find_by_key(&probe).await? {
        Some(row) => Ok(Some(JobView::from_row(&row, None, now_ms()))),
        None => Ok(None),
    }
}

/// The current view of a job.
pub async fn get(app: &App, id: &str) -> Result<JobView, ApiError> {
    let row = app
        .store
        .get_job(id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", id))?;
    let live = if row.status == "running" {
        app.live_progress(id)
    } else {
        None
    };
    Ok(JobView::from_row(&row, live, now_ms()))
}

/// Requests cancellation. A job already succeeded or failed cannot be cancelled (409).
pub async fn cancel(app: &App, id: &str) -> Result<JobView, ApiError> {
    let before = app
        .store
        .get_job(id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", id))?;
    if matches!(before.status.as_str(), "succeeded" | "failed") {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "job_finished",
            format!("job `{id}` already {}", before.status),
        ));
    }
    app.store.cancel(id).await?;
    app.cancel_live(id);
    app.changed(id);
    get(app, id).await
}

/// Keeps a job out of automatic retention, or gives it back to it (`keep` false).
pub async fn set_keep(app: &App, id: &str, keep: bool) -> Result<JobView, ApiError> {
    app.store
        .set_keep(id, keep)
        .await?
        .ok_or_else(|| ApiError::not_found("job", id))?;
    app.changed(id);
    get(app, id).await
}

/// What deleting a job removed with it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Deleted {
    pub decisions: i64,
    pub executions: i64,
}

/// Deletes a finished job (succeeded, failed or cancelled) with its plan, decisions and
/// executions: 404 when there is no such job, 409 while it is queued or running.
pub async fn delete(app: &App, id: &str) -> Result<Deleted, ApiError> {
    match app.store.delete_job(id).await? {
        JobDeletion::Deleted {
            decisions,
            executions,
        } => {
            tracing::info!(job = %id, decisions, executions, "job deleted");
            Ok(Deleted {
                decisions,
                executions,
            })
        }
        JobDeletion::NotFound => Err(ApiError::not_found("job", id)),
        JobDeletion::Active { status } => Err(ApiError::new(
            StatusCode::CONFLICT,
            "job_active",
            format!(
                "job `{id}` is {status}: cancel it (POST /v1/jobs/{id}/cancel, or gRPC CancelJob) \
                 before deleting it"
            ),
        )),
    }
}

/// PLAN.json of a job: 404 when there is no such job, 409 while it is not (or did not) succeed.
pub async fn plan_text(app: &App, id: &str) -> Result<String, ApiError> {
    let job = get(app, id).await?;
    if job.status != "succeeded" {
        let why = match &job.error {
            Some(e) if job.status == "failed" => format!(": {}", e.message),
            _ => String::new(),
        };
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "no_plan",
            format!("job `{id}` is {}; it has no plan{why}", job.status),
        ));
    }
    app.store
        .get_plan(id)
        .await?
        .ok_or_else(|| ApiError::internal(format!("job {id} succeeded without a stored plan")))
}
