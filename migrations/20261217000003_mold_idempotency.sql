-- Idempotent mold uploads: an upload POSTed again with the same Idempotency-Key (an MES retrying
-- after a lost answer) returns the mold stored the first time instead of storing a copy. A
-- re-upload matches when its bytes, format, unit and name are the stored ones.
ALTER TABLE molds ADD COLUMN idempotency_key TEXT;
CREATE UNIQUE INDEX molds_idempotency_key ON molds (idempotency_key);
