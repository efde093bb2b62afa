//! `/v1/batches`: a part family planned overnight — many jobs under one batch id, all validated
//! before any is stored, then stored in one transaction.

use std::collections::BTreeMap;
use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::authorize;
use super::jobs::{body, idempotency_key, parse_body, utf8};
use crate::service::api_error::{ApiError, ErrorBody};
use crate::service::app::App;
use crate::service::auth::{Access, Role};
use crate::service::jobs::{SubmitOptions, check_options, validate};
use crate::service::store::{JobFilter, now_ms};
use crate::service::views::JobView;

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
}

/// A batch and its jobs.
#[derive(Debug, Serialize, ToSchema)]
pub struct BatchView {
    pub id: String,
    pub name: String,
    pub created_at_ms: i64,
    /// Jobs by status (all five).
    pub counts: BTreeMap<String, i64>,
    pub total: i64,
    /// Every job has ended (succeeded, failed or cancelled).
    pub finished: bool,
    pub jobs: Vec<JobView>,
}

async fn view(app: &App, id: &str) -> Result<BatchView, ApiError> {
    let b = app
        .store
        .get_batch(id)
        .await?
        .ok_or_else(|| ApiError::not_found("batch", id))?;
    let counts: BTreeMap<String, i64> = app
        .store
        .count_by_status(Some(id))
        .await?
        .into_iter()
        .collect();
    let total = counts.values().sum();
    let rows = app
        .store
        .list_jobs(&JobFilter {
            batch_id: Some(id.to_string()),
            limit: 1000,
            ..JobFilter::default()
        })
        .await?;
    let now = now_ms();
    let finished = ["queued", "running"]
        .iter()
        .all(|s| counts.get(*s).copied().unwrap_or(0) == 0);
    Ok(BatchView {
        id: b.id,
        name: b.name,
        created_at_ms: b.created_at,
        counts,
        total,
        finished,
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
    post, path = "/v1/batches", tag = "batches",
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
    get, path = "/v1/batches/{id}", tag = "batches",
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
