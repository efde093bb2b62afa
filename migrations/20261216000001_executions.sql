-- Executions of a plan (one ply laid, observed on one or more Monitor streams or REST calls that
-- name it): what the monitoring session learnt beyond the plan — the executed grasps, the
-- corrected references, the believed material (JSON: `monitor::SessionState`) — so that an
-- observation naming the execution resumes it after a dropped stream or a server restart.
CREATE TABLE executions (
    job_id        TEXT NOT NULL REFERENCES jobs(id),
    execution_id  TEXT NOT NULL,
    state         TEXT NOT NULL,
    -- Observations judged in this execution.
    observations  INTEGER NOT NULL DEFAULT 0,
    created_at    INTEGER NOT NULL,
    updated_at    INTEGER NOT NULL,
    PRIMARY KEY (job_id, execution_id)
);

-- Which execution a decision was made in (NULL: none named, a session of its own).
ALTER TABLE decisions ADD COLUMN execution_id TEXT;

CREATE INDEX decisions_execution ON decisions (job_id, execution_id, id);
