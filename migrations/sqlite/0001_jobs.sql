-- Jobs and their results. Times are Unix milliseconds (UTC).
CREATE TABLE IF NOT EXISTS jobs (
    id              TEXT PRIMARY KEY NOT NULL,      -- UUID v7, so id order is submission order
    name            TEXT,
    spec            TEXT NOT NULL,                  -- normalised spec JSON
    status          TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    progress        REAL NOT NULL DEFAULT 0,
    attempts        INTEGER NOT NULL DEFAULT 0,     -- claims so far; the fence of every worker write
    max_attempts    INTEGER NOT NULL,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    lease_owner     TEXT,
    lease_expires_at INTEGER,
    idem_key        TEXT UNIQUE,
    idem_hash       TEXT,
    idem_expires_at INTEGER,
    created_at      INTEGER NOT NULL,
    started_at      INTEGER,
    finished_at     INTEGER,
    error           TEXT
);

CREATE INDEX IF NOT EXISTS jobs_status_id ON jobs (status, id);

CREATE TABLE IF NOT EXISTS results (
    job_id      TEXT PRIMARY KEY NOT NULL REFERENCES jobs (id),
    meta        TEXT NOT NULL,     -- JSON: the result without its arrays, and each array's length
    data        BLOB NOT NULL,     -- deflate of little-endian f64 arrays, in the order meta lists them
    created_at  INTEGER NOT NULL
);
