//! The SQLite adapter: WAL, one writer connection (so writers queue in-process instead of meeting
//! "database is locked"), a separate read pool, embedded migrations run at start-up.

use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteAutoVacuum, SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteQueryResult,
    SqliteRow, SqliteSynchronous,
};
use sqlx::{Connection, Row, Sqlite};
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

/// An idempotent submission's statements. The insert adds a queued job from binds ?1 to ?8 while the
/// `counters` row (kept by triggers) says fewer than ?9 are queued; the single writer serialises submissions,
/// so a key needs no lock of its own.
const SUBMIT: SubmitSql = SubmitSql {
    insert: "INSERT INTO jobs (id, name, spec, status, max_attempts, idem_key, idem_hash, idem_expires_at, created_at, owner)
     SELECT ?1, ?2, ?3, 'queued', ?4, ?5, ?6, ?7, ?8, ?10 WHERE (SELECT value FROM counters WHERE name = 'queued') < ?9
     AND (?11 IS NULL OR (SELECT COUNT(*) FROM jobs WHERE owner = ?10 AND status IN ('queued', 'running')) < ?11)",
    count_active: "SELECT COUNT(*) FROM jobs WHERE owner = ? AND status IN ('queued', 'running')",
    lock_key: None,
    find_key: "SELECT id, idem_hash, idem_expires_at FROM jobs WHERE idem_key = ?",
    free_key: "UPDATE jobs SET idem_key = NULL, idem_hash = NULL, idem_expires_at = NULL WHERE id = ?",
};

/// The block `(?1, ?2, ?3)` held at attempt `?4`; the statements bind their own values from `?5`.
const BATCH_HELD: &str = "job_id = ?1 AND solver = ?2 AND block = ?3 AND attempts = ?4 AND status = 'running'";
/// The block's job still runs and wants its blocks.
const BATCH_JOB_RUNS: &str =
    "EXISTS (SELECT 1 FROM jobs j WHERE j.id = mc_batches.job_id AND j.status = 'running' AND j.cancel_requested = 0)";
/// Frees the stored block moments of job `?1` once it has ended (the rows stay: who ran which block).
const DROP_BATCH_MOMENTS: &str = "UPDATE mc_batches SET moments = NULL WHERE job_id = ?1 AND moments IS NOT NULL";
/// Frees the block moments of every ended job (jobs cancelled while queued, or given up by a reclaim).
const SWEEP_BATCH_MOMENTS: &str = "UPDATE mc_batches SET moments = NULL WHERE moments IS NOT NULL
     AND job_id IN (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled'))";

/// At most `?2` finished jobs that ended before `?1`, oldest first: one purge batch. Run three times in one
/// transaction of the single writer, it names the same rows each time.
const PURGE_BATCH: &str =
    "SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') AND finished_at < ?1
     ORDER BY id LIMIT ?2";

/// A job store on one SQLite file.
#[derive(Clone)]
pub struct SqliteStore {
    pub(super) writer: SqlitePool,
    pub(super) reader: SqlitePool,
}

impl SqliteStore {
    /// Opens (creating if missing) and migrates the database at `url` (`sqlite://PATH`).
    pub async fn open(url: &str) -> Result<SqliteStore, StoreError> {
        let options = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(30))
            .foreign_keys(true);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            // Writers wait for the single connection; under a burst of submissions that is the queue.
            .acquire_timeout(Duration::from_secs(120))
            // A statement that fails with SQLITE_FULL may roll its transaction back inside SQLite; sqlx's
            // rollback then fails and its transaction count stays at 1, so the next `BEGIN IMMEDIATE` would be
            // refused ("non-zero transaction depth"). Such a connection is replaced rather than reused
            // (`service_storage_faults`).
            .before_acquire(|conn, _| Box::pin(async move { Ok(!conn.is_in_transaction()) }))
            // Freed pages go back to the file system after a purge (`PRAGMA incremental_vacuum`). This only
            // takes effect on a new database file; an older one needs `VACUUM` once (docs/SERVICE.md). Only the
            // writer sets it: setting it opens a write transaction, which on a reader's connect would take the
            // write lock from under the writer's transactions.
            .connect_with(options.clone().auto_vacuum(SqliteAutoVacuum::Incremental))
            .await?;
        sqlx::migrate!("./migrations/sqlite").run(&writer).await?;
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(options)
            .await?;
        Ok(SqliteStore { writer, reader })
    }

    /// A transaction of the writer that holds the write lock from its start ([`Engine::BEGIN_WRITE`]).
    async fn begin_write(&self) -> Result<sqlx::Transaction<'static, Sqlite>, sqlx::Error> {
        self.writer.begin_with(<Sqlite as Engine>::BEGIN_WRITE).await
    }

    async fn ping_db(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.reader).await?;
        Ok(())
    }

    async fn get_job(&self, id: Uuid) -> Result<Option<Job>, StoreError> {
        let row = sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
            .bind(id.to_string())
            .fetch_optional(&self.reader)
            .await?;
        row.map(|r| job_from_row(&r)).transpose()
    }

    async fn submit_job(&self, new: NewJob) -> Result<Submitted, StoreError> {
        common::submit(&self.writer, &SUBMIT, new, |id| self.get_job(id)).await
    }

    async fn list_jobs(
        &self,
        before: Option<Uuid>,
        limit: u32,
        status: Option<JobStatus>,
        owner: Option<&str>,
    ) -> Result<JobPage, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE (?1 IS NULL OR id < ?1) AND (?2 IS NULL OR status = ?2)
             AND (?4 IS NULL OR owner = ?4) ORDER BY id DESC LIMIT ?3"
        ))
        .bind(before.map(|b| b.to_string()))
        .bind(status.map(JobStatus::as_str))
        .bind(limit as i64 + 1)
        .bind(owner)
        .fetch_all(&self.reader)
        .await?;
        let jobs = rows.iter().map(job_from_row).collect::<Result<Vec<_>, _>>()?;
        Ok(common::page(jobs, limit))
    }

    async fn cancel_job(&self, id: Uuid) -> Result<Option<Job>, StoreError> {
        let key = id.to_string();
        let mut tx = self.begin_write().await?;
        sqlx::query("UPDATE jobs SET status = 'cancelled', finished_at = ? WHERE id = ? AND status = 'queued'")
            .bind(now_ms())
            .bind(&key)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND status = 'running'")
            .bind(&key)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        self.get_job(id).await
    }

    async fn delete_job(&self, id: Uuid) -> Result<bool, StoreError> {
        let key = id.to_string();
        // The single writer serialises this with a worker's fenced writes: after it, they find no row.
        let mut tx = self.begin_write().await?;
        sqlx::query("DELETE FROM mc_batches WHERE job_id = ?").bind(&key).execute(&mut *tx).await?;
        sqlx::query("DELETE FROM results WHERE job_id = ?").bind(&key).execute(&mut *tx).await?;
        let done = sqlx::query("DELETE FROM jobs WHERE id = ?").bind(&key).execute(&mut *tx).await?;
        tx.commit().await?;
        Ok(done.rows_affected() == 1)
    }

    async fn purge_finished_jobs(&self, before_ms: i64, limit: u32) -> Result<u64, StoreError> {
        let mut tx = self.begin_write().await?;
        for table in ["mc_batches", "results"] {
            sqlx::query(&format!("DELETE FROM {table} WHERE job_id IN ({PURGE_BATCH})"))
                .bind(before_ms)
                .bind(limit as i64)
                .execute(&mut *tx)
                .await?;
        }
        let done = sqlx::query(&format!("DELETE FROM jobs WHERE id IN ({PURGE_BATCH})"))
            .bind(before_ms)
            .bind(limit as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        if done.rows_affected() > 0 {
            // Returns the freed pages to the file system (a no-op on a file made without auto_vacuum).
            sqlx::query("PRAGMA incremental_vacuum").execute(&self.writer).await?;
        }
        Ok(done.rows_affected())
    }

    async fn claim_job(&self, owner: &str, lease: Duration) -> Result<Option<Claim>, StoreError> {
        let now = now_ms();
        let row = sqlx::query(
            "UPDATE jobs SET status = 'running', attempts = attempts + 1, lease_owner = ?1, lease_expires_at = ?2,
                 started_at = ?3, progress = 0, error = NULL
             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' ORDER BY id LIMIT 1)
             RETURNING id, attempts, spec",
        )
        .bind(owner)
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .fetch_optional(&self.writer)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let id: String = row.try_get(0)?;
        let attempt: i64 = row.try_get(1)?;
        let spec: String = row.try_get(2)?;
        Ok(Some(Claim {
            id: Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt(e.to_string()))?,
            attempt: attempt as u32,
            spec: parse_spec_column(&spec)?,
        }))
    }

    async fn heartbeat_job(&self, id: Uuid, attempt: u32, progress: f64, lease: Duration) -> Result<Lease, StoreError> {
        let row = sqlx::query(
            "UPDATE jobs SET progress = ?1, lease_expires_at = ?2
             WHERE id = ?3 AND attempts = ?4 AND status = 'running' RETURNING cancel_requested",
        )
        .bind(progress.clamp(0.0, 1.0))
        .bind(now_ms() + lease.as_millis() as i64)
        .bind(id.to_string())
        .bind(attempt as i64)
        .fetch_optional(&self.writer)
        .await?;
        Ok(match row {
            None => Lease::Lost,
            Some(r) if r.try_get::<i64, _>(0)? != 0 => Lease::CancelRequested,
            Some(_) => Lease::Held,
        })
    }

    async fn complete_job(&self, id: Uuid, attempt: u32, result: &JobResult) -> Result<bool, StoreError> {
        // Encode outside the writer's transaction: the single writer is the service's bottleneck.
        let (meta, data) = codec::encode(result)?;
        let now = now_ms();
        let key = id.to_string();
        let mut tx = self.begin_write().await?;
        let done = sqlx::query(
            "UPDATE jobs SET status = 'succeeded', progress = 1, finished_at = ?1, lease_owner = NULL,
                 lease_expires_at = NULL, error = NULL
             WHERE id = ?2 AND attempts = ?3 AND status = 'running'",
        )
        .bind(now)
        .bind(&key)
        .bind(attempt as i64)
        .execute(&mut *tx)
        .await?;
        if done.rows_affected() == 0 {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query("INSERT OR REPLACE INTO results (job_id, meta, data, created_at) VALUES (?, ?, ?, ?)")
            .bind(&key)
            .bind(meta)
            .bind(data)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        sqlx::query(DROP_BATCH_MOMENTS).bind(&key).execute(&mut *tx).await?;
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
            "UPDATE jobs SET status = ?1, error = ?2, finished_at = ?3, lease_owner = NULL, lease_expires_at = NULL
             WHERE id = ?4 AND attempts = ?5 AND status = 'running'",
        )
        .bind(status.as_str())
        .bind(error)
        .bind(now_ms())
        .bind(id.to_string())
        .bind(attempt as i64)
        .execute(&self.writer)
        .await?;
        if done.rows_affected() == 1 {
            sqlx::query(DROP_BATCH_MOMENTS).bind(id.to_string()).execute(&self.writer).await?;
        }
        Ok(done.rows_affected() == 1)
    }

    async fn requeue_job(&self, id: Uuid, attempt: u32) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE jobs SET status = CASE WHEN cancel_requested = 1 THEN 'cancelled' ELSE 'queued' END,
                 finished_at = CASE WHEN cancel_requested = 1 THEN ?3 ELSE NULL END,
                 attempts = attempts - 1, progress = 0, started_at = NULL, lease_owner = NULL, lease_expires_at = NULL
             WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
        )
        .bind(id.to_string())
        .bind(attempt as i64)
        .bind(now_ms())
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    async fn reclaim_jobs(&self, which: Reclaim) -> Result<u64, StoreError> {
        let all = which.takes_live_leases();
        let now = now_ms();
        let stale = "status = 'running' AND (?1 OR lease_expires_at IS NULL OR lease_expires_at < ?2)";
        let mut tx = self.begin_write().await?;
        let cancelled = sqlx::query(&format!(
            "UPDATE jobs SET status = 'cancelled', finished_at = ?2, lease_owner = NULL, lease_expires_at = NULL
             WHERE {stale} AND cancel_requested = 1"
        ))
        .bind(all)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let failed = sqlx::query(&format!(
            "UPDATE jobs SET status = 'failed', finished_at = ?2, lease_owner = NULL, lease_expires_at = NULL,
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
             WHERE status = 'running' AND (?1 OR lease_expires_at < ?2)",
        )
        .bind(all)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        sqlx::query(SWEEP_BATCH_MOMENTS).execute(&mut *tx).await?;
        tx.commit().await?;
        Ok(cancelled.rows_affected() + failed.rows_affected() + requeued.rows_affected())
    }

    async fn plan_job_batches(&self, job: Uuid, attempt: u32, solver: u32, blocks: u64) -> Result<bool, StoreError> {
        let key = job.to_string();
        let mut tx = self.begin_write().await?;
        let ours = sqlx::query("SELECT 1 FROM jobs WHERE id = ?1 AND attempts = ?2 AND status = 'running'")
            .bind(&key)
            .bind(attempt as i64)
            .fetch_optional(&mut *tx)
            .await?;
        if ours.is_none() {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query(
            "WITH RECURSIVE g(block) AS (SELECT 0 UNION ALL SELECT block + 1 FROM g WHERE block + 1 < ?3)
             INSERT OR IGNORE INTO mc_batches (job_id, solver, block, status) SELECT ?1, ?2, block, 'queued' FROM g",
        )
        .bind(&key)
        .bind(solver as i64)
        .bind(blocks as i64)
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
        // Most claims find no block: asking the readers first keeps them off the single writer.
        let open: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM mc_batches WHERE status IN ('queued', 'running') LIMIT 1")
                .fetch_optional(&self.reader)
                .await?;
        if open.is_none() {
            return Ok(None);
        }
        let now = now_ms();
        let row = sqlx::query(
            "UPDATE mc_batches SET status = 'running', attempts = attempts + 1, owner = ?1, lease_expires_at = ?2,
                 error = NULL
             WHERE rowid = (
                 SELECT b.rowid FROM mc_batches b JOIN jobs j ON j.id = b.job_id
                 WHERE (b.status = 'queued' OR (b.status = 'running' AND b.lease_expires_at < ?3))
                     AND j.status = 'running' AND j.cancel_requested = 0 AND b.attempts < j.max_attempts
                     AND (?4 IS NULL OR b.job_id = ?4)
                 ORDER BY b.job_id, b.solver, b.block LIMIT 1)
             RETURNING job_id, solver, block, attempts",
        )
        .bind(owner)
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .bind(job.map(|j| j.to_string()))
        .fetch_optional(&self.writer)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let job: String = row.try_get(0)?;
        let key = BatchKey {
            job: Uuid::parse_str(&job).map_err(|e| StoreError::Corrupt(e.to_string()))?,
            solver: row.try_get::<i64, _>(1)? as u32,
            block: row.try_get::<i64, _>(2)? as u64,
        };
        let spec: String =
            sqlx::query_scalar("SELECT spec FROM jobs WHERE id = ?").bind(&job).fetch_one(&self.reader).await?;
        Ok(Some(BatchClaim { key, attempt: row.try_get::<i64, _>(3)? as u32, spec: parse_spec_column(&spec)? }))
    }

    async fn heartbeat_job_batch(&self, key: BatchKey, attempt: u32, lease: Duration) -> Result<Lease, StoreError> {
        let done = sqlx::query(&format!(
            "UPDATE mc_batches SET lease_expires_at = ?5 WHERE {BATCH_HELD} AND {BATCH_JOB_RUNS}"
        ))
        .bind(key.job.to_string())
        .bind(key.solver as i64)
        .bind(key.block as i64)
        .bind(attempt as i64)
        .bind(now_ms() + lease.as_millis() as i64)
        .execute(&self.writer)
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
            "UPDATE mc_batches SET status = ?5, moments = ?6, error = ?7, finished_at = ?8, lease_expires_at = NULL
             WHERE {BATCH_HELD} AND (?5 = 'failed' OR {BATCH_JOB_RUNS})"
        ))
        .bind(key.job.to_string())
        .bind(key.solver as i64)
        .bind(key.block as i64)
        .bind(attempt as i64)
        .bind(status)
        .bind(data)
        .bind(error)
        .bind(now_ms())
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    async fn release_job_batch(&self, key: BatchKey, attempt: u32) -> Result<bool, StoreError> {
        let done = sqlx::query(&format!(
            "UPDATE mc_batches SET status = 'queued', attempts = attempts - 1, owner = NULL, lease_expires_at = NULL
             WHERE {BATCH_HELD}"
        ))
        .bind(key.job.to_string())
        .bind(key.solver as i64)
        .bind(key.block as i64)
        .bind(attempt as i64)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    async fn summarize_batches(&self, job: Uuid, solver: u32) -> Result<BatchSummary, StoreError> {
        let rows = sqlx::query(
            "SELECT b.block, b.status, b.attempts, b.lease_expires_at, b.error, j.max_attempts
             FROM mc_batches b JOIN jobs j ON j.id = b.job_id WHERE b.job_id = ?1 AND b.solver = ?2",
        )
        .bind(job.to_string())
        .bind(solver as i64)
        .fetch_all(&self.reader)
        .await?;
        Ok(super::summarize(&common::batch_rows::<Sqlite>(&rows)?, now_ms()))
    }

    async fn load_batch_data(&self, key: BatchKey) -> Result<Option<Vec<u8>>, StoreError> {
        let data: Option<Option<Vec<u8>>> = sqlx::query_scalar(
            "SELECT moments FROM mc_batches WHERE job_id = ?1 AND solver = ?2 AND block = ?3 AND status = 'done'",
        )
        .bind(key.job.to_string())
        .bind(key.solver as i64)
        .bind(key.block as i64)
        .fetch_optional(&self.reader)
        .await?;
        Ok(data.flatten())
    }

    async fn load_result(&self, id: Uuid) -> Result<Option<JobResult>, StoreError> {
        let row = sqlx::query("SELECT meta, data FROM results WHERE job_id = ?")
            .bind(id.to_string())
            .fetch_optional(&self.reader)
            .await?;
        let Some(row) = row else { return Ok(None) };
        common::decode_off_thread(row.try_get(0)?, row.try_get(1)?).await
    }

    async fn count_jobs(&self) -> Result<Counts, StoreError> {
        let rows = sqlx::query("SELECT status, COUNT(*) FROM jobs GROUP BY status").fetch_all(&self.reader).await?;
        Ok(common::status_counts::<Sqlite>(&rows)?)
    }
}

impl_job_store!(SqliteStore, Backend::Sqlite);

impl Engine for Sqlite {
    type Id = String;
    type Int = i64;
    fn id(id: Uuid) -> String {
        id.to_string()
    }
    fn job_id(id: String) -> Result<Uuid, StoreError> {
        Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt(e.to_string()))
    }
    fn int(n: u32) -> i64 {
        n as i64
    }
    const BEGIN_WRITE: &'static str = "BEGIN IMMEDIATE";
    fn rows_affected(done: &SqliteQueryResult) -> u64 {
        done.rows_affected()
    }
}

fn job_from_row(row: &SqliteRow) -> Result<Job, StoreError> {
    let corrupt = |e: &dyn std::fmt::Display| StoreError::Corrupt(e.to_string());
    let id: String = row.try_get(0)?;
    let status: String = row.try_get(3)?;
    let spec: String = row.try_get(2)?;
    Ok(Job {
        id: Uuid::parse_str(&id).map_err(|e| corrupt(&e))?,
        name: row.try_get(1)?,
        spec: parse_spec_column(&spec)?,
        status: JobStatus::parse(&status).ok_or_else(|| corrupt(&format!("status {status}")))?,
        progress: row.try_get(4)?,
        attempts: row.try_get::<i64, _>(5)? as u32,
        max_attempts: row.try_get::<i64, _>(6)? as u32,
        cancel_requested: row.try_get::<i64, _>(7)? != 0,
        created_at: from_ms(row.try_get(8)?),
        started_at: row.try_get::<Option<i64>, _>(9)?.map(from_ms),
        finished_at: row.try_get::<Option<i64>, _>(10)?.map(from_ms),
        error: row.try_get(11)?,
        owner: row.try_get(12)?,
    })
}
