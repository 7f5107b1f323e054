//! The sample blocks of a split Monte Carlo solver, and the points of a sweep. The job's worker plans its
//! blocks (or points) in the store ([`StoreBlocks`]), runs them itself while any is unclaimed, and folds all of
//! them in order once the last lands; meanwhile every idle worker of every process claims them before new
//! jobs ([`run_batch`]).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use uuid::Uuid;

use super::lease::{supervise, Supervised};
use super::Pool;
use crate::jobs::{run_block, run_point, BlockError, JobSpec, PointResult, RunError, SampleBlocks};
use crate::store::{BatchClaim, BatchKey, StoreError, SWEEP_POINTS};
use crate::uq::{monte_carlo, Control};

/// How often a running sample block renews its lease (and so learns that its job was cancelled).
const BLOCK_BEAT: Duration = Duration::from_secs(1);
/// How often a split solver's worker looks at its blocks while other workers run the last ones.
const BLOCKS_POLL: Duration = Duration::from_millis(100);

/// What a claimed unit gives: a sample block (its moments and QoI values) or a sweep point.
enum Unit {
    Block(monte_carlo::Block),
    Point(PointResult),
}

/// Runs one claimed sample block (or sweep point) and stores its moments and QoI values (or the point's result,
/// or why it failed), fenced on the block's attempt.
/// `job_cancel` is the flag of the job's own worker when it runs the block itself, so a cancel stops it at
/// once rather than at the next heartbeat.
pub(super) async fn run_batch(pool: &Arc<Pool>, batch: BatchClaim, job_cancel: Option<Arc<AtomicBool>>) {
    let BatchClaim { key, attempt, spec } = batch;
    let cancel = Arc::new(AtomicBool::new(false));
    // Registered under a token of its own so that stopping the service cancels blocks as it cancels jobs.
    let token = Uuid::new_v4();
    pool.register(token, cancel.clone());
    let progress = AtomicU64::new(0f64.to_bits());
    tracing::debug!(job = %key.job, solver = key.solver, block = key.block, attempt, "sample block started");
    let work = {
        let cancel = cancel.clone();
        move || {
            let control = BlockControl { own: &cancel, job: job_cancel.as_deref() };
            if key.solver == SWEEP_POINTS {
                run_point(&spec, key.block as usize, &control).map(Unit::Point)
            } else {
                run_block(&spec, key.solver as usize, key.block, &control).map(Unit::Block)
            }
        }
    };
    let lease = pool.settings.lease;
    // A block learns of its job's cancel only from its heartbeat, so it beats more often than a job does.
    let every = BLOCK_BEAT.min(lease / 3);
    let supervised =
        supervise(work, &progress, &cancel, every, |_| pool.store.heartbeat_batch(key, attempt, lease)).await;
    pool.unregister(token);
    let outcome = match supervised {
        Supervised::Finished(outcome) => outcome,
        Supervised::LeaseLost => {
            tracing::info!(job = %key.job, block = key.block, attempt, "sample block dropped: job ended or block reclaimed");
            return;
        }
    };
    let store = &pool.store;
    let written = match outcome {
        Ok(Ok(Unit::Block(block))) => store.complete_batch(key, attempt, &block).await,
        Ok(Ok(Unit::Point(point))) => store.complete_point(key, attempt, &point).await,
        Ok(Err(RunError::Cancelled)) => store.release_batch(key, attempt).await,
        Ok(Err(e)) => store.fail_batch(key, attempt, &e.to_string()).await,
        Err(join) => {
            tracing::error!(job = %key.job, block = key.block, error = %join, "a sample block's task panicked");
            store.fail_batch(key, attempt, "internal error: the solver panicked").await
        }
    };
    match written {
        Ok(true) => tracing::debug!(job = %key.job, block = key.block, "sample block done"),
        Ok(false) => tracing::info!(job = %key.job, block = key.block, attempt, "sample block outcome fenced out"),
        // The lease will expire and another worker run the block again.
        Err(e) => tracing::error!(job = %key.job, block = key.block, error = %e, "writing a sample block failed"),
    }
}

/// A block's cancellation: its own flag (lease lost, service stopping) or its job's, when the job's worker
/// runs it. Blocks report no progress of their own: the job's worker counts finished blocks.
struct BlockControl<'a> {
    own: &'a AtomicBool,
    job: Option<&'a AtomicBool>,
}

impl Control for BlockControl<'_> {
    fn report(&self, _: f64) {}
    fn cancelled(&self) -> bool {
        self.own.load(Ordering::Relaxed) || self.job.is_some_and(|j| j.load(Ordering::Relaxed))
    }
}

/// The job's side of a split Monte Carlo solver, on the job's blocking thread: plans the blocks, runs them
/// while any is unclaimed, waits for those other workers hold, and folds them all in block order.
pub(super) struct StoreBlocks {
    pool: Arc<Pool>,
    handle: tokio::runtime::Handle,
    job: Uuid,
    attempt: u32,
    spec: JobSpec,
    cancel: Arc<AtomicBool>,
}

impl StoreBlocks {
    /// The blocks of attempt `attempt` of job `job`, whose worker's cancel flag is `cancel`. Called on the
    /// runtime: the blocking thread reaches the store through its handle.
    pub(super) fn new(pool: Arc<Pool>, job: Uuid, attempt: u32, spec: JobSpec, cancel: Arc<AtomicBool>) -> Self {
        StoreBlocks { pool, handle: tokio::runtime::Handle::current(), job, attempt, spec, cancel }
    }
}

impl StoreBlocks {
    /// Plans units `0..units` of solver row `solver`, runs them while any is unclaimed and waits for those other
    /// workers hold, until every one is done. `what` names them in errors ("solver mc-100000: sample block").
    fn complete_all(&self, solver: u32, units: u64, what: &str, control: &dyn Control) -> Result<(), BlockError> {
        let (store, job) = (&self.pool.store, self.job);
        let unavailable = |e: StoreError| BlockError::Failed(format!("{what}s could not be kept: {e}"));
        if !self.handle.block_on(store.plan_batches(job, self.attempt, solver, units)).map_err(unavailable)? {
            // The attempt was overtaken: run_claim drops whatever this returns.
            return Err(BlockError::Cancelled);
        }
        self.pool.wake.notify_waiters();
        loop {
            if control.cancelled() {
                return Err(BlockError::Cancelled);
            }
            let summary = self.handle.block_on(store.batch_summary(job, solver)).map_err(unavailable)?;
            control.report(summary.done as f64 / summary.total.max(1) as f64);
            if let Some((_, why)) = summary.failed {
                return Err(BlockError::Failed(why));
            }
            if let Some((block, attempts)) = summary.exhausted {
                return Err(BlockError::Failed(format!(
                    "{what} {block} was lost {attempts} times: its workers stopped before finishing"
                )));
            }
            if summary.total == units && summary.done == units {
                return Ok(());
            }
            // Run what nobody has taken; wait for what others hold.
            match self.handle.block_on(store.claim_batch(&self.pool.owner, self.pool.settings.lease, Some(job))) {
                Ok(Some(batch)) => self.handle.block_on(run_batch(&self.pool, batch, Some(self.cancel.clone()))),
                Ok(None) => std::thread::sleep(BLOCKS_POLL),
                Err(e) => {
                    tracing::warn!(%job, error = %e, "claiming a block of this job failed");
                    std::thread::sleep(BLOCKS_POLL);
                }
            }
        }
    }
}

impl SampleBlocks for StoreBlocks {
    fn fold(&self, solver: usize, samples: u64, control: &dyn Control) -> Result<monte_carlo::Block, BlockError> {
        let (store, job) = (&self.pool.store, self.job);
        let label = self.spec.solvers.get(solver).map_or("mc", |s| s.label());
        let blocks = monte_carlo::blocks(samples);
        let solver = solver as u32;
        self.complete_all(solver, blocks, &format!("solver {label}: sample block"), control)?;
        let unavailable =
            |e: StoreError| BlockError::Failed(format!("solver {label}: the sample blocks could not be kept: {e}"));
        // As `monte_carlo::Block::fold`, one block's moments in memory at a time (the QoI values, one number per
        // sample and QoI, are kept for the distributions).
        let mut total = monte_carlo::Block::fold([]);
        for block in 0..blocks {
            let key = BatchKey { job, solver, block };
            let stored = self.handle.block_on(store.batch_block(key)).map_err(unavailable)?.ok_or_else(|| {
                BlockError::Failed(format!("solver {label}: sample block {block} lost its stored moments"))
            })?;
            total.merge(&stored);
        }
        Ok(total)
    }

    fn points(&self, points: usize, control: &dyn Control) -> Result<Vec<PointResult>, BlockError> {
        let (store, job) = (&self.pool.store, self.job);
        self.complete_all(SWEEP_POINTS, points as u64, "sweep point", control)?;
        let unavailable = |e: StoreError| BlockError::Failed(format!("the sweep points could not be kept: {e}"));
        (0..points as u64)
            .map(|block| {
                let key = BatchKey { job, solver: SWEEP_POINTS, block };
                self.handle
                    .block_on(store.batch_point(key))
                    .map_err(unavailable)?
                    .ok_or_else(|| BlockError::Failed(format!("sweep point {block} lost its stored result")))
            })
            .collect()
    }
}
