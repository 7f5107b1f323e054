//! The worker pool: claims jobs while a permit is free, runs each in `spawn_blocking`, renews its lease and
//! writes progress a few times a second, and writes the outcome fenced on the claimed attempt.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::stream::{BoxStream, StreamExt};
use tokio::sync::{watch, OwnedSemaphorePermit, Semaphore};
use tokio::task::JoinSet;

use super::AppState;
use crate::jobs::{run_job, JobControl, RunError};
use crate::store::{Claim, Lease};

/// How often a running job's progress is looked at (and written when it changed).
const PROGRESS_TICK: Duration = Duration::from_millis(250);
/// How long an idle dispatcher sleeps when no submission wakes it: the fallback when a notification is lost.
const IDLE_POLL: Duration = Duration::from_millis(500);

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

    let job = tokio::task::spawn_blocking({
        let cancel = cancel.clone();
        let progress = progress.clone();
        move || {
            let on_progress = |f: f64| progress.store(f.to_bits(), Ordering::Relaxed);
            let control = JobControl { on_progress: &on_progress, cancel: &cancel };
            run_job(&spec, &id.to_string(), &control)
        }
    });
    tokio::pin!(job);
    let lease = state.settings.lease;
    let mut tick = tokio::time::interval(PROGRESS_TICK);
    let mut written = 0.0;
    let mut last_beat = Instant::now();
    let mut lost = false;
    let outcome = loop {
        tokio::select! {
            r = &mut job => break r,
            _ = tick.tick() => {
                let p = f64::from_bits(progress.load(Ordering::Relaxed));
                if p != written || last_beat.elapsed() >= lease / 3 {
                    match state.store.heartbeat(id, attempt, p, lease).await {
                        Ok(Lease::Held) => {}
                        Ok(Lease::CancelRequested) => cancel.store(true, Ordering::Relaxed),
                        Ok(Lease::Lost) => {
                            lost = true;
                            cancel.store(true, Ordering::Relaxed);
                        }
                        Err(e) => tracing::warn!(%id, error = %e, "heartbeat failed"),
                    }
                    written = p;
                    last_beat = Instant::now();
                }
            }
        }
    };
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
