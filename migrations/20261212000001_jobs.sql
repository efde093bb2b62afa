-- The durable job queue, uploaded molds, batches and finished plans. Times are Unix ms.

CREATE TABLE molds (
    id          TEXT PRIMARY KEY,
    name        TEXT NOT NULL,
    -- The mesh as uploaded, with its format (stl | obj | ply) and length unit (m | cm | mm | in).
    format      TEXT NOT NULL,
    unit        TEXT NOT NULL,
    bytes       BLOB NOT NULL,
    vertices    INTEGER NOT NULL,
    triangles   INTEGER NOT NULL,
    created_at  INTEGER NOT NULL
);

CREATE TABLE batches (
    id          TEXT PRIMARY KEY,
    name        TEXT NOT NULL,
    created_at  INTEGER NOT NULL
);

CREATE TABLE jobs (
    id               TEXT PRIMARY KEY,
    name             TEXT NOT NULL,
    batch_id         TEXT REFERENCES batches(id),
    status           TEXT NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    -- Higher runs first.
    priority         INTEGER NOT NULL DEFAULT 0,
    -- The JOB document as submitted (JSON text).
    spec             TEXT NOT NULL,
    exhaustive       INTEGER NOT NULL DEFAULT 0,
    idempotency_key  TEXT UNIQUE,
    attempts         INTEGER NOT NULL DEFAULT 0,
    max_attempts     INTEGER NOT NULL,
    -- Not claimable before this time (retry backoff).
    run_after        INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_at INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    -- Latest progress (JSON), written with the heartbeat.
    progress         TEXT,
    error_kind       TEXT,
    error            TEXT,
    -- Machine-readable detail of a failure (JSON), e.g. the no-plan report.
    error_detail     TEXT,
    created_at       INTEGER NOT NULL,
    started_at       INTEGER,
    finished_at      INTEGER,
    updated_at       INTEGER NOT NULL
);

CREATE INDEX jobs_claim ON jobs (status, priority DESC, run_after, created_at);
CREATE INDEX jobs_created ON jobs (created_at, id);
CREATE INDEX jobs_batch ON jobs (batch_id);

CREATE TABLE plans (
    job_id      TEXT PRIMARY KEY REFERENCES jobs(id),
    -- PLAN.json, exactly as `layup plan --out` writes it.
    plan        TEXT NOT NULL,
    created_at  INTEGER NOT NULL
);
