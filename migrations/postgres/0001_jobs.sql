-- Jobs and their results on PostgreSQL: the same columns and meanings as migrations/sqlite, so the two
-- adapters share their SQL's logic. Times are Unix milliseconds (UTC), as in SQLite.
CREATE TABLE IF NOT EXISTS jobs (
    id               UUID PRIMARY KEY,               -- UUID v7, so id order is submission order
    name             TEXT,
    spec             TEXT NOT NULL,                  -- normalised spec JSON
    status           TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    progress         DOUBLE PRECISION NOT NULL DEFAULT 0,
    attempts         INTEGER NOT NULL DEFAULT 0,     -- claims so far; the fence of every worker write
    max_attempts     INTEGER NOT NULL,
    cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    lease_owner      TEXT,
    lease_expires_at BIGINT,
    idem_key         TEXT UNIQUE,
    idem_hash        TEXT,
    idem_expires_at  BIGINT,
    created_at       BIGINT NOT NULL,
    started_at       BIGINT,
    finished_at      BIGINT,
    error            TEXT
);

CREATE INDEX IF NOT EXISTS jobs_status_id ON jobs (status, id);
-- The queue itself: claims take its first unlocked row, and the depth check counts it. There is no counter
-- row as in SQLite: every worker process would queue on that one row's lock.
CREATE INDEX IF NOT EXISTS jobs_queued ON jobs (id) WHERE status = 'queued';

CREATE TABLE IF NOT EXISTS results (
    job_id      UUID PRIMARY KEY REFERENCES jobs (id),
    meta        TEXT NOT NULL,     -- JSON: the result without its arrays, and each array's length
    data        BYTEA NOT NULL,    -- deflate of little-endian f64 arrays, in the order meta lists them
    created_at  BIGINT NOT NULL
);

-- Wakes idle workers in every process (LISTEN gearuq_queue) whenever a job enters the queue: a submission,
-- a requeue at shutdown, or a reclaimed lease. PostgreSQL folds identical notifications of one transaction.
CREATE OR REPLACE FUNCTION gearuq_notify_queue() RETURNS trigger AS $$
BEGIN
    PERFORM pg_notify('gearuq_queue', '');
    RETURN NULL;
END;
$$ LANGUAGE plpgsql;

CREATE TRIGGER jobs_queued_notify AFTER INSERT OR UPDATE OF status ON jobs
    FOR EACH ROW WHEN (NEW.status = 'queued') EXECUTE FUNCTION gearuq_notify_queue();
