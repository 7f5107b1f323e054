//! The claim loop: claims work while a permit is free, sample blocks of running split jobs before new jobs,
//! and runs each claimed job to its end, writing the outcome fenced on the claimed attempt.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{watch, OwnedSemaphorePermit, Semaphore};
use tokio::task::JoinSet;

use super::blocks::{run_batch, StoreBlocks};
use super::lease::{forward_wakeups, reclaim_loop, supervise, Supervised};
use super::retention::retention_loop;
use super::Pool;
use crate::jobs::{run_job, JobControl, RunError};
use crate::store::Claim;

/// How long an idle dispatcher sleeps when no submission wakes it: the fallback when a notification is lost.
const IDLE_POLL: Duration = Duration::from_millis(500);
/// How long the claim loop waits after the store failed a claim before it tries again.
const CLAIM_RETRY: Duration = Duration::from_secs(1);

/// Claims and runs jobs until the pool stops, then cancels what runs (it is requeued) and waits for it.
pub(super) async fn run(pool: Arc<Pool>, mut stop: watch::Receiver<bool>) {
    let permits = Arc::new(Semaphore::new(pool.settings.workers));
    let mut tasks = JoinSet::new();
    // Reclaiming runs on its own so that it goes on while every worker is busy.
    let reclaimer = tokio::spawn(reclaim_loop(pool.clone(), stop.clone()));
    let purger = pool.settings.retention.map(|keep| tokio::spawn(retention_loop(pool.clone(), keep, stop.clone())));
    // Jobs queued by other processes (PostgreSQL's NOTIFY) wake the claim loop as local submissions do.
    let listener = match pool.store.wakeups() {
        Some(wakeups) if pool.settings.workers > 0 => Some(tokio::spawn(forward_wakeups(pool.clone(), wakeups))),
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
        match pool.store.claim_batch(&pool.owner, pool.settings.lease, None).await {
            Ok(Some(batch)) => {
                tasks.spawn({
                    let pool = pool.clone();
                    async move {
                        run_batch(&pool, batch, None).await;
                        drop(permit);
                    }
                });
                while tasks.try_join_next().is_some() {}
                continue;
            }
            Ok(None) => {}
            Err(e) => tracing::error!(error = %e, "claiming a sample block failed"),
        }
        match pool.store.claim(&pool.owner, pool.settings.lease).await {
            Ok(Some(claim)) => {
                tasks.spawn(run_claim(pool.clone(), claim, permit));
            }
            Ok(None) => {
                drop(permit);
                tokio::select! {
                    _ = pool.wake.notified() => {}
                    _ = tokio::time::sleep(IDLE_POLL) => {}
                    _ = stop.changed() => break,
                }
            }
            Err(e) => {
                drop(permit);
                tracing::error!(error = %e, "claiming a job failed");
                tokio::time::sleep(CLAIM_RETRY).await;
            }
        }
        while tasks.try_join_next().is_some() {}
    }
    let _ = reclaimer.await;
    if let Some(purger) = purger {
        let _ = purger.await;
    }
    if let Some(listener) = listener {
        listener.abort();
    }
    // Stopping: running jobs see their cancel flag, stop, and are requeued by run_claim.
    pool.cancel_all();
    let drained =
        tokio::time::timeout(pool.settings.shutdown_grace, async { while tasks.join_next().await.is_some() {} }).await;
    if drained.is_err() {
        // Whatever is still running keeps its lease until it expires; the next start requeues it.
        tracing::warn!(jobs = tasks.len(), "jobs did not stop within the grace period");
    }
}

/// Runs one claimed job to its end and records the outcome.
async fn run_claim(pool: Arc<Pool>, claim: Claim, _permit: OwnedSemaphorePermit) {
    let Claim { id, attempt, spec } = claim;
    let cancel = Arc::new(AtomicBool::new(false));
    pool.register(id, cancel.clone());
    pool.observer.job_started();
    let progress = Arc::new(AtomicU64::new(0f64.to_bits()));
    tracing::info!(%id, attempt, "job started");

    let lease = pool.settings.lease;
    let blocks = StoreBlocks::new(pool.clone(), id, attempt, spec.clone(), cancel.clone());
    let work = {
        let cancel = cancel.clone();
        let progress = progress.clone();
        move || {
            let on_progress = |f: f64| progress.store(f.to_bits(), Ordering::Relaxed);
            let control = JobControl { on_progress: &on_progress, cancel: &cancel, blocks: Some(&blocks) };
            run_job(&spec, &id.to_string(), &control)
        }
    };
    let supervised =
        supervise(work, &progress, &cancel, lease / 3, |p| pool.store.heartbeat(id, attempt, p, lease)).await;
    pool.unregister(id);
    pool.observer.job_stopped();
    let outcome = match supervised {
        Supervised::Finished(outcome) => outcome,
        Supervised::LeaseLost => {
            tracing::warn!(%id, attempt, "lease lost to a newer attempt; this attempt's outcome is dropped");
            return;
        }
    };
    let store = &pool.store;
    let written = match outcome {
        Err(join) => {
            tracing::error!(%id, error = %join, "the job's task panicked");
            store.fail(id, attempt, "internal error: the solver panicked").await
        }
        Ok(Ok(result)) => {
            pool.observer.solvers_finished(&result);
            if !result.is_finite() {
                store.fail(id, attempt, "the result holds NaN or infinite values; nothing was stored").await
            } else {
                match store.complete(id, attempt, &result).await {
                    Ok(true) => {
                        pool.observer.result_stored(id, result);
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
        Ok(Err(RunError::Cancelled)) if pool.is_stopping() => {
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
