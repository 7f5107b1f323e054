//! A stalled worker process (SIGSTOP) loses its lease to a second process; when it wakes (SIGCONT) it can
//! overwrite nothing: the job ends succeeded once, on attempt 2, with the result of an uninterrupted run.

use std::time::{Duration, Instant};

use crate::common::{free_port, run_cli, serve, signal, wait_healthy};
use serde_json::{json, Value};

async fn job(client: &reqwest::Client, base: &str, id: &str) -> Value {
    client.get(format!("{base}/v1/jobs/{id}")).send().await.unwrap().json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_worker_loses_its_lease_and_cannot_overwrite_the_new_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let client = reqwest::Client::builder().timeout(Duration::from_secs(30)).build().unwrap();
    let (port_a, port_b) = (free_port(), free_port());
    let (base_a, base_b) = (format!("http://127.0.0.1:{port_a}"), format!("http://127.0.0.1:{port_b}"));
    let mut a = serve(&db, port_a, 1, 2);
    wait_healthy(&client, &base_a).await;
    // 100 mesh periods: the job must outlive the worker's first progress tick (250 ms) by a wide margin, or on
    // a fast machine it can finish before it ever shows progress, and A is not stopped mid-run.
    let spec = json!({
        "time": { "mesh_periods": 100, "steps_per_period": 50 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [ { "method": "mc", "samples": 30000, "seed": 4 } ],
        "outputs": ["x1"]
    });
    let r = client.post(format!("{base_a}/v1/jobs")).json(&spec).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    // Stop A once a block is done: by then it has planned the blocks, so it is not frozen inside the planning
    // transaction. Frozen there, it would hold SQLite's write lock (which no other process can take from it) and
    // B could not even start; PostgreSQL ends such a session itself (`store_stalled_transaction::`).
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let j = job(&client, &base_a, &id).await;
        assert!(j["status"] == "queued" || j["status"] == "running", "A must still be running when it is stopped: {j}");
        if j["status"] == "running" && j["progress"].as_f64().unwrap() > 0.0 {
            break;
        }
        assert!(Instant::now() < deadline, "the job never made progress: {j}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    signal(a.id(), "-STOP");

    let mut b = serve(&db, port_b, 1, 2);
    wait_healthy(&client, &base_b).await;
    let deadline = Instant::now() + Duration::from_secs(120);
    let done = loop {
        let j = job(&client, &base_b, &id).await;
        if j["status"] == "succeeded" || j["status"] == "failed" {
            break j;
        }
        assert!(Instant::now() < deadline, "B never finished the job: {j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2, "{done}");
    let result_b: Value =
        client.get(format!("{base_b}/v1/jobs/{id}/result")).send().await.unwrap().json().await.unwrap();

    // Wake the stale worker and give it time to try to write.
    signal(a.id(), "-CONT");
    tokio::time::sleep(Duration::from_secs(4)).await;
    let after = job(&client, &base_b, &id).await;
    assert_eq!(after["status"], "succeeded");
    assert_eq!(after["attempts"], 2);
    assert_eq!(after["finished_at"], done["finished_at"], "the stale attempt rewrote the job");
    let result_after: Value =
        client.get(format!("{base_b}/v1/jobs/{id}/result")).send().await.unwrap().json().await.unwrap();
    assert_eq!(result_after, result_b);
    // And the result is the seed's, as an uninterrupted run gives it.
    let cli = run_cli(&done["spec"], dir.path());
    assert_eq!(result_b["solvers"][0]["series"], cli["solvers"][0]["series"]);
    for child in [&mut a, &mut b] {
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
