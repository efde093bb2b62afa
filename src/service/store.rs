//! The SQLite store: connection pool (WAL, `synchronous=NORMAL`, busy timeout, foreign keys),
//! embedded migrations, and the rows of jobs, batches, molds and plans. Queue transitions live
//! in `queue.rs`.

use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{FromRow, SqlitePool};

/// A store failure (the database is unreachable, full, or corrupt).
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The key was used for another request; `differs` says what differs (`request body`,
    /// `priority`, …).
    #[error("idempotency key `{key}` was used for a request with another {differs}")]
    IdempotencyConflict { key: String, differs: &'static str },
    /// The uploaded mold a job names was deleted while the job was being submitted (`field`:
    /// the JSON path of the id).
    #[error("no mold `{id}`")]
    MoldGone { id: String, field: String },
}

/// Unix time now, ms.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A new random id (UUID v4 text).
pub fn new_id() -> String {
    uuid::Uuid::new_v4().to_string()
}

/// The job states (SPEC §8).
pub const STATUSES: [&str; 5] = ["queued", "running", "succeeded", "failed", "cancelled"];

/// One row of `jobs` (without the spec text).
#[derive(Clone, Debug, FromRow, PartialEq)]
pub struct JobRow {
    pub id: String,
    pub name: String,
    pub batch_id: Option<String>,
    pub status: String,
    pub priority: i64,
    pub exhaustive: bool,
    pub idempotency_key: Option<String>,
    pub attempts: i64,
    pub max_attempts: i64,
    /// How often the job's worker died with the process (its lease expired).
    pub lease_expiries: i64,
    pub run_after: i64,
    pub lease_owner: Option<String>,
    pub lease_expires_at: Option<i64>,
    pub cancel_requested: bool,
    pub progress: Option<String>,
    pub error_kind: Option<String>,
    pub error: Option<String>,
    pub error_detail: Option<String>,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    pub updated_at: i64,
    /// Kept out of automatic retention.
    pub keep: bool,
}

impl JobRow {
    pub fn terminal(&self) -> bool {
        matches!(self.status.as_str(), "succeeded" | "failed" | "cancelled")
    }
}

pub(crate) const JOB_COLUMNS: &str = "id, name, batch_id, status, priority, exhaustive, \
    idempotency_key, attempts, max_attempts, lease_expiries, run_after, lease_owner, \
    lease_expires_at, cancel_requested, progress, error_kind, error, error_detail, created_at, started_at, \
    finished_at, updated_at, keep";

/// A job to insert.
#[derive(Clone, Debug)]
pub struct NewJob {
    pub name: String,
    /// The JOB document (JSON text), validated by the caller.
    pub spec: String,
    pub priority: i64,
    pub exhaustive: bool,
    pub idempotency_key: Option<String>,
    pub max_attempts: i64,
    /// Kept out of automatic retention (`retain_finished_s`).
    pub keep: bool,
}

/// One row of `molds` (without the bytes).
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct MoldRow {
    pub id: String,
    pub name: String,
    pub format: String,
    pub unit: String,
    pub vertices: i64,
    pub triangles: i64,
    /// Corner of the mold's bounding box with the smallest coordinates (m, world frame, after the
    /// unit conversion). Null only for a mold stored by an older version whose bytes no longer
    /// read.
    pub bounds_min_m: Option<[f64; 3]>,
    /// Corner with the largest coordinates (m).
    pub bounds_max_m: Option<[f64; 3]>,
    /// Surface area (m²).
    pub area_m2: Option<f64>,
    /// Triangles wound against their neighbours (or inwards) that were turned to face out / up;
    /// the planner uses the turned mesh.
    pub reoriented_triangles: Option<i64>,
    /// Unix time, ms.
    pub created_at: i64,
}

/// A mold to store: the upload as received and what its check found.
#[derive(Clone, Copy, Debug)]
pub struct NewMold<'a> {
    pub name: &'a str,
    /// `stl | obj | ply`.
    pub format: &'a str,
    /// `m | cm | mm | in`.
    pub unit: &'a str,
    pub bytes: &'a [u8],
    pub vertices: usize,
    pub triangles: usize,
    pub geometry: MoldGeometry,
    pub idempotency_key: Option<&'a str>,
}

/// What the upload's check found about a mold's mesh (SI units).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MoldGeometry {
    /// Bounding box corners (m).
    pub bounds_min_m: [f64; 3],
    pub bounds_max_m: [f64; 3],
    /// Surface area (m²).
    pub area_m2: f64,
    pub reoriented_triangles: usize,
}

impl MoldGeometry {
    pub fn of(mold: &crate::geometry::Mold) -> Self {
        let (lo, hi) = mold.bounds();
        Self {
            bounds_min_m: [lo.x, lo.y, lo.z],
            bounds_max_m: [hi.x, hi.y, hi.z],
            area_m2: mold.area_m2(),
            reoriented_triangles: mold.reoriented_triangles(),
        }
    }
}

/// The columns a `MoldRow` is read from.
const MOLD_COLUMNS: &str = "id, name, format, unit, vertices, triangles, created_at, \
     bounds_min_x, bounds_min_y, bounds_min_z, bounds_max_x, bounds_max_y, bounds_max_z, \
     area_m2, reoriented_triangles";

impl<'r> FromRow<'r, sqlx::sqlite::SqliteRow> for MoldRow {
    fn from_row(r: &'r sqlx::sqlite::SqliteRow) -> sqlx::Result<Self> {
        use sqlx::Row;
        let corner = |c: [&str; 3]| -> sqlx::Result<Option<[f64; 3]>> {
            let x: Option<f64> = r.try_get(c[0])?;
            let y: Option<f64> = r.try_get(c[1])?;
            let z: Option<f64> = r.try_get(c[2])?;
            Ok(x.zip(y).zip(z).map(|((x, y), z)| [x, y, z]))
        };
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            format: r.try_get("format")?,
            unit: r.try_get("unit")?,
            vertices: r.try_get("vertices")?,
            triangles: r.try_get("triangles")?,
            bounds_min_m: corner(["bounds_min_x", "bounds_min_y", "bounds_min_z"])?,
            bounds_max_m: corner(["bounds_max_x", "bounds_max_y", "bounds_max_z"])?,
            area_m2: r.try_get("area_m2")?,
            reoriented_triangles: r.try_get("reoriented_triangles")?,
            created_at: r.try_get("created_at")?,
        })
    }
}

/// A batch with its job count by status.
#[derive(Clone, Debug, FromRow)]
pub struct BatchRow {
    pub id: String,
    pub name: String,
    pub created_at: i64,
}

/// Filters and page of a job listing.
#[derive(Clone, Debug, Default)]
pub struct JobFilter {
    pub status: Option<String>,
    pub batch_id: Option<String>,
    pub name_contains: Option<String>,
    /// Page size (1..=500).
    pub limit: i64,
    /// Keyset cursor: (created_at, id) of the last job of the previous page.
    pub after: Option<(i64, String)>,
}

/// The database.
#[derive(Clone, Debug)]
pub struct Store {
    pub(crate) pool: SqlitePool,
}

impl Store {
    /// Opens (creating when missing) the database at `url` and applies the migrations.
    pub async fn open(url: &str) -> Result<Store, StoreError> {
        let opts = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(opts)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store { pool })
    }

    /// Begins a write transaction: `BEGIN IMMEDIATE` takes SQLite's write lock up front
    /// (waiting up to the busy timeout). A deferred transaction that reads first and writes
    /// later fails at once with `SQLITE_BUSY` (not retried by the busy timeout) whenever another
    /// connection wrote in between — e.g. a submit with an idempotency key while a worker
    /// writes its heartbeat.
    pub(crate) async fn begin_write(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, sqlx::Error> {
        self.pool.begin_with("BEGIN IMMEDIATE").await
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Whether the database answers.
    pub async fn ping(&self) -> bool {
        sqlx::query("SELECT 1").execute(&self.pool).await.is_ok()
    }

    /// Inserts a job (durable when this returns). With an idempotency key already used, returns
    /// the existing job and `false` when the spec is the same, a conflict otherwise.
    pub async fn insert_job(
        &self,
        job: &NewJob,
        batch_id: Option<&str>,
    ) -> Result<(JobRow, bool), StoreError> {
        let attempt = async {
            let mut tx = self.begin_write().await?;
            let r = insert_job_in(&mut tx, job, batch_id).await?;
            tx.commit().await?;
            Ok::<_, StoreError>(r)
        };
        match attempt.await {
            // Two submits with the same new key raced: the other one won, answer with its job.
            Err(StoreError::Db(e))
                if e.as_database_error()
                    .is_some_and(|d| d.is_unique_violation()) =>
            {
                let mut conn = self.pool.acquire().await?;
                match find_by_key_in(&mut conn, job).await? {
                    Some(row) => Ok((row, false)),
                    None => Err(StoreError::Db(e)),
                }
            }
            r => r,
        }
    }

    /// The job submitted earlier with this job's idempotency key (conflict when its body
    /// differs).
    pub async fn find_by_key(&self, job: &NewJob) -> Result<Option<JobRow>, StoreError> {
        let mut conn = self.pool.acquire().await?;
        find_by_key_in(&mut conn, job).await
    }

    /// Inserts a batch and its jobs atomically. With an idempotency key already used, returns
    /// the batch stored with it and `false` when the request (`request`, JSON text) is the same,
    /// a conflict otherwise.
    pub async fn insert_batch(
        &self,
        name: &str,
        jobs: &[NewJob],
        key: Option<&str>,
        request: &str,
    ) -> Result<(BatchRow, bool), StoreError> {
        if let Some(found) = self.find_batch_by_key(key, request).await? {
            return Ok((found, false));
        }
        let now = now_ms();
        let batch = BatchRow {
            id: new_id(),
            name: name.to_string(),
            created_at: now,
        };
        let attempt = async {
            let mut tx = self.begin_write().await?;
            sqlx::query(
                "INSERT INTO batches (id, name, created_at, idempotency_key, request) \
                 VALUES (?, ?, ?, ?, ?)",
            )
            .bind(&batch.id)
            .bind(&batch.name)
            .bind(batch.created_at)
            .bind(key)
            .bind(key.map(|_| request))
            .execute(&mut *tx)
            .await?;
            for (i, j) in jobs.iter().enumerate() {
                insert_job_in(&mut tx, j, Some(&batch.id))
                    .await
                    .map_err(|e| match e {
                        StoreError::MoldGone { id, field } => StoreError::MoldGone {
                            id,
                            field: format!("jobs[{i}].{field}"),
                        },
                        e => e,
                    })?;
            }
            tx.commit().await?;
            Ok::<_, StoreError>(())
        };
        match attempt.await {
            Ok(()) => Ok((batch, true)),
            // Two submits with the same new key raced: the other one won, answer with its batch.
            Err(StoreError::Db(e))
                if e.as_database_error()
                    .is_some_and(|d| d.is_unique_violation()) =>
            {
                match self.find_batch_by_key(key, request).await? {
                    Some(found) => Ok((found, false)),
                    None => Err(StoreError::Db(e)),
                }
            }
            Err(e) => Err(e),
        }
    }

    /// The batch stored earlier with this idempotency key (conflict when its request differs).
    pub async fn find_batch_by_key(
        &self,
        key: Option<&str>,
        request: &str,
    ) -> Result<Option<BatchRow>, StoreError> {
        let Some(key) = key else {
            return Ok(None);
        };
        let found: Option<(String, String, i64, Option<String>)> = sqlx::query_as(
            "SELECT id, name, created_at, request FROM batches WHERE idempotency_key = ?",
        )
        .bind(key)
        .fetch_optional(&self.pool)
        .await?;
        let Some((id, name, created_at, stored)) = found else {
            return Ok(None);
        };
        if !stored.is_some_and(|s| same_json(&s, request)) {
            return Err(StoreError::IdempotencyConflict {
                key: key.to_string(),
                differs: "request body",
            });
        }
        Ok(Some(BatchRow {
            id,
            name,
            created_at,
        }))
    }

    pub async fn get_batch(&self, id: &str) -> Result<Option<BatchRow>, StoreError> {
        Ok(
            sqlx::query_as::<_, BatchRow>("SELECT id, name, created_at FROM batches WHERE id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// Batches, newest first, after the keyset cursor `after` ((created_at, id) of the last
    /// batch of the previous page).
    pub async fn list_batches(
        &self,
        limit: i64,
        after: Option<(i64, String)>,
    ) -> Result<Vec<BatchRow>, StoreError> {
        self.newest_first("SELECT id, name, created_at FROM batches", limit, after)
            .await
    }

    pub async fn get_job(&self, id: &str) -> Result<Option<JobRow>, StoreError> {
        Ok(
            sqlx::query_as::<_, JobRow>(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// The JOB document of a job.
    pub async fn get_spec(&self, id: &str) -> Result<Option<String>, StoreError> {
        Ok(sqlx::query_scalar("SELECT spec FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Jobs newest first, filtered, one page.
    pub async fn list_jobs(&self, f: &JobFilter) -> Result<Vec<JobRow>, StoreError> {
        let mut q = sqlx::QueryBuilder::new(format!("SELECT {JOB_COLUMNS} FROM jobs WHERE 1=1"));
        if let Some(s) = &f.status {
            q.push(" AND status = ").push_bind(s.clone());
        }
        if let Some(b) = &f.batch_id {
            q.push(" AND batch_id = ").push_bind(b.clone());
        }
        if let Some(n) = &f.name_contains {
            q.push(" AND instr(lower(name), lower(")
                .push_bind(n.clone())
                .push(")) > 0");
        }
        if let Some((t, id)) = &f.after {
            q.push(" AND (created_at < ")
                .push_bind(*t)
                .push(" OR (created_at = ")
                .push_bind(*t)
                .push(" AND id < ")
                .push_bind(id.clone())
                .push("))");
        }
        q.push(" ORDER BY created_at DESC, id DESC LIMIT ")
            .push_bind(f.limit);
        Ok(q.build_query_as::<JobRow>().fetch_all(&self.pool).await?)
    }

    /// Job counts by status (all five, zeros included).
    pub async fn count_by_status(
        &self,
        batch_id: Option<&str>,
    ) -> Result<Vec<(String, i64)>, StoreError> {
        let rows: Vec<(String, i64)> = match batch_id {
            Some(b) => {
                sqlx::query_as(
                    "SELECT status, COUNT(*) FROM jobs WHERE batch_id = ? GROUP BY status",
                )
                .bind(b)
                .fetch_all(&self.pool)
                .await?
            }
            None => {
                sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                    .fetch_all(&self.pool)
                    .await?
            }
        };
        Ok(STATUSES
            .iter()
            .map(|s| {
                let n = rows.iter().find(|(k, _)| k == s).map_or(0, |r| r.1);
                (s.to_string(), n)
            })
            .collect())
    }

    /// Stores an uploaded mold; with an idempotency key already used for the same upload, the
    /// mold stored then comes back instead (false: not new).
    pub async fn insert_mold(&self, m: &NewMold<'_>) -> Result<(MoldRow, bool), StoreError> {
        if let Some(found) = self.find_mold_by_key(m).await? {
            return Ok((found, false));
        }
        let g = m.geometry;
        let row = MoldRow {
            id: new_id(),
            name: m.name.to_string(),
            format: m.format.to_string(),
            unit: m.unit.to_string(),
            vertices: m.vertices as i64,
            triangles: m.triangles as i64,
            bounds_min_m: Some(g.bounds_min_m),
            bounds_max_m: Some(g.bounds_max_m),
            area_m2: Some(g.area_m2),
            reoriented_triangles: Some(g.reoriented_triangles as i64),
            created_at: now_ms(),
        };
        let inserted = sqlx::query(
            "INSERT INTO molds (id, name, format, unit, bytes, vertices, triangles, created_at, \
             bounds_min_x, bounds_min_y, bounds_min_z, bounds_max_x, bounds_max_y, bounds_max_z, \
             area_m2, reoriented_triangles, idempotency_key) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&row.id)
        .bind(&row.name)
        .bind(&row.format)
        .bind(&row.unit)
        .bind(m.bytes)
        .bind(row.vertices)
        .bind(row.triangles)
        .bind(row.created_at)
        .bind(g.bounds_min_m[0])
        .bind(g.bounds_min_m[1])
        .bind(g.bounds_min_m[2])
        .bind(g.bounds_max_m[0])
        .bind(g.bounds_max_m[1])
        .bind(g.bounds_max_m[2])
        .bind(g.area_m2)
        .bind(g.reoriented_triangles as i64)
        .bind(m.idempotency_key)
        .execute(&self.pool)
        .await;
        match inserted {
            Ok(_) => Ok((row, true)),
            // Two uploads with the same new key raced: the other one won, answer with its mold.
            Err(e)
                if e.as_database_error()
                    .is_some_and(|d| d.is_unique_violation()) =>
            {
                match self.find_mold_by_key(m).await? {
                    Some(found) => Ok((found, false)),
                    None => Err(StoreError::Db(e)),
                }
            }
            Err(e) => Err(e.into()),
        }
    }

    /// The mold stored earlier with this upload's idempotency key (conflict when that upload
    /// differs: other bytes, format, unit or name).
    pub async fn find_mold_by_key(&self, m: &NewMold<'_>) -> Result<Option<MoldRow>, StoreError> {
        let Some(key) = m.idempotency_key else {
            return Ok(None);
        };
        let same: Option<bool> = sqlx::query_scalar(
            "SELECT bytes = ? AND format = ? AND unit = ? AND name = ? FROM molds \
             WHERE idempotency_key = ?",
        )
        .bind(m.bytes)
        .bind(m.format)
        .bind(m.unit)
        .bind(m.name)
        .bind(key)
        .fetch_optional(&self.pool)
        .await?;
        match same {
            None => Ok(None),
            Some(false) => Err(StoreError::IdempotencyConflict {
                key: key.to_string(),
                differs: "upload (bytes, format, unit or name)",
            }),
            Some(true) => Ok(sqlx::query_as::<_, MoldRow>(&format!(
                "SELECT {MOLD_COLUMNS} FROM molds WHERE idempotency_key = ?"
            ))
            .bind(key)
            .fetch_optional(&self.pool)
            .await?),
        }
    }

    pub async fn get_mold(&self, id: &str) -> Result<Option<MoldRow>, StoreError> {
        Ok(
            sqlx::query_as::<_, MoldRow>(&format!("SELECT {MOLD_COLUMNS} FROM molds WHERE id = ?"))
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// Molds, newest first, after the keyset cursor `after` ((created_at, id) of the last mold
    /// of the previous page).
    pub async fn list_molds(
        &self,
        limit: i64,
        after: Option<(i64, String)>,
    ) -> Result<Vec<MoldRow>, StoreError> {
        self.newest_first(&format!("SELECT {MOLD_COLUMNS} FROM molds"), limit, after)
            .await
    }

    /// The rows of `select` (a `SELECT … FROM table` with `id` and `created_at` columns), newest
    /// first, after the keyset cursor `after` ((created_at, id) of the previous page's last row).
    async fn newest_first<T>(
        &self,
        select: &str,
        limit: i64,
        after: Option<(i64, String)>,
    ) -> Result<Vec<T>, StoreError>
    where
        T: for<'r> FromRow<'r, sqlx::sqlite::SqliteRow> + Send + Unpin,
    {
        let first_page = after.is_none();
        let (t, id) = after.unwrap_or((0, String::new()));
        Ok(sqlx::query_as::<_, T>(&format!(
            "{select} WHERE ?1 OR created_at < ?2 OR (created_at = ?2 AND id < ?3) \
             ORDER BY created_at DESC, id DESC LIMIT ?4"
        ))
        .bind(first_page)
        .bind(t)
        .bind(id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Keeps job `id` out of automatic retention (`keep`) or gives it back to it; the row after,
    /// None when there is no such job. Any status: a queued job kept stays kept once finished.
    pub async fn set_keep(&self, id: &str, keep: bool) -> Result<Option<JobRow>, StoreError> {
        Ok(sqlx::query_as::<_, JobRow>(&format!(
            "UPDATE jobs SET keep = ?, updated_at = ? WHERE id = ? RETURNING {JOB_COLUMNS}"
        ))
        .bind(keep)
        .bind(now_ms())
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Ids of the molds stored without their geometry (by a version before the
    /// `mold_geometry` migration).
    pub async fn molds_without_geometry(&self) -> Result<Vec<String>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT id FROM molds WHERE reoriented_triangles IS NULL")
                .fetch_all(&self.pool)
                .await?,
        )
    }

    /// Stores a mold's geometry (the backfill of molds stored before it was kept).
    pub async fn set_mold_geometry(&self, id: &str, g: MoldGeometry) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE molds SET bounds_min_x = ?, bounds_min_y = ?, bounds_min_z = ?, \
             bounds_max_x = ?, bounds_max_y = ?, bounds_max_z = ?, area_m2 = ?, \
             reoriented_triangles = ? WHERE id = ?",
        )
        .bind(g.bounds_min_m[0])
        .bind(g.bounds_min_m[1])
        .bind(g.bounds_min_m[2])
        .bind(g.bounds_max_m[0])
        .bind(g.bounds_max_m[1])
        .bind(g.bounds_max_m[2])
        .bind(g.area_m2)
        .bind(g.reoriented_triangles as i64)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// The mesh bytes of a mold, with its format and unit.
    pub async fn get_mold_bytes(
        &self,
        id: &str,
    ) -> Result<Option<(String, String, Vec<u8>)>, StoreError> {
        Ok(
            sqlx::query_as("SELECT format, unit, bytes FROM molds WHERE id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// PLAN.json of a job, when it has one.
    pub async fn get_plan(&self, job_id: &str) -> Result<Option<String>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT plan FROM plans WHERE job_id = ?")
                .bind(job_id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }
}

async fn insert_job_in(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    job: &NewJob,
    batch_id: Option<&str>,
) -> Result<(JobRow, bool), StoreError> {
    if let Some(row) = find_by_key_in(tx, job).await? {
        return Ok((row, false));
    }
    // The mold it names is still there (a deletion and this submit are serialised by the
    // write transactions; the submit checked it before).
    let mold: Option<Option<String>> = sqlx::query_scalar(
        "SELECT json_extract(?1, '$.mold.id') WHERE json_valid(?1) \
         AND json_type(?1, '$.mold') = 'object'",
    )
    .bind(&job.spec)
    .fetch_optional(&mut **tx)
    .await?;
    if let Some(Some(m)) = mold {
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM molds WHERE id = ?")
            .bind(&m)
            .fetch_optional(&mut **tx)
            .await?;
        if exists.is_none() {
            return Err(StoreError::MoldGone {
                id: m,
                field: "mold.id".into(),
            });
        }
    }
    let now = now_ms();
    let id = new_id();
    sqlx::query(
        "INSERT INTO jobs (id, name, batch_id, status, priority, spec, exhaustive, \
         idempotency_key, attempts, max_attempts, run_after, created_at, updated_at, keep) \
         VALUES (?, ?, ?, 'queued', ?, ?, ?, ?, 0, ?, ?, ?, ?, ?)",
    )
    .bind(&id)
    .bind(&job.name)
    .bind(batch_id)
    .bind(job.priority)
    .bind(&job.spec)
    .bind(job.exhaustive)
    .bind(&job.idempotency_key)
    .bind(job.max_attempts)
    .bind(now)
    .bind(now)
    .bind(now)
    .bind(job.keep)
    .execute(&mut **tx)
    .await?;
    let row = sqlx::query_as::<_, JobRow>(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
        .bind(&id)
        .fetch_one(&mut **tx)
        .await?;
    Ok((row, true))
}

async fn find_by_key_in(
    conn: &mut sqlx::SqliteConnection,
    job: &NewJob,
) -> Result<Option<JobRow>, StoreError> {
    let Some(key) = &job.idempotency_key else {
        return Ok(None);
    };
    let existing: Option<(String, String, i64, bool)> =
        sqlx::query_as("SELECT id, spec, priority, exhaustive FROM jobs WHERE idempotency_key = ?")
            .bind(key)
            .fetch_optional(&mut *conn)
            .await?;
    let Some((id, spec, priority, exhaustive)) = existing else {
        return Ok(None);
    };
    // `keep` is not compared: it changes after submission (PUT / DELETE …/keep).
    let differs = if !same_json(&spec, &job.spec) {
        Some("request body")
    } else if priority != job.priority {
        Some("priority")
    } else if exhaustive != job.exhaustive {
        Some("exhaustive")
    } else {
        None
    };
    if let Some(differs) = differs {
        return Err(StoreError::IdempotencyConflict {
            key: key.clone(),
            differs,
        });
    }
    Ok(Some(
        sqlx::query_as::<_, JobRow>(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
            .bind(&id)
            .fetch_one(&mut *conn)
            .await?,
    ))
}

/// Whether two JSON texts hold the same value (key order and spacing aside).
fn same_json(a: &str, b: &str) -> bool {
    match (
        serde_json::from_str::<serde_json::Value>(a),
        serde_json::from_str::<serde_json::Value>(b),
    ) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// One stored monitoring decision.
#[derive(Clone, Debug, FromRow, serde::Serialize, utoipa::ToSchema)]
pub struct DecisionRow {
    pub id: i64,
    pub job_id: String,
    pub stage: i64,
    pub sequence: i64,
    /// `continue`, `correct`, `halt`, or `rejected` (an observation refused as bad input; `detail`
    /// names the field at fault).
    pub decision: String,
    pub reason: String,
    /// JSON text: errors, corrected grasps, cloud summary, latency.
    pub detail: String,
    /// `grpc` or `rest`.
    pub source: String,
    /// Unix time, ms.
    pub created_at: i64,
    /// The execution it was made in (none: a session of its own).
    pub execution_id: Option<String>,
}

/// A decision to store.
pub struct NewDecision<'a> {
    pub job_id: &'a str,
    /// The execution it was made in (none: a session of its own).
    pub execution_id: Option<&'a str>,
    pub stage: i64,
    pub sequence: i64,
    /// `continue`, `correct`, `halt` or `rejected`.
    pub decision: &'a str,
    pub reason: &'a str,
    /// JSON text.
    pub detail: &'a str,
    /// `grpc` or `rest`.
    pub source: &'a str,
}

/// What [`Store::insert_decision`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecisionStored {
    /// Stored; in a named execution, its observation count now.
    Stored { observations: Option<i64> },
    /// Not stored: the execution had judged `observations` observations, not the expected count.
    Stale { observations: i64 },
}

/// One stored execution of a plan.
#[derive(Clone, Debug, FromRow)]
pub struct ExecutionRow {
    pub execution_id: String,
    /// JSON text: `monitor::SessionState`.
    pub state: String,
    /// Observations judged in it (refused ones not counted).
    pub observations: i64,
    /// Unix time, ms.
    pub created_at: i64,
    pub updated_at: i64,
}

impl Store {
    /// Stores a decision and, when it was made in a named execution, the execution's session
    /// state (`None`: unchanged) and its observation count — in one transaction, so a resumed
    /// session never lacks a correction its history shows. With `expected` (the execution's
    /// observation count the judging session had taken up; 0: none stored), nothing is stored
    /// when the execution has moved on since (another stream or process judged in it): the
    /// answer is then [`DecisionStored::Stale`] and the caller judges again on the stored state.
    pub async fn insert_decision(
        &self,
        d: &NewDecision<'_>,
        state: Option<&str>,
        expected: Option<i64>,
    ) -> Result<DecisionStored, StoreError> {
        let now = now_ms();
        let mut tx = self.begin_write().await?;
        // A refused observation was not judged: it is in the history, not in the execution.
        let execution = d.execution_id.filter(|_| d.decision != "rejected");
        let mut count = None;
        if let Some(e) = execution {
            let stored: Option<i64> = sqlx::query_scalar(
                "SELECT observations FROM executions WHERE job_id = ? AND execution_id = ?",
            )
            .bind(d.job_id)
            .bind(e)
            .fetch_optional(&mut *tx)
            .await?;
            let stored = stored.unwrap_or(0);
            if expected.is_some_and(|x| x != stored) {
                tx.rollback().await?;
                return Ok(DecisionStored::Stale {
                    observations: stored,
                });
            }
            count = Some(stored + 1);
        }
        sqlx::query(
            "INSERT INTO decisions (job_id, stage, sequence, decision, reason, detail, source, \
             created_at, execution_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(d.job_id)
        .bind(d.stage)
        .bind(d.sequence)
        .bind(d.decision)
        .bind(d.reason)
        .bind(d.detail)
        .bind(d.source)
        .bind(now)
        .bind(d.execution_id)
        .execute(&mut *tx)
        .await?;
        if let Some(e) = execution {
            sqlx::query(
                "INSERT INTO executions (job_id, execution_id, state, observations, created_at, \
                 updated_at) VALUES (?1, ?2, COALESCE(?3, '{\"stages\":[]}'), 1, ?4, ?4) \
                 ON CONFLICT (job_id, execution_id) DO UPDATE SET \
                 state = COALESCE(?3, state), observations = observations + 1, updated_at = ?4",
            )
            .bind(d.job_id)
            .bind(e)
            .bind(state)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(DecisionStored::Stored {
            observations: count,
        })
    }

    /// How many observations execution `execution_id` of job `job_id` has judged (0: none
    /// stored).
    pub async fn execution_observations(
        &self,
        job_id: &str,
        execution_id: &str,
    ) -> Result<i64, StoreError> {
        let n: Option<i64> = sqlx::query_scalar(
            "SELECT observations FROM executions WHERE job_id = ? AND execution_id = ?",
        )
        .bind(job_id)
        .bind(execution_id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(n.unwrap_or(0))
    }

    /// An execution of a job's plan.
    pub async fn get_execution(
        &self,
        job_id: &str,
        execution_id: &str,
    ) -> Result<Option<ExecutionRow>, StoreError> {
        Ok(sqlx::query_as::<_, ExecutionRow>(
            "SELECT execution_id, state, observations, created_at, updated_at FROM executions \
             WHERE job_id = ? AND execution_id = ?",
        )
        .bind(job_id)
        .bind(execution_id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// A job's executions, oldest first (at most `limit`).
    pub async fn list_executions(
        &self,
        job_id: &str,
        limit: i64,
    ) -> Result<Vec<ExecutionRow>, StoreError> {
        Ok(sqlx::query_as::<_, ExecutionRow>(
            "SELECT execution_id, state, observations, created_at, updated_at FROM executions \
             WHERE job_id = ? ORDER BY created_at, execution_id LIMIT ?",
        )
        .bind(job_id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A job's decisions, oldest first (at most `limit`); only those of one execution when
    /// `execution_id` is given.
    pub async fn list_decisions(
        &self,
        job_id: &str,
        execution_id: Option<&str>,
        limit: i64,
    ) -> Result<Vec<DecisionRow>, StoreError> {
        Ok(sqlx::query_as::<_, DecisionRow>(
            "SELECT id, job_id, stage, sequence, decision, reason, detail, source, created_at, \
             execution_id FROM decisions WHERE job_id = ?1 \
             AND (?2 IS NULL OR execution_id = ?2) ORDER BY id LIMIT ?3",
        )
        .bind(job_id)
        .bind(execution_id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }
}
