//! `/v1/jobs`: submit, list, get, cancel, plan, stage data, the stage's sheet and the job's mold
//! as OBJ.

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::authorize;
use crate::service::api_error::{ApiError, ErrorBody};
use crate::service::app::App;
use crate::service::auth::{Access, Role};
use crate::service::job_input::parse_doc;
use crate::service::jobs::{self, SubmitOptions};
use crate::service::plan_doc::PlanDoc;
use crate::service::store::{JobFilter, STATUSES, now_ms};
use crate::service::views::{DeletedView, JobView};

/// Maps a body-extraction failure (too large, unreadable) to an API error.
pub(super) fn body(b: Result<Bytes, BytesRejection>) -> Result<Bytes, ApiError> {
    b.map_err(|e| {
        let status = e.status();
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(status, "body_too_large", e.body_text()).field("(body)")
        } else {
            ApiError::new(StatusCode::BAD_REQUEST, "invalid_body", e.body_text()).field("(body)")
        }
    })
}

pub(super) fn query<T>(q: Result<Query<T>, QueryRejection>) -> Result<T, ApiError> {
    q.map(|Query(t)| t).map_err(|e| {
        ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()).field("(query)")
    })
}

/// Parses a JSON body: not JSON → 400, the wrong shape → 422, both naming the field.
pub(super) fn parse_body<T: serde::de::DeserializeOwned>(
    b: &Bytes,
    error: &'static str,
) -> Result<T, ApiError> {
    crate::input::error::parse_json(utf8(b)?).map_err(|e| {
        let status = if e.field == "(document)" {
            StatusCode::BAD_REQUEST
        } else {
            StatusCode::UNPROCESSABLE_ENTITY
        };
        ApiError::new(status, error, e.reason).field(e.field)
    })
}

pub(super) fn utf8(b: &Bytes) -> Result<&str, ApiError> {
    std::str::from_utf8(b).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_json",
            format!("the body is not UTF-8: {e}"),
        )
        .field("(body)")
    })
}

#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SubmitQuery {
    /// Higher runs first (−1000..=1000, default 0).
    #[param(minimum = -1000, maximum = 1000)]
    pub priority: Option<i64>,
    /// Drop the bounding heuristic (every edge, every grasp combination): slow, for checking.
    pub exhaustive: Option<bool>,
    /// Keep the job out of automatic retention (`retain_finished_s`): a plan production uses
    /// for longer than the retention period without monitoring it.
    pub keep: Option<bool>,
}

pub(super) fn idempotency_key(h: &HeaderMap) -> Result<Option<String>, ApiError> {
    match h.get("idempotency-key") {
        None => Ok(None),
        Some(v) => v
            .to_str()
            .map(|s| Some(s.to_string()))
            .map_err(|_| ApiError::bad_request("Idempotency-Key", "must be visible ASCII")),
    }
}

/// Submit a job (the JOB document of `layup plan`).
///
/// The job is validated (mesh, draping, zones) and stored durably before the answer. With an
/// `Idempotency-Key` already used for the same body, the existing job comes back (200).
#[utoipa::path(
    post, path = "/v1/jobs", operation_id = "submit_job", tag = "jobs",
    params(SubmitQuery, ("Idempotency-Key" = Option<String>, Header, min_length = 1, max_length = 200, description = "Re-submits with the same key return the same job (1 to 200 visible ASCII characters)")),
    request_body(content = Object, content_type = "application/json", description = "A JOB document (schemas/job.schema.json; components.schemas.Job)"),
    responses(
        (status = 202, description = "Queued", body = JobView),
        (status = 200, description = "Idempotent re-submit: the job submitted before", body = JobView),
        (status = 400, description = "Not JSON, bad query or header", body = ErrorBody),
        (status = 401, description = "Missing or unknown token", body = ErrorBody),
        (status = 403, description = "Token lacks the submit role", body = ErrorBody),
        (status = 409, description = "Idempotency key used for another body, priority or exhaustive", body = ErrorBody),
        (status = 413, description = "Body over the size limit", body = ErrorBody),
        (status = 422, description = "Not a valid job; `field` names what is wrong", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn submit(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    q: Result<Query<SubmitQuery>, QueryRejection>,
    b: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    let q = query(q)?;
    let b = body(b)?;
    let opts = SubmitOptions {
        idempotency_key: idempotency_key(&headers)?,
        priority: q.priority.unwrap_or(0),
        exhaustive: q.exhaustive.unwrap_or(false),
        keep: q.keep.unwrap_or(false),
    };
    let (view, created) = jobs::submit(&app, utf8(&b)?, &opts).await?;
    let status = if created {
        StatusCode::ACCEPTED
    } else {
        StatusCode::OK
    };
    let loc = format!("/v1/jobs/{}", view.id);
    Ok((status, [(header::LOCATION, loc)], Json(view)).into_response())
}

#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only jobs in this status.
    #[param(pattern = "^(queued|running|succeeded|failed|cancelled)$")]
    pub status: Option<String>,
    /// Only jobs of this batch.
    pub batch_id: Option<String>,
    /// Only jobs whose name contains this (case-insensitive).
    pub name: Option<String>,
    /// Page size, 1..=500 (default 50).
    #[param(minimum = 1, maximum = 500)]
    pub limit: Option<i64>,
    /// `next_cursor` of the previous page (empty: the first page).
    pub cursor: Option<String>,
}

/// A page of jobs, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobPage {
    pub jobs: Vec<JobView>,
    /// Pass as `cursor` for the next page; absent on the last page.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub next_cursor: Option<String>,
}

/// A listing's page size (1..=500, default 50) and keyset position: the cursor
/// `{created_at}_{id}` a page's `next_cursor` gives (empty or none: the first page).
pub(super) fn page(
    limit: Option<i64>,
    cursor: Option<&str>,
) -> Result<(i64, Option<(i64, String)>), ApiError> {
    page_within(limit, cursor, 50, 500)
}

/// [`page`] with its own default and largest page size.
pub(super) fn page_within(
    limit: Option<i64>,
    cursor: Option<&str>,
    default: i64,
    max: i64,
) -> Result<(i64, Option<(i64, String)>), ApiError> {
    let limit = limit.unwrap_or(default);
    if !(1..=max).contains(&limit) {
        return Err(ApiError::bad_request(
            "limit",
            format!("must be 1..={max}, got {limit}"),
        ));
    }
    let after = match cursor.filter(|c| !c.is_empty()) {
        None => None,
        Some(c) => Some(
            c.split_once('_')
                .and_then(|(t, id)| t.parse::<i64>().ok().map(|t| (t, id.to_string())))
                .ok_or_else(|| ApiError::bad_request("cursor", "not a cursor from this API"))?,
        ),
    };
    Ok((limit, after))
}

/// The `next_cursor` of a page of `limit` rows whose last row is at (`created_at`, `id`).
pub(super) fn next_cursor(rows: usize, limit: i64, last: Option<(i64, &str)>) -> Option<String> {
    (rows as i64 == limit)
        .then(|| last.map(|(t, id)| format!("{t}_{id}")))
        .flatten()
}

/// List jobs, newest first, with filters and keyset pagination.
#[utoipa::path(
    get, path = "/v1/jobs", operation_id = "list_jobs", tag = "jobs", params(ListQuery),
    responses(
        (status = 200, body = JobPage),
        (status = 400, body = ErrorBody),
        (status = 401, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn list(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> Result<Json<JobPage>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let q = query(q)?;
    if let Some(s) = &q.status
        && !STATUSES.contains(&s.as_str())
    {
        return Err(ApiError::bad_request(
            "status",
            format!("unknown status `{s}` ({})", STATUSES.join(", ")),
        ));
    }
    let (limit, after) = page(q.limit, q.cursor.as_deref())?;
    let rows = app
        .store
        .list_jobs(&JobFilter {
            status: q.status,
            batch_id: q.batch_id,
            name_contains: q.name,
            limit,
            after,
        })
        .await?;
    let now = now_ms();
    let next_cursor = next_cursor(
        rows.len(),
        limit,
        rows.last().map(|r| (r.created_at, r.id.as_str())),
    );
    let jobs = rows
        .iter()
        .map(|r| {
            let live = (r.status == "running")
                .then(|| app.live_progress(&r.id))
                .flatten();
            JobView::from_row(r, live, now)
        })
        .collect();
    Ok(Json(JobPage { jobs, next_cursor }))
}

/// A job: status, progress per stage, timings, attempts, error.
#[utoipa::path(
    get, path = "/v1/jobs/{id}", operation_id = "get_job", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = JobView), (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn get_job(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    Ok(Json(jobs::get(&app, &id).await?))
}

/// Cancel a job: a queued job at once, a running one at its planner's next checkpoint (well
/// under a second).
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", operation_id = "cancel_job", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 202, description = "Cancelled or cancellation requested", body = JobView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Already succeeded or failed", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn cancel(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<(StatusCode, Json<JobView>), ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    Ok((StatusCode::ACCEPTED, Json(jobs::cancel(&app, &id).await?)))
}

/// Keep a job out of automatic retention (`retain_finished_s`): it stays however long nobody
/// uses it, until `DELETE /v1/jobs/{id}/keep` or an explicit delete.
#[utoipa::path(
    put, path = "/v1/jobs/{id}/keep", operation_id = "keep_job", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "Kept (`keep` true)", body = JobView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn keep(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    Ok(Json(jobs::set_keep(&app, &id, true).await?))
}

/// Give a kept job back to automatic retention (`keep` false).
#[utoipa::path(
    delete, path = "/v1/jobs/{id}/keep", operation_id = "unkeep_job", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "No longer kept (`keep` false)", body = JobView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn unkeep(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    Ok(Json(jobs::set_keep(&app, &id, false).await?))
}

/// Delete a finished job (succeeded, failed or cancelled) with its plan, monitoring decisions
/// and executions. A queued or running job is refused: cancel it first.
#[utoipa::path(
    delete, path = "/v1/jobs/{id}", operation_id = "delete_job", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "Deleted", body = DeletedView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Queued or running: cancel it first", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn delete_job(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<DeletedView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    let d = jobs::delete(&app, &id).await?;
    Ok(Json(DeletedView {
        deleted: "job",
        id,
        job_id: None,
        jobs: None,
        decisions: Some(d.decisions),
        executions: Some(d.executions),
    }))
}

/// The plan (PLAN.json, as `layup plan --out` writes it).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/plan", operation_id = "get_plan", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "PLAN.json", body = Object),
        (status = 401, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, description = "The job has not succeeded (yet)", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn plan(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let text = jobs::plan_text(&app, &id).await?;
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}

fn stage_doc(text: &str, stage: &str) -> Result<(PlanDoc, usize), ApiError> {
    let doc = PlanDoc::parse(text).map_err(ApiError::internal)?;
    let i: usize = stage
        .parse()
        .map_err(|_| ApiError::bad_request("stage", format!("`{stage}` is not a stage number")))?;
    if i >= doc.stages.len() {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("the plan has stages 0..{}, got {i}", doc.stages.len()),
        )
        .field("stage"));
    }
    Ok((doc, i))
}

/// One stage's archived data: grasps, constraint values, the predicted sheet (vertex positions,
/// m) with the mesh triangles and rest positions.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/stages/{stage}", operation_id = "get_stage", tag = "jobs",
    params(("id" = String, Path, description = "Job id"), ("stage" = usize, Path, description = "0-based stage")),
    responses(
        (status = 200, body = Object),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn stage(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path((id, stage)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let text = jobs::plan_text(&app, &id).await?;
    let (doc, i) = stage_doc(&text, &stage)?;
    let mut v: serde_json::Value = serde_json::from_str(&text).map_err(ApiError::internal)?;
    let st = v["stages"][i].take();
    let body = serde_json::json!({
        "job_id": id,
        "stages": doc.stages.len(),
        "stage": st,
        "mesh": v["mesh"].take(),
    });
    Ok(Json(body).into_response())
}

/// A stage's predicted sheet as Wavefront OBJ (m).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/stages/{stage}/sheet.obj", operation_id = "get_stage_sheet_obj", tag = "jobs",
    params(("id" = String, Path, description = "Job id"), ("stage" = usize, Path, description = "0-based stage")),
    responses(
        (status = 200, description = "OBJ text", content_type = "model/obj", body = String),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn stage_obj(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path((id, stage)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let text = jobs::plan_text(&app, &id).await?;
    let (doc, i) = stage_doc(&text, &stage)?;
    let obj = doc.stages[i].obj(&doc.mesh);
    Ok(([(header::CONTENT_TYPE, "model/obj")], obj).into_response())
}

/// The job's mold as Wavefront OBJ (m, cell frame): the mesh the planner and the monitor check
/// the sheet against — after the unit conversion, with coincident vertices welded and the
/// triangles wound consistently (facing out or up). Any status: the mold is known at submission.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/mold.obj", operation_id = "get_job_mold_obj", tag = "jobs",
    params(("id" = String, Path, description = "Job id"), super::molds::MeshQuery),
    responses(
        (status = 200, description = "OBJ text", content_type = "model/obj", body = String),
        (status = 400, body = ErrorBody),
        (status = 401, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, description = "The mold no longer loads (e.g. its file left the mold directory)", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn mold_obj(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
    q: Result<Query<super::molds::MeshQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let budget = query(q)?.budget()?;
    let spec = app
        .store
        .get_spec(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", &id))?;
    let what = format!("the mold of job `{id}`");
    // The stored spec was valid at submission.
    let doc = parse_doc(&spec).map_err(|e| ApiError::internal(format!("{what}: {e}")))?;
    super::molds::obj_response(&app, &doc.mold, &what, budget).await
}
