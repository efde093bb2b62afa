//! `/v1/batches`: a part family planned overnight — many jobs under one batch id, all validated
//! before any is stored, then stored in one transaction.

use std::collections::BTreeMap;
use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::authorize;
use super::jobs::{body, idempotency_key, next_cursor, page, parse_body, query, utf8};
use crate::service::api_error::{ApiError, ErrorBody};
use crate::service::app::App;
use crate::service::auth::{Access, Role};
use crate::service::jobs::{SubmitOptions, check_options, validate};
use crate::service::retention::BatchDeletion;
use crate::service::store::{BatchRow, JobFilter, now_ms};
use crate::service::views::{DeletedView, JobView};

/// A batch to submit.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BatchRequest {
    /// A name for people (part family, shift).
    #[serde(default)]
    pub name: String,
    /// JOB documents (1..=1000).
    #[schema(value_type = Vec<Object>, min_items = 1, max_items = 1000)]
    pub jobs: Vec<serde_json::Value>,
    /// Priority of every job of the batch (−1000..=1000, default 0).
    #[serde(default, deserialize_with = "crate::input::integral::integral")]
    #[schema(minimum = -1000, maximum = 1000)]
    pub priority: i64,
    #[serde(default)]
    pub exhaustive: bool,
    /// Keep every job of the batch out of automatic retention (`retain_finished_s`); a kept job
    /// also keeps its batch.
    #[serde(default)]
    pub keep: bool,
}

/// A batch and its jobs.
#[derive(Debug, Serialize, ToSchema)]
pub struct BatchView {
    #[serde(flatten)]
    pub summary: BatchSummary,
    pub jobs: Vec<JobView>,
}

/// A batch without its jobs (the batch list).
#[derive(Debug, Serialize, ToSchema)]
pub struct BatchSummary {
    pub id: String,
    pub name: String,
    pub created_at_ms: i64,
    /// Jobs by status (all five).
    pub counts: BTreeMap<String, i64>,
    pub total: i64,
    /// Every job has ended (succeeded, failed or cancelled).
    pub finished: bool,
}

/// A page of batches, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct BatchPage {
    pub batches: Vec<BatchSummary>,
    /// Pass as `cursor` for the next page; absent on the last page.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub next_cursor: Option<String>,
}

#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct BatchListQuery {
    /// Page size, 1..=500 (default 50).
    #[param(minimum = 1, maximum = 500)]
    pub limit: Option<i64>,
    /// `next_cursor` of the previous page (empty: the first page).
    pub cursor: Option<String>,
}

/// A batch's counts by status.
async fn summary(app: &App, b: BatchRow) -> Result<BatchSummary, ApiError> {
    let counts: BTreeMap<String, i64> = app
        .store
        .count_by_status(Some(&b.id))
        .await?
        .into_iter()
        .collect();
    let total = counts.values().sum();
    let finished = ["queued", "running"]
        .iter()
        .all(|s| counts.get(*s).copied().unwrap_or(0) == 0);
    Ok(BatchSummary {
        id: b.id,
        name: b.name,
        created_at_ms: b.created_at,
        counts,
        total,
        finished,
    })
}

async fn view(app: &App, id: &str) -> Result<BatchView, ApiError> {
    let b = app
        .store
        .get_batch(id)
        .await?
        .ok_or_else(|| ApiError::not_found("batch", id))?;
    let summary = summary(app, b).await?;
    let rows = app
        .store
        .list_jobs(&JobFilter {
            batch_id: Some(id.to_string()),
            limit: 1000,
            ..JobFilter::default()
        })
        .await?;
    let now = now_ms();
    Ok(BatchView {
        summary,
        jobs: rows
            .iter()
            .map(|r| JobView::from_row(r, None, now))
            .collect(),
    })
}

/// Submit a batch of jobs. Every job is validated first; one bad job refuses the batch (the
/// error's `field` starts with `jobs[i]`) and nothing is stored. With an `Idempotency-Key`
/// already used for the same request, the batch stored then comes back (200).
#[utoipa::path(
    post, path = "/v1/batches", operation_id = "submit_batch", tag = "batches",
    params(("Idempotency-Key" = Option<String>, Header, min_length = 1, max_length = 200, description = "Re-submits with the same key return the same batch (1 to 200 visible ASCII characters)")),
    request_body = BatchRequest,
    responses(
        (status = 202, description = "Queued", body = BatchView),
        (status = 200, description = "Idempotent re-submit: the batch submitted before", body = BatchView),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody),
        (status = 409, description = "Idempotency key used for another request", body = ErrorBody),
        (status = 413, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn submit(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<BatchView>), ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    let key = idempotency_key(&headers)?;
    check_options(&SubmitOptions {
        idempotency_key: key.clone(),
        ..SubmitOptions::default()
    })?;
    let b = body(b)?;
    let req: BatchRequest = parse_body(&b, "invalid_batch")?;
    let text = utf8(&b)?;
    // A re-submit with a known key answers with the batch stored then, without re-validating.
    if let Some(found) = app.store.find_batch_by_key(key.as_deref(), text).await? {
        return Ok((StatusCode::OK, Json(view(&app, &found.id).await?)));
    }
    if req.jobs.is_empty() || req.jobs.len() > 1000 {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_batch",
            format!("give 1..=1000 jobs, got {}", req.jobs.len()),
        )
        .field("jobs"));
    }
    let opts = SubmitOptions {
        idempotency_key: None,
        priority: req.priority,
        exhaustive: req.exhaustive,
        keep: req.keep,
    };
    let mut new = Vec::with_capacity(req.jobs.len());
    for (i, j) in req.jobs.iter().enumerate() {
        let t = serde_json::to_string(j).map_err(ApiError::internal)?;
        let n = validate(&app, &t, &opts).await.map_err(|mut e| {
            e.field = Some(match e.field.take() {
                Some(f) if !f.starts_with('(') => format!("jobs[{i}].{f}"),
                _ => format!("jobs[{i}]"),
            });
            e
        })?;
        new.push(n);
    }
    let (batch, created) = app
        .store
        .insert_batch(&req.name, &new, key.as_deref(), text)
        .await?;
    let view = view(&app, &batch.id).await?;
    if !created {
        // The same key and request raced in: the other submit stored it.
        return Ok((StatusCode::OK, Json(view)));
    }
    for j in &view.jobs {
        app.metrics.job_submitted();
        app.changed(&j.id);
    }
    app.wake.notify_waiters();
    Ok((StatusCode::ACCEPTED, Json(view)))
}

/// A batch: counts by status and its jobs.
#[utoipa::path(
    get, path = "/v1/batches/{id}", operation_id = "get_batch", tag = "batches",
    params(("id" = String, Path, description = "Batch id")),
    responses((status = 200, body = BatchView), (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn get_batch(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<BatchView>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    Ok(Json(view(&app, &id).await?))
}

/// List batches, newest first, with keyset pagination (each with its job counts).
#[utoipa::path(
    get, path = "/v1/batches", operation_id = "list_batches", tag = "batches", params(BatchListQuery),
    responses((status = 200, body = BatchPage), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn list(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    q: Result<Query<BatchListQuery>, QueryRejection>,
) -> Result<Json<BatchPage>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let q = query(q)?;
    let (limit, after) = page(q.limit, q.cursor.as_deref())?;
    let rows = app.store.list_batches(limit, after).await?;
    let next_cursor = next_cursor(
        rows.len(),
        limit,
        rows.last().map(|r| (r.created_at, r.id.as_str())),
    );
    let mut batches = Vec::with_capacity(rows.len());
    for b in rows {
        batches.push(summary(&app, b).await?);
    }
    Ok(Json(BatchPage {
        batches,
        next_cursor,
    }))
}

/// Cancel every unfinished job of a batch: queued ones at once, running ones at their
/// planner's next checkpoint. Finished jobs keep their results.
#[utoipa::path(
    post, path = "/v1/batches/{id}/cancel", operation_id = "cancel_batch", tag = "batches",
    params(("id" = String, Path, description = "Batch id")),
    responses((status = 202, description = "Cancelled or cancellation requested", body = BatchView),
              (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn cancel(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<(StatusCode, Json<BatchView>), ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    app.store
        .get_batch(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("batch", &id))?;
    for job in app.store.cancel_batch(&id).await? {
        app.cancel_live(&job);
        app.changed(&job);
    }
    Ok((StatusCode::ACCEPTED, Json(view(&app, &id).await?)))
}

/// Delete a batch whose jobs have all finished, with its jobs (their plans, decisions and
/// executions). A batch with jobs queued or running is refused: cancel it first.
#[utoipa::path(
    delete, path = "/v1/batches/{id}", operation_id = "delete_batch", tag = "batches",
    params(("id" = String, Path, description = "Batch id")),
    responses((status = 200, description = "Deleted", body = DeletedView),
              (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody),
              (status = 409, description = "Jobs queued or running: cancel it first", body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn delete(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<DeletedView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    match app.store.delete_batch(&id).await? {
        BatchDeletion::Deleted {
            jobs,
            decisions,
            executions,
        } => {
            tracing::info!(batch = %id, jobs, decisions, executions, "batch deleted");
            Ok(Json(DeletedView {
                deleted: "batch",
                id,
                job_id: None,
                jobs: Some(jobs),
                decisions: Some(decisions),
                executions: Some(executions),
            }))
        }
        BatchDeletion::NotFound => Err(ApiError::not_found("batch", &id)),
        BatchDeletion::Active { jobs } => Err(ApiError::new(
            StatusCode::CONFLICT,
            "batch_active",
            format!(
                "batch `{id}` has {jobs} job(s) queued or running: cancel it (POST \
                 /v1/batches/{id}/cancel) before deleting it"
            ),
        )),
    }
}
