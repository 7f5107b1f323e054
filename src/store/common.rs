//! What both adapters do the same way, written once: the idempotent submission (its statements' order and
//! binds), the mapping of block rows and status counts, and the small pieces both use (pages, the spec
//! column, result decoding). Generic over the sqlx engine ([`Engine`]): the adapters differ in how a job id
//! and the integer columns are stored, which [`Engine`] says, and in their SQL text, which they pass in.
//! The `where` clauses are what sqlx needs to bind, run and read these statements on any engine.

use sha2::{Digest, Sha256};
use sqlx::{ColumnIndex, Database, Decode, Encode, Executor, IntoArguments, Pool, Row, Type};
use uuid::Uuid;

use super::{codec, from_ms, BatchRow, Counts, Job, JobPage, JobStatus, NewJob, StoreError, Submitted};
use crate::jobs::{JobResult, JobSpec};

/// How an engine stores what the shared statements bind and read.
pub(super) trait Engine: Database {
    /// A job id: TEXT on SQLite, UUID on PostgreSQL.
    type Id: for<'q> Encode<'q, Self> + for<'r> Decode<'r, Self> + Type<Self> + Send + 'static;
    /// The `attempts`, `max_attempts`, `solver` and `block` columns: i64 on SQLite, INTEGER (i32) on
    /// PostgreSQL.
    type Int: for<'q> Encode<'q, Self> + for<'r> Decode<'r, Self> + Type<Self> + Into<i64> + Send + 'static;
    /// A job id as stored.
    fn id(id: Uuid) -> Self::Id;
    /// A stored job id.
    fn job_id(id: Self::Id) -> Result<Uuid, StoreError>;
    /// An attempt count as stored (a plain `as` cast, as both adapters have always bound it).
    fn int(n: u32) -> Self::Int;
    /// Rows a statement changed.
    fn rows_affected(done: &Self::QueryResult) -> u64;
    /// The statement that opens a transaction which will write. SQLite's plain `BEGIN` takes the write lock
    /// only at the first write, and a transaction that has read by then fails at once with "database is
    /// locked" if another connection wrote meanwhile (its busy timeout does not apply to that upgrade);
    /// `BEGIN IMMEDIATE` takes the lock first, waiting under the busy timeout.
    const BEGIN_WRITE: &'static str;
}

/// The statements of an idempotent submission, in the engine's SQL. Each binds as its doc says.
pub(super) struct SubmitSql {
    /// Inserts a queued job from binds 1 to 8 and its owner bind 10 ([`bind_job`]'s order) while fewer than
    /// bind 9 jobs are queued and, unless bind 11 is NULL, fewer than bind 11 of the owner's are queued or
    /// running.
    pub insert: &'static str,
    /// How many jobs of owner bind 1 are queued or running (why an insert was refused).
    pub count_active: &'static str,
    /// Run first in the transaction of a keyed submission with the key as bind 1, where the engine needs it
    /// to keep two submissions of one key apart (another process may submit the same key at once).
    pub lock_key: Option<&'static str>,
    /// The id, `idem_hash` and `idem_expires_at` of the job holding key bind 1.
    pub find_key: &'static str,
    /// Frees the key of job bind 1 (it expired).
    pub free_key: &'static str,
}

/// A job to insert, in the insert statement's bind order.
struct JobRow<'a> {
    id: Uuid,
    name: Option<&'a str>,
    spec: &'a str,
    max_attempts: u32,
    idem_key: Option<&'a str>,
    idem_hash: Option<&'a str>,
    idem_expires_at: Option<i64>,
    created_at: i64,
    max_queue_depth: i64,
    owner: &'a str,
    max_active: Option<i64>,
}

/// The insert statement with its eleven binds.
fn bind_job<'q, DB: Engine>(sql: &'q str, row: JobRow<'q>) -> sqlx::query::Query<'q, DB, DB::Arguments<'q>>
where
    for<'s> &'s str: Encode<'s, DB> + Type<DB>,
    for<'s> Option<&'s str>: Encode<'s, DB>,
    i64: for<'s> Encode<'s, DB> + Type<DB>,
    Option<i64>: for<'s> Encode<'s, DB>,
{
    sqlx::query(sql)
        .bind(DB::id(row.id))
        .bind(row.name)
        .bind(row.spec)
        .bind(DB::int(row.max_attempts))
        .bind(row.idem_key)
        .bind(row.idem_hash)
        .bind(row.idem_expires_at)
        .bind(row.created_at)
        .bind(row.max_queue_depth)
        .bind(row.owner)
        .bind(row.max_active)
}

/// Inserts a job, or with an idempotency key returns the live job that key names (refusing another body
/// under it); refused with `QueueFull` when the queue is full. `writer` runs the statements; `get` reads the
/// earlier job back. (Generic bounds: what sqlx needs to run these statements on either engine.)
pub(super) async fn submit<DB, F>(
    writer: &Pool<DB>,
    sql: &SubmitSql,
    new: NewJob,
    get: impl FnOnce(Uuid) -> F,
) -> Result<Submitted, StoreError>
where
    DB: Engine,
    F: std::future::Future<Output = Result<Option<Job>, StoreError>>,
    for<'c> &'c mut DB::Connection: Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: IntoArguments<'q, DB>,
    for<'s> &'s str: Encode<'s, DB> + Type<DB>,
    for<'s> Option<&'s str>: Encode<'s, DB>,
    i64: for<'s> Encode<'s, DB> + for<'r> Decode<'r, DB> + Type<DB>,
    Option<i64>: for<'s> Encode<'s, DB>,
    String: for<'r> Decode<'r, DB> + Type<DB>,
    usize: ColumnIndex<DB::Row>,
{
    let spec_json = serde_json::to_string(&new.spec).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    let hash = hex(&Sha256::digest(spec_json.as_bytes()));
    let now = super::now_ms();
    // Keys are per principal: the stored key is the owner's name, a space, and the client's key (neither
    // holds a space), so one principal's key never finds another's job.
    let scoped_key = new.idempotency.as_ref().map(|(key, ttl)| (format!("{} {key}", new.owner), *ttl));
    let clamp = |n: u64| n.min(i64::MAX as u64) as i64;
    let row = |idem_key, idem_hash, idem_expires_at| JobRow {
        id: new.id,
        name: new.spec.name.as_deref(),
        spec: &spec_json,
        max_attempts: new.max_attempts,
        idem_key,
        idem_hash,
        idem_expires_at,
        created_at: now,
        max_queue_depth: clamp(new.max_queue_depth),
        owner: &new.owner,
        max_active: new.max_active.map(clamp),
    };
    let inserted = match &scoped_key {
        // The common case is one statement: the depth check and the insert together, no transaction.
        None => DB::rows_affected(&bind_job::<DB>(sql.insert, row(None, None, None)).execute(writer).await?) == 1,
        Some((key, ttl)) => {
            let mut tx = writer.begin_with(DB::BEGIN_WRITE).await?;
            if let Some(lock) = sql.lock_key {
                sqlx::query(lock).bind(key.as_str()).execute(&mut *tx).await?;
            }
            let earlier = sqlx::query(sql.find_key).bind(key.as_str()).fetch_optional(&mut *tx).await?;
            if let Some(earlier) = earlier {
                let id: DB::Id = earlier.try_get(0)?;
                let earlier_hash: Option<String> = earlier.try_get(1)?;
                let expires: Option<i64> = earlier.try_get(2)?;
                if expires.is_some_and(|e| e > now) {
                    tx.rollback().await?;
                    if earlier_hash.as_deref() != Some(hash.as_str()) {
                        return Err(StoreError::IdempotencyMismatch);
                    }
                    let job = get(DB::job_id(id)?).await?.ok_or_else(|| StoreError::Corrupt("vanished job".into()))?;
                    return Ok(Submitted { job, created: false });
                }
                // An expired key is free again.
                sqlx::query(sql.free_key).bind(id).execute(&mut *tx).await?;
            }
            let keyed = row(Some(key.as_str()), Some(hash.as_str()), Some(now + ttl.as_millis() as i64));
            let done = bind_job::<DB>(sql.insert, keyed).execute(&mut *tx).await?;
            tx.commit().await?;
            DB::rows_affected(&done) == 1
        }
    };
    if !inserted {
        if let Some(max) = new.max_active {
            let row = sqlx::query(sql.count_active).bind(new.owner.as_str()).fetch_one(writer).await?;
            if row.try_get::<i64, _>(0)? as u64 >= max {
                return Err(StoreError::ShareFull(max));
            }
        }
        return Err(StoreError::QueueFull(new.max_queue_depth));
    }
    Ok(Submitted { job: queued_job(new, now), created: true })
}

/// The block rows of `SELECT b.block, b.status, b.attempts, b.lease_expires_at, b.error, j.max_attempts`.
pub(super) fn batch_rows<DB>(rows: &[DB::Row]) -> Result<Vec<BatchRow>, sqlx::Error>
where
    DB: Engine,
    i64: for<'r> Decode<'r, DB> + Type<DB>,
    String: for<'r> Decode<'r, DB> + Type<DB>,
    usize: ColumnIndex<DB::Row>,
{
    rows.iter()
        .map(|r| {
            let int = |i: usize| r.try_get::<DB::Int, _>(i).map(Into::<i64>::into);
            Ok(BatchRow {
                block: int(0)? as u64,
                status: r.try_get(1)?,
                attempts: int(2)? as u32,
                lease_expires_at: r.try_get(3)?,
                error: r.try_get(4)?,
                max_attempts: int(5)? as u32,
            })
        })
        .collect()
}

/// Counts for every status from the rows of `SELECT status, COUNT(*) FROM jobs GROUP BY status` (statuses
/// with no job count 0).
pub(super) fn status_counts<DB>(rows: &[DB::Row]) -> Result<Counts, sqlx::Error>
where
    DB: Engine,
    i64: for<'r> Decode<'r, DB> + Type<DB>,
    String: for<'r> Decode<'r, DB> + Type<DB>,
    usize: ColumnIndex<DB::Row>,
{
    let mut by_status: Vec<(JobStatus, u64)> = JobStatus::ALL.iter().map(|&s| (s, 0)).collect();
    for r in rows {
        let (s, n) = (r.try_get::<String, _>(0)?, r.try_get::<i64, _>(1)?);
        if let Some(entry) = by_status.iter_mut().find(|(st, _)| st.as_str() == s) {
            entry.1 = n as u64;
        }
    }
    Ok(Counts { by_status })
}

/// The job a fresh submission inserted, as [`super::JobStore::submit`] returns it (no read back needed).
fn queued_job(new: NewJob, now: i64) -> Job {
    Job {
        id: new.id,
        name: new.spec.name.clone(),
        status: JobStatus::Queued,
        progress: 0.0,
        attempts: 0,
        max_attempts: new.max_attempts,
        cancel_requested: false,
        created_at: from_ms(now),
        started_at: None,
        finished_at: None,
        error: None,
        spec: new.spec,
        owner: new.owner,
    }
}

/// A page of at most `limit` jobs from a query that asked for `limit + 1` (the extra one says there is more).
pub(super) fn page(mut jobs: Vec<Job>, limit: u32) -> JobPage {
    let next = if jobs.len() > limit as usize {
        jobs.truncate(limit as usize);
        jobs.last().map(|j| j.id)
    } else {
        None
    };
    JobPage { jobs, next }
}

/// Decodes a stored result on a blocking thread: inflating a large result is CPU work.
pub(super) async fn decode_off_thread(meta: String, data: Vec<u8>) -> Result<Option<JobResult>, StoreError> {
    tokio::task::spawn_blocking(move || codec::decode(&meta, &data).map(Some))
        .await
        .map_err(|e| StoreError::Corrupt(e.to_string()))?
}

/// The spec column of a job row.
pub(super) fn parse_spec_column(spec: &str) -> Result<JobSpec, StoreError> {
    serde_json::from_str(spec).map_err(|e| StoreError::Corrupt(format!("stored spec: {e}")))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
