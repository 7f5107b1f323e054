//! kill -9 the real binary while jobs are queued and running; the next start finishes every job once, with
//! the same result as an uninterrupted run.

use std::time::{Duration, Instant};

use crate::common::{free_port, run_cli, serve, wait_healthy};
use serde_json::Value;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_loses_no_job_and_runs_none_twice() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let client = reqwest::Client::new();
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut server = serve(&db, port, 2, 4);
    wait_healthy(&client, &base).await;
    let mut ids = Vec::new();
    for seed in 0..6 {
        // 100 mesh periods, not the usual 20: a job must outlive the workers' first progress tick (250 ms)
        // by a wide margin, or on a fast machine every job can finish before any shows progress, and the
        // wait below sees none running.
        let mut spec = crate::common::mc_spec("crash", 20000, seed);
        spec["time"]["mesh_periods"] = 100.into();
        let r = client.post(format!("{base}/v1/jobs")).json(&spec).send().await.unwrap();
        assert_eq!(r.status(), 202);
        ids.push(r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string());
    }
    // Wait until a job is running with some progress, then kill without warning.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let list: Value =
            client.get(format!("{base}/v1/jobs?status=running")).send().await.unwrap().json().await.unwrap();
        if list["jobs"].as_array().unwrap().iter().any(|j| j["progress"].as_f64().unwrap() > 0.0) {
            break;
        }
        if Instant::now() >= deadline {
            let all: Value =
                client.get(format!("{base}/v1/jobs?limit=100")).send().await.unwrap().json().await.unwrap();
            panic!("no job seen running with progress in 30 s; the jobs: {all}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server.kill().unwrap(); // SIGKILL
    server.wait().unwrap();

    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut server = serve(&db, port, 2, 4);
    wait_healthy(&client, &base).await;
    let deadline = Instant::now() + Duration::from_secs(240);
    let mut jobs = Vec::new();
    for id in &ids {
        loop {
            let job: Value = client.get(format!("{base}/v1/jobs/{id}")).send().await.unwrap().json().await.unwrap();
            if job["status"] == "succeeded" {
                jobs.push(job);
                break;
            }
            assert!(job["status"] == "queued" || job["status"] == "running", "{job}");
            assert!(Instant::now() < deadline, "job {id} did not finish: {job}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    let interrupted: Vec<&Value> = jobs.iter().filter(|j| j["attempts"] == 2).collect();
    assert!(!interrupted.is_empty(), "no job was interrupted by the kill");
    assert!(jobs.iter().all(|j| j["attempts"].as_u64().unwrap() <= 2), "a job ran more than twice");

    // An interrupted job's result equals an uninterrupted run of its spec.
    let job = interrupted[0];
    let result: Value = client
        .get(format!("{base}/v1/jobs/{}/result", job["id"].as_str().unwrap()))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let cli = run_cli(&job["spec"], dir.path());
    assert_eq!(result["t"], cli["t"]);
    assert_eq!(result["solvers"][0]["series"], cli["solvers"][0]["series"]);

    let list: Value = client.get(format!("{base}/v1/jobs?limit=100")).send().await.unwrap().json().await.unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 6, "a job was duplicated or lost");
    server.kill().unwrap();
    server.wait().unwrap();
}

/// A job in a phase that checks no cancel flag (here the Galerkin projection and factorisation of a PC run
/// of 7,752 unknowns, tens of seconds) must not hold a stopping process past its shutdown grace: SIGTERM
/// ends `gearuq serve` about a grace later, and the job, left running, is back in the queue at the next start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_the_process_after_the_grace_even_when_a_job_does_not_stop() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let url = crate::common::database_url(&db);
    let client = reqwest::Client::new();
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let addr = format!("127.0.0.1:{port}");
    let args =
        ["serve", "--addr", &addr, "--workers", "1", "--shutdown-grace-secs", "1", "--max-galerkin-size", "10000"];
    let mut server = crate::common::gearuq(&args, &url);
    wait_healthy(&client, &base).await;
    let spec = serde_json::json!({
        "uncertain": [
            { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } },
            { "parameter": "mesh_stiffness_mean", "distribution": { "kind": "uniform", "low": 1.8e8, "high": 2.2e8 } },
            { "parameter": "shaft_stiffness_1", "distribution": { "kind": "uniform", "low": 0.9, "high": 1.1 } }
        ],
        "solvers": [{ "method": "pc", "order": 16 }]
    });
    let r = client.post(format!("{base}/v1/jobs")).json(&spec).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let job: Value = client.get(format!("{base}/v1/jobs/{id}")).send().await.unwrap().json().await.unwrap();
        if job["status"] == "running" {
            // Still projecting: the solve reports its first progress only once it integrates.
            assert_eq!(job["progress"], 0.0, "{job}");
            break;
        }
        assert!(Instant::now() < deadline, "the job did not start: {job}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let stopping = Instant::now();
    crate::common::signal(server.id(), "-TERM");
    let exited = loop {
        if let Some(status) = server.try_wait().unwrap() {
            break status;
        }
        if stopping.elapsed() > Duration::from_secs(20) {
            server.kill().unwrap();
            server.wait().unwrap();
            panic!("gearuq serve was still running 20 s after SIGTERM with a 1 s grace");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let took = stopping.elapsed();
    assert!(exited.success(), "{exited}");
    assert!(took < Duration::from_secs(8), "took {took:?} to stop with a 1 s grace");

    // API only: the job is not lost and not run again. SQLite takes back every running job at start;
    // PostgreSQL only those whose lease ran out (other processes may hold theirs), so there it stays `running`
    // until its lease expires and a worker's reclaim loop requeues it.
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let addr = format!("127.0.0.1:{port}");
    let mut server = crate::common::gearuq(&["serve", "--addr", &addr, "--no-workers"], &url);
    wait_healthy(&client, &base).await;
    let job: Value = client.get(format!("{base}/v1/jobs/{id}")).send().await.unwrap().json().await.unwrap();
    let want: &[&str] = if crate::common::postgres() { &["running", "queued"] } else { &["queued"] };
    assert!(want.contains(&job["status"].as_str().unwrap_or_default()), "{job}");
    assert_eq!(job["attempts"], 1, "{job}");
    server.kill().unwrap();
    server.wait().unwrap();
}
