//! The search's worker pool: the states a batch asks for first, and on threads that would
//! otherwise wait for the batch's last state, states the search is likely to ask for next
//! ("ahead"). A state solved ahead is only a cache: the search takes it when it asks for that
//! state and would solve it cold too (no warm start), so the states, their results and the counts
//! are what they would be without it, whatever the timing; only the wall time changes. A state
//! being solved ahead when the search asks for it is waited for instead of solved twice; one the
//! search no longer expects to need is interrupted.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use super::evaluate_stage::EvaluatedState;
use crate::geometry::Point3;
use crate::shell::Workspace;

/// A state to solve: (stage, index) in the search's table, the state, and its warm start.
#[derive(Clone)]
pub(crate) struct Task {
    pub key: (usize, usize),
    pub state: EvaluatedState,
    pub warm: Option<Vec<Point3>>,
}

/// A solved state and its solve's wall time (s); `None`: cut short (cancelled, out of time or
/// interrupted), not a result.
pub(crate) type Solved = Option<(EvaluatedState, f64)>;

/// Solves a task on a worker's workspace; the flag is an ahead task's interrupt (none for a
/// batch's own).
pub(crate) type SolveTask<'a> =
    dyn Fn(&mut Workspace, &Task, Option<&Arc<AtomicBool>>) -> Solved + Sync + 'a;

#[derive(Default)]
struct Shared {
    /// The batch's tasks not started yet, with their result slots.
    primary: VecDeque<(usize, Task)>,
    /// Results of the batch's tasks by slot (`None`: not finished).
    results: Vec<Option<Solved>>,
    /// The batch's tasks not finished yet.
    outstanding: usize,
    /// Ahead tasks not started yet, most likely needed first.
    ahead: VecDeque<Task>,
    /// Ahead tasks running, with their interrupt flags.
    running: HashMap<(usize, usize), Arc<AtomicBool>>,
    /// Ahead results (cold solves).
    cached: HashMap<(usize, usize), (EvaluatedState, f64)>,
    shutdown: bool,
    /// Wall time of ahead solves that were cut short, and of those taken, s (diagnostics).
    cut_s: f64,
    used_s: f64,
}

pub(crate) struct Pool {
    shared: Mutex<Shared>,
    wake: Condvar,
}

impl Pool {
    pub fn new() -> Self {
        Self {
            shared: Mutex::new(Shared::default()),
            wake: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A worker's loop until [`Pool::shutdown`]: `solve(ws, task, ahead_flag)` solves a task
    /// (`ahead_flag`: the interrupt of an ahead task; none for a batch's own).
    pub fn work(&self, mut ws: Workspace, solve: &SolveTask<'_>) {
        let mut g = self.lock();
        loop {
            if g.shutdown {
                return;
            }
            if let Some((slot, task)) = g.primary.pop_front() {
                drop(g);
                let r = solve(&mut ws, &task, None);
                g = self.lock();
                g.results[slot] = Some(r);
                g.outstanding -= 1;
                self.wake.notify_all();
                continue;
            }
            if let Some(task) = g.ahead.pop_front() {
                let flag = Arc::new(AtomicBool::new(false));
                g.running.insert(task.key, Arc::clone(&flag));
                drop(g);
                let t0 = std::time::Instant::now();
                let r = solve(&mut ws, &task, Some(&flag));
                g = self.lock();
                if r.is_none() {
                    g.cut_s += t0.elapsed().as_secs_f64();
                }
                g.running.remove(&task.key);
                if let Some(r) = r {
                    g.cached.insert(task.key, r);
                }
                self.wake.notify_all();
                continue;
            }
            g = self.wake.wait(g).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Solves `batch` (results in its order) and queues `ahead` for threads the batch leaves
    /// idle (replacing the previous ahead queue; running ahead tasks that are in neither are
    /// interrupted). A task without a warm start is taken from the ahead results, or waited for
    /// when it is running ahead. `taken(stage, seconds)` is called for each result the batch
    /// takes from ahead (the batch's own solves report themselves).
    pub fn batch(
        &self,
        batch: Vec<Task>,
        ahead: Vec<Task>,
        taken: &dyn Fn(usize, f64),
    ) -> Vec<Solved> {
        let mut g = self.lock();
        let n = batch.len();
        let mut out: Vec<Option<Solved>> = vec![None; n];
        let mut awaited: Vec<(usize, (usize, usize))> = Vec::new();
        g.results = vec![None; n];
        g.outstanding = 0;
        for (slot, task) in batch.into_iter().enumerate() {
            if task.warm.is_none() {
                if let Some((st, s)) = g.cached.remove(&task.key) {
                    g.used_s += s;
                    taken(task.key.0, s);
                    out[slot] = Some(Some((st, s)));
                    continue;
                }
                if g.running.contains_key(&task.key) {
                    awaited.push((slot, task.key));
                    continue;
                }
            }
            g.outstanding += 1;
            g.primary.push_back((slot, task));
        }
        let wanted = |k: &(usize, usize)| awaited.iter().any(|(_, a)| a == k);
        let keep: Vec<(usize, usize)> = ahead.iter().map(|t| t.key).collect();
        g.ahead = ahead
            .into_iter()
            .filter(|t| t.warm.is_none())
            .filter(|t| !g.cached.contains_key(&t.key) && !g.running.contains_key(&t.key))
            .collect();
        for (k, flag) in &g.running {
            if !wanted(k) && !keep.contains(k) {
                flag.store(true, Ordering::SeqCst);
            }
        }
        if std::env::var_os("LAYUP_DEBUG_SEARCH").is_some() {
            eprintln!(
                "search: batch of {n}: {} solved, {} from ahead, {} being solved ahead; {} queued ahead",
                g.outstanding,
                out.iter().filter(|o| o.is_some()).count(),
                awaited.len(),
                g.ahead.len()
            );
        }
        self.wake.notify_all();
        while g.outstanding > 0 || awaited.iter().any(|(_, k)| g.running.contains_key(k)) {
            g = self.wake.wait(g).unwrap_or_else(|e| e.into_inner());
        }
        for (slot, k) in awaited {
            // Finished ahead meanwhile; cut short (the deadline, cancellation): no result.
            let r = g.cached.remove(&k);
            if let Some((_, s)) = &r {
                g.used_s += s;
                taken(k.0, *s);
            }
            out[slot] = Some(r);
        }
        let results = std::mem::take(&mut g.results);
        out.into_iter()
            .zip(results)
            .map(|(o, r)| o.or(r).flatten())
            .collect()
    }

    /// Stops the workers (interrupting running ahead tasks).
    pub fn shutdown(&self) {
        let mut g = self.lock();
        if std::env::var_os("LAYUP_DEBUG_SEARCH").is_some() {
            let unused: f64 = g.cached.values().map(|(_, s)| s).sum();
            eprintln!(
                "search: ahead solves taken {:.1} s, unused {unused:.1} s, cut short {:.1} s",
                g.used_s, g.cut_s
            );
        }
        g.shutdown = true;
        g.ahead.clear();
        for flag in g.running.values() {
            flag.store(true, Ordering::SeqCst);
        }
        self.wake.notify_all();
    }
}
