//! `layup example-parts [--out DIR]`: writes the generated example molds (binary STL) and their
//! JOB files (the ones shipped in `examples/parts/`).

use std::path::PathBuf;

use super::{Failure, print_stdout};
use crate::catalog::example_parts;
use crate::geometry::to_stl_binary;

#[derive(clap::Args)]
pub struct Args {
    /// Output directory (created if missing).
    #[arg(long, default_value = "examples/parts")]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<(), Failure> {
    std::fs::create_dir_all(&args.out)
        .map_err(|e| Failure::other(format!("{}: {e}", args.out.display())))?;
    for p in example_parts() {
        let stl = args.out.join(format!("{}.stl", p.name));
        let job = args.out.join(format!("{}.json", p.name));
        std::fs::write(
            &stl,
            to_stl_binary(&p.mold, &format!("layup-planner example {}", p.name)),
        )
        .map_err(|e| Failure::other(format!("{}: {e}", stl.display())))?;
        let text = serde_json::to_string_pretty(&p.job).expect("json") + "\n";
        std::fs::write(&job, text)
            .map_err(|e| Failure::other(format!("{}: {e}", job.display())))?;
        print_stdout(&format!("wrote {} and {}", stl.display(), job.display()))?;
    }
    Ok(())
}
