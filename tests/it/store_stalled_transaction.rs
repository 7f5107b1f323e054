//! A process stalled inside a transaction (stopped, swapped out, cut off) must not block the others for as long
//! as it stays stalled. On PostgreSQL every connection of the store sets `idle_in_transaction_session_timeout`,
//! so the server ends such a session and frees its row locks; the lease it held then expires and is reclaimed.
//! SQLite has no server to do so: a process frozen while it holds the write lock blocks every writer until it
//! runs again (docs/SERVICE.md, *Several processes on one SQLite file*).
//!
//! Needs `GEARUQ_TEST_POSTGRES_URL`; without it the test says it is skipped.

use std::time::{Duration, Instant};

use crate::store_contract::owned;
use gearuq::store::{JobStatus, Reclaim};
use sqlx::{Connection, Executor, PgConnection};
use uuid::Uuid;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_stalled_inside_a_transaction_is_ended_and_its_row_locks_freed() {
    let Some(server) = crate::common::postgres_server_url() else {
        eprintln!("skipped: set GEARUQ_TEST_POSTGRES_URL (scripts/postgres.sh starts a server and prints it)");
        return;
    };
    let url = crate::common::fresh_postgres_database(&server, &format!("stalled-{}", Uuid::now_v7()));
    let store = gearuq::store::open(&url).await.unwrap();
    let new = owned("a", None, None);
    let id = new.id;
    store.submit(new).await.unwrap();
    let claim = store.claim("stalled", Duration::from_millis(1)).await.unwrap().unwrap();
    assert_eq!((claim.id, claim.attempt), (id, 1));

    // The stalled worker: a session opened as the store opens its own, frozen holding the job's row (as the
    // planning of sample blocks holds it) with its lease already expired.
    let options = gearuq::store::postgres::connect_options(&url).unwrap();
    let mut stalled = PgConnection::connect_with(&options).await.unwrap();
    stalled.execute("BEGIN").await.unwrap();
    sqlx::query("SELECT 1 FROM jobs WHERE id = $1 FOR SHARE").bind(id).execute(&mut stalled).await.unwrap();

    let started = Instant::now();
    let reclaimed = tokio::time::timeout(Duration::from_secs(60), store.reclaim(Reclaim::Expired))
        .await
        .expect("the reclaim still waits for the stalled session's row lock after 60 s")
        .unwrap();
    let waited = started.elapsed();
    assert_eq!(reclaimed, 1);
    // It waited for the lock until the server ended the session (5 s), not until the session woke.
    assert!(waited >= Duration::from_secs(4), "the reclaim did not wait for the row lock ({waited:?})");
    let job = store.get(id).await.unwrap().unwrap();
    assert_eq!((job.status, job.attempts), (JobStatus::Queued, 1));
    // The stalled session, when it runs again, finds itself ended: nothing of its transaction can commit.
    assert!(stalled.execute("COMMIT").await.is_err(), "the stalled session survived");
}
