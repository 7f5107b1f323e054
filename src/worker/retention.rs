//! Retention: every process with a worker pool (`gearuq serve`, API-only ones too, and `gearuq worker`)
//! purges finished jobs older than `--retention-days` with their results, a batch at a time.
//!
//! Running it in every process is harmless: on PostgreSQL concurrent purges take disjoint rows (`SKIP
//! LOCKED`) and one that finds nothing left does nothing; on SQLite the single writer runs one batch at a
//! time. Batches are small and separated by a pause, so submissions, claims and heartbeats get the
//! database between them: the queue never waits behind a purge.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;

use super::Pool;

/// Jobs removed by one statement (one short transaction).
pub(super) const PURGE_BATCH: u32 = 500;
/// Pause between two batches of one sweep.
const BATCH_PAUSE: Duration = Duration::from_millis(50);
/// Time between sweeps; the first comes right after start-up.
const SWEEP_EVERY: Duration = Duration::from_secs(15 * 60);

/// Sweeps every [`SWEEP_EVERY`] until the pool stops, purging the finished jobs that ended more than `keep`
/// ago.
pub(super) async fn retention_loop(pool: Arc<Pool>, keep: Duration, mut stop: watch::Receiver<bool>) {
    loop {
        if *stop.borrow() {
            return;
        }
        match sweep(&pool, keep, &mut stop).await {
            Ok(0) => {}
            Ok(purged) => tracing::info!(purged, days = keep.as_secs() / 86_400, "retention: purged finished jobs"),
            Err(e) => tracing::error!(error = %e, "retention: purging finished jobs failed"),
        }
        tokio::select! {
            _ = tokio::time::sleep(SWEEP_EVERY) => {}
            _ = stop.changed() => return,
        }
    }
}

/// One sweep: batches until one comes back short (or the pool stops); returns how many jobs were purged.
async fn sweep(pool: &Pool, keep: Duration, stop: &mut watch::Receiver<bool>) -> Result<u64, crate::store::StoreError> {
    // A retention longer than chrono's calendar purges nothing.
    let Some(cutoff) = chrono::Duration::from_std(keep).ok().and_then(|k| chrono::Utc::now().checked_sub_signed(k))
    else {
        return Ok(0);
    };
    let mut purged = 0;
    loop {
        let n = pool.store.purge_finished(cutoff, PURGE_BATCH).await?;
        purged += n;
        if n < u64::from(PURGE_BATCH) || *stop.borrow() {
            return Ok(purged);
        }
        tokio::select! {
            _ = tokio::time::sleep(BATCH_PAUSE) => {}
            _ = stop.changed() => return Ok(purged),
        }
    }
}
