//! Storage faults: a write that fails marks the job failed with the reason (or refuses the submission with
//! 503); the service neither crashes nor reports success for an unsaved result.
//!
//! The fault is injected with SQLite triggers from a second connection, which fail exactly the writes a full
//! disk or read-only file would.

mod common;

use std::time::Duration;

use common::{config, small_spec, TestServer};
use serde_json::Value;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failed_result_write_fails_the_job_and_failed_insert_answers_503() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let server = TestServer::start(config(&db)).await;
    let side = sqlx::SqlitePool::connect(&format!("sqlite://{}", db.display())).await.unwrap();
    sqlx::query(
        "CREATE TRIGGER full_disk BEFORE INSERT ON results BEGIN SELECT RAISE(FAIL, 'database or disk is full'); END",
    )
    .execute(&side)
    .await
    .unwrap();

    let id = server.submit_ok(&small_spec(3)).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert!(job["error"].as_str().unwrap().starts_with("the result could not be stored"), "{job}");
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409);

    // A submission whose insert fails: 503 problem+json, no internals, Retry-After.
    sqlx::query("CREATE TRIGGER no_jobs BEFORE INSERT ON jobs BEGIN SELECT RAISE(FAIL, 'disk I/O error'); END")
        .execute(&side)
        .await
        .unwrap();
    let r = server.submit(&small_spec(4)).await;
    assert_eq!(r.status(), 503);
    assert!(r.headers().contains_key("retry-after"));
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert!(!p["detail"].as_str().unwrap().contains("disk I/O"), "internals leaked: {p}");

    // Once the fault clears, the service works as before.
    sqlx::query("DROP TRIGGER no_jobs").execute(&side).await.unwrap();
    sqlx::query("DROP TRIGGER full_disk").execute(&side).await.unwrap();
    let id = server.submit_ok(&small_spec(5)).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["status"], "succeeded");
    server.stop().await;
}
