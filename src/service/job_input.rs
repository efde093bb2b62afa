//! From a submitted JOB text to a validated planner [`Job`]: JSON syntax, the document, the mold
//! (an uploaded mold id, inline, or a file inside the configured `mold_dir`), then the full
//! build (mesh, draping, zones) on a blocking thread. Used at submit (so bad input is refused
//! with the field named before anything is stored) and again by the worker.

use std::path::{Component, Path};

use crate::geometry::{Mold, MoldLimits};
use crate::input::{InputError, Job, JobDoc, MoldDoc, mold_from_bytes, mold_inline};

use super::app::App;
use super::store::StoreError;

/// Why a JOB text was refused.
#[derive(Debug, thiserror::Error)]
pub enum JobInputError {
    /// Not JSON at all (400).
    #[error("body: {0}")]
    Syntax(String),
    /// JSON, but not a valid job (422); names the field.
    #[error("{0}")]
    Invalid(InputError),
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// The mesh bytes a mold reference resolved to.
enum MoldBytes {
    Bytes {
        bytes: Vec<u8>,
        path: String,
        format: Option<String>,
        unit: Option<String>,
    },
    Inline,
}

fn invalid(field: &str, reason: impl Into<String>) -> JobInputError {
    JobInputError::Invalid(InputError::new(field, reason))
}

/// Parses the JOB text (syntax first, then the document).
pub fn parse_doc(text: &str) -> Result<JobDoc, JobInputError> {
    if let Err(e) = serde_json::from_str::<serde::de::IgnoredAny>(text) {
        return Err(JobInputError::Syntax(e.to_string()));
    }
    JobDoc::from_json(text).map_err(JobInputError::Invalid)
}

async fn mold_bytes(app: &App, mold: &MoldDoc) -> Result<MoldBytes, JobInputError> {
    match mold {
        MoldDoc::Id { id } => {
            let (format, unit, bytes) = app.store.get_mold_bytes(id).await?.ok_or_else(|| {
                invalid(
                    "mold.id",
                    format!("no uploaded mold `{id}` (POST /v1/molds uploads one)"),
                )
            })?;
            Ok(MoldBytes::Bytes {
                bytes,
                path: format!("mold {id}"),
                format: Some(format),
                unit: Some(unit),
            })
        }
        MoldDoc::File { file, format, unit } => {
            let Some(dir) = &app.config.mold_dir else {
                return Err(invalid(
                    "mold.file",
                    "this server takes no mold file paths (no mold_dir configured): upload the \
                     mesh with POST /v1/molds and give mold.id, or give the mold inline",
                ));
            };
            let rel = Path::new(file);
            if rel
                .components()
                .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
            {
                return Err(invalid(
                    "mold.file",
                    format!("`{file}` must be a relative path inside the mold directory"),
                ));
            }
            let full = dir.join(rel);
            let bytes = tokio::fs::read(&full)
                .await
                .map_err(|e| invalid("mold.file", format!("`{file}`: {e}")))?;
            Ok(MoldBytes::Bytes {
                bytes,
                path: file.clone(),
                format: format.clone(),
                unit: unit.clone(),
            })
        }
        MoldDoc::Inline { .. } => Ok(MoldBytes::Inline),
    }
}

fn mold_of(doc: &MoldDoc, mold: MoldBytes, limits: &MoldLimits) -> Result<Mold, InputError> {
    match mold {
        MoldBytes::Bytes {
            bytes,
            path,
            format,
            unit,
        } => mold_from_bytes(&bytes, &path, format.as_deref(), unit.as_deref(), limits),
        MoldBytes::Inline => mold_inline(doc, limits)?
            .ok_or_else(|| InputError::new("mold", "expected an inline mold")),
    }
}

fn build(doc: &JobDoc, mold: MoldBytes, limits: &MoldLimits) -> Result<Job, InputError> {
    doc.build(mold_of(&doc.mold, mold, limits)?)
}

/// The mold limits this server reads meshes under.
pub(crate) fn limits(app: &App) -> MoldLimits {
    MoldLimits {
        max_triangles: app.config.max_mold_triangles,
        ..MoldLimits::default()
    }
}

/// Runs `f` on a blocking thread; a panic becomes an error naming the document.
async fn off_runtime<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, InputError> + Send + 'static,
) -> Result<T, JobInputError> {
    tokio::task::spawn_blocking(move || std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)))
        .await
        .map_err(|e| invalid("(document)", format!("validation stopped: {e}")))?
        .map_err(|_| {
            invalid(
                "(document)",
                "validation failed unexpectedly (internal error)",
            )
        })?
        .map_err(JobInputError::Invalid)
}

/// Parses and fully validates a JOB text into a planner job (the heavy part off the runtime).
pub async fn prepare(app: &App, text: &str) -> Result<(JobDoc, Job), JobInputError> {
    let doc = parse_doc(text)?;
    let mold = mold_bytes(app, &doc.mold).await?;
    let limits = limits(app);
    let d = doc.clone();
    let job = off_runtime(move || build(&d, mold, &limits)).await?;
    Ok((doc, job))
}

/// The mold a JOB names (uploaded, inline or a file), loaded as the planner sees it: metres,
/// cell frame, welded and oriented. Only the mold is built, not the rest of the job.
pub async fn load_mold(app: &App, mold: &MoldDoc) -> Result<Mold, JobInputError> {
    let bytes = mold_bytes(app, mold).await?;
    let limits = limits(app);
    let doc = mold.clone();
    off_runtime(move || mold_of(&doc, bytes, &limits)).await
}
