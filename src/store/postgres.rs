//! The PostgreSQL adapter: one database shared by any number of API and worker processes.
//!
//! It keeps the SQLite adapter's semantics statement for statement (same columns, same fencing on
//! `attempts`), and differs where many processes meet: claims lock their row with `FOR UPDATE SKIP LOCKED`
//! so concurrent workers never wait on or double-claim one job, submissions with one idempotency key are
//! serialised by a transaction-scoped advisory lock, and a trigger `NOTIFY`s `gearuq_queue` whenever a job
//! enters the queue, which `PostgresStore::queue_wakeups` turns into wake-ups for idle workers.

use std::time::Duration;

use futures::stream::BoxStream;
use sqlx::postgres::{PgConnectOptions, PgListener, PgPool, PgPoolOptions, PgQueryResult, PgRow};
use sqlx::{Postgres, Row};
use uuid::Uuid;

use super::common::{self, parse_spec_column, Engine, SubmitSql};
use super::{
    codec, from_ms, now_ms, Backend, BatchClaim, BatchKey, BatchSummary, Claim, Counts, Job, JobPage, JobStatus, Lease,
    NewJob, Reclaim, StoreError, Submitted,
};
use crate::jobs::JobResult;

/// Columns of a [`Job`], in the order [`job_from_row`] reads them.
const JOB_COLUMNS: &str =
    "id, name, spec, status, progress, attempts, max_attempts, cancel_requested, created_at, started_at, finished_at, error,
     owner";

/// The channel the queue trigger notifies (see `migrations/postgres/0001_jobs.sql`).
pub const QUEUE_CHANNEL: &str = "gearuq_queue";

/// An idempotent submission's statements. The insert adds a queued job from binds $1 to $8 while fewer than
/// $9 jobs are queued. Two submitters may both pass the check at once, so the depth limit can be overshot by
/// the number of concurrent submissions; it is a back-pressure signal, not an invariant, and a shared counter
/// row would serialise every status change. Two processes submitting one key at once: the second waits on the
/// key's advisory lock, then sees the first's job.
const SUBMIT: SubmitSql = SubmitSql {
    insert: "INSERT INTO jobs (id, name, spec, status, max_attempts, idem_key, idem_hash, idem_expires_at, created_at, owner)
     SELECT $1, $2, $3, 'queued', $4, $5, $6, $7, $8, $10
     WHERE (SELECT COUNT(*) FROM jobs WHERE status = 'queued') < $9
     AND ($11::bigint IS NULL OR (SELECT COUNT(*) FROM jobs WHERE owner = $10 AND status IN ('queued', 'running')) < $11)",
    count_active: "SELECT COUNT(*) FROM jobs WHERE owner = $1 AND status IN ('queued', 'running')",
    lock_key: Some("SELECT pg_advisory_xact_lock(hashtextextended($1, 0))"),
    find_key: "SELECT id, idem_hash, idem_expires_at FROM jobs WHERE idem_key = $1",
    free_key: "UPDATE jobs SET idem_key = NULL, idem_hash = NULL, idem_expires_at = NULL WHERE id = $1",
};

/// How long a session may sit inside a transaction waiting for its client before the server ends it. Every
/// transaction here runs its statements back to back, so a session that idles this long belongs to a process
/// that stalled mid-transaction (stopped, swapped out, partitioned). Its row locks would otherwise block every
/// other process's reclaim of that process's own expired lease for as long as it stays stalled.
const IDLE_IN_TRANSACTION_TIMEOUT: &str = "5s";

/// The block `($1, $2, $3)` held at attempt `$4`; the statements bind their own values from `$5`.
const BATCH_HELD: &str = "job_id = $1 AND solver = $2 AND block = $3 AND attempts = $4 AND status = 'running'";
/// The block's job still runs and wants its blocks.
const BATCH_JOB_RUNS: &str =
    "EXISTS (SELECT 1 FROM jobs j WHERE j.id = mc_batches.job_id AND j.status = 'running' AND NOT j.cancel_requested)";

/// Frees the stored block moments of job `$1` once it has ended (the rows stay: who ran which block).
const DROP_BATCH_MOMENTS: &str = "UPDATE mc_batches SET moments = NULL WHERE job_id = $1 AND moments IS NOT NULL";
/// Frees the block moments of every ended job (jobs cancelled while queued, or given up by a reclaim).
const SWEEP_BATCH_MOMENTS: &str = "UPDATE mc_batches SET moments = NULL WHERE moments IS NOT NULL
     AND job_id IN (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled'))";

/// How the store connects to the database at `url`: as the URL says, and with the session settings above.
pub fn connect_options(url: &str) -> Result<PgConnectOptions, StoreError> {
    let options: PgConnectOptions = url.parse()?;
    Ok(options.options([("idle_in_transaction_session_timeout", IDLE_IN_TRANSACTION_TIMEOUT)]))
}

/// A job store on one PostgreSQL database.
#[derive(Clone)]
pub struct PostgresStore {
    pub(super) pool: PgPool,
}

impl PostgresStore {
    /// Connects to and migrates the database at `url` (`postgres://...`). Migrations take PostgreSQL's
    /// advisory lock, so processes starting together apply them once.
    pub async fn open(url: &str) -> Result<PostgresStore, StoreError> {
        let pool = PgPoolOptions::new()
            .max_connections(8)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(connect_options(url)?)
            .await?;
        sqlx::migrate!("./migrations/postgres").run(&pool).await?;
        Ok(PostgresStore { pool })
    }

    async fn ping_db(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    async fn get_job(&self, id: Uuid) -> Result<Option<Job>, StoreError> {
        let row = sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| job_from_row(&r)).transpose()
    }

    async fn submit_job(&self, new: NewJob) -> Result<Submitted, StoreError> {
        common::submit(&self.pool, &SUBMIT, new, |id| self.get_job(id)).await
    }

    async fn list_jobs(
        &self,
        before: Option<Uuid>,
        limit: u32,
        status: Option<JobStatus>,
        owner: Option<&str>,
    ) -> Result<JobPage, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE ($1::uuid IS NULL OR id < $1) AND ($2::text IS NULL OR status = $2)
             AND ($4::text IS NULL OR owner = $4) ORDER BY id DESC LIMIT $3"
        ))
        .bind(before)
        .bind(status.map(JobStatus::as_str))
        .bind(limit as i64 + 1)
        .bind(owner)
        .fetch_all(&self.pool)
        .await?;
        let jobs = rows.iter().map(job_from_row).collect::<Result<Vec<_>, _>>()?;
        Ok(common::page(jobs, limit))
    }

    async fn cancel_job(&self, id: Uuid) -> Result<Option<Job>, StoreError> {
        let mut tx = self.pool.begin().await?;
        sqlx::query("UPDATE jobs SET status = 'cancelled', finished_at = $1 WHERE id = $2 AND status = 'queued'")
            .bind(now_ms())
            .bind(id)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET cancel_requested = TRUE WHERE id = $1 AND status = 'running'")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        self.get_job(id).await
    }

    async fn delete_job(&self, id: Uuid) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        // The row lock orders this with a worker's fenced writes (which lock the row too): a completion that
        // commits first has its result deleted here; one that comes after finds no row.
        let found =
            sqlx::query("SELECT 1 FROM jobs WHERE id = $1 FOR UPDATE").bind(id).fetch_optional(&mut *tx).await?;
        if found.is_none() {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query("DELETE FROM mc_batches WHERE job_id = $1").bind(id).execute(&mut *tx).await?;
        sqlx::query("DELETE FROM results WHERE job_id = $1").bind(id).execute(&mut *tx).await?;
        sqlx::query("DELETE FROM jobs WHERE id = $1").bind(id).execute(&mut *tx).await?;
        tx.commit().await?;
        Ok(true)
    }

    async fn purge_finished_jobs(&self, before_ms: i64, limit: u32) -> Result<u64, StoreError> {
        // One statement: SKIP LOCKED lets purges in several processes take disjoint batches, and the foreign
        // keys are checked at its end, once the children are gone.
        let done = sqlx::query(
            "WITH doomed AS (
                 SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') AND finished_at < $1
                 ORDER BY id LIMIT $2 FOR UPDATE SKIP LOCKED),
             blocks AS (DELETE FROM mc_batches WHERE job_id IN (SELECT id FROM doomed)),
             results AS (DELETE FROM results WHERE job_id IN (SELECT id FROM doomed))
             DELETE FROM jobs WHERE id IN (SELECT id FROM doomed)",
        )
        .bind(before_ms)
        .bind(limit as i64)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected())
    }

    async fn claim_job(&self, owner: &str, lease: Duration) -> Result<Option<Claim>, StoreError> {
        let now = now_ms();
        // SKIP LOCKED: a worker passes over the row another worker is claiming instead of waiting for it. The
        // outer `status = 'queued'` makes a row claimed in between (re-checked after the lock) no match.
        let row = sqlx::query(
            "UPDATE jobs SET status = 'running', attempts = attempts + 1, lease_owner = $1, lease_expires_at = $2,
                 started_at = $3, progress = 0, error = NULL
             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' ORDER BY id LIMIT 1 FOR UPDATE SKIP LOCKED)
                 AND status = 'queued'
             RETURNING id, attempts, spec",
        )
        .bind(owner)
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let spec: String = row.try_get(2)?;
        Ok(Some(Claim {
            id: row.try_get(0)?,
            attempt: row.try_get::<i32, _>(1)? as u32,
            spec: parse_spec_column(&spec)?,
        }))
    }

    async fn heartbeat_job(&self, id: Uuid, attempt: u32, progress: f64, lease: Duration) -> Result<Lease, StoreError> {
        let row = sqlx::query(
            "UPDATE jobs SET progress = $1, lease_expires_at = $2
             WHERE id = $3 AND attempts = $4 AND status = 'running' RETURNING cancel_requested",
        )
        .bind(progress.clamp(0.0, 1.0))
        .bind(now_ms() + lease.as_millis() as i64)
        .bind(id)
        .bind(attempt as i32)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match row {
            None => Lease::Lost,
            Some(r) if r.try_get::<bool, _>(0)? => Lease::CancelRequested,
            Some(_) => Lease::Held,
        })
    }

    async fn complete_job(&self, id: Uuid, attempt: u32, result: &JobResult) -> Result<bool, StoreError> {
        let (meta, data) = codec::encode(result)?;
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let done = sqlx::query(
            "UPDATE jobs SET status = 'succeeded', progress = 1, finished_at = $1, lease_owner = NULL,
                 lease_expires_at = NULL, error = NULL
             WHERE id = $2 AND attempts = $3 AND status = 'running'",
        )
        .bind(now)
        .bind(id)
        .bind(attempt as i32)
        .execute(&mut *tx)
        .await?;
        if done.rows_affected() == 0 {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query(
            "INSERT INTO results (job_id, meta, data, created_at) VALUES ($1, $2, $3, $4)
             ON CONFLICT (job_id) DO UPDATE SET meta = EXCLUDED.meta, data = EXCLUDED.data,
                 created_at = EXCLUDED.created_at",
        )
        .bind(id)
        .bind(meta)
        .bind(data)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        sqlx::query(DROP_BATCH_MOMENTS).bind(id).execute(&mut *tx).await?;
        tx.commit().await?;
        Ok(true)
    }

    async fn finish_job(
        &self,
        id: Uuid,
        attempt: u32,
        status: JobStatus,
        error: Option<&str>,
    ) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE jobs SET status = $1, error = $2, finished_at = $3, lease_owner = NULL, lease_expires_at = NULL
             WHERE id = $4 AND attempts = $5 AND status = 'running'",
        )
        .bind(status.as_str())
        .bind(error)
        .bind(now_ms())
        .bind(id)
        .bind(attempt as i32)
        .execute(&self.pool)
        .await?;
        if done.rows_affected() == 1 {
            sqlx::query(DROP_BATCH_MOMENTS).bind(id).execute(&self.pool).await?;
        }
        Ok(done.rows_affected() == 1)
    }

    async fn requeue_job(&self, id: Uuid, attempt: u32) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE jobs SET status = CASE WHEN cancel_requested THEN 'cancelled' ELSE 'queued' END,
                 finished_at = CASE WHEN cancel_requested THEN $3 ELSE NULL END,
                 attempts = attempts - 1, progress = 0, started_at = NULL, lease_owner = NULL, lease_expires_at = NULL
             WHERE id = $1 AND attempts = $2 AND status = 'running'",
        )
        .bind(id)
        .bind(attempt as i32)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    async fn reclaim_jobs(&self, which: Reclaim) -> Result<u64, StoreError> {
        let all = which.takes_live_leases();
        let now = now_ms();
        let stale = "status = 'running' AND ($1 OR lease_expires_at IS NULL OR lease_expires_at < $2)";
        let mut tx = self.pool.begin().await?;
        let cancelled = sqlx::query(&format!(
            "UPDATE jobs SET status = 'cancelled', finished_at = $2, lease_owner = NULL, lease_expires_at = NULL
             WHERE {stale} AND cancel_requested"
        ))
        .bind(all)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let failed = sqlx::query(&format!(
            "UPDATE jobs SET status = 'failed', finished_at = $2, lease_owner = NULL, lease_expires_at = NULL,
                 error = 'gave up after ' || attempts || ' attempts: the worker stopped before finishing'
             WHERE {stale} AND attempts >= max_attempts"
        ))
        .bind(all)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let requeued = sqlx::query(&format!(
            "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, lease_owner = NULL,
                 lease_expires_at = NULL
             WHERE {stale}"
        ))
        .bind(all)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        // Blocks: claims take expired ones directly; at start-up (`Reclaim::All`) nothing of this store's runs.
        sqlx::query(
            "UPDATE mc_batches SET status = 'queued', owner = NULL, lease_expires_at = NULL
             WHERE status = 'running' AND ($1 OR lease_expires_at < $2)",
        )
        .bind(all)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        sqlx::query(SWEEP_BATCH_MOMENTS).execute(&mut *tx).await?;
        tx.commit().await?;
        Ok(cancelled.rows_affected() + failed.rows_affected() + requeued.rows_affected())
    }

    async fn load_result(&self, id: Uuid) -> Result<Option<JobResult>, StoreError> {
        let row =
            sqlx::query("SELECT meta, data FROM results WHERE job_id = $1").bind(id).fetch_optional(&self.pool).await?;
        let Some(row) = row else { return Ok(None) };
        common::decode_off_thread(row.try_get(0)?, row.try_get(1)?).await
    }

    async fn count_jobs(&self) -> Result<Counts, StoreError> {
        let rows = sqlx::query("SELECT status, COUNT(*) FROM jobs GROUP BY status").fetch_all(&self.pool).await?;
        Ok(common::status_counts::<Postgres>(&rows)?)
    }

    async fn plan_job_batches(&self, job: Uuid, attempt: u32, solver: u32, blocks: u64) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        let ours = sqlx::query("SELECT 1 FROM jobs WHERE id = $1 AND attempts = $2 AND status = 'running' FOR SHARE")
            .bind(job)
            .bind(attempt as i32)
            .fetch_optional(&mut *tx)
            .await?;
        if ours.is_none() {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query(
            "INSERT INTO mc_batches (job_id, solver, block, status)
             SELECT $1, $2, g, 'queued' FROM generate_series(0, $3 - 1) AS g
             ON CONFLICT (job_id, solver, block) DO NOTHING",
        )
        .bind(job)
        .bind(solver as i32)
        .bind(blocks as i32)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    async fn claim_job_batch(
        &self,
        owner: &str,
        lease: Duration,
        job: Option<Uuid>,
    ) -> Result<Option<BatchClaim>, StoreError> {
        let now = now_ms();
        // As claim_job: SKIP LOCKED passes over a block another worker is claiming; the outer condition
        // re-checks the row after the lock.
        let row = sqlx::query(
            "UPDATE mc_batches SET status = 'running', attempts = attempts + 1, owner = $1, lease_expires_at = $2,
                 error = NULL
             WHERE (job_id, solver, block) = (
                 SELECT b.job_id, b.solver, b.block FROM mc_batches b JOIN jobs j ON j.id = b.job_id
                 WHERE (b.status = 'queued' OR (b.status = 'running' AND b.lease_expires_at < $3))
                     AND j.status = 'running' AND NOT j.cancel_requested AND b.attempts < j.max_attempts
                     AND ($4::uuid IS NULL OR b.job_id = $4)
                 ORDER BY b.job_id, b.solver, b.block LIMIT 1 FOR UPDATE OF b SKIP LOCKED)
                 AND (status = 'queued' OR (status = 'running' AND lease_expires_at < $3))
             RETURNING job_id, solver, block, attempts",
        )
        .bind(owner)
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .bind(job)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let key = BatchKey {
            job: row.try_get(0)?,
            solver: row.try_get::<i32, _>(1)? as u32,
            block: row.try_get::<i32, _>(2)? as u64,
        };
        let spec: String =
            sqlx::query_scalar("SELECT spec FROM jobs WHERE id = $1").bind(key.job).fetch_one(&self.pool).await?;
        Ok(Some(BatchClaim { key, attempt: row.try_get::<i32, _>(3)? as u32, spec: parse_spec_column(&spec)? }))
    }

    async fn heartbeat_job_batch(&self, key: BatchKey, attempt: u32, lease: Duration) -> Result<Lease, StoreError> {
        let done = sqlx::query(&format!(
            "UPDATE mc_batches SET lease_expires_at = $5 WHERE {BATCH_HELD} AND {BATCH_JOB_RUNS}"
        ))
        .bind(key.job)
        .bind(key.solver as i32)
        .bind(key.block as i32)
        .bind(attempt as i32)
        .bind(now_ms() + lease.as_millis() as i64)
        .execute(&self.pool)
        .await?;
        Ok(if done.rows_affected() == 1 { Lease::Held } else { Lease::Lost })
    }

    async fn finish_job_batch(
        &self,
        key: BatchKey,
        attempt: u32,
        outcome: Result<Vec<u8>, &str>,
    ) -> Result<bool, StoreError> {
        let (status, data, error) = match outcome {
            Ok(data) => ("done", Some(data), None),
            Err(error) => ("failed", None, Some(error)),
        };
        // Moments only while the job runs (nobody would fold them); a failure is kept, as it says why.
        let done = sqlx::query(&format!(
            "UPDATE mc_batches SET status = $5, moments = $6, error = $7, finished_at = $8, lease_expires_at = NULL
             WHERE {BATCH_HELD} AND ($5 = 'failed' OR {BATCH_JOB_RUNS})"
        ))
        .bind(key.job)
        .bind(key.solver as i32)
        .bind(key.block as i32)
        .bind(attempt as i32)
        .bind(status)
        .bind(data)
        .bind(error)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    async fn release_job_batch(&self, key: BatchKey, attempt: u32) -> Result<bool, StoreError> {
        let done = sqlx::query(&format!(
            "UPDATE mc_batches SET status = 'queued', attempts = attempts - 1, owner = NULL, lease_expires_at = NULL
             WHERE {BATCH_HELD}"
        ))
        .bind(key.job)
        .bind(key.solver as i32)
        .bind(key.block as i32)
        .bind(attempt as i32)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    async fn summarize_batches(&self, job: Uuid, solver: u32) -> Result<BatchSummary, StoreError> {
        let rows = sqlx::query(
            "SELECT b.block, b.status, b.attempts, b.lease_expires_at, b.error, j.max_attempts
             FROM mc_batches b JOIN jobs j ON j.id = b.job_id WHERE b.job_id = $1 AND b.solver = $2",
        )
        .bind(job)
        .bind(solver as i32)
        .fetch_all(&self.pool)
        .await?;
        Ok(super::summarize(&common::batch_rows::<Postgres>(&rows)?, now_ms()))
    }

    async fn load_batch_data(&self, key: BatchKey) -> Result<Option<Vec<u8>>, StoreError> {
        let data: Option<Option<Vec<u8>>> = sqlx::query_scalar(
            "SELECT moments FROM mc_batches WHERE job_id = $1 AND solver = $2 AND block = $3 AND status = 'done'",
        )
        .bind(key.job)
        .bind(key.solver as i32)
        .bind(key.block as i32)
        .fetch_optional(&self.pool)
        .await?;
        Ok(data.flatten())
    }

    /// A stream that yields whenever a job enters the queue, from any process. On a lost connection it yields
    /// once (so the worker looks at the queue) and listens again after a pause; polling covers the gap.
    fn queue_wakeups(&self) -> BoxStream<'static, ()> {
        let pool = self.pool.clone();
        Box::pin(futures::stream::unfold(None::<PgListener>, move |listener| {
            let pool = pool.clone();
            async move {
                let mut listener = match listener {
                    Some(l) => l,
                    None => match listen(&pool).await {
                        Ok(l) => l,
                        Err(e) => {
                            tracing::warn!(error = %e, "LISTEN {QUEUE_CHANNEL} failed; polling until it works");
                            tokio::time::sleep(Duration::from_secs(1)).await;
                            return Some(((), None));
                        }
                    },
                };
                match listener.recv().await {
                    Ok(_) => Some(((), Some(listener))),
                    Err(e) => {
                        tracing::warn!(error = %e, "the LISTEN connection failed; reconnecting");
                        tokio::time::sleep(Duration::from_secs(1)).await;
                        Some(((), None))
                    }
                }
            }
        }))
    }
}

async fn listen(pool: &PgPool) -> Result<PgListener, sqlx::Error> {
    let mut listener = PgListener::connect_with(pool).await?;
    listener.listen(QUEUE_CHANNEL).await?;
    Ok(listener)
}

impl_job_store!(
    PostgresStore,
    Backend::Postgres,
    fn wakeups(&self) -> Option<BoxStream<'static, ()>> {
        Some(self.queue_wakeups())
    }
);

impl Engine for Postgres {
    type Id = Uuid;
    type Int = i32;
    fn id(id: Uuid) -> Uuid {
        id
    }
    fn job_id(id: Uuid) -> Result<Uuid, StoreError> {
        Ok(id)
    }
    fn int(n: u32) -> i32 {
        n as i32
    }
    const BEGIN_WRITE: &'static str = "BEGIN";
    fn rows_affected(done: &PgQueryResult) -> u64 {
        done.rows_affected()
    }
}

fn job_from_row(row: &PgRow) -> Result<Job, StoreError> {
    let status: String = row.try_get(3)?;
    let spec: String = row.try_get(2)?;
    Ok(Job {
        id: row.try_get(0)?,
        name: row.try_get(1)?,
        spec: parse_spec_column(&spec)?,
        status: JobStatus::parse(&status).ok_or_else(|| StoreError::Corrupt(format!("status {status}")))?,
        progress: row.try_get(4)?,
        attempts: row.try_get::<i32, _>(5)? as u32,
        max_attempts: row.try_get::<i32, _>(6)? as u32,
        cancel_requested: row.try_get(7)?,
        created_at: from_ms(row.try_get(8)?),
        started_at: row.try_get::<Option<i64>, _>(9)?.map(from_ms),
        finished_at: row.try_get::<Option<i64>, _>(10)?.map(from_ms),
        error: row.try_get(11)?,
        owner: row.try_get(12)?,
    })
}
