-- Refused observations belong to the monitoring history too: `decision` may be 'rejected' (the
-- observation could not be judged — bad data, a stage or a robot that does not exist; `detail`
-- names the field at fault). SQLite cannot change a CHECK constraint in place, so the table is
-- rebuilt with every stored row (ids included) copied over.
CREATE TABLE decisions_new (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id      TEXT NOT NULL REFERENCES jobs(id),
    stage       INTEGER NOT NULL,
    sequence    INTEGER NOT NULL,
    -- continue | correct | halt | rejected
    decision    TEXT NOT NULL CHECK (decision IN ('continue', 'correct', 'halt', 'rejected')),
    reason      TEXT NOT NULL,
    -- JSON: the per-quantity errors, corrected grasps, cloud summary, latency; for a rejected
    -- observation the field at fault and the latency.
    detail      TEXT NOT NULL,
    source      TEXT NOT NULL,
    created_at  INTEGER NOT NULL
);

INSERT INTO decisions_new (id, job_id, stage, sequence, decision, reason, detail, source, created_at)
    SELECT id, job_id, stage, sequence, decision, reason, detail, source, created_at FROM decisions;

DROP TABLE decisions;

ALTER TABLE decisions_new RENAME TO decisions;

CREATE INDEX decisions_job ON decisions (job_id, id);
