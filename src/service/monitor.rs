//! The service side of execution monitoring: a session per Monitor stream (or per REST
//! observation) over a succeeded job — the job rebuilt from its stored spec, the plan's archive —
//! proto observations converted to the core's input (validated, fields named), decisions
//! converted back and stored with the job.

use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};
use serde_json::json;

use super::api_error::ApiError;
use super::app::App;
use super::job_input::prepare;
use super::jobs;
use super::plan_doc::PlanDoc;
use super::proto;
use super::store::{DecisionStored, NewDecision};
use crate::monitor::{
    Band, Case, MonitorSession, ObservationInput, Outcome, SensorCloud, decode_xyz_f32,
};
use crate::robot::Pose;

/// Opens a monitoring session on job `id` (must have succeeded).
pub async fn open_session(app: &App, id: &str) -> Result<MonitorSession, ApiError> {
    let text = jobs::plan_text(app, id).await?;
    let spec = app
        .store
        .get_spec(id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", id))?;
    let (_, job) = prepare(app, &spec).await.map_err(ApiError::from)?;
    let doc = PlanDoc::parse(&text).map_err(ApiError::internal)?;
    let job = Arc::new(job);
    let archive = doc.archives(&job.part);
    let mut s = MonitorSession::new(job, archive);
    s.cloud.max_points = app.config.monitor_max_points;
    Ok(s)
}

/// A monitoring session and the execution of the plan it belongs to.
pub struct Execution {
    pub session: MonitorSession,
    /// The execution named (`None`: the session is its own, forgotten with it).
    pub id: Option<String>,
    /// The session's revision last stored, so that only changes are written.
    saved: u64,
    /// The execution's stored observation count the session has taken up (0: none stored).
    observations: i64,
}

/// The longest execution id (characters).
pub const EXECUTION_ID_MAX_CHARS: usize = 200;

/// An observation's `execution_id`: empty is none; else 1–200 characters, no control
/// characters.
pub fn execution_id(raw: &str) -> Result<Option<String>, ApiError> {
    if raw.is_empty() {
        return Ok(None);
    }
    if raw.chars().count() > EXECUTION_ID_MAX_CHARS || raw.chars().any(char::is_control) {
        return Err(ApiError::bad_request(
            "execution_id",
            format!("must be 1–{EXECUTION_ID_MAX_CHARS} characters without control characters"),
        ));
    }
    Ok(Some(raw.to_string()))
}

/// Opens a session on job `id` in execution `execution` (`None`: a session of its own): an
/// execution already stored is resumed with what its session had learnt.
pub async fn open_execution(
    app: &App,
    id: &str,
    execution: Option<&str>,
) -> Result<Execution, ApiError> {
    let session = open_session(app, id).await?;
    let saved = session.revision();
    let mut e = Execution {
        session,
        id: execution.map(str::to_string),
        saved,
        observations: 0,
    };
    if execution.is_some() {
        take_up_stored(app, id, &mut e).await?;
    }
    Ok(e)
}

/// Puts the execution's stored state (the plan's, when none is stored) into the session.
async fn take_up_stored(app: &App, job: &str, execution: &mut Execution) -> Result<(), ApiError> {
    let Some(e) = execution.id.clone() else {
        return Ok(());
    };
    let (state, observations) = match app.store.get_execution(job, &e).await? {
        Some(row) => {
            let state: crate::monitor::SessionState =
                serde_json::from_str(&row.state).map_err(|err| {
                    ApiError::internal(format!("execution `{e}`: stored state: {err}"))
                })?;
            (state, row.observations)
        }
        None => (Default::default(), 0),
    };
    execution.session.restore(&state).map_err(|err| {
        ApiError::new(
            axum::http::StatusCode::CONFLICT,
            "execution_mismatch",
            format!("execution `{e}` was stored for another plan of this job: {err}"),
        )
        .field("execution_id")
    })?;
    execution.saved = execution.session.revision();
    execution.observations = observations;
    Ok(())
}

/// The largest gripper force read as a load, N. A layup cell's grippers hold a sheet of a few
/// kilograms with forces of newtons to hundreds of newtons, and force/torque sensors are rated to
/// a few thousand; a larger reading is a fault or a unit error (kN, mN), and taken as a load it
/// would read as an absurd material error and halt for the wrong reason.
pub const MAX_FORCE_N: f64 = 1e5;

fn bad(field: String, detail: impl Into<String>) -> ApiError {
    ApiError::new(
        axum::http::StatusCode::UNPROCESSABLE_ENTITY,
        "invalid_observation",
        detail,
    )
    .field(field)
}

fn vec3(field: &str, v: Option<&proto::Vec3>) -> Result<Vector3<f64>, ApiError> {
    let v = v.copied().unwrap_or_default();
    let out = Vector3::new(v.x, v.y, v.z);
    if out.iter().all(|x| x.is_finite()) {
        Ok(out)
    } else {
        Err(bad(field.into(), "must be finite"))
    }
}

// The bounds of a plausible pose, the same as for the JOB (m; rad).
use crate::input::scenario::{
    MAX_ROTATION_RAD as MAX_ROTATION_VECTOR_RAD, MAX_TRANSLATION_M as MAX_CELL_COORDINATE_M,
};

/// A proto pose: `rotation` (9 numbers, row-major, a proper rotation) wins over
/// `rotation_vector`; nothing given is the identity.
pub fn pose(field: &str, p: &proto::Pose) -> Result<Pose, ApiError> {
    let t = vec3(&format!("{field}.position"), p.position.as_ref())?;
    if let Some(x) = t.iter().find(|x| x.abs() > MAX_CELL_COORDINATE_M) {
        return Err(bad(
            format!("{field}.position"),
            format!(
                "{x:.3e} m is not a coordinate in a robot cell (at most {MAX_CELL_COORDINATE_M:.0e} m \
                 from its origin: positions are in metres)"
            ),
        ));
    }
    match p.rotation.len() {
        9 => {
            let m = Matrix3::from_row_slice(&p.rotation);
            let ortho = (m.transpose() * m - Matrix3::identity()).norm();
            if !m.iter().all(|x| x.is_finite()) || ortho > 1e-6 || m.determinant() < 0.0 {
                return Err(bad(
                    format!("{field}.rotation"),
                    "must be a proper rotation matrix (orthonormal, det +1), row-major",
                ));
            }
            Ok(Pose::from_matrix(t, m))
        }
        0 => {
            let r = vec3(
                &format!("{field}.rotation_vector"),
                p.rotation_vector.as_ref(),
            )?;
            if r.norm().is_nan() || r.norm() > MAX_ROTATION_VECTOR_RAD {
                return Err(bad(
                    format!("{field}.rotation_vector"),
                    format!(
                        "an angle of {:.3e} rad is not a rotation (axis × angle, at most \
                         {MAX_ROTATION_VECTOR_RAD:.0e} rad)",
                        r.norm()
                    ),
                ));
            }
            Ok(Pose::from_vectors(t, r))
        }
        n => Err(bad(
            format!("{field}.rotation"),
            format!("give 9 numbers (row-major 3x3) or none, got {n}"),
        )),
    }
}

/// Validates a proto observation into the core's input.
pub fn observation(
    o: &proto::Observation,
    robots: usize,
    max_points: usize,
) -> Result<ObservationInput, ApiError> {
    let mut total = 0usize;
    let mut clouds = Vec::with_capacity(o.clouds.len());
    for (i, c) in o.clouds.iter().enumerate() {
        total += c.xyz_f32.len() / 12;
        if total > max_points {
            return Err(bad(
                format!("clouds[{i}].xyz_f32"),
                format!("more than {max_points} points in all"),
            ));
        }
        let points = decode_xyz_f32(i, &c.xyz_f32)
            .map_err(|e| bad(format!("clouds[{i}].xyz_f32"), e.to_string()))?;
        let sensor_to_cell = match &c.sensor_to_cell {
            Some(p) => pose(&format!("clouds[{i}].sensor_to_cell"), p)?,
            None => Pose::identity(),
        };
        clouds.push(SensorCloud {
            sensor_id: c.sensor_id.clone(),
            points,
            sensor_to_cell,
        });
    }
    let mut forces = vec![None; 0];
    let mut given: Vec<Option<usize>> = vec![None; robots];
    for (i, w) in o.wrenches.iter().enumerate() {
        let r = w.robot as usize;
        if r >= robots {
            return Err(bad(
                format!("wrenches[{i}].robot"),
                format!("robot {r} does not exist ({robots} robots)"),
            ));
        }
        if let Some(j) = given[r] {
            return Err(bad(
                format!("wrenches[{i}].robot"),
                format!("robot {r} already has a reading (wrenches[{j}]); give one per robot"),
            ));
        }
        given[r] = Some(i);
        if forces.len() < robots {
            forces.resize(robots, None);
        }
        let field = format!("wrenches[{i}].force_n");
        let f = vec3(&field, w.force_n.as_ref())?;
        if f.norm() > MAX_FORCE_N {
            return Err(bad(
                field,
                format!(
                    "{:.3e} N is not a plausible gripper force (a reading above {MAX_FORCE_N:.0e} N \
                     is a sensor fault or a unit error: forces are in newtons)",
                    f.norm()
                ),
            ));
        }
        forces[r] = Some(f);
    }
    let commanded = if o.commanded_poses.is_empty() {
        None
    } else {
        Some(
            o.commanded_poses
                .iter()
                .enumerate()
                .map(|(i, p)| pose(&format!("commanded_poses[{i}]"), p))
                .collect::<Result<Vec<_>, _>>()?,
        )
    };
    let joints = if o.joint_angles.is_empty() {
        None
    } else {
        for (r, q) in o.joint_angles.iter().enumerate() {
            if let Some(k) = q.rad.iter().position(|a| !a.is_finite()) {
                return Err(bad(
                    format!("joint_angles[{r}].rad[{k}]"),
                    "must be a finite angle in radians",
                ));
            }
        }
        Some(o.joint_angles.iter().map(|q| q.rad.clone()).collect())
    };
    Ok(ObservationInput {
        stage: o.stage as usize,
        clouds,
        forces,
        commanded,
        joints,
        measured: o
            .measured
            .iter()
            .map(|m| (m.name.clone(), m.value))
            .collect(),
    })
}

fn case_name(c: Case) -> &'static str {
    match c {
        Case::Continue => "continue",
        Case::Correct => "correct",
        Case::Halt => "halt",
    }
}

/// The proto message of a pose (rotation as matrix and as vector).
pub fn pose_message(p: &Pose) -> proto::Pose {
    let v = p.rotation_vector();
    proto::Pose {
        position: Some(proto::Vec3 {
            x: p.translation.x,
            y: p.translation.y,
            z: p.translation.z,
        }),
        rotation: p.rotation_rows().iter().flatten().copied().collect(),
        rotation_vector: Some(proto::Vec3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }),
    }
}

/// The proto observation of clouds (cell-frame extrinsics kept), gripper forces (N) and the
/// commanded poses, as a cell would send it.
pub fn observation_message(
    job_id: &str,
    stage: usize,
    sequence: u64,
    clouds: &[SensorCloud],
    forces: &[Vector3<f64>],
    commanded: &[Pose],
) -> proto::Observation {
    proto::Observation {
        job_id: job_id.to_string(),
        stage: stage as u32,
        sequence,
        clouds: clouds
            .iter()
            .map(|c| proto::PointCloud {
                sensor_id: c.sensor_id.clone(),
                xyz_f32: crate::monitor::encode_xyz_f32(&c.points),
                sensor_to_cell: Some(pose_message(&c.sensor_to_cell)),
            })
            .collect(),
        wrenches: forces
            .iter()
            .enumerate()
            .map(|(r, f)| proto::GripperWrench {
                robot: r as u32,
                force_n: Some(proto::Vec3 {
                    x: f.x,
                    y: f.y,
                    z: f.z,
                }),
                torque_nm: None,
            })
            .collect(),
        commanded_poses: commanded.iter().map(pose_message).collect(),
        measured: Vec::new(),
        joint_angles: Vec::new(),
        execution_id: String::new(),
    }
}

/// The proto decision of an outcome.
pub fn decision(o: &proto::Observation, out: &Outcome, latency_s: f64) -> proto::Decision {
    let i = &out.intervention;
    let pose_msg = pose_message;
    proto::Decision {
        job_id: o.job_id.clone(),
        stage: o.stage,
        sequence: o.sequence,
        case: match i.case {
            Case::Continue => proto::DecisionCase::Continue,
            Case::Correct => proto::DecisionCase::Correct,
            Case::Halt => proto::DecisionCase::Halt,
        } as i32,
        corrected_poses: i
            .corrected
            .iter()
            .flatten()
            .map(|g| pose_msg(&g.pose))
            .collect(),
        corrected_boundary_s_m: i.corrected.iter().flatten().map(|g| g.at.s_m).collect(),
        corrected_joints: match (&i.corrected, &i.resim) {
            (Some(_), Some(r)) => r
                .joints
                .iter()
                .map(|q| proto::JointAngles {
                    rad: q.clone().unwrap_or_default(),
                })
                .collect(),
            _ => Vec::new(),
        },
        rejected_field: String::new(),
        execution_id: o.execution_id.clone(),
        errors: i
            .errors
            .iter()
            .map(|e| proto::ConstraintError {
                name: e.name.clone(),
                observed: e.observed,
                archived: e.reference,
                expected: e.expected,
                error: e.error,
                tolerance: e.tolerance,
                within_tolerance: e.band == Band::Within,
                halt: e.halt,
                within_limit: e.within_limit,
            })
            .collect(),
        reason: i.reason.clone(),
        latency_s,
        cloud: out.cloud.as_ref().map(|s| proto::CloudSummary {
            points_in: s.input as u64,
            points_kept: s.kept as u64,
            on_mold: s.on_mold as u64,
            outliers: s.outliers as u64,
            coverage: out.coverage.unwrap_or(f64::NAN),
            deviation_mean_m: out.deviation_mean_m.unwrap_or(f64::NAN),
            deviation_p95_m: out.deviation_p95_m.unwrap_or(f64::NAN),
            on_robots: s.on_robots as u64,
        }),
    }
}

/// The JSON of a decision (stored, and the REST answer).
pub fn decision_json(d: &proto::Decision) -> serde_json::Value {
    let case = match proto::DecisionCase::try_from(d.case) {
        Ok(proto::DecisionCase::Continue) => "continue",
        Ok(proto::DecisionCase::Correct) => "correct",
        _ => "halt",
    };
    json!({
        "job_id": d.job_id,
        "execution_id": (!d.execution_id.is_empty()).then_some(&d.execution_id),
        "stage": d.stage,
        "sequence": d.sequence,
        "decision": case,
        "reason": d.reason,
        "errors": d.errors.iter().map(|e| json!({
            "name": e.name, "observed": e.observed, "reference": e.archived,
            "expected": e.expected, "error": e.error,
            "tolerance": e.tolerance, "halt": e.halt, "within_tolerance": e.within_tolerance,
            "within_limit": e.within_limit,
        })).collect::<Vec<_>>(),
        "corrected": d.corrected_poses.iter().zip(&d.corrected_boundary_s_m).enumerate()
            .map(|(k, (p, s))| json!({
                "boundary_s_m": s,
                "position": p.position.map(|v| [v.x, v.y, v.z]),
                "rotation_vector": p.rotation_vector.map(|v| [v.x, v.y, v.z]),
                "joints_rad": d.corrected_joints.get(k).map(|q| q.rad.clone()),
            })).collect::<Vec<_>>(),
        "cloud": d.cloud.map(|c| json!({
            "points_in": c.points_in, "points_kept": c.points_kept, "on_mold": c.on_mold,
            "outliers": c.outliers, "coverage": c.coverage,
            "deviation_mean_m": c.deviation_mean_m, "deviation_p95_m": c.deviation_p95_m,
            "on_robots": c.on_robots,
        })),
        "latency_s": d.latency_s,
    })
}

/// The stream's answer to a refused observation: case REJECTED with the field at fault, stored
/// in the job's history as a `rejected` row (the field in its detail) like every answer the
/// stream gives.
pub async fn rejection(
    app: &App,
    (job_id, execution_id): (&str, Option<&str>),
    stage: u32,
    sequence: u64,
    e: &ApiError,
    started: std::time::Instant,
) -> proto::Decision {
    let seconds = started.elapsed().as_secs_f64();
    let reason = e.message();
    let detail = json!({"rejected_field": e.field, "latency_s": seconds});
    let row = NewDecision {
        job_id,
        execution_id,
        stage: stage as i64,
        sequence: i64::try_from(sequence).unwrap_or(i64::MAX),
        decision: "rejected",
        reason: &reason,
        detail: &detail.to_string(),
        source: "grpc",
    };
    if let Err(err) = app.store.insert_decision(&row, None, None).await {
        tracing::warn!(job = %job_id, "refusal not stored: {err}");
    }
    crate::service::metrics::Metrics::get().monitor_decision("rejected", seconds);
    tracing::info!(job = %job_id, stage, sequence, "observation refused: {}", e.detail);
    proto::Decision {
        job_id: job_id.to_string(),
        stage,
        sequence,
        case: proto::DecisionCase::Rejected as i32,
        reason,
        rejected_field: e.field.clone().unwrap_or_default(),
        latency_s: seconds,
        execution_id: execution_id.unwrap_or_default().to_string(),
        ..Default::default()
    }
}

/// How often an observation is judged again when another process judged in its execution
/// meanwhile, before the stale judgement is answered unstored.
const STALE_RETRIES: usize = 3;

/// Judges one observation and stores the decision — with the execution's session state when
/// the session belongs to a named execution and the observation changed it. In a named
/// execution the judgement waits for any other in this process and starts from the stored
/// state when another stream, REST call or process has moved the execution on since this
/// session last took it up.
pub async fn judge(
    app: &App,
    mut execution: Execution,
    mut obs: proto::Observation,
    source: &str,
    started: std::time::Instant,
) -> (Option<Execution>, Result<proto::Decision, ApiError>) {
    // Stored as SQLite's signed 64-bit integer: a larger count would come back negative.
    if i64::try_from(obs.sequence).is_err() {
        let e = bad(
            "sequence".into(),
            format!(
                "sequence {} is over {}, the largest stored",
                obs.sequence,
                i64::MAX
            ),
        );
        return (Some(execution), Err(e));
    }
    let Some(eid) = execution.id.clone() else {
        return match judge_once(app, execution, obs, source, started, None).await {
            Judged::Done(e, d) => (e, d),
            Judged::Stale(e, _) => (Some(e), Err(ApiError::internal("unexpected stale"))),
        };
    };
    let _turn = app.executions.lock(&obs.job_id, &eid).await;
    for _ in 0..STALE_RETRIES {
        let stored = match app.store.execution_observations(&obs.job_id, &eid).await {
            Ok(n) => n,
            Err(e) => return (Some(execution), Err(e.into())),
        };
        if stored != execution.observations
            && let Err(e) = take_up_stored(app, &obs.job_id, &mut execution).await
        {
            return (Some(execution), Err(e));
        }
        let expected = Some(execution.observations);
        match judge_once(app, execution, obs, source, started, expected).await {
            Judged::Done(e, d) => return (e, d),
            Judged::Stale(e, o) => {
                tracing::info!(job = %o.job_id, execution = %eid, "execution moved on while judging: judged again");
                (execution, obs) = (e, o);
            }
        }
    }
    let e = ApiError::new(
        axum::http::StatusCode::CONFLICT,
        "execution_busy",
        format!(
            "execution `{eid}` kept moving on while this observation was judged ({STALE_RETRIES} \
             times): other streams or servers are judging in it; send it again"
        ),
    )
    .field("execution_id");
    (Some(execution), Err(e))
}

/// One judgement: the decision, or the session and observation back when the execution moved
/// on (nothing stored).
enum Judged {
    Done(Option<Execution>, Result<proto::Decision, ApiError>),
    Stale(Execution, proto::Observation),
}

/// Judges one observation on a blocking thread (the session moves there and back; `None` back
/// when that thread failed) and stores the decision, on condition that the execution's stored
/// observation count is `expected`.
async fn judge_once(
    app: &App,
    execution: Execution,
    obs: proto::Observation,
    source: &str,
    started: std::time::Instant,
    expected: Option<i64>,
) -> Judged {
    // Decoding the clouds is part of the work: it runs on the monitor pool too.
    let joined = tokio::task::spawn_blocking(move || {
        let mut e = execution;
        let r = crate::service::threads::monitor_pool().install(|| {
            observation(&obs, e.session.robots(), e.session.cloud.max_points)
                .map(|input| e.session.observe(&input))
        });
        // What the session now knows, for the execution's record, when it changed.
        let revision = e.session.revision();
        let state =
            e.id.as_ref()
                .filter(|_| matches!(r, Ok(Ok(_))) && revision != e.saved)
                .and_then(|_| serde_json::to_string(&e.session.state()).ok())
                .map(|t| (t, revision));
        (e, obs, r, state)
    })
    .await;
    let (mut execution, obs, result, state) = match joined {
        Ok((e, o, Ok(r), state)) => (e, o, r, state),
        Ok((e, _, Err(err), _)) => return Judged::Done(Some(e), Err(err)),
        Err(e) => {
            // The session is lost with the panicked thread; the caller reopens one.
            return Judged::Done(
                None,
                Err(ApiError::internal(format!("monitor thread: {e}"))),
            );
        }
    };
    let out = match result {
        Ok(o) => o,
        Err(e) => {
            let field: String = match &e {
                crate::monitor::ObservationError::NoSuchStage { .. } => "stage".into(),
                crate::monitor::ObservationError::PoseCount { .. } => "commanded_poses".into(),
                crate::monitor::ObservationError::NoSuchRobot { .. } => "wrenches".into(),
                crate::monitor::ObservationError::JointsCount { .. } => "joint_angles".into(),
                crate::monitor::ObservationError::JointsDof { robot, .. } => {
                    format!("joint_angles[{robot}]")
                }
                crate::monitor::ObservationError::UnknownConstraint(..)
                | crate::monitor::ObservationError::NotFinite(_) => "measured".into(),
                _ => "clouds".into(),
            };
            return Judged::Done(Some(execution), Err(bad(field, e.to_string())));
        }
    };
    let d = decision(&obs, &out, started.elapsed().as_secs_f64());
    let detail = decision_json(&d).to_string();
    let row = NewDecision {
        job_id: &obs.job_id,
        execution_id: execution.id.as_deref(),
        stage: obs.stage as i64,
        sequence: obs.sequence as i64,
        decision: case_name(out.intervention.case),
        reason: &out.intervention.reason,
        detail: &detail,
        source,
    };
    match app
        .store
        .insert_decision(&row, state.as_ref().map(|(t, _)| t.as_str()), expected)
        .await
    {
        Ok(DecisionStored::Stored { observations }) => {
            if let Some((_, revision)) = state {
                execution.saved = revision;
            }
            if let Some(n) = observations {
                execution.observations = n;
            }
        }
        Ok(DecisionStored::Stale { .. }) => return Judged::Stale(execution, obs),
        Err(e) => {
            // A job deleted while a stream was open on it: say so rather than answer unstored.
            if let Ok(None) = app.store.get_job(&obs.job_id).await {
                return Judged::Done(
                    Some(execution),
                    Err(ApiError::not_found("job", &obs.job_id)),
                );
            }
            tracing::warn!(job = %obs.job_id, "decision not stored: {e}");
        }
    }
    app.metrics
        .monitor_decision(case_name(out.intervention.case), d.latency_s);
    Judged::Done(Some(execution), Ok(d))
}
