//! Thread pools of the service. Planning (the FEM over candidate states) runs on rayon's global
//! pool at a lower scheduling priority (`planner_nice`); monitoring observations run on their own
//! pool at normal priority, so a robot cell's decisions never queue behind a planner's states and
//! the kernel gives the monitor the cores first when both want them.

use std::sync::OnceLock;

/// Lowers the calling thread's priority to `nice` (0 leaves it; Linux only, where a thread's
/// nice value is its own). Unprivileged processes can lower but not raise their priority.
pub fn lower_priority(nice: i32) {
    #[cfg(target_os = "linux")]
    if nice > 0 {
        // SAFETY: plain syscalls on the calling thread's id.
        unsafe {
            let tid = libc::gettid();
            libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice);
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

/// Builds rayon's global pool (the planners') with its threads at `nice`. Returns false when
/// the pool already existed (something in this process used rayon first — an in-process test
/// server): planning then runs at the priority it has.
pub fn init_planner_pool(nice: i32) -> bool {
    rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("layup-plan-{i}"))
        .start_handler(move |_| lower_priority(nice))
        .build_global()
        .is_ok()
}

/// The monitoring pool: one thread per core at normal priority, built on first use.
pub fn monitor_pool() -> &'static rayon::ThreadPool {
    static POOL: OnceLock<rayon::ThreadPool> = OnceLock::new();
    POOL.get_or_init(|| {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .thread_name(|i| format!("layup-monitor-{i}"))
            .build()
            .expect("the monitor thread pool starts")
    })
}
