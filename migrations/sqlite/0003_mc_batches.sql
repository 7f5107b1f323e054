-- The sample blocks of split Monte Carlo solvers: the job's worker plans one row per block, any worker claims
-- rows like jobs (leases fenced on `attempts`) and stores the block's moments, and the job's worker folds them
-- in block order. Same columns and meanings as migrations/postgres/0002.
CREATE TABLE IF NOT EXISTS mc_batches (
    job_id           TEXT NOT NULL REFERENCES jobs (id),
    solver           INTEGER NOT NULL,      -- the solver's index in the job's spec
    block            INTEGER NOT NULL,      -- samples [block * 8192, (block + 1) * 8192) of the solver's run
    status           TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    owner            TEXT,                  -- the worker that holds the block, or last held it
    lease_expires_at INTEGER,
    moments          BLOB,                  -- the block's moments once done (store/codec.rs); dropped when the job ends
    error            TEXT,
    finished_at      INTEGER,
    PRIMARY KEY (job_id, solver, block)
);

CREATE INDEX IF NOT EXISTS mc_batches_open ON mc_batches (job_id, solver, block)
    WHERE status IN ('queued', 'running');
