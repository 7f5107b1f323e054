//! The worker pool: claims jobs from the store and runs them, in `gearuq serve` (next to the HTTP API) or
//! alone in `gearuq worker`. It serves no HTTP and knows nothing of it: the HTTP side holds a [`Pool`] to
//! cancel the jobs running here and to wake idle workers, and learns what the workers did through an
//! [`Observer`].
//!
//! - `pool.rs`: the claim loop and the run of one claimed job;
//! - `lease.rs`: heartbeats while a job or block runs, the periodic reclaim of expired leases, store wake-ups;
//! - `blocks.rs`: the sample blocks of a split Monte Carlo solver (`StoreBlocks`);
//! - `retention.rs`: the periodic purge of finished jobs past `--retention-days`.

mod blocks;
mod lease;
mod pool;
mod retention;

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{watch, Notify};
use tokio::task::JoinHandle;
use uuid::Uuid;

use crate::config::{ServeConfig, WorkerConfig};
use crate::jobs::JobResult;
use crate::store::{self, Backend, JobStore, Reclaim, StoreError};

/// The settings the workers read.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Jobs run at once (0: none; the pool then only reclaims expired leases).
    pub workers: usize,
    /// Lease length.
    pub lease: Duration,
    /// Wait for running jobs on shutdown.
    pub shutdown_grace: Duration,
    /// How long finished jobs are kept (`None`: forever); the retention loop purges older ones.
    pub retention: Option<Duration>,
}

impl Settings {
    /// The worker settings a configuration gives.
    pub fn from_config(config: &ServeConfig) -> Settings {
        Settings {
            workers: config.worker_count(),
            lease: Duration::from_secs(config.lease_secs.max(1)),
            shutdown_grace: Duration::from_secs(config.shutdown_grace_secs),
            retention: config.retention_days.map(|d| Duration::from_secs(u64::from(d) * 86_400)),
        }
    }
}

/// What the workers tell the process they run in. The HTTP service counts jobs and solver times for
/// `/metrics` and keeps fresh results in its cache; a worker-only process has nobody to tell (`()`).
pub trait Observer: Send + Sync + 'static {
    /// A job started running in this process.
    fn job_started(&self) {}
    /// A job stopped running in this process, whatever its outcome.
    fn job_stopped(&self) {}
    /// A job's solvers all finished (before the result is checked and stored).
    fn solvers_finished(&self, _result: &JobResult) {}
    /// A job's result was stored: the job succeeded.
    fn result_stored(&self, _id: Uuid, _result: JobResult) {}
}

impl Observer for () {}

/// What the workers of one process share, and what the HTTP side of the process reaches them by.
pub struct Pool {
    /// The job store.
    pub store: Arc<dyn JobStore>,
    /// Settings.
    pub settings: Settings,
    /// This process's lease owner name.
    pub owner: String,
    /// Cancel flags of the jobs (and sample blocks) running in this process.
    running: Mutex<HashMap<Uuid, Arc<AtomicBool>>>,
    /// Woken on every submission so idle workers claim at once.
    wake: Notify,
    /// Set once shutdown began.
    stopping: AtomicBool,
    /// Flips to true when shutdown begins (the claim and reclaim loops end on it; so do SSE streams).
    stop: watch::Sender<bool>,
    observer: Box<dyn Observer>,
}

impl Pool {
    /// A pool over `store`, reporting to `observer`; its claim loop runs once [`spawn`]ed.
    pub fn new(store: Arc<dyn JobStore>, settings: Settings, observer: Box<dyn Observer>) -> Arc<Pool> {
        Arc::new(Pool {
            store,
            settings,
            owner: format!("{}-{}", std::process::id(), Uuid::new_v4().simple()),
            running: Mutex::default(),
            wake: Notify::new(),
            stopping: AtomicBool::new(false),
            stop: watch::channel(false).0,
            observer,
        })
    }

    /// Wakes an idle worker: a job was just queued.
    pub fn job_queued(&self) {
        self.wake.notify_one();
    }

    /// Raises the cancel flag of job `id` if it runs in this process (elsewhere its heartbeat tells it).
    pub fn cancel_here(&self, id: Uuid) {
        if let Some(flag) = self.running.lock().expect("running lock").get(&id) {
            flag.store(true, Ordering::Relaxed);
        }
    }

    /// Whether shutdown began.
    pub fn is_stopping(&self) -> bool {
        self.stopping.load(Ordering::SeqCst)
    }

    /// Begins shutdown: no new claims; running jobs stop and are requeued.
    pub fn stop(&self) {
        self.stopping.store(true, Ordering::SeqCst);
        self.stop.send_replace(true);
    }

    /// A receiver that sees `true` once shutdown began.
    pub fn stop_signal(&self) -> watch::Receiver<bool> {
        self.stop.subscribe()
    }

    /// Registers the cancel flag of something running here under `key` (a job's id, or a block's token).
    fn register(&self, key: Uuid, cancel: Arc<AtomicBool>) {
        self.running.lock().expect("running lock").insert(key, cancel);
    }

    /// Forgets what runs under `key`.
    fn unregister(&self, key: Uuid) {
        self.running.lock().expect("running lock").remove(&key);
    }

    /// Raises every cancel flag: the process is stopping.
    fn cancel_all(&self) {
        for flag in self.running.lock().expect("running lock").values() {
            flag.store(true, Ordering::Relaxed);
        }
    }
}

/// The pool's claim loop on its own task, until [`Pool::stop`].
pub struct Dispatcher(JoinHandle<()>);

/// Starts the claim loop (and the reclaim loop, and the store's wake-ups) of `pool`.
pub fn spawn(pool: &Arc<Pool>) -> Dispatcher {
    // Subscribed before the task starts, so a stop that comes before the loop runs is still seen as a change.
    Dispatcher(tokio::spawn(pool::run(pool.clone(), pool.stop_signal())))
}

impl Dispatcher {
    /// Waits until the loop has ended (after [`Pool::stop`]) and the running jobs stopped or the grace ran out.
    pub async fn join(self) {
        if let Err(e) = self.0.await {
            tracing::error!(error = %e, "the worker pool ended abnormally");
        }
    }
}

/// Opens the store and returns jobs whose worker died to the queue. On SQLite a starting process assumes it
/// is the only one and takes back every running job; on PostgreSQL other processes' live leases are theirs,
/// so only expired ones are taken back.
pub async fn open_store(database_url: &str) -> Result<Arc<dyn JobStore>, StoreError> {
    let store = store::open(database_url).await?;
    let which = match store.backend() {
        Backend::Sqlite => Reclaim::All,
        Backend::Postgres => Reclaim::Expired,
    };
    let recovered = store.reclaim(which).await?;
    if recovered > 0 {
        tracing::warn!(recovered, "jobs left running by a stopped process were returned to the queue");
    }
    Ok(store)
}

/// Runs workers only (`gearuq worker`) until `shutdown` completes, then requeues what could not finish.
pub async fn work(config: WorkerConfig, shutdown: impl Future<Output = ()> + Send + 'static) -> Result<(), StoreError> {
    let config = config.serve_config();
    let store = open_store(&config.database_url).await?;
    if store.backend() == Backend::Sqlite {
        tracing::warn!("a worker on SQLite shares the file with processes on this machine only");
    }
    let pool = Pool::new(store, Settings::from_config(&config), Box::new(()));
    tracing::info!(workers = pool.settings.workers, owner = %pool.owner, "gearuq worker running");
    let dispatcher = spawn(&pool);
    shutdown.await;
    tracing::info!("shutting down: no new claims, requeueing unfinished jobs");
    pool.stop();
    dispatcher.join().await;
    Ok(())
}
