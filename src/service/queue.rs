//! The durable job queue on the `jobs` table: claim by one atomic `UPDATE … RETURNING` with a
//! lease, heartbeats that renew it, completion and failure fenced on the lease owner, retries
//! with capped exponential backoff, cooperative cancellation. A job whose worker died (the
//! process was killed) is claimed again once its lease has expired, without spending an attempt
//! (up to `max_lease_expiries` deaths) — sooner when the dead worker ran on this host: at once
//! after a job's first death, then after a doubling wait ([`Store::expire_dead_leases`],
//! `lease_owner.rs`).

use super::store::{JOB_COLUMNS, JobRow, Store, StoreError, now_ms};

/// A job a worker now holds.
#[derive(Clone, Debug)]
pub struct Claimed {
    pub id: String,
    pub spec: String,
    pub exhaustive: bool,
    /// This attempt (1-based).
    pub attempt: i64,
    pub max_attempts: i64,
}

/// What a heartbeat found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heartbeat {
    /// The lease is renewed.
    Held { cancel_requested: bool },
    /// Another worker holds the job now, or it was finished elsewhere: stop, write nothing.
    Lost,
}

/// How a failure is recorded.
#[derive(Clone, Debug)]
pub struct Failure {
    pub kind: String,
    pub message: String,
    /// JSON detail (e.g. the no-plan report).
    pub detail: Option<String>,
    /// Try again later (when attempts remain) rather than fail for good.
    pub retryable: bool,
}

/// Wait before a job whose worker died on this host for the `death`-th time is claimed again
/// (s): none after the first death (a killed server comes back to its work at once), then
/// [`backoff_s`]`(death − 1)`: a server killed again and again (or by the job itself) does not
/// spend the job's `max_lease_expiries` within seconds.
pub fn dead_holder_wait_s(death: i64, base_s: f64, max_s: f64) -> f64 {
    if death <= 1 {
        0.0
    } else {
        backoff_s(death - 1, base_s, max_s)
    }
}

/// Backoff before attempt `attempt + 1`: base · 2^(attempt−1), at most `max_s` (s).
pub fn backoff_s(attempt: i64, base_s: f64, max_s: f64) -> f64 {
    let exp = (attempt.max(1) - 1).min(30) as i32;
    (base_s * 2f64.powi(exp)).min(max_s)
}

impl Store {
    /// Ends running jobs whose lease expired with a cancellation pending (cancelled) or whose
    /// worker has now died `max_lease_expiries` times (failed: the job itself may be what kills
    /// the server), and queued jobs with a cancellation pending (cancelled: the queue never
    /// claims them; an older version gave a running job whose cancellation was pending back to
    /// the queue at shutdown, where it stayed). Returns how many.
    pub async fn sweep_expired(&self, max_lease_expiries: i64) -> Result<u64, StoreError> {
        let now = now_ms();
        let stuck = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_at = ?1, updated_at = ?1 \
             WHERE status = 'queued' AND cancel_requested = 1",
        )
        .bind(now)
        .execute(&self.pool)
        .await?
        .rows_affected();
        let a = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_at = ?1, updated_at = ?1, \
             lease_owner = NULL, lease_expires_at = NULL \
             WHERE status = 'running' AND lease_expires_at < ?1 AND cancel_requested = 1",
        )
        .bind(now)
        .execute(&self.pool)
        .await?
        .rows_affected();
        let b = sqlx::query(
            "UPDATE jobs SET status = 'failed', finished_at = ?1, updated_at = ?1, \
             lease_owner = NULL, lease_expires_at = NULL, error_kind = 'lease_expired', \
             error = ?2 \
             WHERE status = 'running' AND lease_expires_at < ?1 AND lease_expiries + 1 >= ?3",
        )
        .bind(now)
        .bind(format!(
            "the worker running this job stopped answering (process killed?) {max_lease_expiries} \
             times: not claimed again (max_lease_expiries)"
        ))
        .bind(max_lease_expiries)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(stuck + a + b)
    }

    /// Brings forward the leases of running jobs whose holder `dead(owner)` says is gone (a
    /// server on this host killed with its jobs), so that [`Store::claim`] takes them before
    /// `lease_s` has passed: a job's first death at once, its k-th after `wait_s(k)` seconds
    /// (never later than its lease would have expired). Fenced on the owner read: a lease
    /// renewed or taken meanwhile is left alone. Returns the ids brought forward.
    pub async fn expire_dead_leases(
        &self,
        dead: impl Fn(&str) -> bool,
        wait_s: impl Fn(i64) -> f64,
    ) -> Result<Vec<String>, StoreError> {
        let now = now_ms();
        let held: Vec<(String, String, i64, i64)> = sqlx::query_as(
            "SELECT id, lease_owner, lease_expiries, lease_expires_at FROM jobs \
             WHERE status = 'running' AND lease_owner IS NOT NULL AND lease_expires_at >= ?1",
        )
        .bind(now)
        .fetch_all(&self.pool)
        .await?;
        let mut expired = Vec::new();
        for (id, owner, deaths, expires) in held.into_iter().filter(|r| dead(&r.1)) {
            let at = now - 1 + (wait_s(deaths + 1).max(0.0) * 1000.0) as i64;
            if at >= expires {
                continue;
            }
            let done = sqlx::query(
                "UPDATE jobs SET lease_expires_at = ?1 \
                 WHERE id = ?2 AND lease_owner = ?3 AND status = 'running' \
                 AND lease_expires_at > ?1",
            )
            .bind(at)
            .bind(&id)
            .bind(&owner)
            .execute(&self.pool)
            .await?
            .rows_affected();
            if done > 0 {
                expired.push(id);
            }
        }
        Ok(expired)
    }

    /// Claims the next job: highest priority, then oldest; queued and due (a new attempt), or
    /// running with an expired lease (its worker died with the process: the same attempt again,
    /// counted in `lease_expiries`, at most `max_lease_expiries` − 1 times). Atomic: two workers
    /// never claim the same job.
    pub async fn claim(
        &self,
        owner: &str,
        lease_s: f64,
        max_lease_expiries: i64,
    ) -> Result<Option<Claimed>, StoreError> {
        self.sweep_expired(max_lease_expiries).await?;
        let now = now_ms();
        let expires = now + (lease_s * 1000.0) as i64;
        // SET expressions read the row as it was: `status` is the old one.
        let row: Option<(String, String, bool, i64, i64)> = sqlx::query_as(
            "UPDATE jobs SET status = 'running', attempts = attempts + (status = 'queued'), \
             lease_expiries = lease_expiries + (status = 'running'), lease_owner = ?1, \
             lease_expires_at = ?2, started_at = COALESCE(started_at, ?3), updated_at = ?3, \
             error_kind = NULL, error = NULL, error_detail = NULL \
             WHERE id = (SELECT id FROM jobs WHERE cancel_requested = 0 AND \
                ((status = 'queued' AND run_after <= ?3) OR \
                 (status = 'running' AND lease_expires_at < ?3 AND lease_expiries + 1 < ?4)) \
                ORDER BY priority DESC, created_at, id LIMIT 1) \
             RETURNING id, spec, exhaustive, attempts, max_attempts",
        )
        .bind(owner)
        .bind(expires)
        .bind(now)
        .bind(max_lease_expiries)
        .fetch_optional(&self.pool)
        .await?;
        Ok(
            row.map(|(id, spec, exhaustive, attempt, max_attempts)| Claimed {
                id,
                spec,
                exhaustive,
                attempt,
                max_attempts,
            }),
        )
    }

    /// Renews the lease and stores the latest progress (JSON).
    pub async fn heartbeat(
        &self,
        id: &str,
        owner: &str,
        lease_s: f64,
        progress: Option<&str>,
    ) -> Result<Heartbeat, StoreError> {
        let now = now_ms();
        let row: Option<(bool,)> = sqlx::query_as(
            "UPDATE jobs SET lease_expires_at = ?1, updated_at = ?2, \
             progress = COALESCE(?3, progress) \
             WHERE id = ?4 AND lease_owner = ?5 AND status = 'running' \
             RETURNING cancel_requested",
        )
        .bind(now + (lease_s * 1000.0) as i64)
        .bind(now)
        .bind(progress)
        .bind(id)
        .bind(owner)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match row {
            Some((c,)) => Heartbeat::Held {
                cancel_requested: c,
            },
            None => Heartbeat::Lost,
        })
    }

    /// Stores the plan and marks the job succeeded, in one transaction, only while `owner`
    /// still holds the lease. Returns whether it did.
    pub async fn complete(
        &self,
        id: &str,
        owner: &str,
        plan_json: &str,
        progress: Option<&str>,
    ) -> Result<bool, StoreError> {
        let now = now_ms();
        let mut tx = self.begin_write().await?;
        let n = sqlx::query(
            "UPDATE jobs SET status = 'succeeded', finished_at = ?1, updated_at = ?1, \
             lease_owner = NULL, lease_expires_at = NULL, progress = COALESCE(?2, progress) \
             WHERE id = ?3 AND lease_owner = ?4 AND status = 'running'",
        )
        .bind(now)
        .bind(progress)
        .bind(id)
        .bind(owner)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 0 {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query(
            "INSERT INTO plans (job_id, plan, created_at) VALUES (?, ?, ?) \
             ON CONFLICT(job_id) DO UPDATE SET plan = excluded.plan, created_at = excluded.created_at",
        )
        .bind(id)
        .bind(plan_json)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    /// Records a failed attempt: back to the queue after the backoff when retryable and attempts
    /// remain, failed for good otherwise. Fenced on the lease owner.
    pub async fn fail(
        &self,
        id: &str,
        owner: &str,
        f: &Failure,
        backoff_base_s: f64,
        backoff_max_s: f64,
    ) -> Result<bool, StoreError> {
        let now = now_ms();
        let Some(job) = self.get_job(id).await? else {
            return Ok(false);
        };
        let retry = f.retryable && job.attempts < job.max_attempts;
        let n = if retry {
            let wait = backoff_s(job.attempts, backoff_base_s, backoff_max_s);
            // A cancellation requested meanwhile ends the job instead of the retry.
            sqlx::query(
                "UPDATE jobs SET status = CASE WHEN cancel_requested = 1 THEN 'cancelled' \
                 ELSE 'queued' END, finished_at = CASE WHEN cancel_requested = 1 THEN ?2 \
                 ELSE finished_at END, run_after = ?1, updated_at = ?2, \
                 lease_owner = NULL, lease_expires_at = NULL, error_kind = ?3, error = ?4, \
                 error_detail = ?5 WHERE id = ?6 AND lease_owner = ?7 AND status = 'running'",
            )
            .bind(now + (wait * 1000.0) as i64)
            .bind(now)
            .bind(&f.kind)
            .bind(&f.message)
            .bind(&f.detail)
            .bind(id)
            .bind(owner)
            .execute(&self.pool)
            .await?
            .rows_affected()
        } else {
            sqlx::query(
                "UPDATE jobs SET status = 'failed', finished_at = ?1, updated_at = ?1, \
                 lease_owner = NULL, lease_expires_at = NULL, error_kind = ?2, error = ?3, \
                 error_detail = ?4 WHERE id = ?5 AND lease_owner = ?6 AND status = 'running'",
            )
            .bind(now)
            .bind(&f.kind)
            .bind(&f.message)
            .bind(&f.detail)
            .bind(id)
            .bind(owner)
            .execute(&self.pool)
            .await?
            .rows_affected()
        };
        Ok(n > 0)
    }

    /// A running job stopped because cancellation was requested.
    pub async fn mark_cancelled(&self, id: &str, owner: &str) -> Result<bool, StoreError> {
        let now = now_ms();
        let n = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_at = ?1, updated_at = ?1, \
             lease_owner = NULL, lease_expires_at = NULL \
             WHERE id = ?2 AND lease_owner = ?3 AND status = 'running'",
        )
        .bind(now)
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(n > 0)
    }

    /// Gives a running job back to the queue without spending an attempt (graceful shutdown);
    /// one whose cancellation was requested meanwhile ends cancelled instead (the queue never
    /// claims it again).
    pub async fn release(&self, id: &str, owner: &str) -> Result<bool, StoreError> {
        let now = now_ms();
        let n = sqlx::query(
            "UPDATE jobs SET status = CASE WHEN cancel_requested = 1 THEN 'cancelled' \
             ELSE 'queued' END, finished_at = CASE WHEN cancel_requested = 1 THEN ?1 \
             ELSE finished_at END, attempts = MAX(attempts - 1, 0), run_after = ?1, \
             updated_at = ?1, lease_owner = NULL, lease_expires_at = NULL \
             WHERE id = ?2 AND lease_owner = ?3 AND status = 'running'",
        )
        .bind(now)
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(n > 0)
    }

    /// Requests cancellation: a queued job is cancelled at once, a running one is flagged for
    /// its worker. Returns the job after the change (None: no such job).
    pub async fn cancel(&self, id: &str) -> Result<Option<JobRow>, StoreError> {
        let mut tx = self.begin_write().await?;
        request_cancel(&mut tx, "id", id).await?;
        tx.commit().await?;
        self.get_job(id).await
    }

    /// Requests cancellation of every unfinished job of a batch (as [`Store::cancel`] does for
    /// one), in one transaction. Returns the ids of the jobs it touched.
    pub async fn cancel_batch(&self, batch_id: &str) -> Result<Vec<String>, StoreError> {
        let mut tx = self.begin_write().await?;
        let ids: Vec<String> = sqlx::query_scalar(
            "SELECT id FROM jobs WHERE batch_id = ? AND status IN ('queued', 'running') \
             ORDER BY created_at, id",
        )
        .bind(batch_id)
        .fetch_all(&mut *tx)
        .await?;
        request_cancel(&mut tx, "batch_id", batch_id).await?;
        tx.commit().await?;
        Ok(ids)
    }

    /// Jobs waiting to run (queued), for the queue-depth gauge.
    pub async fn queue_depth(&self) -> Result<i64, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
                .fetch_one(&self.pool)
                .await?,
        )
    }

    /// The running jobs whose lease `owner` holds (for tests and shutdown).
    pub async fn leased_by(&self, owner: &str) -> Result<Vec<JobRow>, StoreError> {
        Ok(sqlx::query_as::<_, JobRow>(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE lease_owner = ? AND status = 'running'"
        ))
        .bind(owner)
        .fetch_all(&self.pool)
        .await?)
    }
}

/// Cancels the queued jobs whose `column` (`id` or `batch_id`) is `value` and flags the running
/// ones for their workers.
async fn request_cancel(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    column: &'static str,
    value: &str,
) -> Result<(), StoreError> {
    let now = now_ms();
    sqlx::query(&format!(
        "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = ?1, \
         updated_at = ?1 WHERE {column} = ?2 AND status = 'queued'"
    ))
    .bind(now)
    .bind(value)
    .execute(&mut **tx)
    .await?;
    sqlx::query(&format!(
        "UPDATE jobs SET cancel_requested = 1, updated_at = ?1 \
         WHERE {column} = ?2 AND status = 'running'"
    ))
    .bind(now)
    .bind(value)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_caps() {
        assert_eq!(backoff_s(1, 2.0, 300.0), 2.0);
        assert_eq!(backoff_s(2, 2.0, 300.0), 4.0);
        assert_eq!(backoff_s(4, 2.0, 300.0), 16.0);
        assert_eq!(backoff_s(20, 2.0, 300.0), 300.0);
    }

    #[test]
    fn a_killed_workers_job_waits_nothing_after_its_first_death_then_doubles() {
        let waits: Vec<f64> = (1..=6).map(|k| dead_holder_wait_s(k, 2.0, 20.0)).collect();
        assert_eq!(waits, [0.0, 2.0, 4.0, 8.0, 16.0, 20.0]);
    }
}
