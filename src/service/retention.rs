//! Deleting what the service stores, on request (and, with `retain_finished_s`, what nobody
//! has used for that long: [`expire_unused`]): a finished job with its plan, monitoring
//! history and executions; a batch whose jobs have all finished, with them; one execution of a plan (its stored session and its decisions); an
//! uploaded mold no job refers to. Each deletion is one transaction; what is still needed (a
//! job queued or running, a mold a job names) is refused, not deleted.

use std::time::Duration;

use tracing::{info, warn};

use super::store::{Store, StoreError, now_ms};

/// Jobs (and batches) one retention transaction deletes at most: a long backlog is worked off
/// in short write transactions that let submits and workers in between.
const SWEEP_MAX: i64 = 100;

/// Runs forever: every tenth of `retain_s` (at least 1 s, at most an hour, the first at once)
/// deletes what nobody has used for `retain_s` seconds ([`Store::delete_expired`]).
pub async fn expire_unused(store: Store, retain_s: f64) {
    let every = Duration::from_secs_f64((retain_s / 10.0).clamp(1.0, 3600.0));
    loop {
        let cutoff = now_ms() - (retain_s * 1e3) as i64;
        let mut total = Expired::default();
        loop {
            match store.delete_expired(cutoff, SWEEP_MAX).await {
                Ok(e) => {
                    total.jobs += e.jobs;
                    total.batches += e.batches;
                    if e.jobs + e.batches == 0 {
                        break;
                    }
                }
                Err(e) => {
                    warn!("retention: {e}");
                    break;
                }
            }
        }
        if total.jobs + total.batches > 0 {
            super::metrics::Metrics::get().retention_deleted(total.jobs, total.batches);
            info!(
                jobs = total.jobs,
                batches = total.batches,
                retain_s,
                "retention: deleted what nobody used for retain_finished_s"
            );
        }
        tokio::time::sleep(every).await;
    }
}

/// What deleting a job did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum JobDeletion {
    /// Deleted, with this many decisions and executions.
    Deleted { decisions: i64, executions: i64 },
    /// No such job.
    NotFound,
    /// Not finished (queued or running): cancel it first.
    Active { status: String },
}

/// What deleting a batch did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BatchDeletion {
    /// Deleted with this many jobs (and their decisions and executions).
    Deleted {
        jobs: i64,
        decisions: i64,
        executions: i64,
    },
    NotFound,
    /// This many of its jobs are queued or running: cancel the batch first.
    Active {
        jobs: i64,
    },
}

/// What one retention sweep ([`Store::delete_expired`]) deleted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Expired {
    /// Jobs, those of the batches below included.
    pub jobs: i64,
    pub batches: i64,
}

/// A job nobody has used since `?1` (Unix ms): not kept, finished before it, and no decision
/// stored since (a plan a cell still executes stays, however old; an execution is only ever
/// updated with a decision).
const UNUSED: &str = "(j.keep = 0 AND j.status IN ('succeeded', 'failed', 'cancelled') \
     AND COALESCE(j.finished_at, j.updated_at) < ?1 \
     AND NOT EXISTS (SELECT 1 FROM decisions d WHERE d.job_id = j.id AND d.created_at >= ?1))";

/// What deleting a mold did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MoldDeletion {
    Deleted,
    NotFound,
    /// Jobs (at most ten of them, oldest first) name it: the planner and the monitor load it.
    InUse {
        jobs: Vec<String>,
        count: i64,
    },
}

impl Store {
    /// Deletes a finished (succeeded, failed or cancelled) job and everything stored with it.
    pub async fn delete_job(&self, id: &str) -> Result<JobDeletion, StoreError> {
        let mut tx = self.begin_write().await?;
        let status: Option<String> = sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        let Some(status) = status else {
            tx.rollback().await?;
            return Ok(JobDeletion::NotFound);
        };
        if matches!(status.as_str(), "queued" | "running") {
            tx.rollback().await?;
            return Ok(JobDeletion::Active { status });
        }
        let (_, decisions, executions) = delete_jobs(&mut tx, "id", id).await?;
        tx.commit().await?;
        Ok(JobDeletion::Deleted {
            decisions,
            executions,
        })
    }

    /// Deletes a batch whose jobs have all finished, with every one of them (as
    /// [`Store::delete_job`]).
    pub async fn delete_batch(&self, id: &str) -> Result<BatchDeletion, StoreError> {
        let mut tx = self.begin_write().await?;
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM batches WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            tx.rollback().await?;
            return Ok(BatchDeletion::NotFound);
        }
        let active: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM jobs WHERE batch_id = ? AND status IN ('queued', 'running')",
        )
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        if active > 0 {
            tx.rollback().await?;
            return Ok(BatchDeletion::Active { jobs: active });
        }
        let (jobs, decisions, executions) = delete_batch_in(&mut tx, id).await?;
        tx.commit().await?;
        Ok(BatchDeletion::Deleted {
            jobs,
            decisions,
            executions,
        })
    }

    /// Deletes an execution of a job's plan: its stored session and the decisions made in it
    /// (None: no such execution). A later observation naming it starts from the plan.
    pub async fn delete_execution(
        &self,
        job_id: &str,
        execution_id: &str,
    ) -> Result<Option<i64>, StoreError> {
        let mut tx = self.begin_write().await?;
        let n = sqlx::query("DELETE FROM executions WHERE job_id = ? AND execution_id = ?")
            .bind(job_id)
            .bind(execution_id)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if n == 0 {
            tx.rollback().await?;
            return Ok(None);
        }
        let decisions = sqlx::query("DELETE FROM decisions WHERE job_id = ? AND execution_id = ?")
            .bind(job_id)
            .bind(execution_id)
            .execute(&mut *tx)
            .await?
            .rows_affected() as i64;
        tx.commit().await?;
        Ok(Some(decisions))
    }

    /// Automatic retention: deletes up to `max` jobs that nobody has used since `cutoff_ms`
    /// (Unix ms; see [`UNUSED`]) that belong to no batch, and up to `max` batches created
    /// before it whose jobs are all such (with them; an emptied batch goes too), each as
    /// [`Store::delete_job`] does, in one transaction. Uploaded molds are kept.
    pub async fn delete_expired(&self, cutoff_ms: i64, max: i64) -> Result<Expired, StoreError> {
        let mut tx = self.begin_write().await?;
        let jobs: Vec<String> = sqlx::query_scalar(&format!(
            "SELECT j.id FROM jobs j WHERE j.batch_id IS NULL AND {UNUSED} \
             ORDER BY j.finished_at LIMIT ?2"
        ))
        .bind(cutoff_ms)
        .bind(max)
        .fetch_all(&mut *tx)
        .await?;
        let batches: Vec<String> = sqlx::query_scalar(&format!(
            "SELECT b.id FROM batches b WHERE b.created_at < ?1 \
             AND NOT EXISTS (SELECT 1 FROM jobs j WHERE j.batch_id = b.id AND NOT {UNUSED}) \
             ORDER BY b.created_at LIMIT ?2"
        ))
        .bind(cutoff_ms)
        .bind(max)
        .fetch_all(&mut *tx)
        .await?;
        let mut done = Expired::default();
        for id in &jobs {
            done.jobs += delete_jobs(&mut tx, "id", id).await?.0;
        }
        for id in &batches {
            done.jobs += delete_batch_in(&mut tx, id).await?.0;
            done.batches += 1;
        }
        tx.commit().await?;
        Ok(done)
    }

    /// Deletes an uploaded mold that no stored job names (`"mold": {"id": …}`).
    pub async fn delete_mold(&self, id: &str) -> Result<MoldDeletion, StoreError> {
        let mut tx = self.begin_write().await?;
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM molds WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            tx.rollback().await?;
            return Ok(MoldDeletion::NotFound);
        }
        const NAMES: &str = "FROM jobs WHERE json_valid(spec) \
                             AND json_type(spec, '$.mold') = 'object' \
                             AND json_extract(spec, '$.mold.id') = ?";
        let count: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) {NAMES}"))
            .bind(id)
            .fetch_one(&mut *tx)
            .await?;
        if count > 0 {
            let jobs: Vec<String> = sqlx::query_scalar(&format!(
                "SELECT id {NAMES} ORDER BY created_at, id LIMIT 10"
            ))
            .bind(id)
            .fetch_all(&mut *tx)
            .await?;
            tx.rollback().await?;
            return Ok(MoldDeletion::InUse { jobs, count });
        }
        sqlx::query("DELETE FROM molds WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(MoldDeletion::Deleted)
    }
}

/// Deletes batch `id` with its jobs (as [`delete_jobs`]); returns how many jobs, decisions and
/// executions went.
async fn delete_batch_in(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    id: &str,
) -> Result<(i64, i64, i64), StoreError> {
    let deleted = delete_jobs(tx, "batch_id", id).await?;
    sqlx::query("DELETE FROM batches WHERE id = ?")
        .bind(id)
        .execute(&mut **tx)
        .await?;
    Ok(deleted)
}

/// Deletes the jobs whose `column` (`id` or `batch_id`) is `value` with their plans, decisions
/// and executions. Returns how many jobs, decisions and executions went.
async fn delete_jobs(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    column: &'static str,
    value: &str,
) -> Result<(i64, i64, i64), StoreError> {
    let of_jobs = format!("job_id IN (SELECT id FROM jobs WHERE {column} = ?)");
    let mut deleted = [0i64; 3];
    for (n, table) in deleted.iter_mut().zip(["executions", "decisions", "plans"]) {
        *n = sqlx::query(&format!("DELETE FROM {table} WHERE {of_jobs}"))
            .bind(value)
            .execute(&mut **tx)
            .await?
            .rows_affected() as i64;
    }
    let jobs = sqlx::query(&format!("DELETE FROM jobs WHERE {column} = ?"))
        .bind(value)
        .execute(&mut **tx)
        .await?
        .rows_affected() as i64;
    Ok((jobs, deleted[1], deleted[0]))
}
