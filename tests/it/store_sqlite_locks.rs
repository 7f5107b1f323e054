//! SQLite's locks, whichever engine the rest of the run tests: the store's transactions that write take the
//! write lock at their start and wait for it under the busy timeout, and its readers never take it. Another
//! connection (another process, or a tool like `sqlite3`) holds the write lock here.
//!
//! Both failed once in CI as "database is locked": a reader's connect set `auto_vacuum`, which writes, while
//! the writer's transaction that had already read tried to write.

use std::time::Duration;

use crate::store_contract::spec;
use gearuq::store::NewJob;
use sqlx::{Connection, Executor, SqliteConnection};
use uuid::Uuid;

fn keyed(key: &str) -> NewJob {
    let idempotency = Some((key.to_string(), Duration::from_secs(3600)));
    NewJob {
        id: Uuid::now_v7(),
        spec: spec(),
        max_attempts: 3,
        idempotency,
        max_queue_depth: 100,
        owner: "a".into(),
        max_active: None,
    }
}

/// A store on a fresh file, and a second connection to the same file.
async fn store_and_intruder() -> (tempfile::TempDir, std::sync::Arc<dyn gearuq::store::JobStore>, SqliteConnection) {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("t.db").display());
    let store = gearuq::store::open(&url).await.unwrap();
    let intruder = SqliteConnection::connect(&url).await.unwrap();
    (dir, store, intruder)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_write_transaction_waits_for_another_connections_write_lock() {
    let (_dir, store, mut intruder) = store_and_intruder().await;
    // A first keyed submission, so that the next one's transaction reads a row before it writes.
    store.submit(keyed("a")).await.unwrap();
    intruder.execute("BEGIN IMMEDIATE").await.unwrap();
    let submitting = tokio::spawn({
        let store = store.clone();
        async move { store.submit(keyed("b")).await }
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(!submitting.is_finished(), "the submission did not wait for the write lock: {:?}", submitting.await);
    intruder.execute("COMMIT").await.unwrap();
    let submitted = submitting.await.unwrap().expect("the submission failed instead of waiting for the lock");
    assert!(submitted.created);
    assert_eq!(store.list(None, 10, None, None).await.unwrap().jobs.len(), 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readers_never_take_the_write_lock() {
    let (_dir, store, mut intruder) = store_and_intruder().await;
    intruder.execute("BEGIN IMMEDIATE").await.unwrap();
    // Four reads at once open the readers' other connections now, while another connection holds the write
    // lock: neither their connect nor their reads may wait for it.
    let reads = (0..4).map(|_| {
        let store = store.clone();
        tokio::spawn(async move { store.get(Uuid::now_v7()).await })
    });
    let read = tokio::time::timeout(Duration::from_secs(10), futures::future::join_all(reads)).await;
    intruder.execute("COMMIT").await.unwrap();
    for job in read.expect("a read waited for the write lock") {
        assert!(job.unwrap().unwrap().is_none());
    }
}
