//! 1,000 concurrent submissions of small jobs on loopback: all stored, all succeed, none sees a database error.

use std::time::{Duration, Instant};

use crate::common::{config, TestServer};
use serde_json::{json, Value};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thousand_concurrent_submissions_all_stored_and_succeeded() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let spec = |seed: u64| {
        json!({
            "time": { "mesh_periods": 2, "steps_per_period": 20 },
            "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
            "solvers": [ { "method": "pc", "order": 1 }, { "method": "mc", "samples": 8, "seed": seed } ],
            "outputs": ["x1"]
        })
    };
    let client = reqwest::Client::builder().pool_max_idle_per_host(1000).build().unwrap();
    let began = Instant::now();
    let mut tasks = Vec::new();
    for seed in 0..1000u64 {
        let client = client.clone();
        let url = server.url("/v1/jobs");
        let body = spec(seed);
        tasks.push(tokio::spawn(async move {
            let t = Instant::now();
            let r = client.post(url).json(&body).send().await.unwrap();
            let status = r.status().as_u16();
            let text = r.text().await.unwrap();
            (status, text, t.elapsed())
        }));
    }
    let mut latencies = Vec::new();
    let mut ids = std::collections::HashSet::new();
    for t in tasks {
        let (status, text, latency) = t.await.unwrap();
        assert_eq!(status, 202, "{text}");
        assert!(!text.contains("locked"), "{text}");
        let job: Value = serde_json::from_str(&text).unwrap();
        ids.insert(job["id"].as_str().unwrap().to_string());
        latencies.push(latency);
    }
    let elapsed = began.elapsed();
    latencies.sort();
    eprintln!(
        "1000 concurrent submissions in {:.2} s: {:.0}/s, p50 {:?}, p99 {:?}",
        elapsed.as_secs_f64(),
        1000.0 / elapsed.as_secs_f64(),
        latencies[500],
        latencies[990]
    );
    assert_eq!(ids.len(), 1000);

    let deadline = Instant::now() + Duration::from_secs(180);
    loop {
        let metrics = server.client.get(server.url("/metrics")).send().await.unwrap().text().await.unwrap();
        if metrics.contains("gearuq_jobs{status=\"succeeded\"} 1000") {
            break;
        }
        assert!(!metrics.contains("gearuq_jobs{status=\"failed\"} 1"), "{metrics}");
        assert!(Instant::now() < deadline, "not all jobs succeeded:\n{metrics}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    server.stop().await;
}
