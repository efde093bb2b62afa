//! The shared state of one server process: configuration, store, auth, the in-process view of
//! running jobs (cancel flags, live progress) and the job-change notifications that feed
//! `WatchJob`.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::{Arc, Mutex};

use tokio::sync::{Notify, broadcast};

use super::auth::Auth;
use super::config::Config;
use super::metrics::Metrics;
use super::progress::ProgressView;
use super::store::Store;

/// A job running in this process.
pub struct LiveJob {
    /// Set to stop the planner (cancellation, lost lease, shutdown).
    pub cancel: Arc<AtomicBool>,
    /// The latest progress, fresher than the stored one.
    pub progress: Arc<Mutex<ProgressView>>,
}

/// State shared by the listeners and workers.
pub struct App {
    pub config: Config,
    pub store: Store,
    pub auth: Auth,
    pub metrics: Metrics,
    /// Ids of jobs whose state or progress changed (for watchers; lagging receivers re-read).
    pub changes: broadcast::Sender<String>,
    /// Wakes idle workers when a job is submitted.
    pub wake: Notify,
    pub live: Mutex<HashMap<String, LiveJob>>,
    /// Set once shutdown began: workers stop claiming and give running jobs back.
    pub shutting_down: AtomicBool,
    /// Workers currently planning.
    pub busy_workers: AtomicUsize,
    /// This process's lease-owner prefix (unique per start; with the process identity that
    /// lets a later server on this host see it died, `lease_owner.rs`).
    pub instance: String,
    /// This process's identity (None where `/proc` does not tell).
    pub process: Option<super::lease_owner::ProcessId>,
    /// One judgement at a time per named execution.
    pub executions: super::execution_lock::ExecutionLocks,
}

impl App {
    pub fn new(config: Config, store: Store) -> Arc<App> {
        let (changes, _) = broadcast::channel(4096);
        let nonce = super::store::new_id();
        let process = super::lease_owner::ProcessId::current();
        Arc::new(App {
            auth: Auth::new(config.tokens.clone()),
            config,
            store,
            metrics: Metrics::get(),
            changes,
            wake: Notify::new(),
            live: Mutex::new(HashMap::new()),
            shutting_down: AtomicBool::new(false),
            busy_workers: AtomicUsize::new(0),
            instance: super::lease_owner::instance(&nonce, process.as_ref()),
            process,
            executions: Default::default(),
        })
    }

    /// Tells watchers that job `id` changed.
    pub fn changed(&self, id: &str) {
        let _ = self.changes.send(id.to_string());
    }

    /// The live progress of a job running in this process.
    pub fn live_progress(&self, id: &str) -> Option<ProgressView> {
        let live = self.live.lock().expect("live jobs lock");
        live.get(id)
            .map(|j| j.progress.lock().expect("progress lock").clone())
    }

    /// Sets the cancel flag of a job running in this process (true when it runs here).
    pub fn cancel_live(&self, id: &str) -> bool {
        let live = self.live.lock().expect("live jobs lock");
        match live.get(id) {
            Some(j) => {
                j.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                true
            }
            None => false,
        }
    }
}
