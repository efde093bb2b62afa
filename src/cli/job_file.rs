//! Reading a JOB file: parse, resolve the mold (a file path is relative to the job file), build.

use std::path::Path;

use super::Failure;
use crate::geometry::MoldLimits;
use crate::input::{Job, JobDoc, MoldDoc, mold_from_bytes, mold_inline};

/// Mold limits, with the triangle-count limit from `LAYUP_MAX_MOLD_TRIANGLES` when set.
pub fn mold_limits() -> Result<MoldLimits, Failure> {
    let mut limits = MoldLimits::default();
    if let Ok(v) = std::env::var("LAYUP_MAX_MOLD_TRIANGLES") {
        limits.max_triangles = v
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| {
                Failure::input(format!(
                    "LAYUP_MAX_MOLD_TRIANGLES: must be a positive integer, got `{v}`"
                ))
            })?;
    }
    Ok(limits)
}

/// Reads and validates the job at `path`. Bad input → exit code 2 with the field named.
pub fn load_job(path: &Path) -> Result<(JobDoc, Job), Failure> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::input(format!("{}: {e}", path.display())))?;
    let doc =
        JobDoc::from_json(&text).map_err(|e| Failure::input(format!("{}: {e}", path.display())))?;
    let limits = mold_limits()?;
    let mold = match &doc.mold {
        MoldDoc::File { file, format, unit } => {
            let full = path.parent().unwrap_or(Path::new(".")).join(file);
            let bytes = std::fs::read(&full)
                .map_err(|e| Failure::input(format!("mold.file: {}: {e}", full.display())))?;
            mold_from_bytes(&bytes, file, format.as_deref(), unit.as_deref(), &limits)
                .map_err(|e| Failure::input(e.to_string()))?
        }
        MoldDoc::Id { id } => {
            return Err(Failure::input(format!(
                "mold.id: `{id}` refers to a mold uploaded to the service; offline, give mold.file or inline vertices"
            )));
        }
        inline @ MoldDoc::Inline { .. } => mold_inline(inline, &limits)
            .map_err(|e| Failure::input(e.to_string()))?
            .expect("inline mold"),
    };
    let job = doc.build(mold).map_err(|e| Failure::input(e.to_string()))?;
    Ok((doc, job))
}
