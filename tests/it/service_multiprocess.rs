//! Many processes on one PostgreSQL: one `gearuq serve --no-workers` and three `gearuq worker` processes.
//! 300 jobs and a 100,000-sample Monte Carlo split into sample blocks, one worker killed with `kill -9` while
//! it runs a job halfway through: every job succeeds, only the job the dead worker held is claimed twice, each
//! job has exactly one stored result, and the split run's blocks, run by several processes, fold to the bits
//! of a one-process `gearuq run`.
//!
//! Needs `GEARUQ_TEST_POSTGRES_URL` (scripts/postgres.sh prints one); without it the tests say they are skipped.

use std::process::Child;
use std::time::{Duration, Instant};

use crate::common::{free_port, gearuq, run_cli, signal, wait_healthy};
use serde_json::Value;

/// The processes of one deployment, killed when the test ends however it ends.
struct Fleet {
    api: Child,
    workers: Vec<Child>,
    base: String,
    database_url: String,
}

impl Drop for Fleet {
    fn drop(&mut self) {
        for child in std::iter::once(&mut self.api).chain(self.workers.iter_mut()) {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn worker(database_url: &str) -> Child {
    gearuq(&["worker", "--workers", "1", "--lease-secs", "8"], database_url)
}

/// Starts the API process and `workers` worker processes on a fresh database, or says why it cannot.
async fn fleet(client: &reqwest::Client, key: &str, workers: usize) -> Option<Fleet> {
    let Some(server) = crate::common::postgres_server_url() else {
        eprintln!("skipped: set GEARUQ_TEST_POSTGRES_URL (scripts/postgres.sh starts a server and prints it)");
        return None;
    };
    let database_url = crate::common::fresh_postgres_database(&server, key);
    let port = free_port();
    let api = gearuq(&["serve", "--no-workers", "--addr", &format!("127.0.0.1:{port}")], &database_url);
    let base = format!("http://127.0.0.1:{port}");
    // The API process migrates the database before it answers; workers start on a migrated schema.
    let mut fleet = Fleet { api, workers: Vec::new(), base, database_url };
    wait_healthy(client, &fleet.base).await;
    fleet.workers = (0..workers).map(|_| worker(&fleet.database_url)).collect();
    Some(fleet)
}

async fn submit_all(client: &reqwest::Client, base: &str, jobs: u64) {
    for seed in 0..jobs {
        let r = client
            .post(format!("{base}/v1/jobs"))
            .json(&crate::common::mc_spec("fleet", 2048, seed))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 202, "{:?}", r.text().await);
    }
}

async fn count(pool: &sqlx::PgPool, sql: &str) -> i64 {
    sqlx::query_scalar(sql).fetch_one(pool).await.unwrap()
}

/// Waits until every one of `jobs` jobs succeeded (none may fail), returning how long it took.
async fn wait_all_succeeded(pool: &sqlx::PgPool, jobs: i64, timeout: Duration) -> Duration {
    let began = Instant::now();
    loop {
        let failed = count(pool, "SELECT COUNT(*) FROM jobs WHERE status IN ('failed', 'cancelled')").await;
        assert_eq!(failed, 0, "a job failed");
        if count(pool, "SELECT COUNT(*) FROM jobs WHERE status = 'succeeded'").await == jobs {
            return began.elapsed();
        }
        assert!(began.elapsed() < timeout, "not every job succeeded in {timeout:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_workers_one_killed_every_job_succeeds_once() {
    let client = reqwest::Client::builder().timeout(Duration::from_secs(30)).build().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let Some(mut fleet) = fleet(&client, &dir.path().display().to_string(), 3).await else { return };
    let pool = sqlx::PgPool::connect(&fleet.database_url).await.unwrap();
    const JOBS: i64 = 300;
    // First the large run, so every worker takes its blocks before the small jobs (claims prefer blocks).
    let split_spec = serde_json::json!({
        "name": "split-100000",
        "time": { "mesh_periods": 20, "steps_per_period": 50 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [ { "method": "mc", "samples": 100000, "seed": 2015 } ],
        "outputs": ["x1", "y2", "theta12"],
        "quantities": [ { "output": "dte", "statistic": "rms" }, { "output": "dynamic_factor", "thresholds": [1.2] } ]
    });
    let r = client.post(format!("{}/v1/jobs", fleet.base)).json(&split_spec).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let split: uuid::Uuid = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().parse().unwrap();
    submit_all(&client, &fleet.base, JOBS as u64).await;

    // Halfway, kill a worker while it holds a job (its lease owner names its pid). It is stopped first, so the
    // job seen running under its lease cannot finish between the look and the kill.
    let victim = fleet.workers[0].id();
    let owner = format!("{victim}-%");
    let deadline = Instant::now() + Duration::from_secs(120);
    let held: uuid::Uuid = loop {
        let done = count(&pool, "SELECT COUNT(*) FROM jobs WHERE status = 'succeeded'").await;
        if done >= JOBS / 2 {
            signal(victim, "-STOP");
            // Let a commit the worker sent just before it stopped land.
            tokio::time::sleep(Duration::from_millis(100)).await;
            let running: Option<uuid::Uuid> =
                sqlx::query_scalar("SELECT id FROM jobs WHERE status = 'running' AND lease_owner LIKE $1")
                    .bind(&owner)
                    .fetch_optional(&pool)
                    .await
                    .unwrap();
            if let Some(id) = running {
                fleet.workers[0].kill().unwrap(); // SIGKILL
                fleet.workers[0].wait().unwrap();
                break id;
            }
            signal(victim, "-CONT");
        }
        assert!(Instant::now() < deadline, "the fleet never reached half the jobs with the victim busy");
        tokio::time::sleep(Duration::from_millis(5)).await;
    };

    // The survivors reclaim the dead worker's job when its lease expires and finish everything.
    wait_all_succeeded(&pool, JOBS + 1, Duration::from_secs(300)).await;
    let results = count(&pool, "SELECT COUNT(*) FROM results").await;
    assert_eq!(results, JOBS + 1, "every job has exactly one result");
    let retried: Vec<(uuid::Uuid, i32)> =
        sqlx::query_as("SELECT id, attempts FROM jobs WHERE attempts <> 1").fetch_all(&pool).await.unwrap();
    // The dead worker's job alone ran twice: no live worker's job was taken from it, none was claimed by two.
    assert_eq!(retried, vec![(held, 2)], "only the killed worker's job may be claimed twice");
    let (status, job) = {
        let r = client.get(format!("{}/v1/jobs/{held}", fleet.base)).send().await.unwrap();
        (r.status(), r.json::<Value>().await.unwrap())
    };
    assert_eq!(status, 200);
    assert_eq!(job["status"], "succeeded", "{job}");

    // The split run: 13 blocks, run by more than one process, every one done and its moments freed...
    let blocks: Vec<(i32, String, Option<String>, bool)> = sqlx::query_as(
        "SELECT block, status, owner, moments IS NOT NULL FROM mc_batches WHERE job_id = $1 ORDER BY block",
    )
    .bind(split)
    .fetch_all(&pool)
    .await
    .unwrap();
    assert_eq!(blocks.len(), 13, "{blocks:?}");
    assert!(blocks.iter().all(|(_, status, _, kept)| status == "done" && !kept), "{blocks:?}");
    let mut owners: Vec<&str> = blocks.iter().filter_map(|(_, _, o, _)| o.as_deref()).collect();
    owners.sort();
    owners.dedup();
    assert!(owners.len() >= 2, "one process ran every block: {owners:?}");
    eprintln!("split run: 13 blocks run by {} worker processes", owners.len());
    // ...whose result is bit for bit that of one process running the whole spec.
    let result: Value =
        client.get(format!("{}/v1/jobs/{split}/result", fleet.base)).send().await.unwrap().json().await.unwrap();
    let one = run_cli(&split_spec, dir.path());
    assert_eq!(result["solvers"][0]["samples"], 100000);
    // serde_json writes the shortest text that reads back as the same f64: equal text is equal bits.
    assert_eq!(result["solvers"][0]["series"], one["solvers"][0]["series"]);
    // The blocks' QoI values, concatenated in block order, give the same distributions and warnings.
    assert_eq!(result["solvers"][0]["quantities"], one["solvers"][0]["quantities"]);
    assert_eq!(result["solvers"][0]["quantities"]["rms(dte)"]["draws"], 100000);
    assert_eq!(result["solvers"][0]["warnings"], one["solvers"][0]["warnings"]);
}

/// Throughput of the same 120 jobs with 1, 2 and 3 worker processes (one job at a time each). Run with
/// `cargo test --test it service_multiprocess:: -- --ignored --nocapture` (the test profile is optimised).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a measurement, not a check: prints jobs per second for 1, 2 and 3 workers"]
async fn throughput_with_one_two_and_three_workers() {
    let client = reqwest::Client::builder().timeout(Duration::from_secs(30)).build().unwrap();
    const JOBS: i64 = 120;
    let mut table = Vec::new();
    for workers in 1..=3 {
        let dir = tempfile::tempdir().unwrap();
        // Jobs are queued before the workers start, so the clock measures running, not submitting.
        let Some(mut fleet) = fleet(&client, &dir.path().display().to_string(), 0).await else { return };
        let pool = sqlx::PgPool::connect(&fleet.database_url).await.unwrap();
        submit_all(&client, &fleet.base, JOBS as u64).await;
        fleet.workers = (0..workers).map(|_| worker(&fleet.database_url)).collect();
        let elapsed = wait_all_succeeded(&pool, JOBS, Duration::from_secs(600)).await;
        table.push((workers, elapsed, JOBS as f64 / elapsed.as_secs_f64()));
    }
    eprintln!("workers  seconds  jobs/s");
    for (workers, elapsed, rate) in table {
        eprintln!("{workers:>7}  {:>7.2}  {rate:>6.1}", elapsed.as_secs_f64());
    }
}

/// Wall time of the paper case's 100,000-sample Monte Carlo (`examples/paper-sigma10.json`'s model and grid)
/// split over 1, 2 and 3 worker processes, against `gearuq run` in one process. Run with
/// `GEARUQ_BIN=target/release/gearuq cargo test --test service_multiprocess split -- --ignored --nocapture`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a measurement, not a check: prints the split run's wall time for 1, 2 and 3 workers"]
async fn split_paper_run_with_one_two_and_three_workers() {
    let client = reqwest::Client::builder().timeout(Duration::from_secs(30)).build().unwrap();
    let spec = serde_json::json!({
        "name": "paper mc-100000",
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } } ],
        "solvers": [ { "method": "mc", "samples": 100000, "seed": 2015 } ]
    });
    let dir = tempfile::tempdir().unwrap();
    let began = Instant::now();
    let one = run_cli(&spec, dir.path());
    let mut table = vec![("gearuq run".to_string(), began.elapsed())];
    for workers in 1..=3 {
        let key = format!("{}-{workers}", dir.path().display());
        let Some(mut fleet) = fleet(&client, &key, 0).await else { return };
        let pool = sqlx::PgPool::connect(&fleet.database_url).await.unwrap();
        let r = client.post(format!("{}/v1/jobs", fleet.base)).json(&spec).send().await.unwrap();
        assert_eq!(r.status(), 202);
        let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
        let began = Instant::now();
        fleet.workers = (0..workers).map(|_| worker(&fleet.database_url)).collect();
        wait_all_succeeded(&pool, 1, Duration::from_secs(600)).await;
        table.push((format!("{workers} worker process(es)"), began.elapsed()));
        let result: Value =
            client.get(format!("{}/v1/jobs/{id}/result", fleet.base)).send().await.unwrap().json().await.unwrap();
        assert_eq!(result["solvers"][0]["series"], one["solvers"][0]["series"], "the split run's bits differ");
    }
    eprintln!("paper case, mc 100,000 samples (13 blocks), same bits in every row");
    for (what, elapsed) in table {
        eprintln!("{what:>22}  {:>6.2} s", elapsed.as_secs_f64());
    }
}
