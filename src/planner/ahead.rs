//! The search's worker pool: the states a batch asks for first, and on threads that would
//! otherwise wait for the batch's last state, states the search is likely to ask for next
//! ("ahead"). A state solved ahead is only a cache: the search takes it when it asks for that
//! state and would solve it cold too (no warm start), so the states, their results and the counts
//! are what they would be without it, whatever the timing; only the wall time changes. A state
//! being solved ahead when the search asks for it is waited for instead of solved twice; one the
//! search no longer expects to need is interrupted.

use std::collections::{HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use crate::geometry::Point3;

/// A state to solve: (stage, index) in the search's table, the state, and its warm start.
#[derive(Clone)]
pub(crate) struct Task<S> {
    pub key: (usize, usize),
    pub state: S,
    pub warm: Option<Vec<Point3>>,
}

/// A solved state and its solve's wall time (s); `None`: cut short (cancelled, out of time or
/// interrupted), not a result.
pub(crate) type Solved<S> = Option<(S, f64)>;

/// Solves a task on a worker's workspace; the flag is an ahead task's interrupt (none for a
/// batch's own).
pub(crate) type SolveTask<'a, S, W> =
    dyn Fn(&mut W, &Task<S>, Option<&Arc<AtomicBool>>) -> Solved<S> + Sync + 'a;

struct Shared<S> {
    /// The batch's tasks not started yet, with their result slots.
    primary: VecDeque<(usize, Task<S>)>,
    /// Results of the batch's tasks by slot (`None`: not finished).
    results: Vec<Option<Solved<S>>>,
    /// The batch's tasks not finished yet.
    outstanding: usize,
    /// Ahead tasks not started yet, most likely needed first.
    ahead: VecDeque<Task<S>>,
    /// Ahead tasks running, with their interrupt flags.
    running: HashMap<(usize, usize), Arc<AtomicBool>>,
    /// Ahead results (cold solves).
    cached: HashMap<(usize, usize), (S, f64)>,
    shutdown: bool,
    /// Wall time of ahead solves that were cut short, and of those taken, s (diagnostics).
    cut_s: f64,
    used_s: f64,
    /// A worker's panic, resumed on the searching thread (as a rayon job's would be).
    panic: Option<Box<dyn std::any::Any + Send>>,
}

impl<S> Shared<S> {
    /// A worker's result, or no result with the panic kept for the searching thread.
    fn unless_panicked(&mut self, r: std::thread::Result<Solved<S>>) -> Solved<S> {
        r.unwrap_or_else(|p| {
            self.panic.get_or_insert(p);
            None
        })
    }
}

pub(crate) struct Pool<S> {
    shared: Mutex<Shared<S>>,
    wake: Condvar,
}

impl<S: Clone> Pool<S> {
    pub fn new() -> Self {
        Self {
            shared: Mutex::new(Shared {
                primary: VecDeque::new(),
                results: Vec::new(),
                outstanding: 0,
                ahead: VecDeque::new(),
                running: HashMap::new(),
                cached: HashMap::new(),
                shutdown: false,
                cut_s: 0.0,
                used_s: 0.0,
                panic: None,
            }),
            wake: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Shared<S>> {
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A worker's loop until [`Pool::shutdown`]: `solve(ws, task, ahead_flag)` solves a task
    /// (`ahead_flag`: the interrupt of an ahead task; none for a batch's own).
    pub fn work<W>(&self, mut ws: W, solve: &SolveTask<'_, S, W>) {
        let mut g = self.lock();
        loop {
            if g.shutdown {
                return;
            }
            if let Some((slot, task)) = g.primary.pop_front() {
                drop(g);
                let r = catch_unwind(AssertUnwindSafe(|| solve(&mut ws, &task, None)));
                g = self.lock();
                let r = g.unless_panicked(r);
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
                let r = catch_unwind(AssertUnwindSafe(|| solve(&mut ws, &task, Some(&flag))));
                g = self.lock();
                let r = g.unless_panicked(r);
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
    /// when it is running ahead. `taken(stage, seconds)` is called (without the pool's lock held)
    /// for each result the batch takes from ahead (the batch's own solves report themselves).
    pub fn batch(
        &self,
        batch: Vec<Task<S>>,
        ahead: Vec<Task<S>>,
        taken: &dyn Fn(usize, f64),
    ) -> Vec<Solved<S>> {
        let mut g = self.lock();
        let n = batch.len();
        let mut out: Vec<Option<Solved<S>>> = vec![None; n];
        let mut awaited: Vec<(usize, (usize, usize))> = Vec::new();
        // (stage, seconds) of the results taken from ahead: reported once the lock is released.
        let mut notes: Vec<(usize, f64)> = Vec::new();
        g.results = vec![None; n];
        g.outstanding = 0;
        for (slot, task) in batch.into_iter().enumerate() {
            if task.warm.is_none() {
                if let Some((st, s)) = g.cached.remove(&task.key) {
                    g.used_s += s;
                    notes.push((task.key.0, s));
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
        if let Some(p) = g.panic.take() {
            drop(g);
            self.shutdown();
            resume_unwind(p);
        }
        for (slot, k) in awaited {
            // Finished ahead meanwhile; cut short (the deadline, cancellation): no result.
            let r = g.cached.remove(&k);
            if let Some((_, s)) = &r {
                g.used_s += s;
                notes.push((k.0, *s));
            }
            out[slot] = Some(r);
        }
        let results = std::mem::take(&mut g.results);
        drop(g);
        for (stage, seconds) in notes {
            taken(stage, seconds);
        }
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

/// Stops the pool's workers when dropped (however the search using them ends).
pub(crate) struct ShutdownOnDrop<'a, S: Clone>(pub &'a Pool<S>);

impl<S: Clone> Drop for ShutdownOnDrop<'_, S> {
    fn drop(&mut self) {
        self.0.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;
    use std::time::{Duration, Instant};

    fn task(key: (usize, usize), warm: bool) -> Task<usize> {
        Task {
            key,
            state: 0,
            warm: warm.then(|| vec![Point3::zeros()]),
        }
    }

    /// Waits (at most 10 s) until `done` says so.
    fn until(done: impl Fn() -> bool) {
        let t0 = Instant::now();
        while !done() && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn a_state_solved_ahead_is_taken_cold_and_never_for_a_warm_request() {
        let pool: Pool<usize> = Pool::new();
        let solves: Vec<AtomicUsize> = (0..4).map(|_| AtomicUsize::new(0)).collect();
        let finished: Vec<AtomicBool> = (0..4).map(|_| AtomicBool::new(false)).collect();
        // Task k's result is 10·k + its number of solves so far; task 0 holds its worker until
        // task 1 has started ahead, task 2 until task 3 has finished ahead.
        let solve = |_: &mut (), t: &Task<usize>, _: Option<&Arc<AtomicBool>>| {
            let k = t.key.1;
            let n = solves[k].fetch_add(1, Ordering::SeqCst) + 1;
            match k {
                0 => until(|| solves[1].load(Ordering::SeqCst) > 0),
                2 => until(|| finished[3].load(Ordering::SeqCst)),
                _ => {}
            }
            finished[k].store(true, Ordering::SeqCst);
            Some((10 * k + n, 0.0))
        };
        let taken = Mutex::new(Vec::new());
        let note = |stage: usize, _: f64| taken.lock().unwrap().push(stage);
        std::thread::scope(|s| {
            for _ in 0..2 {
                s.spawn(|| pool.work((), &solve));
            }
            let r = pool.batch(vec![task((0, 0), false)], vec![task((1, 1), false)], &note);
            assert_eq!(
                r.iter()
                    .map(|r| r.as_ref().map(|x| x.0))
                    .collect::<Vec<_>>(),
                [Some(1)]
            );
            // Task 1 started ahead: the batch asking for it cold gets that solve (waited for or
            // cached), not a second one.
            let r = pool.batch(vec![task((1, 1), false)], Vec::new(), &note);
            assert_eq!(r[0].as_ref().map(|x| x.0), Some(11));
            assert_eq!(solves[1].load(Ordering::SeqCst), 1);
            assert_eq!(*taken.lock().unwrap(), [1]);
            // Task 3 solved ahead (cold); asked for with a warm start it is solved again.
            let r = pool.batch(vec![task((2, 2), false)], vec![task((3, 3), false)], &note);
            assert_eq!(r[0].as_ref().map(|x| x.0), Some(21));
            let r = pool.batch(
                vec![task((3, 3), true), task((0, 0), false)],
                Vec::new(),
                &note,
            );
            let values: Vec<_> = r.iter().map(|r| r.as_ref().map(|x| x.0)).collect();
            assert_eq!(values, [Some(32), Some(2)], "in the batch's order");
            assert_eq!(*taken.lock().unwrap(), [1]);
            pool.shutdown();
        });
    }

    #[test]
    fn a_panic_in_a_worker_reaches_the_searching_thread() {
        let pool: Pool<usize> = Pool::new();
        let solve = |_: &mut (), t: &Task<usize>, _: Option<&Arc<AtomicBool>>| {
            if t.key == (9, 9) {
                panic!("solver bug");
            }
            Some((1, 0.0))
        };
        std::thread::scope(|s| {
            for _ in 0..2 {
                s.spawn(|| pool.work((), &solve));
            }
            let r = catch_unwind(AssertUnwindSafe(|| {
                pool.batch(
                    vec![task((0, 0), false), task((9, 9), false)],
                    Vec::new(),
                    &|_, _| {},
                )
            }));
            assert!(
                r.is_err(),
                "the batch must not return as if the state were solved"
            );
            pool.shutdown();
        });
    }
}
