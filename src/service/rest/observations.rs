//! Offline monitoring over REST: judge a recorded stage observation (JSON with base64 clouds, or
//! a PLY/PCD cloud file) against the plan — each request on a fresh session whose references are
//! the plan's archive, or, naming an execution, on that execution's stored session (corrections
//! made in it stay its references) — and list the decisions and executions stored with a job
//! (from gRPC and REST).

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use base64::Engine;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::authorize;
use super::jobs::{body, parse_body, query};
use crate::monitor::cloud_file::{read_pcd, read_ply_cloud};
use crate::service::api_error::{ApiError, ErrorBody};
use crate::service::app::App;
use crate::service::auth::{Access, Role};
use crate::service::monitor::{decision_json, execution_id, judge, open_execution};
use crate::service::proto;
use crate::service::store::DecisionRow;
use crate::service::store::ExecutionRow;
use crate::service::views::DeletedView;

/// A pose: position (m) and rotation vector (axis × angle, rad).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PoseBody {
    #[schema(min_items = 3, max_items = 3)]
    pub position: [f64; 3],
    #[serde(default)]
    #[schema(min_items = 3, max_items = 3)]
    pub rotation: [f64; 3],
}

/// One sensor's cloud: packed little-endian float32 xyz (m, sensor frame), base64.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CloudBody {
    #[serde(default)]
    pub sensor_id: String,
    /// Packed little-endian float32 x, y, z (m, sensor frame), standard base64.
    #[schema(format = Byte)]
    pub xyz_f32_base64: String,
    /// Sensor frame → cell frame (default: identity, points already in the cell frame).
    #[serde(default)]
    pub sensor_to_cell: Option<PoseBody>,
}

/// Force on the sheet measured at a gripper (cell frame, N; torque N·m).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WrenchBody {
    #[serde(deserialize_with = "crate::input::integral::integral")]
    pub robot: u32,
    #[schema(min_items = 3, max_items = 3)]
    pub force_n: [f64; 3],
    #[serde(default)]
    #[schema(min_items = 3, max_items = 3)]
    pub torque_nm: [f64; 3],
}

/// A constraint value the cell measured itself.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MeasuredBody {
    pub name: String,
    pub value: f64,
}

/// A recorded observation of one stage.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObservationBody {
    #[serde(deserialize_with = "crate::input::integral::integral")]
    pub stage: u32,
    /// Echoed in the decision (0 … 2⁶³ − 1).
    #[serde(default, deserialize_with = "crate::input::integral::integral")]
    pub sequence: u64,
    #[serde(default)]
    pub clouds: Vec<CloudBody>,
    #[serde(default)]
    pub wrenches: Vec<WrenchBody>,
    /// Per robot, in robot order (default: the plan's grasps).
    #[serde(default)]
    pub commanded_poses: Vec<PoseBody>,
    #[serde(default)]
    pub measured: Vec<MeasuredBody>,
    /// Per robot, in robot order: its joint angles (rad) as the cell reports them; the robots
    /// are masked out of the clouds there (default: the inverse kinematics of the commanded
    /// poses).
    #[serde(default)]
    pub joint_angles: Vec<Vec<f64>>,
    /// The execution of the plan this observation belongs to (1–200 characters): judged on
    /// that execution's session, which it then updates (see the gRPC `Observation`). Absent: a
    /// fresh session against the plan alone.
    #[serde(default)]
    #[schema(max_length = 200, pattern = "^[^\\u0000-\\u001F\\u007F-\\u009F]*$")]
    pub execution_id: Option<String>,
}

fn v3(a: [f64; 3]) -> Option<proto::Vec3> {
    Some(proto::Vec3 {
        x: a[0],
        y: a[1],
        z: a[2],
    })
}

fn pose(p: &PoseBody) -> proto::Pose {
    proto::Pose {
        position: v3(p.position),
        rotation: Vec::new(),
        rotation_vector: v3(p.rotation),
    }
}

/// The decision on one observation (see the gRPC `Decision`): `decision` continue | correct |
/// halt, `reason`, `errors` per quantity, `corrected` grasps, `cloud` summary.
#[derive(Debug, Serialize, ToSchema)]
pub struct DecisionView {
    #[schema(value_type = Object)]
    #[serde(flatten)]
    pub decision: serde_json::Value,
}

async fn decide_one(
    app: &App,
    id: &str,
    obs: proto::Observation,
) -> Result<DecisionView, ApiError> {
    let execution = execution_id(&obs.execution_id)?;
    let session = open_execution(app, id, execution.as_deref()).await?;
    let (_, d) = judge(app, session, obs, "rest", std::time::Instant::now()).await;
    Ok(DecisionView {
        decision: decision_json(&d.map_err(body_field_names)?),
    })
}

/// A refusal names the field as the REST body spells it (the checks are the gRPC message's:
/// a pose's `rotation_vector` is the body's `rotation`, a cloud's `xyz_f32` its
/// `xyz_f32_base64`).
fn body_field_names(mut e: ApiError) -> ApiError {
    if let Some(f) = e.field.as_mut() {
        if let Some(head) = f.strip_suffix(".rotation_vector") {
            *f = format!("{head}.rotation");
        } else if f.starts_with("clouds[") && f.ends_with("].xyz_f32") {
            f.push_str("_base64");
        }
    }
    e
}

/// Judge a recorded observation of a stage against the plan.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/observations", operation_id = "observe", tag = "monitoring",
    params(("id" = String, Path, description = "Job id (succeeded)")),
    request_body = ObservationBody,
    responses(
        (status = 200, body = DecisionView),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 413, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn observe(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> Result<Json<DecisionView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Cell))?;
    let b = body(b)?;
    let o: ObservationBody = parse_body(&b, "invalid_observation")?;
    let mut clouds = Vec::with_capacity(o.clouds.len());
    for (i, c) in o.clouds.iter().enumerate() {
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(c.xyz_f32_base64.as_bytes())
            .map_err(|e| {
                ApiError::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "invalid_observation",
                    e.to_string(),
                )
                .field(format!("clouds[{i}].xyz_f32_base64"))
            })?;
        clouds.push(proto::PointCloud {
            sensor_id: c.sensor_id.clone(),
            xyz_f32: bytes,
            sensor_to_cell: c.sensor_to_cell.as_ref().map(pose),
        });
    }
    let obs = proto::Observation {
        job_id: id.clone(),
        stage: o.stage,
        sequence: o.sequence,
        clouds,
        wrenches: o
            .wrenches
            .iter()
            .map(|w| proto::GripperWrench {
                robot: w.robot,
                force_n: v3(w.force_n),
                torque_nm: v3(w.torque_nm),
            })
            .collect(),
        commanded_poses: o.commanded_poses.iter().map(pose).collect(),
        joint_angles: o
            .joint_angles
            .iter()
            .map(|q| proto::JointAngles { rad: q.clone() })
            .collect(),
        measured: o
            .measured
            .iter()
            .map(|m| proto::MeasuredConstraint {
                name: m.name.clone(),
                value: m.value,
            })
            .collect(),
        execution_id: o.execution_id.clone().unwrap_or_default(),
    };
    Ok(Json(decide_one(&app, &id, obs).await?))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct CloudQuery {
    /// `ply` or `pcd`.
    #[param(pattern = "^(ply|pcd)$")]
    pub format: String,
    pub sensor_id: Option<String>,
    /// The execution of the plan the cloud belongs to (see `ObservationBody.execution_id`).
    #[param(max_length = 200, pattern = "^[^\\u0000-\\u001F\\u007F-\\u009F]*$")]
    pub execution_id: Option<String>,
}

/// Judge a stage from one point-cloud file (PLY or PCD, points in the cell frame, m).
#[utoipa::path(
    post, path = "/v1/jobs/{id}/stages/{stage}/cloud", operation_id = "observe_cloud_file", tag = "monitoring",
    params(("id" = String, Path, description = "Job id (succeeded)"),
           ("stage" = u32, Path, description = "0-based stage"), CloudQuery),
    request_body(content = Vec<u8>, content_type = "application/octet-stream", description = "PLY or PCD file"),
    responses(
        (status = 200, body = DecisionView),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 413, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("bearer" = []))
)]
pub async fn cloud_file(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path((id, stage)): Path<(String, String)>,
    q: Result<Query<CloudQuery>, QueryRejection>,
    b: Result<Bytes, BytesRejection>,
) -> Result<Json<DecisionView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Cell))?;
    let q = query(q)?;
    let b = body(b)?;
    let stage: u32 = stage
        .parse()
        .map_err(|_| ApiError::bad_request("stage", format!("`{stage}` is not a stage number")))?;
    let max = app.config.monitor_max_points;
    let bytes = b.to_vec();
    let points = match q.format.to_ascii_lowercase().as_str() {
        "ply" => tokio::task::spawn_blocking(move || read_ply_cloud(&bytes, max)).await,
        "pcd" => tokio::task::spawn_blocking(move || read_pcd(&bytes, max)).await,
        f => {
            return Err(ApiError::bad_request(
                "format",
                format!("unknown cloud format `{f}` (ply, pcd)"),
            ));
        }
    }
    .map_err(ApiError::internal)?
    .map_err(|e| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_cloud",
            e.to_string(),
        )
        .field("(body)")
    })?;
    let packed: Vec<[f32; 3]> = points
        .iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    let obs = proto::Observation {
        job_id: id.clone(),
        stage,
        sequence: 0,
        clouds: vec![proto::PointCloud {
            sensor_id: q.sensor_id.unwrap_or_default(),
            xyz_f32: crate::monitor::encode_xyz_f32(&packed),
            sensor_to_cell: None,
        }],
        execution_id: q.execution_id.unwrap_or_default(),
        ..Default::default()
    };
    Ok(Json(decide_one(&app, &id, obs).await?))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct DecisionQuery {
    /// At most this many, oldest first (1..=10000, default 1000).
    #[param(minimum = 1, maximum = 10000)]
    pub limit: Option<i64>,
    /// Only the decisions made in this execution.
    pub execution_id: Option<String>,
}

/// The decisions stored with a job.
#[derive(Debug, Serialize, ToSchema)]
pub struct DecisionList {
    pub decisions: Vec<DecisionRow>,
}

/// Every monitoring decision of a job (gRPC Monitor and REST), oldest first.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/decisions", operation_id = "list_decisions", tag = "monitoring",
    params(("id" = String, Path, description = "Job id"), DecisionQuery),
    responses((status = 200, body = DecisionList), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn decisions(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
    q: Result<Query<DecisionQuery>, QueryRejection>,
) -> Result<Json<DecisionList>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let q = query(q)?;
    let limit = q.limit.unwrap_or(1000);
    if !(1..=10_000).contains(&limit) {
        return Err(ApiError::bad_request(
            "limit",
            format!("must be 1..=10000, got {limit}"),
        ));
    }
    job_exists(&app, &id).await?;
    Ok(Json(DecisionList {
        decisions: app
            .store
            .list_decisions(&id, q.execution_id.as_deref(), limit)
            .await?,
    }))
}

/// 404 unless job `id` exists.
async fn job_exists(app: &App, id: &str) -> Result<(), ApiError> {
    app.store
        .get_job(id)
        .await?
        .map(|_| ())
        .ok_or_else(|| ApiError::not_found("job", id))
}

/// One execution of a job's plan and what its monitoring session has learnt.
#[derive(Debug, Serialize, ToSchema)]
pub struct ExecutionView {
    pub execution_id: String,
    /// Observations judged in it.
    pub observations: i64,
    /// Unix time, ms.
    pub created_at: i64,
    pub updated_at: i64,
    /// The stages whose references a correction replaced.
    pub corrected_stages: Vec<usize>,
    /// The believed material error of each stage where one is believed.
    pub believed_material: Vec<BelievedMaterial>,
    /// The whole session state (grasps executed, corrected references with their expected
    /// sheet, believed material): with `?state=true` only.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub state: Option<serde_json::Value>,
}

/// The material believed at a stage.
#[derive(Debug, Serialize, ToSchema)]
pub struct BelievedMaterial {
    pub stage: usize,
    /// Relative error against the job's material (+: softer and heavier).
    pub material_error: f64,
}

fn execution_view(row: ExecutionRow, with_state: bool) -> Result<ExecutionView, ApiError> {
    let state: crate::monitor::SessionState = serde_json::from_str(&row.state)
        .map_err(|e| ApiError::internal(format!("execution `{}`: {e}", row.execution_id)))?;
    Ok(ExecutionView {
        corrected_stages: state
            .stages
            .iter()
            .filter(|s| s.corrected.is_some())
            .map(|s| s.stage)
            .collect(),
        believed_material: state
            .stages
            .iter()
            .filter_map(|s| {
                s.belief.as_ref().map(|b| BelievedMaterial {
                    stage: s.stage,
                    material_error: b.offset,
                })
            })
            .collect(),
        state: if with_state {
            Some(serde_json::to_value(&state).map_err(ApiError::internal)?)
        } else {
            None
        },
        execution_id: row.execution_id,
        observations: row.observations,
        created_at: row.created_at,
        updated_at: row.updated_at,
    })
}

/// A job's executions.
#[derive(Debug, Serialize, ToSchema)]
pub struct ExecutionList {
    pub executions: Vec<ExecutionView>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ExecutionQuery {
    /// Include the whole session state (default false).
    pub state: Option<bool>,
}

/// The executions of a job's plan that observations named, oldest first (at most 1000).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/executions", operation_id = "list_executions", tag = "monitoring",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = ExecutionList), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn executions(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<ExecutionList>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    job_exists(&app, &id).await?;
    let rows = app.store.list_executions(&id, 1000).await?;
    Ok(Json(ExecutionList {
        executions: rows
            .into_iter()
            .map(|r| execution_view(r, false))
            .collect::<Result<_, _>>()?,
    }))
}

/// One execution of a job's plan: what its monitoring session has learnt.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/executions/{execution_id}", operation_id = "get_execution", tag = "monitoring",
    params(("id" = String, Path, description = "Job id"),
           ("execution_id" = String, Path, description = "Execution id"), ExecutionQuery),
    responses((status = 200, body = ExecutionView), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn execution(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path((id, execution_id)): Path<(String, String)>,
    q: Result<Query<ExecutionQuery>, QueryRejection>,
) -> Result<Json<ExecutionView>, ApiError> {
    authorize(&app, &headers, Access::Read)?;
    let q = query(q)?;
    job_exists(&app, &id).await?;
    let row = app
        .store
        .get_execution(&id, &execution_id)
        .await?
        .ok_or_else(|| ApiError::not_found("execution", &execution_id))?;
    Ok(Json(execution_view(row, q.state.unwrap_or(false))?))
}

/// Delete an execution of a job's plan: its stored session and the decisions made in it. An
/// observation naming it afterwards starts from the plan again (a stream still open on it
/// takes that up with its next observation).
#[utoipa::path(
    delete, path = "/v1/jobs/{id}/executions/{execution_id}", operation_id = "delete_execution", tag = "monitoring",
    params(("id" = String, Path, description = "Job id"),
           ("execution_id" = String, Path, description = "Execution id")),
    responses((status = 200, description = "Deleted", body = DeletedView),
              (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody)),
    security(("bearer" = []))
)]
pub async fn delete_execution(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Path((id, execution_id)): Path<(String, String)>,
) -> Result<Json<DeletedView>, ApiError> {
    authorize(&app, &headers, Access::Role(Role::Cell))?;
    job_exists(&app, &id).await?;
    // Not while one of its observations is being judged here.
    let _turn = app.executions.lock(&id, &execution_id).await;
    let decisions = app
        .store
        .delete_execution(&id, &execution_id)
        .await?
        .ok_or_else(|| ApiError::not_found("execution", &execution_id))?;
    tracing::info!(job = %id, execution = %execution_id, decisions, "execution deleted");
    Ok(Json(DeletedView {
        deleted: "execution",
        id: execution_id,
        job_id: Some(id),
        jobs: None,
        decisions: Some(decisions),
        executions: None,
    }))
}
