//! The `layup` command line: subcommand definitions and dispatch. Exit codes: 0 success,
//! 2 bad input (the message names the field or file), 1 anything else.

mod bench;
mod example_parts;
mod experiment;
mod export;
mod job_file;
mod plan;
mod robot;
mod serve;
mod simulate;
mod validate;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "layup",
    version,
    about = "Simulation-based grasp planner for robotic composite sheet layup"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One thin-shell static solve of a scenario (SPEC §8); JSON report on stdout.
    Simulate(simulate::Args),
    /// Plan the grasps of a job (SPEC §5); PLAN.json out.
    Plan(plan::Args),
    /// Write a stage's predicted sheet from a PLAN.json as OBJ.
    Export(export::Args),
    /// Load and prepare a JOB file (mesh, zones, draping) without planning; JSON summary.
    Validate(validate::Args),
    /// Write the generated example parts (STL molds and JOB files).
    ExampleParts(example_parts::Args),
    /// Robot arm kinematics: `fk` (flange pose, manipulability) and `ik` (SPEC §8).
    Robot(robot::Args),
    /// The paper's experiments end to end (`material-error`: simulated material errors seen by
    /// simulated depth sensors, streamed to the monitor over gRPC).
    Experiment(experiment::Args),
    /// Run the planning service: REST + gRPC + planning workers on a durable SQLite queue.
    Serve(serve::Args),
    /// Speed measurements of the FEM (figures for BENCHMARKS.md).
    Bench(bench::Args),
}

/// A failure with its exit code.
pub struct Failure {
    pub code: i32,
    pub message: String,
}

impl Failure {
    pub fn input(message: impl Into<String>) -> Self {
        Self {
            code: 2,
            message: message.into(),
        }
    }
    pub fn other(message: impl Into<String>) -> Self {
        Self {
            code: 1,
            message: message.into(),
        }
    }
}

/// Writes `text` and a newline to stdout; a closed pipe (`| head`) ends quietly, not in a panic.
pub fn print_stdout(text: &str) -> Result<(), Failure> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|_| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(Failure::other(format!("stdout: {e}"))),
    }
}

/// Parses the command line and runs it; returns the process exit code.
pub fn run() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    let result = match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Robot(a) => robot::run(a),
        Command::Validate(a) => validate::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Export(a) => export::run(a),
        Command::ExampleParts(a) => example_parts::run(a),
    };
    match result {
        Ok(()) => 0,
        Err(f) => {
            eprintln!("error: {}", f.message);
            f.code
        }
    }
}
