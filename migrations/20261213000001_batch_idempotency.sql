-- Idempotent batch submits: a batch POSTed again with the same Idempotency-Key (an MES retrying
-- after a lost answer) returns the batch stored the first time instead of planning it twice.
-- `request` is the batch request as submitted (JSON text), compared on a re-submit.
ALTER TABLE batches ADD COLUMN idempotency_key TEXT;
ALTER TABLE batches ADD COLUMN request TEXT;
CREATE UNIQUE INDEX batches_idempotency_key ON batches (idempotency_key);
