-- Monitoring history: one row per observation judged (Monitor stream or REST), with the errors
-- that caused the decision and a summary of what the sensors saw. Times are Unix ms.
CREATE TABLE decisions (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id      TEXT NOT NULL REFERENCES jobs(id),
    stage       INTEGER NOT NULL,
    sequence    INTEGER NOT NULL,
    -- continue | correct | halt
    decision    TEXT NOT NULL CHECK (decision IN ('continue', 'correct', 'halt')),
    reason      TEXT NOT NULL,
    -- JSON: the per-quantity errors, corrected grasps, cloud summary, latency.
    detail      TEXT NOT NULL,
    source      TEXT NOT NULL,
    created_at  INTEGER NOT NULL
);

CREATE INDEX decisions_job ON decisions (job_id, id);
