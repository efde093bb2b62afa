//! A robot-cell-side gRPC client: watch a job until it ends, then fetch its plan stage by stage.
//!
//! ```sh
//! cargo run --release --example grpc_watch -- <JOB_ID> [http://127.0.0.1:50051] [TOKEN]
//! ```

use layup::service::proto::planner_client::PlannerClient;
use layup::service::proto::{JobStatus, StreamStagesRequest, WatchJobRequest};

fn authed<T>(msg: T, token: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    if let Some(t) = token {
        r.metadata_mut().insert(
            "authorization",
            format!("Bearer {t}").parse().expect("token is ASCII"),
        );
    }
    r
}

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let job_id = args
        .next()
        .ok_or("usage: grpc_watch JOB_ID [ADDR] [TOKEN]")?;
    let addr = args
        .next()
        .unwrap_or_else(|| "http://127.0.0.1:50051".into());
    let token = args.next();
    let mut client = PlannerClient::connect(addr).await?;

    let mut events = client
        .watch_job(authed(
            WatchJobRequest {
                job_id: job_id.clone(),
            },
            token.as_deref(),
        ))
        .await?
        .into_inner();
    let mut last = None;
    while let Some(e) = events.message().await? {
        let job = e.job.unwrap_or_default();
        let status = JobStatus::try_from(job.status).unwrap_or(JobStatus::Unspecified);
        match &job.progress {
            Some(p) => println!(
                "{status:?}: {}/{} states solved ({})",
                p.states_done,
                p.states_total,
                p.per_stage
                    .iter()
                    .map(|s| format!("stage {}: {}", s.stage, s.solved))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            None => println!("{status:?}"),
        }
        last = Some((status, job.error));
        if e.terminal {
            break;
        }
    }
    match last {
        Some((JobStatus::Succeeded, _)) => {}
        Some((s, err)) => return Err(format!("job ended {s:?}: {err}").into()),
        None => return Err("no events".into()),
    }

    let mut stages = client
        .stream_stages(authed(
            StreamStagesRequest {
                job_id,
                from_stage: 0,
                include_sheet: false,
            },
            token.as_deref(),
        ))
        .await?
        .into_inner();
    while let Some(cmd) = stages.message().await? {
        let st = cmd.stage.unwrap_or_default();
        println!(
            "stage {}/{}: transition {:.2} s",
            st.stage + 1,
            cmd.stages,
            st.transition_time_s
        );
        for g in &st.grasps {
            let p = g.tcp.as_ref().and_then(|t| t.position).unwrap_or_default();
            println!(
                "  robot {} at s = {:.3} m, TCP ({:.3}, {:.3}, {:.3}) m, joints {:?}",
                g.robot, g.boundary_s_m, p.x, p.y, p.z, g.joints_rad
            );
        }
    }
    Ok(())
}
