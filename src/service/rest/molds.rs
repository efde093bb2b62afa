//! `/v1/molds`: upload a mold mesh once (STL, OBJ or PLY as the raw body), reference it from many
//! jobs as `"mold": {"id": "…"}`. The mesh is checked (format, unit, size, degenerate triangles)
//! before it is stored; `mesh.obj` gives it back as the planner reads it.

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
use super::jobs::{body, idempotency_key, next_cursor, page_within, query};
use crate::geometry::{LengthUnit, MeshFormat, read_mold};
use crate::input::MoldDoc;
use crate::service::api_error::{ApiError, ErrorBody};
use crate::service::app::App;
use crate::service::auth::{Access, Role};
use crate::service::job_input::{JobInputError, limits as mold_limits, load_mold};
use crate::service::jobs::{SubmitOptions, check_options};
use crate::service::retention::MoldDeletion;
use crate::service::store::{MoldGeometry, MoldRow, NewMold};
use crate::service::views::DeletedView;

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadQuery {
    /// `stl`, `obj` or `ply`.
    #[param(pattern = "^(stl|obj|ply)$", example = "stl")]
    pub format: String,
    /// Length unit of the file: `m` (default), `cm`, `mm`, `in`.
    #[param(pattern = "^(m|cm|mm|in)$")]
    pub unit: Option<String>,
    /// A name for people.
    pub name: Option<String>,
}

/// How much of a mold's mesh to send back (`mold.obj`, `mesh.obj`).
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct MeshQuery {
    /// At most this many triangles (1..=2000000): a larger mesh comes back thinned by vertex
    /// clustering, its first line naming the triangles it had and the cell size (m) — for
    /// looking at; the planner always reads the whole mesh. Default: the whole mesh.
    #[param(minimum = 1, maximum = 2000000)]
    pub max_triangles: Option<i64>,
}

impl MeshQuery {
    /// The budget, checked.
    pub fn budget(&self) -> Result<Option<usize>, ApiError> {
        match self.max_triangles {
            None => Ok(None),
            Some(n) if (1..=MAX_TRIANGLES_QUERY).contains(&n) => Ok(Some(n as usize)),
            Some(n) => Err(ApiError::bad_request(
                "max_triangles",
                format!("must be 1..={MAX_TRIANGLES_QUERY}, got {n}"),
            )),
        }
    }
}

/// The largest `max_triangles` asked for (the mold limit's default).
const MAX_TRIANGLES_QUERY: i64 = 2_000_000;

/// A page of uploaded molds, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct MoldList {
    pub molds: Vec<MoldRow>,
    /// Pass as `cursor` for the next page; absent on the last page.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub next_cursor: Option<String>,
}

#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct MoldListQuery {
    /// Page size, 1..=1000 (default 1000).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
    /// `next_cursor` of the previous page (empty: the first page).
    pub cursor: Option<String>,
}

/// Upload a mold mesh (raw STL, OBJ or PLY body).
///
/// With an `Idempotency-Key` already used for the same upload (bytes, format, unit, name), the
/// mold stored then comes back (200) instead of a copy.
#[utoipa::path(
    post, path = "/v1/molds", operation_id = "upload_mold", tag = "molds",
    params(UploadQuery, ("Idempotency-Key" = Option<String>, Header, min_length = 1, max_length = 200, description = "Re-uploads with the same key return the same mold (1 to 200 visible ASCII characters)")),
    request_body(content = Vec<u8>, content_type = "application/octet-stream", description = "The mesh file"),
    responses(
        (status = 201, body = MoldRow),
        (status = 200, description = "Idempotent re-upload: the mold stored before", body = MoldRow),
        (status = 409, description = "Idempotency key used for another upload", body = ErrorBody),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 413, body = ErrorBody),
        (status = 422, description = "Not a valid mesh; the detail says where", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn upload(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    q: Result<Query<UploadQuery>, QueryRejection>,
    b: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    let key = idempotency_key(&headers)?;
    check_options(&SubmitOptions {
        idempotency_key: key.clone(),
        ..SubmitOptions::default()
    })?;
    let q = query(q)?;
    let b = body(b)?;
    let format = MeshFormat::parse(&q.format).ok_or_else(|| {
        ApiError::bad_request(
            "format",
            format!("unknown format `{}` (stl, obj, ply)", q.format),
        )
    })?;
    let unit_name = q.unit.clone().unwrap_or_else(|| "m".into());
    let unit = LengthUnit::parse(&unit_name).ok_or_else(|| {
        ApiError::bad_request(
            "unit",
            format!("unknown unit `{unit_name}` (m, cm, mm, in)"),
        )
    })?;
    let name = q.name.unwrap_or_default();
    let format_name = q.format.to_ascii_lowercase();
    let loc = |row: &MoldRow| format!("/v1/molds/{}", row.id);
    // A retried upload answers from the store without reading the mesh again.
    if key.is_some() {
        let probe = NewMold {
            name: &name,
            format: &format_name,
            unit: &unit_name,
            bytes: &b,
            vertices: 0,
            triangles: 0,
            geometry: MoldGeometry::default(),
            idempotency_key: key.as_deref(),
        };
        if let Some(row) = app.store.find_mold_by_key(&probe).await? {
            return Ok((StatusCode::OK, [(header::LOCATION, loc(&row))], Json(row)).into_response());
        }
    }
    let limits = mold_limits(&app);
    let bytes = b.clone();
    let mold = tokio::task::spawn_blocking(move || read_mold(&bytes, format, unit, &limits))
        .await
        .map_err(ApiError::internal)?
        .map_err(|e| {
            ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_mesh",
                e.to_string(),
            )
            .field("(body)")
        })?;
    let (row, created) = app
        .store
        .insert_mold(&NewMold {
            name: &name,
            format: &format_name,
            unit: &unit_name,
            bytes: &b,
            vertices: mold.vertices().len(),
            triangles: mold.triangles().len(),
            geometry: MoldGeometry::of(&mold),
            idempotency_key: key.as_deref(),
        })
        .await?;
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((status, [(header::LOCATION, loc(&row))], Json(row)).into_response())
}

/// The uploaded molds, newest first, with keyset pagination (pages of at most 1000).
#[utoipa::path(
    get, path = "/v1/molds", operation_id = "list_molds", tag = "molds", params(MoldListQuery),
    responses((status = 200, body = MoldList), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn list(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    q: Result<Query<MoldListQuery>, QueryRejection>,
) -> Result<Json<MoldList>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let q = query(q)?;
    let (limit, after) = page_within(q.limit, q.cursor.as_deref(), 1000, 1000)?;
    let molds = app.store.list_molds(limit, after).await?;
    let next_cursor = next_cursor(
        molds.len(),
        limit,
        molds.last().map(|m| (m.created_at, m.id.as_str())),
    );
    Ok(Json(MoldList { molds, next_cursor }))
}

/// One uploaded mold (without its bytes).
#[utoipa::path(
    get, path = "/v1/molds/{id}", operation_id = "get_mold", tag = "molds",
    params(("id" = String, Path, description = "Mold id")),
    responses((status = 200, body = MoldRow), (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn get_mold(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<MoldRow>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    app.store
        .get_mold(&id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("mold", &id))
}

/// An uploaded mold as Wavefront OBJ (m, cell frame), as the planner reads it: after the unit
/// conversion, with coincident vertices welded and the triangles wound consistently.
#[utoipa::path(
    get, path = "/v1/molds/{id}/mesh.obj", operation_id = "get_mold_mesh_obj", tag = "molds",
    params(("id" = String, Path, description = "Mold id"), MeshQuery),
    responses(
        (status = 200, description = "OBJ text", content_type = "model/obj", body = String),
        (status = 400, body = ErrorBody),
        (status = 401, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, description = "The stored mesh no longer loads under this server's limits", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn mesh_obj(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
    q: Result<Query<MeshQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let budget = query(q)?.budget()?;
    if app.store.get_mold(&id).await?.is_none() {
        return Err(ApiError::not_found("mold", &id));
    }
    obj_response(
        &app,
        &MoldDoc::Id { id: id.clone() },
        &format!("mold `{id}`"),
        budget,
    )
    .await
}

/// The mold `mold` names, loaded as the planner reads it, as an OBJ response (thinned to
/// `max_triangles` when given); 409 `mold_unavailable` (naming `what`) when it no longer loads.
/// The OBJ text is written off the async runtime (a large mold is megabytes of it).
pub(super) async fn obj_response(
    app: &App,
    mold: &MoldDoc,
    what: &str,
    max_triangles: Option<usize>,
) -> Result<Response, ApiError> {
    let mold = load_mold(app, mold).await.map_err(|e| match e {
        JobInputError::Store(s) => ApiError::from(s),
        e => ApiError::new(
            StatusCode::CONFLICT,
            "mold_unavailable",
            format!("{what} no longer loads: {e}"),
        ),
    })?;
    let obj = tokio::task::spawn_blocking(move || mold_obj_text(&mold, max_triangles))
        .await
        .map_err(ApiError::internal)?;
    Ok(([(header::CONTENT_TYPE, "model/obj")], obj).into_response())
}

/// OBJ text of `mold`, thinned to `max_triangles` when it has more.
fn mold_obj_text(mold: &crate::geometry::Mold, max_triangles: Option<usize>) -> String {
    let (v, t) = (mold.vertices(), mold.triangles());
    match max_triangles {
        Some(n) if t.len() > n => {
            let s = crate::geometry::simplify::simplify(v, t, n);
            let what = format!(
                "mold thinned from {} to {} triangles (vertex clustering, {:.4} m cells)",
                t.len(),
                s.triangles.len(),
                s.cell_m
            );
            crate::geometry::obj::to_obj_named(&what, &s.vertices, &s.triangles)
        }
        _ => crate::geometry::obj::to_obj_named("mold", v, t),
    }
}

/// Delete an uploaded mold. Refused while a stored job names it (the planner and the monitor
/// load it from here): delete those jobs first.
#[utoipa::path(
    delete, path = "/v1/molds/{id}", operation_id = "delete_mold", tag = "molds",
    params(("id" = String, Path, description = "Mold id")),
    responses(
        (status = 200, description = "Deleted", body = DeletedView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Jobs name it", body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn delete_mold(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<DeletedView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Submit))?;
    match app.store.delete_mold(&id).await? {
        MoldDeletion::Deleted => Ok(Json(DeletedView {
            deleted: "mold",
            id,
            job_id: None,
            jobs: None,
            decisions: None,
            executions: None,
        })),
        MoldDeletion::NotFound => Err(ApiError::not_found("mold", &id)),
        MoldDeletion::InUse { jobs, count } => Err(ApiError::new(
            StatusCode::CONFLICT,
            "mold_in_use",
            format!(
                "mold `{id}` is named by {count} job(s) ({}{}): delete them first",
                jobs.join(", "),
                if count as usize > jobs.len() {
                    ", …"
                } else {
                    ""
                }
            ),
        )),
    }
}
