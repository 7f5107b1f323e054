//! Storage faults: a write that fails marks the job failed with the reason (or refuses the submission with
//! 503); the service neither crashes nor reports success for an unsaved result.
//!
//! The fault is injected with triggers from a second connection (SQLite's `RAISE`, or PostgreSQL's
//! `RAISE EXCEPTION` under `GEARUQ_TEST_BACKEND=postgres`), which fail exactly the writes a full disk or
//! read-only file would.

use std::time::Duration;

use crate::common::{config, small_spec, TestServer};
use serde_json::Value;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failed_result_write_fails_the_job_and_failed_insert_answers_503() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let config = config(&db);
    let url = config.database_url.clone();
    // After the start: the service creates and migrates the database.
    let server = TestServer::start(config).await;
    let faults = Faults::connect(&url).await;
    faults.fail_inserts("results", "database or disk is full").await;

    let id = server.submit_ok(&small_spec(3)).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert!(job["error"].as_str().unwrap().starts_with("the result could not be stored"), "{job}");
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409);

    // A submission whose insert fails: 503 problem+json, no internals, Retry-After.
    faults.fail_inserts("jobs", "disk I/O error").await;
    let r = server.submit(&small_spec(4)).await;
    assert_eq!(r.status(), 503);
    assert!(r.headers().contains_key("retry-after"));
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert!(!p["detail"].as_str().unwrap().contains("disk I/O"), "internals leaked: {p}");

    // Once the fault clears, the service works as before.
    faults.clear("jobs").await;
    faults.clear("results").await;
    let id = server.submit_ok(&small_spec(5)).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["status"], "succeeded");
    server.stop().await;
}

/// A second connection that makes inserts into a table fail, on either engine.
enum Faults {
    Sqlite(sqlx::SqlitePool),
    Postgres(sqlx::PgPool),
}

impl Faults {
    async fn connect(url: &str) -> Faults {
        if url.starts_with("sqlite:") {
            Faults::Sqlite(sqlx::SqlitePool::connect(url).await.unwrap())
        } else {
            Faults::Postgres(sqlx::PgPool::connect(url).await.unwrap())
        }
    }

    async fn fail_inserts(&self, table: &str, message: &str) {
        match self {
            Faults::Sqlite(pool) => {
                let sql = format!(
                    "CREATE TRIGGER fail_{table} BEFORE INSERT ON {table} BEGIN SELECT RAISE(FAIL, '{message}'); END"
                );
                sqlx::query(&sql).execute(pool).await.unwrap();
            }
            Faults::Postgres(pool) => {
                let function = format!(
                    "CREATE FUNCTION fail_{table}() RETURNS trigger AS $$ BEGIN RAISE EXCEPTION '{message}'; END $$
                     LANGUAGE plpgsql"
                );
                sqlx::query(&function).execute(pool).await.unwrap();
                let trigger = format!(
                    "CREATE TRIGGER fail_{table} BEFORE INSERT ON {table} FOR EACH ROW EXECUTE FUNCTION fail_{table}()"
                );
                sqlx::query(&trigger).execute(pool).await.unwrap();
            }
        }
    }

    async fn clear(&self, table: &str) {
        match self {
            Faults::Sqlite(pool) => {
                sqlx::query(&format!("DROP TRIGGER fail_{table}")).execute(pool).await.unwrap();
            }
            Faults::Postgres(pool) => {
                sqlx::query(&format!("DROP TRIGGER fail_{table} ON {table}")).execute(pool).await.unwrap();
                sqlx::query(&format!("DROP FUNCTION fail_{table}")).execute(pool).await.unwrap();
            }
        }
    }
}

/// Unmounts the test's tmpfs however the test ends.
struct Unmount(std::path::PathBuf);

impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// A really full disk, not a simulated one: the database lives on a 2 MiB tmpfs and a job's result does not
/// fit. The job fails with the reason, nothing is reported as stored, and the service keeps serving small jobs.
/// Mounting needs root (as in CI); elsewhere the test says it is skipped.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_really_full_disk_fails_the_job_and_the_service_keeps_serving() {
    if crate::common::postgres() {
        eprintln!("skipped: the database file on a tmpfs is SQLite's; PostgreSQL's disk is its server's");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mount_point = dir.path().join("tiny");
    std::fs::create_dir(&mount_point).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"])
        .arg(&mount_point)
        .stderr(std::process::Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    }
    let _unmount = Unmount(mount_point.clone());
    let server = TestServer::start(config(&mount_point.join("jobs.db"))).await;

    // 40,001 points x 8 coordinates x 4 Monte Carlo series of noisy f64: about 10 MB, far past 2 MiB.
    let big = serde_json::json!({
        "name": "too big for the disk",
        "time": { "mesh_periods": 400, "steps_per_period": 100 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [ { "method": "mc", "samples": 20, "seed": 1 } ]
    });
    let id = server.submit_ok(&big).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(120)).await;
    assert_eq!(job["status"], "failed", "{job}");
    let error = job["error"].as_str().unwrap();
    assert!(error.starts_with("the result could not be stored"), "{job}");
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409, "no result may be reported for an unsaved job");

    // Still serving: health, and a small job that fits.
    let (status, _) = server.get_json("/healthz").await;
    assert_eq!(status, 200);
    let id = server.submit_ok(&small_spec(6)).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    server.stop().await;
}
