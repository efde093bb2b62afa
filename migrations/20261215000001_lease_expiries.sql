-- A killed server is not a failed attempt: a running job whose lease expired (its worker died
-- with the process) is claimed again without spending one of its `max_attempts`; this counts
-- how often that happened, and a job whose worker dies `max_lease_expiries` times (one that
-- brings the server down itself, e.g. out of memory) fails instead of being claimed again.
ALTER TABLE jobs ADD COLUMN lease_expiries INTEGER NOT NULL DEFAULT 0;
