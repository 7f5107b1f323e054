//! A real server on 127.0.0.1:0 with a temporary SQLite file (or, with `GEARUQ_TEST_BACKEND=postgres`, a
//! fresh database on the PostgreSQL server `GEARUQ_TEST_POSTGRES_URL` names), and small helpers to talk to it.
mod oscillator;
mod process;

pub use oscillator::Oscillator;
pub use process::{binary, gearuq, run_cli, run_cli_file, serve, signal};

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use gearuq::config::ServeConfig;
use serde_json::Value;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// A running service.
pub struct TestServer {
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    /// A client for it.
    pub client: reqwest::Client,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<()>>,
}

/// Whether this run tests the PostgreSQL adapter (`GEARUQ_TEST_BACKEND=postgres`).
pub fn postgres() -> bool {
    std::env::var("GEARUQ_TEST_BACKEND").is_ok_and(|b| b == "postgres")
}

/// The PostgreSQL server for tests, when one is configured (`postgres://USER@HOST:PORT/DB`).
pub fn postgres_server_url() -> Option<String> {
    std::env::var("GEARUQ_TEST_POSTGRES_URL").ok().filter(|u| !u.is_empty())
}

/// The database URL a test uses for the file `db`: the file itself on SQLite, or a PostgreSQL database named
/// after it (created if missing), so a test that restarts the service on one file finds its jobs again.
pub fn database_url(db: &Path) -> String {
    if !postgres() {
        return format!("sqlite://{}", db.display());
    }
    let server = postgres_server_url().expect("GEARUQ_TEST_BACKEND=postgres needs GEARUQ_TEST_POSTGRES_URL");
    fresh_postgres_database(&server, &db.display().to_string())
}

/// Creates (once) a database on `server` named after `key` and returns its URL.
pub fn fresh_postgres_database(server: &str, key: &str) -> String {
    use std::hash::{Hash, Hasher};
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    key.hash(&mut hasher);
    let name = format!("gearuq_test_{:016x}", hasher.finish());
    let admin = server.to_string();
    let created = name.clone();
    // Its own thread and runtime: callers are sync functions that run inside a test's runtime.
    std::thread::spawn(move || {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        runtime.block_on(async move {
            use sqlx::Connection;
            let mut conn = sqlx::PgConnection::connect(&admin).await.expect("the test PostgreSQL server answers");
            let exists: Option<i32> = sqlx::query_scalar("SELECT 1 FROM pg_database WHERE datname = $1")
                .bind(&created)
                .fetch_optional(&mut conn)
                .await
                .unwrap();
            if exists.is_none() {
                sqlx::query(&format!("CREATE DATABASE {created}")).execute(&mut conn).await.unwrap();
            }
        })
    })
    .join()
    .unwrap();
    with_database(server, &name)
}

/// `url` with its database replaced by `name`.
fn with_database(url: &str, name: &str) -> String {
    let (base, query) = url.split_once('?').map_or((url, None), |(b, q)| (b, Some(q)));
    let authority_end = base.find("://").map_or(0, |i| i + 3);
    let root = match base[authority_end..].find('/') {
        Some(slash) => &base[..authority_end + slash],
        None => base,
    };
    match query {
        Some(q) => format!("{root}/{name}?{q}"),
        None => format!("{root}/{name}"),
    }
}

/// Rows in the results table of the database at `url`, on either engine.
pub async fn stored_results(url: &str) -> i64 {
    if url.starts_with("sqlite:") {
        let pool = sqlx::SqlitePool::connect(url).await.unwrap();
        sqlx::query_scalar("SELECT COUNT(*) FROM results").fetch_one(&pool).await.unwrap()
    } else {
        let pool = sqlx::PgPool::connect(url).await.unwrap();
        sqlx::query_scalar("SELECT COUNT(*) FROM results").fetch_one(&pool).await.unwrap()
    }
}

/// Defaults for tests: 2 workers, the given database file (or its PostgreSQL stand-in).
pub fn config(db: &Path) -> ServeConfig {
    let mut c = ServeConfig::defaults();
    c.database_url = database_url(db);
    c.workers = Some(2);
    c.shutdown_grace_secs = 20;
    c
}

impl TestServer {
    /// Starts the service with `config`.
    pub async fn start(config: ServeConfig) -> TestServer {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            gearuq::api::serve(config, listener, async {
                let _ = rx.await;
            })
            .await
            .expect("the server runs");
        });
        let client = reqwest::Client::builder().timeout(Duration::from_secs(120)).build().unwrap();
        let server = TestServer { base, client, stop: Some(tx), task: Some(task) };
        server.wait_healthy().await;
        server
    }

    async fn wait_healthy(&self) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Ok(r) = self.client.get(self.url("/healthz")).send().await {
                if r.status() == 200 {
                    return;
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        panic!("the server did not become healthy");
    }

    /// Stops the service gracefully and waits for it.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(task) = self.task.take() {
            tokio::time::timeout(Duration::from_secs(60), task).await.expect("the server stops").unwrap();
        }
    }

    /// An absolute URL.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// POSTs a spec as JSON.
    pub async fn submit(&self, spec: &Value) -> reqwest::Response {
        self.client.post(self.url("/v1/jobs")).json(spec).send().await.unwrap()
    }

    /// Submits a spec and returns the job id, asserting 202.
    pub async fn submit_ok(&self, spec: &Value) -> String {
        let r = self.submit(spec).await;
        assert_eq!(r.status(), 202, "{:?}", r.text().await);
        let job: Value = r.json().await.unwrap();
        job["id"].as_str().unwrap().to_string()
    }

    /// GETs a path as JSON with its status.
    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        let r = self.client.get(self.url(path)).send().await.unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// Polls a job until its status is terminal (or `want`), returning the job.
    pub async fn wait_for(&self, id: &str, want: &[&str], timeout: Duration) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let (status, job) = self.get_json(&format!("/v1/jobs/{id}")).await;
            assert_eq!(status, 200, "{job}");
            let s = job["status"].as_str().unwrap().to_string();
            if want.contains(&s.as_str()) {
                return job;
            }
            assert!(Instant::now() < deadline, "job {id} still {s} (wanted {want:?}): {job}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

/// A small, fast spec (a few mesh periods, small samples).
pub fn small_spec(seed: u64) -> Value {
    serde_json::json!({
        "name": format!("small-{seed}"),
        "time": { "mesh_periods": 4, "steps_per_period": 40 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [ { "method": "pc", "order": 2 }, { "method": "mc", "samples": 50, "seed": seed } ],
        "outputs": ["x1", "y1"]
    })
}

/// A Monte Carlo job of `samples` samples on a 20-period grid (a second or so of work), named `{prefix}-{seed}`:
/// the unit of the tests that kill processes while jobs run.
pub fn mc_spec(prefix: &str, samples: u64, seed: u64) -> Value {
    serde_json::json!({
        "name": format!("{prefix}-{seed}"),
        "time": { "mesh_periods": 20, "steps_per_period": 50 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [ { "method": "mc", "samples": samples, "seed": seed } ],
        "outputs": ["x1"]
    })
}

/// A spec that runs for many seconds unless cancelled.
pub fn long_spec() -> Value {
    serde_json::json!({
        "name": "long",
        "time": { "mesh_periods": 100, "steps_per_period": 100 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } } ],
        "solvers": [ { "method": "mc", "samples": 1000000, "seed": 3 } ],
        "outputs": ["x1"]
    })
}

/// The repository's examples folder.
pub fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name)
}

/// Reads an example spec.
pub fn example_json(name: &str) -> Value {
    serde_json::from_slice(&std::fs::read(example(name)).unwrap()).unwrap()
}

/// A free port on loopback (for service processes a test starts).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Waits until the service at `base` answers `/healthz` with 200.
pub async fn wait_healthy(client: &reqwest::Client, base: &str) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        if let Ok(r) = client.get(format!("{base}/healthz")).send().await {
            if r.status() == 200 {
                return;
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("the server did not start");
}
