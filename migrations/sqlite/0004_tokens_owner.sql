-- Who may do what (docs/API.md): the principal that owns each job, and the API tokens. Same columns and
-- meanings as migrations/postgres/0003. Jobs queued before this migration belong to `anonymous`, the one
-- principal of `--auth none`.
ALTER TABLE jobs ADD COLUMN owner TEXT NOT NULL DEFAULT 'anonymous';

-- A principal's active jobs (its share of the queue) and its own lists.
CREATE INDEX IF NOT EXISTS jobs_owner_status ON jobs (owner, status, id);

-- `idem_key` now holds the principal and the client's key, `OWNER KEY` (neither may contain a space), so keys
-- are per principal while the column stays UNIQUE.

CREATE TABLE IF NOT EXISTS tokens (
    hash        TEXT PRIMARY KEY NOT NULL,     -- hex SHA-256 of the secret; the secret itself is never stored
    name        TEXT NOT NULL,                 -- the principal; several tokens may share one
    role        TEXT NOT NULL CHECK (role IN ('reader', 'submitter', 'admin')),
    created_at  INTEGER NOT NULL,
    expires_at  INTEGER,                       -- NULL: never
    revoked_at  INTEGER                        -- NULL: live
);

CREATE INDEX IF NOT EXISTS tokens_name ON tokens (name);
