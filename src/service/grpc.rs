//! gRPC (tonic) `layup.v1.Planner`: submit/get/cancel/delete jobs, fetch the plan, stream its stages,
//! watch a job's progress, and the bidirectional `Monitor` stream. Thin: auth, convert, call the
//! same operations as REST (`service::jobs`).

use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

use super::api_error::{ApiError, ECHO_MAX_CHARS, clip};
use super::app::App;
use super::auth::{Access, Role};
use super::jobs::{self, SubmitOptions};
use super::monitor;
use super::plan_doc::PlanDoc;
use super::proto::planner_server::Planner;
use super::proto::{self, JobStatus};
use super::views::JobView;

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

/// The `Planner` service.
pub struct PlannerService {
    app: Arc<App>,
}

impl PlannerService {
    pub fn new(app: Arc<App>) -> Self {
        Self { app }
    }

    fn authorize<T>(&self, req: &Request<T>, need: Access) -> Result<(), Status> {
        let h = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok());
        self.app
            .auth
            .check(h, need)
            .map_err(|e| ApiError::from(e).to_status())
    }
}

fn status_of(s: &str) -> JobStatus {
    match s {
        "queued" => JobStatus::Queued,
        "running" => JobStatus::Running,
        "succeeded" => JobStatus::Succeeded,
        "failed" => JobStatus::Failed,
        "cancelled" => JobStatus::Cancelled,
        _ => JobStatus::Unspecified,
    }
}

/// The gRPC `Job` of a job view.
pub fn job_message(v: &JobView) -> proto::Job {
    proto::Job {
        id: v.id.clone(),
        name: v.name.clone(),
        status: status_of(&v.status) as i32,
        progress: v.progress.as_ref().map(|p| proto::Progress {
            states_done: p.states_done as u32,
            states_total: p.states_total as u32,
            stages: p.stages as u32,
            per_stage: p
                .per_stage
                .iter()
                .map(|s| proto::StageProgress {
                    stage: s.stage as u32,
                    solved: s.solved as u32,
                    candidates: s.candidates as u32,
                })
                .collect(),
        }),
        attempts: v.attempts as u32,
        max_attempts: v.max_attempts as u32,
        lease_expiries: v.lease_expiries as u32,
        priority: v.priority as i32,
        error: v
            .error
            .as_ref()
            .map(|e| e.message.clone())
            .unwrap_or_default(),
        error_kind: v.error.as_ref().map(|e| e.kind.clone()).unwrap_or_default(),
        batch_id: v.batch_id.clone().unwrap_or_default(),
        created_at_ms: v.created_at_ms,
        started_at_ms: v.started_at_ms.unwrap_or(0),
        finished_at_ms: v.finished_at_ms.unwrap_or(0),
        cancel_requested: v.cancel_requested,
        keep: v.keep,
    }
}

fn st(e: ApiError) -> Status {
    e.to_status()
}

fn need_id(id: &str) -> Result<(), Status> {
    if id.is_empty() {
        Err(Status::invalid_argument("job_id: required"))
    } else {
        Ok(())
    }
}

async fn plan_doc(app: &App, id: &str) -> Result<PlanDoc, Status> {
    need_id(id)?;
    let text = jobs::plan_text(app, id).await.map_err(st)?;
    PlanDoc::parse(&text).map_err(|e| st(ApiError::internal(e)))
}

#[tonic::async_trait]
impl Planner for PlannerService {
    async fn submit_job(
        &self,
        req: Request<proto::SubmitJobRequest>,
    ) -> Result<Response<proto::Job>, Status> {
        self.authorize(&req, Access::Role(Role::Submit))?;
        let r = req.into_inner();
        let opts = SubmitOptions {
            idempotency_key: (!r.idempotency_key.is_empty()).then_some(r.idempotency_key),
            priority: r.priority as i64,
            exhaustive: false,
            keep: r.keep,
        };
        let (v, _) = jobs::submit(&self.app, &r.job_json, &opts)
            .await
            .map_err(|mut e| {
                if e.field.as_deref() == Some("(body)") {
                    e.field = Some("job_json".into());
                }
                st(e)
            })?;
        Ok(Response::new(job_message(&v)))
    }

    async fn get_job(
        &self,
        req: Request<proto::GetJobRequest>,
    ) -> Result<Response<proto::Job>, Status> {
        self.authorize(&req, Access::Read)?;
        let id = req.into_inner().job_id;
        need_id(&id)?;
        let v = jobs::get(&self.app, &id).await.map_err(st)?;
        Ok(Response::new(job_message(&v)))
    }

    async fn cancel_job(
        &self,
        req: Request<proto::CancelJobRequest>,
    ) -> Result<Response<proto::Job>, Status> {
        self.authorize(&req, Access::Role(Role::Submit))?;
        let id = req.into_inner().job_id;
        need_id(&id)?;
        let v = jobs::cancel(&self.app, &id).await.map_err(st)?;
        Ok(Response::new(job_message(&v)))
    }

    async fn delete_job(
        &self,
        req: Request<proto::DeleteJobRequest>,
    ) -> Result<Response<proto::DeleteJobResponse>, Status> {
        self.authorize(&req, Access::Role(Role::Submit))?;
        let id = req.into_inner().job_id;
        need_id(&id)?;
        let d = jobs::delete(&self.app, &id).await.map_err(st)?;
        Ok(Response::new(proto::DeleteJobResponse {
            job_id: id,
            decisions: d.decisions.max(0) as u64,
            executions: d.executions.max(0) as u64,
        }))
    }

    async fn get_plan(
        &self,
        req: Request<proto::GetPlanRequest>,
    ) -> Result<Response<proto::Plan>, Status> {
        self.authorize(&req, Access::Read)?;
        let id = req.into_inner().job_id;
        let doc = plan_doc(&self.app, &id).await?;
        Ok(Response::new(doc.to_proto(&id)))
    }

    type StreamStagesStream = BoxStream<proto::StageCommand>;

    async fn stream_stages(
        &self,
        req: Request<proto::StreamStagesRequest>,
    ) -> Result<Response<Self::StreamStagesStream>, Status> {
        self.authorize(&req, Access::Read)?;
        let r = req.into_inner();
        let doc = plan_doc(&self.app, &r.job_id).await?;
        let n = doc.stages.len();
        if r.from_stage as usize >= n {
            return Err(Status::invalid_argument(format!(
                "from_stage: the plan has stages 0..{n}, got {}",
                r.from_stage
            )));
        }
        let cmds: Vec<Result<proto::StageCommand, Status>> = doc.stages[r.from_stage as usize..]
            .iter()
            .map(|s| {
                Ok(proto::StageCommand {
                    job_id: r.job_id.clone(),
                    stages: n as u32,
                    stage: Some(s.to_proto()),
                    predicted_sheet: r.include_sheet.then(|| s.sheet(&doc.mesh)),
                })
            })
            .collect();
        Ok(Response::new(Box::pin(tokio_stream::iter(cmds))))
    }

    type WatchJobStream = BoxStream<proto::JobEvent>;

    async fn watch_job(
        &self,
        req: Request<proto::WatchJobRequest>,
    ) -> Result<Response<Self::WatchJobStream>, Status> {
        self.authorize(&req, Access::Read)?;
        let id = req.into_inner().job_id;
        need_id(&id)?;
        // Subscribe before the first read so no change falls in between.
        let mut changes = self.app.changes.subscribe();
        let first = jobs::get(&self.app, &id).await.map_err(st)?;
        let (tx, rx) = mpsc::channel(32);
        let app = Arc::clone(&self.app);
        tokio::spawn(async move {
            let mut last = job_message(&first);
            let terminal = |j: &proto::Job| {
                matches!(
                    JobStatus::try_from(j.status),
                    Ok(JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled)
                )
            };
            let done = terminal(&last);
            if tx
                .send(Ok(proto::JobEvent {
                    job: Some(last.clone()),
                    terminal: done,
                }))
                .await
                .is_err()
                || done
            {
                return;
            }
            loop {
                // A change of this job, or a periodic re-read (changes made by another process
                // sharing the database arrive this way).
                let wait = tokio::time::timeout(Duration::from_millis(500), async {
                    loop {
                        match changes.recv().await {
                            Ok(j) if j == id => return true,
                            Ok(_) => {}
                            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {
                                return true;
                            }
                            Err(tokio::sync::broadcast::error::RecvError::Closed) => {
                                return false;
                            }
                        }
                    }
                })
                .await;
                if wait == Ok(false) {
                    return;
                }
                let now = match jobs::get(&app, &id).await {
                    Ok(v) => job_message(&v),
                    Err(e) => {
                        let _ = tx.send(Err(st(e))).await;
                        return;
                    }
                };
                if now != last {
                    let done = terminal(&now);
                    last = now.clone();
                    if tx
                        .send(Ok(proto::JobEvent {
                            job: Some(now),
                            terminal: done,
                        }))
                        .await
                        .is_err()
                        || done
                    {
                        return;
                    }
                } else if tx.is_closed() {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    type MonitorStream = BoxStream<proto::Decision>;

    async fn monitor(
        &self,
        req: Request<Streaming<proto::Observation>>,
    ) -> Result<Response<Self::MonitorStream>, Status> {
        self.authorize(&req, Access::Role(Role::Cell))?;
        let mut input = req.into_inner();
        let app = Arc::clone(&self.app);
        let (tx, rx) = mpsc::channel(16);
        tokio::spawn(async move {
            // One session per stream: corrections sent on it become its stages' references
            // (kept in the database, and resumed by a later stream, when the observations name
            // an execution).
            let mut session: Option<(String, monitor::Execution)> = None;
            while let Some(msg) = input.next().await {
                let obs = match msg {
                    Ok(obs) => obs,
                    Err(status) => {
                        // A message that does not decode ends the stream with the library's
                        // status (INTERNAL "failed to decode Protobuf message", as gRPC's status
                        // codes document for a request that does not parse, and as the unary
                        // calls answer), not with OK as if the cell had closed it. A transport
                        // error has no one left to tell.
                        let _ = tx.send(Err(status)).await;
                        return;
                    }
                };
                let t0 = Instant::now();
                // One stream monitors one job and one execution: an observation naming another
                // (or none, or an invalid execution id) once the session is open is refused on
                // the stream, which keeps its session (a typo in the cell must not cost the
                // corrections already sent).
                if let Some((id, open)) = &session {
                    let refusal = if *id != obs.job_id {
                        Some(ApiError::bad_request(
                            "job_id",
                            format!(
                                "this stream monitors job `{id}`, got `{}`: open another Monitor stream for another job",
                                clip(&obs.job_id, ECHO_MAX_CHARS)
                            ),
                        ))
                    } else if open.id.as_deref().unwrap_or_default() != obs.execution_id {
                        Some(ApiError::bad_request(
                            "execution_id",
                            match open.id.as_deref() {
                                Some(e) => format!(
                                    "this stream monitors execution `{e}` of job `{id}`, got `{}`: open another Monitor stream for another execution",
                                    clip(&obs.execution_id, ECHO_MAX_CHARS)
                                ),
                                None => format!(
                                    "this stream's session belongs to no execution (its first observation named none), got `{}`: open another Monitor stream for that execution",
                                    clip(&obs.execution_id, ECHO_MAX_CHARS)
                                ),
                            },
                        ))
                    } else {
                        None
                    };
                    if let Some(e) = refusal {
                        let d = monitor::rejection(
                            &app,
                            (id, open.id.as_deref()),
                            obs.stage,
                            obs.sequence,
                            &e,
                            t0,
                        )
                        .await;
                        if tx.send(Ok(d)).await.is_err() {
                            return;
                        }
                        continue;
                    }
                }
                if obs.job_id.is_empty() {
                    let _ = tx
                        .send(Err(Status::invalid_argument("job_id: required")))
                        .await;
                    return;
                }
                let s = match session.take() {
                    Some((_, s)) => s,
                    None => {
                        let opened = match monitor::execution_id(&obs.execution_id) {
                            Ok(e) => monitor::open_execution(&app, &obs.job_id, e.as_deref()).await,
                            Err(e) => Err(e),
                        };
                        match opened {
                            Ok(s) => s,
                            Err(e) => {
                                let _ = tx.send(Err(e.to_status())).await;
                                return;
                            }
                        }
                    }
                };
                let id = obs.job_id.clone();
                let execution = s.id.clone();
                let (stage, sequence) = (obs.stage, obs.sequence);
                let (back, d) = monitor::judge(&app, s, obs, "grpc", t0).await;
                let kept = back.is_some();
                session = back.map(|s| (id.clone(), s));
                // A refused observation (bad data, a stage that does not exist) is answered on
                // the stream, which goes on with its session; anything else ends it.
                let d = match d {
                    Err(e) if kept && e.status.is_client_error() => Ok(monitor::rejection(
                        &app,
                        (&id, execution.as_deref()),
                        stage,
                        sequence,
                        &e,
                        t0,
                    )
                    .await),
                    other => other,
                };
                let fatal = d.is_err();
                if tx.send(d.map_err(|e| e.to_status())).await.is_err() || fatal {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}
