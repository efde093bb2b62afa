//! Planning workers: each claims a job from the queue, prepares it, runs the planner on a
//! blocking thread (the planner's own rayon pool does the FEM; the async runtime's threads
//! never do), heartbeats its lease with the latest progress, and records the outcome fenced on
//! the lease. Cancellation, a lost lease and shutdown all stop the planner cooperatively.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tracing::{error, info, warn};

use crate::planner::{PlanError, plan};

use super::app::{App, LiveJob};
use super::job_input::{JobInputError, prepare};
use super::lease_owner;
use super::progress::ProgressView;
use super::queue::{Claimed, Failure, Heartbeat, dead_holder_wait_s};

/// Runs worker `index` until shutdown.
pub async fn run(app: Arc<App>, index: usize) {
    let owner = format!("{}/{}", app.instance, index);
    let poll = Duration::from_secs_f64(app.config.poll_s);
    while !app.shutting_down.load(Ordering::Relaxed) {
        expire_dead_leases(&app).await;
        match app
            .store
            .claim(
                &owner,
                app.config.lease_s,
                i64::from(app.config.max_lease_expiries),
            )
            .await
        {
            Ok(Some(job)) => {
                app.busy_workers.fetch_add(1, Ordering::Relaxed);
                run_job(&app, &owner, job).await;
                app.busy_workers.fetch_sub(1, Ordering::Relaxed);
            }
            Ok(None) => {
                let _ = tokio::time::timeout(poll, app.wake.notified()).await;
            }
            Err(e) => {
                warn!(worker = index, "claim failed: {e}");
                tokio::time::sleep(poll).await;
            }
        }
    }
}

/// Expires the leases of jobs whose worker died on this host (`lease_owner.rs`).
async fn expire_dead_leases(app: &App) {
    let Some(me) = &app.process else {
        return;
    };
    let dead = |owner: &str| lease_owner::holder(owner, me) == lease_owner::Holder::Dead;
    let cfg = &app.config;
    let wait = |death| dead_holder_wait_s(death, cfg.backoff_base_s, cfg.backoff_max_s);
    match app.store.expire_dead_leases(dead, wait).await {
        Ok(ids) => {
            for id in ids {
                info!(job = %id, "its worker's process is gone: claimed again before its lease expires");
            }
        }
        Err(e) => warn!("checking the leases of dead workers failed: {e}"),
    }
}

/// How the planning thread ended.
enum Outcome {
    Plan(String),
    NoPlan {
        kind: &'static str,
        message: String,
        detail: String,
    },
    Invalid(String),
    Cancelled,
    Panicked(String),
}

async fn run_job(app: &Arc<App>, owner: &str, job: Claimed) {
    let id = job.id.clone();
    info!(job = %id, attempt = job.attempt, "planning");
    app.metrics.job_started();
    let cancel = Arc::new(AtomicBool::new(false));
    let progress = Arc::new(Mutex::new(ProgressView::preparing()));
    app.live.lock().expect("live jobs lock").insert(
        id.clone(),
        LiveJob {
            cancel: Arc::clone(&cancel),
            progress: Arc::clone(&progress),
        },
    );
    app.changed(&id);
    let started = Instant::now();
    let outcome = plan_job(app, owner, &job, &cancel, &progress).await;
    let final_progress = {
        let mut p = progress.lock().expect("progress lock");
        if matches!(outcome.0, Outcome::Plan(_)) {
            p.phase = "done".into();
        }
        p.to_json()
    };
    let store = &app.store;
    let cfg = &app.config;
    let recorded = match outcome {
        (Outcome::Plan(json), _) => {
            app.metrics
                .plan_finished("succeeded", started.elapsed().as_secs_f64());
            store
                .complete(&id, owner, &json, Some(&final_progress))
                .await
        }
        (
            Outcome::NoPlan {
                kind,
                message,
                detail,
            },
            _,
        ) => {
            app.metrics.plan_finished(
                if kind == "time_limit" {
                    "time_limit"
                } else {
                    "no_plan"
                },
                started.elapsed().as_secs_f64(),
            );
            let f = Failure {
                kind: kind.into(),
                message,
                detail: Some(detail),
                retryable: false,
            };
            store
                .fail(&id, owner, &f, cfg.backoff_base_s, cfg.backoff_max_s)
                .await
        }
        (Outcome::Invalid(message), _) => {
            let f = Failure {
                kind: "invalid_job".into(),
                message,
                detail: None,
                retryable: false,
            };
            store
                .fail(&id, owner, &f, cfg.backoff_base_s, cfg.backoff_max_s)
                .await
        }
        (Outcome::Panicked(message), _) => {
            error!(job = %id, "planner failed: {message}");
            let f = Failure {
                kind: "internal".into(),
                message: format!("the planner failed: {message}"),
                detail: None,
                retryable: true,
            };
            store
                .fail(&id, owner, &f, cfg.backoff_base_s, cfg.backoff_max_s)
                .await
        }
        (Outcome::Cancelled, StopReason::CancelRequested) => {
            app.metrics
                .plan_finished("cancelled", started.elapsed().as_secs_f64());
            store.mark_cancelled(&id, owner).await
        }
        (Outcome::Cancelled, StopReason::Shutdown) => store.release(&id, owner).await,
        (Outcome::Cancelled, StopReason::LeaseLost) => Ok(false),
        (Outcome::Cancelled, StopReason::None) => store.release(&id, owner).await,
    };
    match recorded {
        Ok(true) => info!(job = %id, "recorded"),
        Ok(false) => warn!(job = %id, "lease lost: the outcome of this attempt is discarded"),
        Err(e) => error!(job = %id, "could not record the outcome: {e}"),
    }
    app.live.lock().expect("live jobs lock").remove(&id);
    app.changed(&id);
}

/// Why the planner was told to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum StopReason {
    None,
    CancelRequested,
    LeaseLost,
    Shutdown,
}

async fn plan_job(
    app: &Arc<App>,
    owner: &str,
    job: &Claimed,
    cancel: &Arc<AtomicBool>,
    progress: &Arc<Mutex<ProgressView>>,
) -> (Outcome, StopReason) {
    let prepared = match prepare(app, &job.spec).await {
        Ok((_, j)) => j,
        Err(JobInputError::Store(e)) => {
            return (
                Outcome::Panicked(format!("database: {e}")),
                StopReason::None,
            );
        }
        Err(e) => return (Outcome::Invalid(e.to_string()), StopReason::None),
    };
    let mut prepared = prepared;
    if let Some(cap) = app.config.max_planning_s {
        let own = prepared.search.time_limit_s.unwrap_or(f64::INFINITY);
        prepared.search.time_limit_s = Some(own.min(cap));
    }
    if job.exhaustive {
        prepared.search.exhaustive = true;
    }
    let thread_cancel = Arc::clone(cancel);
    let thread_progress = Arc::clone(progress);
    let notify_app = Arc::clone(app);
    let id = job.id.clone();
    let mut task = tokio::task::spawn_blocking(move || {
        let last_event = Mutex::new(Instant::now() - Duration::from_secs(1));
        let on_progress = |p: &crate::planner::Progress| {
            thread_progress.lock().expect("progress lock").update(p);
            notify_app.metrics.state_solved(p.last_solve_s);
            // At most 20 events a second per job.
            let mut last = last_event.lock().expect("event lock");
            if p.done == 0 || last.elapsed() >= Duration::from_millis(50) {
                *last = Instant::now();
                notify_app.changed(&id);
            }
        };
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            plan(&prepared, &on_progress, &thread_cancel)
        }))
    });
    let beat = Duration::from_secs_f64(app.config.heartbeat_s);
    let mut reason = StopReason::None;
    let mut ticker = tokio::time::interval(beat);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let result = loop {
        tokio::select! {
            r = &mut task => break r,
            _ = ticker.tick() => {
                if app.shutting_down.load(Ordering::Relaxed) && reason == StopReason::None {
                    reason = StopReason::Shutdown;
                    cancel.store(true, Ordering::Relaxed);
                }
                let json = progress.lock().expect("progress lock").to_json();
                match app.store.heartbeat(&job.id, owner, app.config.lease_s, Some(&json)).await {
                    Ok(Heartbeat::Held { cancel_requested: true }) => {
                        if reason == StopReason::None {
                            reason = StopReason::CancelRequested;
                        }
                        cancel.store(true, Ordering::Relaxed);
                    }
                    Ok(Heartbeat::Held { .. }) => {}
                    Ok(Heartbeat::Lost) => {
                        reason = StopReason::LeaseLost;
                        cancel.store(true, Ordering::Relaxed);
                    }
                    Err(e) => warn!(job = %job.id, "heartbeat failed: {e}"),
                }
            }
        }
    };
    // A cancel through this process's REST/gRPC sets the flag directly.
    if reason == StopReason::None && cancel.load(Ordering::Relaxed) {
        reason = if app.shutting_down.load(Ordering::Relaxed) {
            StopReason::Shutdown
        } else {
            StopReason::CancelRequested
        };
    }
    let outcome = match result {
        Err(e) => Outcome::Panicked(format!("planning thread: {e}")),
        Ok(Err(panic)) => Outcome::Panicked(panic_message(&panic)),
        Ok(Ok(Ok(p))) => {
            if reason == StopReason::None {
                Outcome::Plan(serde_json::to_string(&p).expect("plan serialises"))
            } else {
                // Finished just as it was told to stop: keep the plan unless the lease is gone.
                match reason {
                    StopReason::LeaseLost => Outcome::Cancelled,
                    _ => Outcome::Plan(serde_json::to_string(&p).expect("plan serialises")),
                }
            }
        }
        Ok(Ok(Err(PlanError::Cancelled))) => Outcome::Cancelled,
        Ok(Ok(Err(e))) => Outcome::NoPlan {
            kind: e.kind(),
            message: e.message(),
            detail: serde_json::to_string(
                &serde_json::json!({"feasible": false, "no_plan": e.report()}),
            )
            .expect("no-plan serialises"),
        },
    };
    if matches!(outcome, Outcome::Plan(_)) && reason != StopReason::LeaseLost {
        return (outcome, StopReason::None);
    }
    (outcome, reason)
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic".to_string()
    }
}
