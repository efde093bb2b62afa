//! `layup plan JOB.json [--out PLAN.json] [--exhaustive] [--time-limit S]`: offline planning with a progress bar
//! on a terminal (plain progress lines otherwise); PLAN.json to `--out` or stdout. Exit 0 with a
//! plan, 1 when no feasible plan exists (the account of why is printed as JSON), 2 on bad input.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use indicatif::{ProgressBar, ProgressStyle};

use super::job_file::load_job;
use super::{Failure, print_stdout};
use crate::planner::{Progress, plan};

#[derive(clap::Args)]
pub struct Args {
    /// JOB JSON file.
    job: PathBuf,
    /// Write PLAN.json here instead of stdout.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Drop the bounding heuristic (every edge, every grasp pair, no symmetry) to check it.
    #[arg(long)]
    exhaustive: bool,
    /// Override the discretisation fraction (default from the job, else 0.04).
    #[arg(long)]
    fraction: Option<f64>,
    /// Planning time budget in seconds, overriding the job's `search.time_limit`: when it runs
    /// out, the cheapest plan through the states shown feasible so far (`optimal: false`), or
    /// exit 1 with what the search learned.
    #[arg(long)]
    time_limit: Option<f64>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

fn write(out: &Option<PathBuf>, text: &str) -> Result<(), Failure> {
    match out {
        Some(p) => std::fs::write(p, text.as_bytes())
            .map_err(|e| Failure::other(format!("{}: {e}", p.display()))),
        None => print_stdout(text),
    }
}

pub fn run(args: Args) -> Result<(), Failure> {
    let (_, mut job) = load_job(&args.job)?;
    if args.exhaustive {
        job.search.exhaustive = true;
    }
    if let Some(f) = args.fraction {
        if !(f.is_finite() && (0.005..=0.25).contains(&f)) {
            return Err(Failure::input(format!(
                "--fraction: must be in [0.005, 0.25], got {f}"
            )));
        }
        job.search.fraction = f;
    }
    if let Some(t) = args.time_limit {
        if !(t.is_finite() && (1.0..=1e6).contains(&t)) {
            return Err(Failure::input(format!(
                "--time-limit: must be in [1, 1e6] s, got {t}"
            )));
        }
        job.search.time_limit_s = Some(t);
    }
    let tty = std::io::stderr().is_terminal() && !args.quiet;
    let bar = Mutex::new(None::<ProgressBar>);
    let quiet = args.quiet;
    let progress = |p: &Progress| {
        if quiet {
            return;
        }
        if tty {
            let mut b = bar.lock().expect("progress lock");
            let pb = b.get_or_insert_with(|| {
                let pb = ProgressBar::new(p.total as u64);
                pb.set_style(
                    ProgressStyle::with_template(
                        "{msg} [{bar:30}] {pos} solved (of at most {len} states), {elapsed}",
                    )
                    .expect("template")
                    .progress_chars("=> "),
                );
                pb
            });
            pb.set_message(format!("stage {}/{}", p.stage + 1, p.stages));
            pb.set_position(p.done as u64);
        } else if p.done <= 20 || p.done % 10 == 0 {
            // Plain lines for logs: every state at first, then every tenth.
            eprintln!(
                "solved {} states (of at most {}); last at stage {}/{}",
                p.done,
                p.total,
                p.stage + 1,
                p.stages
            );
        }
    };
    let cancel = Arc::new(AtomicBool::new(false));
    let result = plan(&job, &progress, &cancel);
    if let Some(pb) = bar.lock().expect("progress lock").take() {
        pb.finish();
    }
    match result {
        Ok(p) => {
            if !quiet {
                if !p.optimal {
                    eprintln!(
                        "time limit reached: the cheapest plan through the states shown feasible so far (not proven optimal)"
                    );
                }
                eprintln!(
                    "plan: {} stages, T = {:.2} s; {} candidate states, {} pruned, {} solved ({} feasible), {} FEM solves, in {:.1} s",
                    p.stages.len(),
                    p.total_time_s,
                    p.counts.states_evaluated,
                    p.counts.states_pruned,
                    p.counts.states_solved,
                    p.counts.states_feasible,
                    p.counts.fem_solves,
                    p.planning_seconds
                );
            }
            write(&args.out, &serde_json::to_string(&p).expect("json"))
        }
        Err(e) => {
            if let Some(np) = e.report() {
                write(
                    &args.out,
                    &serde_json::to_string_pretty(
                        &serde_json::json!({"feasible": false, "kind": e.kind(), "no_plan": np}),
                    )
                    .expect("json"),
                )?;
            }
            Err(Failure::other(e.message()))
        }
    }
}
