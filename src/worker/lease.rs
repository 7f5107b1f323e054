//! Leases: a running job or block renews its lease while it runs ([`supervise`]), every process returns
//! expired leases to the queue ([`reclaim_loop`]), and wake-ups from the store reach idle workers.

use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::stream::{BoxStream, StreamExt};
use tokio::sync::watch;
use tokio::task::JoinError;

use super::Pool;
use crate::store::{Lease, Reclaim, StoreError};

/// How often a running job's progress is looked at (and written when it changed).
const PROGRESS_TICK: Duration = Duration::from_millis(250);
/// The shortest pause between two reclaims, however short the lease.
const MIN_RECLAIM_EVERY: Duration = Duration::from_millis(200);

/// How supervised work ended.
pub(super) enum Supervised<T> {
    /// It ran to its end (or panicked) while the lease was held: its outcome may be written.
    Finished(Result<T, JoinError>),
    /// The attempt is no longer ours (reclaimed, or the job ended): nothing may be written.
    LeaseLost,
}

/// Runs `work` on a blocking thread while renewing its lease: every tick, `beat` is called with the progress
/// when it changed or `every` has passed. A cancel request or a lost lease raises `cancel`.
pub(super) async fn supervise<T, B, F>(
    work: impl FnOnce() -> T + Send + 'static,
    progress: &AtomicU64,
    cancel: &AtomicBool,
    every: Duration,
    mut beat: B,
) -> Supervised<T>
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
    if lost {
        Supervised::LeaseLost
    } else {
        Supervised::Finished(outcome)
    }
}

/// Every half lease, returns jobs whose lease expired to the queue (or fails those out of attempts).
pub(super) async fn reclaim_loop(pool: Arc<Pool>, mut stop: watch::Receiver<bool>) {
    let every = (pool.settings.lease / 2).max(MIN_RECLAIM_EVERY);
    loop {
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = stop.changed() => return,
        }
        if *stop.borrow() {
            return;
        }
        match pool.store.reclaim(Reclaim::Expired).await {
            Ok(0) => {}
            Ok(n) => tracing::warn!(jobs = n, "reclaimed jobs whose lease expired"),
            Err(e) => tracing::error!(error = %e, "reclaiming stale leases failed"),
        }
    }
}

/// Turns each store wake-up into a wake-up of the claim loop; a permit is kept when the loop is busy, so a
/// notification that arrives mid-claim is not lost.
pub(super) async fn forward_wakeups(pool: Arc<Pool>, mut wakeups: BoxStream<'static, ()>) {
    while wakeups.next().await.is_some() {
        pool.wake.notify_one();
    }
}
