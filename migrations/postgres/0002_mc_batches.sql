-- The sample blocks of split Monte Carlo solvers: a job's worker plans one row per block, any worker of any
-- process claims rows like jobs (SKIP LOCKED, leases fenced on `attempts`) and stores the block's moments, and
-- the job's worker folds them in block order. Same columns and meanings as migrations/sqlite/0003.
CREATE TABLE IF NOT EXISTS mc_batches (
    job_id           UUID NOT NULL REFERENCES jobs (id),
    solver           INTEGER NOT NULL,      -- the solver's index in the job's spec
    block            INTEGER NOT NULL,      -- samples [block * 8192, (block + 1) * 8192) of the solver's run
    status           TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    owner            TEXT,                  -- the worker that holds the block, or last held it
    lease_expires_at BIGINT,
    moments          BYTEA,                 -- the block's moments once done (store/codec.rs); dropped when the job ends
    error            TEXT,
    finished_at      BIGINT,
    PRIMARY KEY (job_id, solver, block)
);

CREATE INDEX IF NOT EXISTS mc_batches_open ON mc_batches (job_id, solver, block)
    WHERE status IN ('queued', 'running');

-- Planned blocks wake idle workers in every process, as queued jobs do.
CREATE TRIGGER mc_batches_queued_notify AFTER INSERT ON mc_batches
    FOR EACH STATEMENT EXECUTE FUNCTION gearuq_notify_queue();
