-- A job kept out of automatic retention (`retain_finished_s`): a plan production still uses,
-- fetched but not monitored, stays however long nobody judges an observation against it. Set
-- at submit (`keep`) or later (PUT / DELETE /v1/jobs/{id}/keep); an explicit DELETE still
-- deletes it.
ALTER TABLE jobs ADD COLUMN keep INTEGER NOT NULL DEFAULT 0;
