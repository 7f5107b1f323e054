//! The life of a job over real HTTP: submit, follow, fetch, cancel, restart, idempotency, limits.

use std::time::Duration;

use crate::common::{config, example, example_json, long_spec, run_cli, run_cli_file, small_spec, TestServer};
use serde_json::{json, Value};

fn problem_type(r: &reqwest::Response) -> String {
    r.headers().get("content-type").and_then(|v| v.to_str().ok()).unwrap_or("").to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn quick_job_result_equals_gearuq_run() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let spec = example_json("quick.json");
    let r = server.submit(&spec).await;
    assert_eq!(r.status(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let job: Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    assert_eq!(job["status"], "queued");
    assert_eq!(job["spec"]["solvers"][0]["label"], "pc-4");
    assert_eq!(job["spec"]["preset"], "guerine2015");
    for key in ["created_at", "started_at", "finished_at", "error", "progress"] {
        assert!(job.get(key).is_some(), "job lacks {key}");
    }

    let done = server.wait_for(&id, &["succeeded", "failed"], Duration::from_secs(60)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["progress"], 1.0);
    assert_eq!(done["attempts"], 1);
    assert!(done["finished_at"].as_str().unwrap() >= done["started_at"].as_str().unwrap());

    let (status, result) = server.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(status, 200);
    assert_eq!(result["job_id"], id.as_str());

    // The CLI on the same spec gives the same numbers.
    let cli = run_cli_file(&example("quick.json"), dir.path());
    assert_eq!(result["t"], cli["t"]);
    assert_eq!(result["solvers"].as_array().unwrap().len(), 3);
    for (a, b) in result["solvers"].as_array().unwrap().iter().zip(cli["solvers"].as_array().unwrap()) {
        assert_eq!(a["label"], b["label"]);
        assert_eq!(a["series"], b["series"], "solver {}", a["label"]);
        assert_eq!(a["samples"], b["samples"]);
    }
    let mc = &result["solvers"][2];
    assert_eq!(mc["samples"], 2000);
    assert!(mc["series"]["x1"]["mean_stderr"].is_array());

    // Downsampled: t and series keep the same points, first and last included.
    let (status, small) = server.get_json(&format!("/v1/jobs/{id}/result?outputs=y1&max_points=50")).await;
    assert_eq!(status, 200);
    let t = small["t"].as_array().unwrap();
    assert_eq!(t.len(), 50);
    assert_eq!(t[0], result["t"][0]);
    assert_eq!(t[49], *result["t"].as_array().unwrap().last().unwrap());
    let series = small["solvers"][0]["series"].as_object().unwrap();
    assert_eq!(series.keys().collect::<Vec<_>>(), vec!["y1"]);
    assert_eq!(series["y1"]["mean"].as_array().unwrap().len(), 50);
    let full_index = result["t"].as_array().unwrap().iter().position(|x| *x == t[10]).unwrap();
    assert_eq!(series["y1"]["mean"][10], result["solvers"][0]["series"]["y1"]["mean"][full_index]);

    // CSV: header and one row per point.
    let csv = server.client.get(server.url(&format!("/v1/jobs/{id}/result.csv?max_points=10"))).send().await.unwrap();
    assert_eq!(csv.status(), 200);
    assert!(csv.headers()["content-type"].to_str().unwrap().starts_with("text/csv"));
    let text = csv.text().await.unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 11);
    assert!(lines[0].starts_with("t,pc-4.x1.mean,pc-4.x1.std,pc-4.y1.mean,pc-4.y1.std,collocation-16.x1.mean"));
    assert!(lines[0].contains("mc-2000.x1.mean_stderr"));
    let last_t: f64 = lines[10].split(',').next().unwrap().parse().unwrap();
    assert_eq!(last_t, result["t"].as_array().unwrap().last().unwrap().as_f64().unwrap());

    // Listed, and the metrics count it.
    let (_, list) = server.get_json("/v1/jobs").await;
    assert_eq!(list["jobs"][0]["id"], id.as_str());
    let metrics = server.client.get(server.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("gearuq_jobs{status=\"succeeded\"} 1"), "{metrics}");
    assert!(metrics.contains("gearuq_queue_depth 0"));
    assert!(metrics.contains("gearuq_solver_duration_seconds_count{method=\"mc\"} 1"));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn error_bodies_are_problem_json() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0); // nothing runs, so a job stays queued
    let server = TestServer::start(c).await;

    let r = server.client.get(server.url("/v1/jobs/0190a0a0-0000-7000-8000-000000000000")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(problem_type(&r), "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["status"], 404);
    assert_eq!(p["type"], "urn:gearuq:problem:not-found");
    assert!(p["title"].is_string() && p["detail"].is_string());

    let r = server.client.get(server.url("/v1/jobs/0190a0a0-0000-7000-8000-000000000000/result")).send().await.unwrap();
    assert_eq!(r.status(), 404);

    let id = server.submit_ok(&small_spec(1)).await;
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409);
    assert_eq!(problem_type(&r), "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["status"], 409);
    assert!(p["detail"].as_str().unwrap().contains("Queued"), "{p}");
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result.csv"))).send().await.unwrap();
    assert_eq!(r.status(), 409);

    let mut bad = small_spec(1);
    bad["solvers"][0]["order"] = json!(-1);
    bad["uncertain"][0]["distribution"]["std"] = json!(0);
    let r = server.submit(&bad).await;
    assert_eq!(r.status(), 422);
    assert_eq!(problem_type(&r), "application/problem+json");
    let p: Value = r.json().await.unwrap();
    let paths: Vec<&str> = p["errors"].as_array().unwrap().iter().map(|e| e["path"].as_str().unwrap()).collect();
    assert!(paths.contains(&"solvers[0].order"), "{p}");
    assert!(paths.contains(&"uncertain[0].distribution.std"), "{p}");
    assert!(p["errors"][0]["message"].as_str().unwrap().len() > 3);

    let r = server.client.get(server.url("/no/such/route")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(problem_type(&r), "application/problem+json");
    let r = server.client.delete(server.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(r.status(), 405);
    assert_eq!(problem_type(&r), "application/problem+json");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_ends_queued_and_running_jobs_as_cancelled() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(1);
    let server = TestServer::start(c).await;
    let running = server.submit_ok(&long_spec()).await;
    let queued = server.submit_ok(&long_spec()).await;
    server.wait_for(&running, &["running"], Duration::from_secs(20)).await;

    let r = server.client.post(server.url(&format!("/v1/jobs/{queued}/cancel"))).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let job: Value = r.json().await.unwrap();
    assert_eq!(job["status"], "cancelled");

    let r = server.client.post(server.url(&format!("/v1/jobs/{running}/cancel"))).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let job = server.wait_for(&running, &["cancelled", "succeeded", "failed"], Duration::from_secs(20)).await;
    assert_eq!(job["status"], "cancelled");
    assert!(job["finished_at"].is_string());
    let r = server.client.get(server.url(&format!("/v1/jobs/{running}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409);

    let r =
        server.client.post(server.url("/v1/jobs/0190a0a0-0000-7000-8000-000000000000/cancel")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_on_the_same_database_keeps_jobs_and_results() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let server = TestServer::start(config(&db)).await;
    let done = server.submit_ok(&small_spec(11)).await;
    server.wait_for(&done, &["succeeded"], Duration::from_secs(60)).await;
    let (_, before) = server.get_json(&format!("/v1/jobs/{done}/result")).await;
    server.stop().await;

    // Second life, no workers: the first job and its result are still there; a job submitted now stays queued.
    let mut c = config(&db);
    c.workers = Some(0);
    let server = TestServer::start(c).await;
    let (status, job) = server.get_json(&format!("/v1/jobs/{done}")).await;
    assert_eq!(status, 200);
    assert_eq!(job["status"], "succeeded");
    let (status, after) = server.get_json(&format!("/v1/jobs/{done}/result")).await;
    assert_eq!(status, 200);
    assert_eq!(before, after);
    let pending = server.submit_ok(&small_spec(12)).await;
    server.stop().await;

    // Third life with workers: the queued job runs.
    let server = TestServer::start(config(&db)).await;
    let job = server.wait_for(&pending, &["succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["attempts"], 1);
    let (_, list) = server.get_json("/v1/jobs").await;
    assert_eq!(list["jobs"].as_array().unwrap().len(), 2);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idempotency_key_replays_the_same_job_and_refuses_another_body() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0);
    c.idempotency_ttl_secs = 1;
    let server = TestServer::start(c).await;
    let post = |spec: Value, key: &str| {
        server.client.post(server.url("/v1/jobs")).header("Idempotency-Key", key).json(&spec).send()
    };
    let a: Value = post(small_spec(1), "key-1").await.unwrap().json().await.unwrap();
    let r = post(small_spec(1), "key-1").await.unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(r.headers()["idempotent-replayed"], "true");
    let b: Value = r.json().await.unwrap();
    assert_eq!(a["id"], b["id"]);

    let r = post(small_spec(2), "key-1").await.unwrap();
    assert_eq!(r.status(), 422);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["path"], "Idempotency-Key");

    let other: Value = post(small_spec(1), "key-2").await.unwrap().json().await.unwrap();
    assert_ne!(other["id"], a["id"]);

    // After the TTL the key names a new job.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let c: Value = post(small_spec(2), "key-1").await.unwrap().json().await.unwrap();
    assert_ne!(c["id"], a["id"]);
    let (_, list) = server.get_json("/v1/jobs").await;
    assert_eq!(list["jobs"].as_array().unwrap().len(), 3);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queue_past_its_depth_answers_429_with_retry_after() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0);
    c.max_queue_depth = 3;
    let server = TestServer::start(c).await;
    let mut ids = Vec::new();
    for seed in 0..3 {
        ids.push(server.submit_ok(&small_spec(seed)).await);
    }
    let r = server.submit(&small_spec(9)).await;
    assert_eq!(r.status(), 429);
    assert!(r.headers()["retry-after"].to_str().unwrap().parse::<u64>().unwrap() >= 1);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["type"], "urn:gearuq:problem:queue-full");
    let keyed = server.client.post(server.url("/v1/jobs")).header("Idempotency-Key", "k").json(&small_spec(9));
    assert_eq!(keyed.send().await.unwrap().status(), 429);
    // A job leaving the queue frees a place.
    let r = server.client.post(server.url(&format!("/v1/jobs/{}/cancel", ids[0]))).send().await.unwrap();
    assert_eq!(r.status(), 202);
    server.submit_ok(&small_spec(9)).await;
    assert_eq!(server.submit(&small_spec(10)).await.status(), 429);
    let metrics = server.client.get(server.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("gearuq_queue_depth 3"), "{metrics}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn diverging_undamped_job_fails_with_a_clear_error_and_no_result() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let spec = json!({
        "model": { "rayleigh_alpha": 0, "rayleigh_beta": 0 },
        "time": { "mesh_periods": 100, "steps_per_period": 50 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } } ],
        "solvers": [ { "method": "mc", "samples": 200, "seed": 1 } ],
        "outputs": ["x1"]
    });
    let id = server.submit_ok(&spec).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(job["status"], "failed");
    let error = job["error"].as_str().unwrap();
    assert!(error.starts_with("solver mc-200:"), "{error}");
    assert!(error.contains("diverged"), "{error}");
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409);
    server.stop().await;
    // Nothing was stored for it.
    assert_eq!(crate::common::stored_results(&crate::common::database_url(&dir.path().join("jobs.db"))).await, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn list_is_newest_first_with_a_next_cursor() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0);
    let server = TestServer::start(c).await;
    let mut ids = Vec::new();
    for seed in 0..5 {
        ids.push(server.submit_ok(&small_spec(seed)).await);
    }
    let (status, page1) = server.get_json("/v1/jobs?limit=2").await;
    assert_eq!(status, 200);
    let got: Vec<&str> = page1["jobs"].as_array().unwrap().iter().map(|j| j["id"].as_str().unwrap()).collect();
    assert_eq!(got, vec![ids[4].as_str(), ids[3].as_str()]);
    let next = page1["next_url"].as_str().unwrap();
    let (_, page2) = server.get_json(next).await;
    let got: Vec<&str> = page2["jobs"].as_array().unwrap().iter().map(|j| j["id"].as_str().unwrap()).collect();
    assert_eq!(got, vec![ids[2].as_str(), ids[1].as_str()]);
    let (_, page3) = server.get_json(page2["next_url"].as_str().unwrap()).await;
    assert_eq!(page3["jobs"].as_array().unwrap().len(), 1);
    assert!(page3["next"].is_null());
    let (_, queued) = server.get_json("/v1/jobs?status=succeeded").await;
    assert_eq!(queued["jobs"].as_array().unwrap().len(), 0);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_stream_status_until_the_job_ends() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let id = server.submit_ok(&small_spec(5)).await;
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/events"))).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("text/event-stream"));
    let text = tokio::time::timeout(Duration::from_secs(60), r.text()).await.unwrap().unwrap();
    assert!(text.contains("event: status"), "{text}");
    let last = text.lines().rfind(|l| l.starts_with("data:")).unwrap();
    let data: Value = serde_json::from_str(last.trim_start_matches("data:").trim()).unwrap();
    assert_eq!(data["status"], "succeeded");
    assert_eq!(data["id"], id.as_str());
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn preset_health_and_openapi_answer() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let (status, preset) = server.get_json("/v1/presets/guerine2015").await;
    assert_eq!(status, 200);
    assert_eq!(preset["model"]["mesh_stiffness_mean"], 2e8);
    assert_eq!(preset["model"]["wheel_radius"], 1.0);
    assert_eq!(preset["time"]["mesh_periods"], 100);
    assert_eq!(preset["time"]["steps_per_period"], 100);
    let density = preset["parameters"].as_array().unwrap().iter().find(|p| p["name"] == "density").unwrap();
    assert_eq!(density["value"], 7860.0);
    assert!(density["unit"].is_string() && density["description"].is_string());

    let (status, health) = server.get_json("/healthz").await;
    assert_eq!((status, health["status"].as_str()), (200, Some("ok")));

    let (status, doc) = server.get_json("/openapi.json").await;
    assert_eq!(status, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    let paths = doc["paths"].as_object().unwrap();
    for (path, method) in [
        ("/v1/jobs", "post"),
        ("/v1/jobs", "get"),
        ("/v1/jobs/{id}", "get"),
        ("/v1/jobs/{id}", "delete"),
        ("/v1/jobs/{id}/result", "get"),
        ("/v1/jobs/{id}/result.csv", "get"),
        ("/v1/jobs/{id}/cancel", "post"),
        ("/v1/jobs/{id}/events", "get"),
        ("/v1/presets/guerine2015", "get"),
        ("/healthz", "get"),
        ("/metrics", "get"),
        ("/openapi.json", "get"),
    ] {
        assert!(paths.get(path).and_then(|p| p.get(method)).is_some(), "{method} {path} missing from the document");
    }
    // Every documented operation is served: none falls through to the no-route fallback.
    let any_id = "0190a0a0-0000-7000-8000-000000000000";
    for (path, ops) in paths {
        for method in ops.as_object().unwrap().keys() {
            let url = server.url(&path.replace("{id}", any_id));
            let m = reqwest::Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
            let r = server
                .client
                .request(m, &url)
                .header("content-type", "application/json")
                .body("{}")
                .send()
                .await
                .unwrap();
            let status = r.status().as_u16();
            let body = r.text().await.unwrap_or_default();
            assert!(!body.contains("no route for"), "{method} {path} is documented but not routed");
            assert_ne!(status, 405, "{method} {path}");
        }
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn graceful_shutdown_requeues_a_running_job_without_using_an_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let mut c = config(&db);
    c.workers = Some(1);
    let server = TestServer::start(c).await;
    let id = server.submit_ok(&long_spec()).await;
    server.wait_for(&id, &["running"], Duration::from_secs(20)).await;
    let began = std::time::Instant::now();
    server.stop().await;
    assert!(began.elapsed() < Duration::from_secs(15), "shutdown took {:?}", began.elapsed());

    let mut c = config(&db);
    c.workers = Some(0);
    let server = TestServer::start(c).await;
    let (_, job) = server.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(job["status"], "queued", "{job}");
    assert_eq!(job["attempts"], 0);
    assert_eq!(job["progress"], 0.0);
    server.stop().await;
}

/// The split run's rows of `job` in the database at `url`: (block, status, attempts, whether moments are kept).
async fn block_rows(url: &str, job: &str) -> Vec<(i64, String, i64, bool)> {
    let sql = "SELECT block, status, attempts, moments IS NOT NULL FROM mc_batches WHERE job_id = $1 ORDER BY block";
    if url.starts_with("sqlite:") {
        let pool = sqlx::SqlitePool::connect(url).await.unwrap();
        sqlx::query_as(&sql.replace("$1", "?")).bind(job).fetch_all(&pool).await.unwrap()
    } else {
        let pool = sqlx::PgPool::connect(url).await.unwrap();
        let rows: Vec<(i32, String, i32, bool)> =
            sqlx::query_as(&sql.replace("$1", "$1::uuid")).bind(job).fetch_all(&pool).await.unwrap();
        rows.into_iter().map(|(b, s, a, m)| (b as i64, s, a as i64, m)).collect()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn split_monte_carlo_equals_gearuq_run_bit_for_bit() {
    use gearuq::uq::monte_carlo::BLOCK_SAMPLES;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let server = TestServer::start(config(&db)).await;
    // Two whole blocks and a short third, after a solver that is not split.
    let samples = 2 * BLOCK_SAMPLES + 3000;
    let spec = json!({
        "name": "split",
        "time": { "mesh_periods": 4, "steps_per_period": 40 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [ { "method": "pc", "order": 3 }, { "method": "mc", "samples": samples, "seed": 11 } ],
        "outputs": ["x1", "theta12", "dte"],
        // Every block hands back its samples' QoI values with its moments.
        "quantities": [
            { "output": "dte", "statistic": "rms" },
            { "output": "dynamic_factor", "thresholds": [1.5] },
            { "output": "mesh_force", "statistic": "max_abs", "window": { "from_period": 1, "to_period": 4 } }
        ],
        "probabilities": [0.05, 0.5, 0.95]
    });
    let id = server.submit_ok(&spec).await;
    let done = server.wait_for(&id, &["succeeded", "failed"], Duration::from_secs(120)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let (_, result) = server.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(result["solvers"][1]["samples"], samples);
    let mc = &result["solvers"][1];
    assert_eq!(mc["quantities"]["rms(dte)"]["draws"], samples, "{}", mc["quantities"]);
    assert_eq!(mc["quantities"]["dynamic_factor"]["exceedance"].as_array().unwrap().len(), 1);

    let cli = run_cli(&spec, dir.path());
    for (a, b) in result["solvers"].as_array().unwrap().iter().zip(cli["solvers"].as_array().unwrap()) {
        // serde_json writes the shortest text that reads back as the same f64: equal text is equal bits.
        assert_eq!(a["series"], b["series"], "solver {}", a["label"]);
        assert_eq!(a["quantities"], b["quantities"], "solver {}", a["label"]);
        // The contact-loss warning (the nominal gear loses contact) is the same too.
        assert_eq!(a["warnings"], b["warnings"], "solver {}", a["label"]);
    }
    assert!(
        mc["warnings"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().starts_with("contact loss")),
        "{}",
        mc["warnings"]
    );

    // Three blocks, each run once and done; their moments freed once the job ended.
    let rows = block_rows(&crate::common::database_url(&db), &id).await;
    assert_eq!(rows.len(), 3, "{rows:?}");
    for (i, (block, status, attempts, kept)) in rows.iter().enumerate() {
        assert_eq!((*block, status.as_str(), *attempts, *kept), (i as i64, "done", 1, false), "{rows:?}");
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn split_monte_carlo_with_diverging_samples_fails_naming_them() {
    use gearuq::uq::monte_carlo::BLOCK_SAMPLES;
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let samples = BLOCK_SAMPLES + 100;
    let spec = json!({
        "model": { "rayleigh_alpha": 0, "rayleigh_beta": 0 },
        "time": { "mesh_periods": 100, "steps_per_period": 20 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } } ],
        "solvers": [ { "method": "mc", "samples": samples, "seed": 1 } ],
        "outputs": ["x1"]
    });
    let id = server.submit_ok(&spec).await;
    let job = server.wait_for(&id, &["failed", "succeeded"], Duration::from_secs(120)).await;
    assert_eq!(job["status"], "failed", "{job}");
    let error = job["error"].as_str().unwrap();
    assert!(error.starts_with(&format!("solver mc-{samples}:")), "{error}");
    // The first block found failing ends the job (the others' work would be wasted); it names its samples.
    assert!(error.contains("diverged"), "{error}");
    assert!(
        error.ends_with("; samples 0 to 8191") || error.ends_with(&format!("; samples 8192 to {}", samples - 1)),
        "{error}"
    );
    let r = server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap();
    assert_eq!(r.status(), 409);
    server.stop().await;
}
