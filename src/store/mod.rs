//! The job store: a [`JobStore`] trait (what the service needs from a database) and its two adapters,
//! SQLite (embedded, one machine) and PostgreSQL (any number of API and worker processes on many hosts).
//!
//! Every change a worker makes to a running job is fenced on the attempt number it claimed, so a worker whose
//! lease was reclaimed can never overwrite the newer attempt.

#[macro_use]
mod adapter;
pub mod codec;
mod common;
pub mod postgres;
pub mod sqlite;
mod tokens;

use chrono::{DateTime, Utc};
use futures::future::BoxFuture;
use futures::stream::BoxStream;
use serde::Serialize;
use uuid::Uuid;

use crate::jobs::{JobResult, JobSpec, PointResult};
use crate::uq::monte_carlo::Block;

pub use postgres::PostgresStore;
pub use sqlite::SqliteStore;
pub use tokens::{NewToken, Token};

/// Errors of the store layer.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database refused or failed an operation.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// Migrations could not be applied.
    #[error("migration error: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The same idempotency key came with another body.
    #[error("the idempotency key was already used with another body")]
    IdempotencyMismatch,
    /// The queue holds its maximum number of jobs.
    #[error("the queue is full ({0} jobs)")]
    QueueFull(u64),
    /// The submitting principal has its maximum number of queued and running jobs.
    #[error("this principal already has {0} queued or running jobs, its share of the queue")]
    ShareFull(u64),
    /// A token by that hash exists already (a secret was reused).
    #[error("a token with that secret exists already")]
    TokenExists,
    /// A result with a NaN or an infinity; never stored.
    #[error("the result holds a non-finite number")]
    NonFinite,
    /// Stored data that cannot be decoded.
    #[error("corrupt stored data: {0}")]
    Corrupt(String),
    /// The database URL names no supported engine.
    #[error("unsupported database URL (expected sqlite://PATH or postgres://...): {0}")]
    UnsupportedUrl(String),
}

/// The life of a job: `queued` → `running` → `succeeded` | `failed` | `cancelled` (and back to `queued`
/// when a lease is lost or the service stops).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    /// Waiting for a worker.
    Queued,
    /// Claimed by a worker holding a lease.
    Running,
    /// Finished with a stored result.
    Succeeded,
    /// Finished with an error.
    Failed,
    /// Stopped on request.
    Cancelled,
}

impl JobStatus {
    /// Every status, in life order.
    pub const ALL: [JobStatus; 5] =
        [JobStatus::Queued, JobStatus::Running, JobStatus::Succeeded, JobStatus::Failed, JobStatus::Cancelled];

    /// The status's API name.
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    /// Parses an API name.
    pub fn parse(s: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|x| x.as_str() == s)
    }

    /// Whether the job will not change any more.
    pub fn is_terminal(self) -> bool {
        matches!(self, JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled)
    }
}

/// A job as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Job {
    /// The job's id (UUID v7).
    pub id: Uuid,
    /// The spec's free-form name.
    pub name: Option<String>,
    /// Where the job is in its life.
    pub status: JobStatus,
    /// Fraction done, 0 to 1.
    pub progress: f64,
    /// Times a worker has claimed the job.
    pub attempts: u32,
    /// Claims allowed before the job fails.
    pub max_attempts: u32,
    /// Whether a cancel was asked for a running job.
    pub cancel_requested: bool,
    /// When the job was accepted.
    pub created_at: DateTime<Utc>,
    /// When the current (or last) attempt started.
    pub started_at: Option<DateTime<Utc>>,
    /// When the job ended.
    pub finished_at: Option<DateTime<Utc>>,
    /// Why the job failed.
    pub error: Option<String>,
    /// The spec, as normalised.
    pub spec: JobSpec,
    /// The principal that submitted it (not shown by the API: a principal sees only its own jobs anyway).
    #[serde(skip)]
    pub owner: String,
}

/// A job to insert.
#[derive(Debug, Clone)]
pub struct NewJob {
    /// Its id.
    pub id: Uuid,
    /// The normalised spec.
    pub spec: JobSpec,
    /// Claims allowed.
    pub max_attempts: u32,
    /// The client's idempotency key, with how long it stays valid.
    pub idempotency: Option<(String, std::time::Duration)>,
    /// Most queued jobs; past it the job is refused.
    pub max_queue_depth: u64,
    /// The principal submitting it: its owner, and the scope of its idempotency key.
    pub owner: String,
    /// Most queued plus running jobs of `owner`; past it the job is refused (`ShareFull`). None: no limit.
    pub max_active: Option<u64>,
}

/// What a submission did.
#[derive(Debug, Clone)]
pub struct Submitted {
    /// The job (the earlier one for a replayed idempotency key).
    pub job: Job,
    /// False when an idempotency key matched an earlier job.
    pub created: bool,
}

/// A job claimed by a worker: run it and report back fenced on `attempt`.
#[derive(Debug, Clone)]
pub struct Claim {
    /// The job's id.
    pub id: Uuid,
    /// The attempt number this claim holds.
    pub attempt: u32,
    /// The spec to run.
    pub spec: JobSpec,
}

/// The answer to a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lease {
    /// Lease renewed; keep going.
    Held,
    /// Lease renewed, but a cancel was asked.
    CancelRequested,
    /// The attempt is no longer ours (reclaimed or finished): stop and write nothing.
    Lost,
}

/// A page of jobs, newest first.
#[derive(Debug, Clone)]
pub struct JobPage {
    /// The jobs.
    pub jobs: Vec<Job>,
    /// The cursor of the next page, if there is one.
    pub next: Option<Uuid>,
}

/// Store-wide counts for `/metrics`.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// Jobs per status.
    pub by_status: Vec<(JobStatus, u64)>,
}

/// The `solver` of the block rows that hold a sweep's points (block k is point k): past any solver index (a job
/// has at most `max_solvers` solvers) and inside every engine's INTEGER.
pub const SWEEP_POINTS: u32 = 1 << 20;

/// One sample block of a split Monte Carlo solver: solver `solver` (its index in the spec) of job `job`,
/// samples `[block * BLOCK_SAMPLES, (block + 1) * BLOCK_SAMPLES)` of its run (`uq::monte_carlo::block_range`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BatchKey {
    /// The job.
    pub job: Uuid,
    /// The solver's index in the job's spec.
    pub solver: u32,
    /// The block's index.
    pub block: u64,
}

/// A block claimed by a worker: run it and report back fenced on `attempt`.
#[derive(Debug, Clone)]
pub struct BatchClaim {
    /// Which block.
    pub key: BatchKey,
    /// The block's attempt number this claim holds.
    pub attempt: u32,
    /// The job's spec (the block's problem and seed).
    pub spec: JobSpec,
}

/// Where the blocks of one solver stand.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BatchSummary {
    /// Blocks planned.
    pub total: u64,
    /// Blocks done.
    pub done: u64,
    /// The first failed block and why (its samples diverged).
    pub failed: Option<(u64, String)>,
    /// A block nobody will claim again: its workers stopped before finishing `max_attempts` times.
    pub exhausted: Option<(u64, u32)>,
}

/// A block's row as [`summarize`] reads it (`common::batch_rows` maps the rows of both engines).
struct BatchRow {
    block: u64,
    status: String,
    attempts: u32,
    lease_expires_at: Option<i64>,
    error: Option<String>,
    max_attempts: u32,
}

/// The summary of a solver's block rows at time `now` (ms).
fn summarize(rows: &[BatchRow], now: i64) -> BatchSummary {
    let mut s = BatchSummary { total: rows.len() as u64, ..BatchSummary::default() };
    for r in rows {
        match r.status.as_str() {
            "done" => s.done += 1,
            "failed" => {
                if s.failed.as_ref().is_none_or(|(b, _)| r.block < *b) {
                    s.failed = Some((r.block, r.error.clone().unwrap_or_default()));
                }
            }
            _ => {
                let claimable = r.status == "queued" || r.lease_expires_at.is_none_or(|t| t < now);
                if claimable && r.attempts >= r.max_attempts && s.exhausted.is_none_or(|(b, _)| r.block < b) {
                    s.exhausted = Some((r.block, r.attempts));
                }
            }
        }
    }
    s
}

/// Which running jobs (and sample blocks) a reclaim takes back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reclaim {
    /// Those whose lease expired: their worker stopped renewing it. The periodic sweep of every process, and
    /// start-up on a database other processes share (their live leases are theirs).
    Expired,
    /// Every running one, live lease or not: start-up of a process that is alone on its database (SQLite),
    /// where whatever is still marked running belonged to a process that died.
    All,
}

impl Reclaim {
    /// The flag the reclaim statements bind: true when every running row is taken back.
    fn takes_live_leases(self) -> bool {
        self == Reclaim::All
    }
}

/// The database engine behind a store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// One SQLite file: one machine, normally one process.
    Sqlite,
    /// A PostgreSQL database shared by many processes.
    Postgres,
}

/// Shorthand for the store's futures.
pub type StoreFuture<'a, T> = BoxFuture<'a, Result<T, StoreError>>;

/// What the service needs from a job database. One adapter per engine.
pub trait JobStore: Send + Sync + 'static {
    /// Which engine this is.
    fn backend(&self) -> Backend;
    /// Answers when the database does.
    fn ping(&self) -> StoreFuture<'_, ()>;
    /// Inserts a job (or returns the one its owner's idempotency key names: keys are per owner). Refused with
    /// `QueueFull` past the queue's depth, `ShareFull` past the owner's `max_active`.
    fn submit(&self, job: NewJob) -> StoreFuture<'_, Submitted>;
    /// One job.
    fn get(&self, id: Uuid) -> StoreFuture<'_, Option<Job>>;
    /// Jobs newest first, after the cursor `before`, optionally of one status, of one owner when given (a
    /// cursor naming another owner's job only bounds the ids: it shows nothing of that job).
    fn list(
        &self,
        before: Option<Uuid>,
        limit: u32,
        status: Option<JobStatus>,
        owner: Option<String>,
    ) -> StoreFuture<'_, JobPage>;
    /// Cancels a queued job at once, flags a running one; returns the job after the change.
    fn cancel(&self, id: Uuid) -> StoreFuture<'_, Option<Job>>;
    /// Claims the oldest queued job for `owner` with a lease of `lease`.
    fn claim(&self, owner: &str, lease: std::time::Duration) -> StoreFuture<'_, Option<Claim>>;
    /// Renews a lease and records progress.
    fn heartbeat(&self, id: Uuid, attempt: u32, progress: f64, lease: std::time::Duration) -> StoreFuture<'_, Lease>;
    /// Stores the result and marks the job succeeded; false when the attempt was fenced out.
    fn complete(&self, id: Uuid, attempt: u32, result: &JobResult) -> StoreFuture<'_, bool>;
    /// Marks the job failed with a reason; false when fenced out.
    fn fail(&self, id: Uuid, attempt: u32, error: &str) -> StoreFuture<'_, bool>;
    /// Marks the job cancelled; false when fenced out.
    fn mark_cancelled(&self, id: Uuid, attempt: u32) -> StoreFuture<'_, bool>;
    /// Gives a job back to the queue without counting the attempt (the service is stopping).
    fn requeue(&self, id: Uuid, attempt: u32) -> StoreFuture<'_, bool>;
    /// Returns the running jobs `which` names to the queue, or fails those out of attempts (cancels those
    /// asked to stop), and frees their sample blocks; returns how many jobs were touched.
    fn reclaim(&self, which: Reclaim) -> StoreFuture<'_, u64>;
    /// Removes a job with its result and sample blocks; false when no job has the id. A worker still running
    /// it is fenced out like a stale attempt: its heartbeat finds no row (lease lost) and its outcome's
    /// fenced writes change nothing.
    fn delete(&self, id: Uuid) -> StoreFuture<'_, bool>;
    /// Removes at most `limit` finished jobs (succeeded, failed, cancelled) that ended before `before`, with
    /// their results and sample blocks, in one short transaction; returns how many. Safe to run from many
    /// processes at once (each removes rows nobody else is removing).
    fn purge_finished(&self, before: DateTime<Utc>, limit: u32) -> StoreFuture<'_, u64>;
    /// The stored result of a succeeded job.
    fn result(&self, id: Uuid) -> StoreFuture<'_, Option<JobResult>>;
    /// Jobs per status.
    fn counts(&self) -> StoreFuture<'_, Counts>;
    /// Plans the sample blocks `0..blocks` of solver `solver` of a running job (a split Monte Carlo run):
    /// inserts the missing ones as queued and keeps those an earlier attempt planned or finished. False when the
    /// attempt was fenced out.
    fn plan_batches(&self, job: Uuid, attempt: u32, solver: u32, blocks: u64) -> StoreFuture<'_, bool>;
    /// Claims a queued block (or one whose lease expired) of a running, not cancelled job, of `job` only when
    /// given, oldest job and lowest block first.
    fn claim_batch(
        &self,
        owner: &str,
        lease: std::time::Duration,
        job: Option<Uuid>,
    ) -> StoreFuture<'_, Option<BatchClaim>>;
    /// Renews a block's lease; `Lost` when the claim was overtaken or the job ended or was cancelled.
    fn heartbeat_batch(&self, key: BatchKey, attempt: u32, lease: std::time::Duration) -> StoreFuture<'_, Lease>;
    /// Stores a block's moments and QoI values and marks it done; false when fenced out or the job no longer
    /// runs.
    fn complete_batch(&self, key: BatchKey, attempt: u32, block: &Block) -> StoreFuture<'_, bool>;
    /// Stores a sweep point's result (block k of the [`SWEEP_POINTS`] row) and marks it done; false when fenced
    /// out or the job no longer runs.
    fn complete_point(&self, key: BatchKey, attempt: u32, point: &PointResult) -> StoreFuture<'_, bool>;
    /// The stored result of a done sweep point.
    fn batch_point(&self, key: BatchKey) -> StoreFuture<'_, Option<PointResult>>;
    /// Marks a block failed (its samples diverged); the job's worker fails the job with `error`.
    fn fail_batch(&self, key: BatchKey, attempt: u32, error: &str) -> StoreFuture<'_, bool>;
    /// Gives a block back without counting the attempt (its worker is stopping).
    fn release_batch(&self, key: BatchKey, attempt: u32) -> StoreFuture<'_, bool>;
    /// Where the blocks of one solver of a job stand.
    fn batch_summary(&self, job: Uuid, solver: u32) -> StoreFuture<'_, BatchSummary>;
    /// The stored moments and QoI values of a done block.
    fn batch_block(&self, key: BatchKey) -> StoreFuture<'_, Option<Block>>;
    /// Stores a new API token (`TokenExists` when its hash is taken).
    fn create_token(&self, token: NewToken) -> StoreFuture<'_, ()>;
    /// Every token, oldest first, revoked and expired ones too.
    fn tokens(&self) -> StoreFuture<'_, Vec<Token>>;
    /// The token whose secret has this hash, live or not.
    fn find_token(&self, hash: &str) -> StoreFuture<'_, Option<Token>>;
    /// Revokes every live token of a principal, or only its token of `handle` ([`Token::handle`]); returns
    /// how many.
    fn revoke_tokens(&self, name: &str, handle: Option<&str>) -> StoreFuture<'_, u64>;
    /// Yields whenever another process may have queued a job (PostgreSQL's LISTEN/NOTIFY); `None` for
    /// engines that cannot tell, where workers rely on in-process wake-ups and polling.
    fn wakeups(&self) -> Option<BoxStream<'static, ()>> {
        None
    }
}

/// Opens the store a database URL names.
pub async fn open(url: &str) -> Result<std::sync::Arc<dyn JobStore>, StoreError> {
    if url.starts_with("sqlite:") {
        Ok(std::sync::Arc::new(SqliteStore::open(url).await?))
    } else if url.starts_with("postgres:") || url.starts_with("postgresql:") {
        Ok(std::sync::Arc::new(PostgresStore::open(url).await?))
    } else {
        Err(StoreError::UnsupportedUrl(url.to_string()))
    }
}

/// Milliseconds since the Unix epoch, now.
pub(crate) fn now_ms() -> i64 {
    Utc::now().timestamp_millis()
}

/// A stored millisecond time as a UTC time.
pub(crate) fn from_ms(ms: i64) -> DateTime<Utc> {
    DateTime::from_timestamp_millis(ms).unwrap_or_default()
}
