//! The worker pool: claims jobs while a permit is free, runs each in `spawn_blocking`, renews its lease and
//! writes progress a few times a second, and writes the outcome fenced on the claimed attempt.
//!
//! A Monte Carlo solver of more than one sample block is split: the job's worker plans its blocks in the store
//! ([`StoreBlocks`]), runs blocks itself while any is unclaimed, and folds all of them in block order once the
//! last lands; meanwhile every idle worker of every process claims blocks before new jobs ([`run_batch`]).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use std::future::Future;

use futures::stream::{BoxStream, StreamExt};
use tokio::sync::{watch, OwnedSemaphorePermit, Semaphore};
use tokio::task::{JoinError, JoinSet};
use uuid::Uuid;

use super::AppState;
use crate::jobs::{run_block, run_job, BlockError, JobControl, JobSpec, RunError, SampleBlocks};
use crate::store::{BatchClaim, Claim, Lease, StoreError};
use crate::uq::statistics::Moments;
use crate::uq::{monte_carlo, Control};

/// How often a running job's progress is looked at (and written when it changed).
const PROGRESS_TICK: Duration = Duration::from_millis(250);
/// How long an idle dispatcher sleeps when no submission wakes it: the fallback when a notification is lost.
const IDLE_POLL: Duration = Duration::from_millis(500);
/// How often a running sample block renews its lease (and so learns that its job was cancelled).
const BLOCK_BEAT: Duration = Duration::from_secs(1);
/// How often a split solver's worker looks at its blocks while other workers run the last ones.
const BLOCKS_POLL: Duration = Duration::from_millis(100);

/// Claims and runs jobs until `stop` flips, then cancels what runs (it is requeued) and waits for it.
pub async fn run(state: AppState, mut stop: watch::Receiver<bool>) {
    let permits = Arc::new(Semaphore::new(state.settings.workers));
    let mut tasks = JoinSet::new();
    // Reclaiming runs on its own so that it goes on while every worker is busy.
    let reclaimer = tokio::spawn(reclaim_loop(state.clone(), stop.clone()));
    // Jobs queued by other processes (PostgreSQL's NOTIFY) wake the claim loop as local submissions do.
    let listener = match state.store.wakeups() {
        Some(wakeups) if state.settings.workers > 0 => Some(tokio::spawn(forward_wakeups(state.clone(), wakeups))),
        _ => None,
    };
    loop {
        if *stop.borrow() {
            break;
        }
        let permit = tokio::select! {
            p = permits.clone().acquire_owned() => p.expect("the semaphore is never closed"),
            _ = stop.changed() => break,
        };
        // Blocks of running split jobs first: they finish work already started.
        match state.store.claim_batch(&state.owner, state.settings.lease, None).await {
            Ok(Some(batch)) => {
                tasks.spawn({
                    let state = state.clone();
                    async move {
                        run_batch(&state, batch, None).await;
                        drop(permit);
                    }
                });
                while tasks.try_join_next().is_some() {}
                continue;
            }
            Ok(None) => {}
            Err(e) => tracing::error!(error = %e, "claiming a sample block failed"),
        }
        match state.store.claim(&state.owner, state.settings.lease).await {
            Ok(Some(claim)) => {
                tasks.spawn(run_claim(state.clone(), claim, permit));
            }
            Ok(None) => {
                drop(permit);
                tokio::select! {
                    _ = state.wake.notified() => {}
                    _ = tokio::time::sleep(IDLE_POLL) => {}
                    _ = stop.changed() => break,
                }
            }
            Err(e) => {
                drop(permit);
                tracing::error!(error = %e, "claiming a job failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
        while tasks.try_join_next().is_some() {}
    }
    let _ = reclaimer.await;
    if let Some(listener) = listener {
        listener.abort();
    }
    // Stopping: running jobs see their cancel flag, stop, and are requeued by run_claim.
    for flag in state.running.lock().expect("running lock").values() {
        flag.store(true, Ordering::Relaxed);
    }
    let drained =
        tokio::time::timeout(state.settings.shutdown_grace, async { while tasks.join_next().await.is_some() {} }).await;
    if drained.is_err() {
        // Whatever is still running keeps its lease until it expires; the next start requeues it.
        tracing::warn!(jobs = tasks.len(), "jobs did not stop within the grace period");
    }
}

/// Turns each store wake-up into a wake-up of the claim loop; a permit is kept when the loop is busy, so a
/// notification that arrives mid-claim is not lost.
async fn forward_wakeups(state: AppState, mut wakeups: BoxStream<'static, ()>) {
    while wakeups.next().await.is_some() {
        state.wake.notify_one();
    }
}

/// Every half lease, returns jobs whose lease expired to the queue (or fails those out of attempts).
async fn reclaim_loop(state: AppState, mut stop: watch::Receiver<bool>) {
    let every = (state.settings.lease / 2).max(Duration::from_millis(200));
    loop {
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = stop.changed() => return,
        }
        if *stop.borrow() {
            return;
        }
        match state.store.reclaim(false).await {
            Ok(0) => {}
            Ok(n) => tracing::warn!(jobs = n, "reclaimed jobs whose lease expired"),
            Err(e) => tracing::error!(error = %e, "reclaiming stale leases failed"),
        }
    }
}

/// Runs one claimed job to its end and records the outcome.
async fn run_claim(state: AppState, claim: Claim, _permit: OwnedSemaphorePermit) {
    let Claim { id, attempt, spec } = claim;
    let cancel = Arc::new(AtomicBool::new(false));
    state.running.lock().expect("running lock").insert(id, cancel.clone());
    state.metrics.running_here.fetch_add(1, Ordering::Relaxed);
    let progress = Arc::new(AtomicU64::new(0f64.to_bits()));
    tracing::info!(%id, attempt, "job started");

    let lease = state.settings.lease;
    let blocks = StoreBlocks {
        state: state.clone(),
        handle: tokio::runtime::Handle::current(),
        job: id,
        attempt,
        spec: spec.clone(),
        cancel: cancel.clone(),
    };
    let work = {
        let cancel = cancel.clone();
        let progress = progress.clone();
        move || {
            let on_progress = |f: f64| progress.store(f.to_bits(), Ordering::Relaxed);
            let control = JobControl { on_progress: &on_progress, cancel: &cancel, blocks: Some(&blocks) };
            run_job(&spec, &id.to_string(), &control)
        }
    };
    let (outcome, lost) =
        supervise(work, &progress, &cancel, lease / 3, |p| state.store.heartbeat(id, attempt, p, lease)).await;
    state.running.lock().expect("running lock").remove(&id);
    state.metrics.running_here.fetch_sub(1, Ordering::Relaxed);
    if lost {
        tracing::warn!(%id, attempt, "lease lost to a newer attempt; this attempt's outcome is dropped");
        return;
    }
    let store = &state.store;
    let written = match outcome {
        Err(join) => {
            tracing::error!(%id, error = %join, "the job's task panicked");
            store.fail(id, attempt, "internal error: the solver panicked").await
        }
        Ok(Ok(result)) => {
            for s in &result.solvers {
                state.metrics.observe_solver(&s.method, s.elapsed_s);
            }
            if !result.is_finite() {
                store.fail(id, attempt, "the result holds NaN or infinite values; nothing was stored").await
            } else {
                match store.complete(id, attempt, &result).await {
                    Ok(true) => {
                        state.cache.insert(id, result);
                        tracing::info!(%id, attempt, "job succeeded");
                        Ok(true)
                    }
                    Ok(false) => Ok(false),
                    Err(e) => {
                        tracing::error!(%id, error = %e, "storing the result failed");
                        store.fail(id, attempt, &format!("the result could not be stored: {e}")).await
                    }
                }
            }
        }
        Ok(Err(RunError::Cancelled)) if state.stopping.load(Ordering::SeqCst) => {
            tracing::info!(%id, "service stopping: job requeued");
            store.requeue(id, attempt).await
        }
        Ok(Err(RunError::Cancelled)) => store.mark_cancelled(id, attempt).await,
        Ok(Err(e)) => {
            tracing::info!(%id, error = %e, "job failed");
            store.fail(id, attempt, &e.to_string()).await
        }
    };
    match written {
        Ok(true) => {}
        Ok(false) => tracing::warn!(%id, attempt, "outcome not written: the attempt was fenced out"),
        // The lease will expire and the job be retried (or failed once out of attempts).
        Err(e) => tracing::error!(%id, attempt, error = %e, "writing the job's outcome failed"),
    }
}

/// Runs `work` on a blocking thread while renewing its lease: every tick, `beat` is called with the progress
/// when it changed or `every` has passed. A cancel request or a lost lease raises `cancel`. Returns the work's
/// outcome and whether the lease was lost (then nothing may be written).
async fn supervise<T, B, F>(
    work: impl FnOnce() -> T + Send + 'static,
    progress: &AtomicU64,
    cancel: &AtomicBool,
    every: Duration,
    mut beat: B,
) -> (Result<T, JoinError>, bool)
where
    T: Send + 'static,
    B: FnMut(f64) -> F,
    F: Future<Output = Result<Lease, StoreError>>,
{
    let job = tokio::task::spawn_blocking(work);
    tokio::pin!(job);
    let mut tick = tokio::time::interval(PROGRESS_TICK);
    let mut written = 0.0;
    let mut last_beat = Instant::now();
    let mut lost = false;
    let outcome = loop {
        tokio::select! {
            r = &mut job => break r,
            _ = tick.tick() => {
                let p = f64::from_bits(progress.load(Ordering::Relaxed));
                if p != written || last_beat.elapsed() >= every {
                    match beat(p).await {
                        Ok(Lease::Held) => {}
                        Ok(Lease::CancelRequested) => cancel.store(true, Ordering::Relaxed),
                        Ok(Lease::Lost) => {
                            lost = true;
                            cancel.store(true, Ordering::Relaxed);
                        }
                        Err(e) => tracing::warn!(error = %e, "heartbeat failed"),
                    }
                    written = p;
                    last_beat = Instant::now();
                }
            }
        }
    };
    (outcome, lost)
}

/// Runs one claimed sample block and stores its moments (or why it failed), fenced on the block's attempt.
/// `job_cancel` is the flag of the job's own worker when it runs the block itself, so a cancel stops it at
/// once rather than at the next heartbeat.
async fn run_batch(state: &AppState, batch: BatchClaim, job_cancel: Option<Arc<AtomicBool>>) {
    let BatchClaim { key, attempt, spec } = batch;
    let cancel = Arc::new(AtomicBool::new(false));
    // Registered under a token of its own so that stopping the service cancels blocks as it cancels jobs.
    let token = Uuid::new_v4();
    state.running.lock().expect("running lock").insert(token, cancel.clone());
    let progress = AtomicU64::new(0f64.to_bits());
    tracing::debug!(job = %key.job, solver = key.solver, block = key.block, attempt, "sample block started");
    let work = {
        let cancel = cancel.clone();
        move || {
            let control = BlockControl { own: &cancel, job: job_cancel.as_deref() };
            run_block(&spec, key.solver as usize, key.block, &control)
        }
    };
    let lease = state.settings.lease;
    // A block learns of its job's cancel only from its heartbeat, so it beats more often than a job does.
    let every = BLOCK_BEAT.min(lease / 3);
    let (outcome, lost) =
        supervise(work, &progress, &cancel, every, |_| state.store.heartbeat_batch(key, attempt, lease)).await;
    state.running.lock().expect("running lock").remove(&token);
    if lost {
        tracing::info!(job = %key.job, block = key.block, attempt, "sample block dropped: job ended or block reclaimed");
        return;
    }
    let store = &state.store;
    let written = match outcome {
        Ok(Ok(moments)) => store.complete_batch(key, attempt, &moments).await,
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
struct StoreBlocks {
    state: AppState,
    handle: tokio::runtime::Handle,
    job: Uuid,
    attempt: u32,
    spec: JobSpec,
    cancel: Arc<AtomicBool>,
}

impl SampleBlocks for StoreBlocks {
    fn fold(&self, solver: usize, samples: u64, control: &dyn Control) -> Result<Moments, BlockError> {
        let (store, job) = (&self.state.store, self.job);
        let label = self.spec.solvers.get(solver).map_or("mc", |s| s.label());
        let unavailable =
            |e: StoreError| BlockError::Failed(format!("solver {label}: the sample blocks could not be kept: {e}"));
        let blocks = monte_carlo::blocks(samples);
        let solver = solver as u32;
        if !self.handle.block_on(store.plan_batches(job, self.attempt, solver, blocks)).map_err(unavailable)? {
            // The attempt was overtaken: run_claim drops whatever this returns.
            return Err(BlockError::Cancelled);
        }
        self.state.wake.notify_waiters();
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
                    "solver {label}: sample block {block} was lost {attempts} times: its workers stopped before \
                     finishing"
                )));
            }
            if summary.total == blocks && summary.done == blocks {
                break;
            }
            // Run what nobody has taken; wait for what others hold.
            match self.handle.block_on(store.claim_batch(&self.state.owner, self.state.settings.lease, Some(job))) {
                Ok(Some(batch)) => self.handle.block_on(run_batch(&self.state, batch, Some(self.cancel.clone()))),
                Ok(None) => std::thread::sleep(BLOCKS_POLL),
                Err(e) => {
                    tracing::warn!(%job, error = %e, "claiming a block of this job failed");
                    std::thread::sleep(BLOCKS_POLL);
                }
            }
        }
        // As `monte_carlo::fold_blocks`, one block in memory at a time: merging into an empty total takes the
        // first block as it is, so the start needs no size.
        let mut total = Moments::empty(0);
        for block in 0..blocks {
            let key = crate::store::BatchKey { job, solver, block };
            let moments = self.handle.block_on(store.batch_moments(key)).map_err(unavailable)?.ok_or_else(|| {
                BlockError::Failed(format!("solver {label}: sample block {block} lost its stored moments"))
            })?;
            total.merge(&moments);
        }
        Ok(total)
    }
}
