//! The store's contract, through the `JobStore` trait, on whichever engine the run tests (SQLite, or
//! PostgreSQL with `GEARUQ_TEST_BACKEND=postgres`): fencing on the attempt, bounded attempts, leases,
//! shutdown requeues and non-finite results, ownership (lists by owner, idempotency keys and queue shares per
//! principal) and tokens, the same on both adapters.

use std::sync::Arc;
use std::time::Duration;

use gearuq::auth::Role;
use gearuq::jobs::{JobResult, JobSpec, Limits};
use gearuq::store::{JobStatus, JobStore, Lease, NewJob, NewToken, Reclaim, StoreError};
use uuid::Uuid;

/// A small valid spec (also the other store suites').
pub(crate) fn spec() -> JobSpec {
    gearuq::jobs::parse_spec(
        br#"{"uncertain": [{"parameter": "wheel_radius", "distribution": {"kind": "normal", "mean": 1, "std": 0.1}}],
             "solvers": [{"method": "pc", "order": 2}]}"#,
        &Limits::default(),
    )
    .unwrap()
}

async fn store_with_job(max_attempts: u32) -> (tempfile::TempDir, Arc<dyn JobStore>, Uuid) {
    let dir = tempfile::tempdir().unwrap();
    let store = gearuq::store::open(&crate::common::database_url(&dir.path().join("t.db"))).await.unwrap();
    let id = Uuid::now_v7();
    let new = NewJob { id, max_attempts, ..owned("a", None, None) };
    store.submit(new).await.unwrap();
    (dir, store, id)
}

fn tiny_result(id: Uuid) -> JobResult {
    JobResult { job_id: id.to_string(), t: vec![0.0, 1.0], solvers: vec![] }
}

const SHORT: Duration = Duration::from_millis(1);
const LONG: Duration = Duration::from_secs(60);

#[tokio::test]
async fn stale_worker_cannot_overwrite_a_reclaimed_attempt() {
    let (_dir, store, id) = store_with_job(3).await;
    let first = store.claim("a", SHORT).await.unwrap().unwrap();
    assert_eq!(first.attempt, 1);
    tokio::time::sleep(Duration::from_millis(10)).await;
    assert_eq!(store.reclaim(Reclaim::Expired).await.unwrap(), 1);
    let second = store.claim("b", LONG).await.unwrap().unwrap();
    assert_eq!((second.id, second.attempt), (id, 2));
    // The first worker wakes up: every write of its attempt is refused.
    assert_eq!(store.heartbeat(id, 1, 0.5, LONG).await.unwrap(), Lease::Lost);
    assert!(!store.complete(id, 1, &tiny_result(id)).await.unwrap());
    assert!(!store.fail(id, 1, "stale").await.unwrap());
    assert_eq!(store.get(id).await.unwrap().unwrap().status, JobStatus::Running);
    assert_eq!(store.heartbeat(id, 2, 0.5, LONG).await.unwrap(), Lease::Held);
    assert!(store.complete(id, 2, &tiny_result(id)).await.unwrap());
    let job = store.get(id).await.unwrap().unwrap();
    assert_eq!((job.status, job.attempts), (JobStatus::Succeeded, 2));
    assert_eq!(store.result(id).await.unwrap().unwrap(), tiny_result(id));
}

#[tokio::test]
async fn attempts_are_bounded_and_shown() {
    let (_dir, store, id) = store_with_job(2).await;
    for _ in 0..2 {
        store.claim("a", SHORT).await.unwrap().unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
        store.reclaim(Reclaim::Expired).await.unwrap();
    }
    let job = store.get(id).await.unwrap().unwrap();
    assert_eq!((job.status, job.attempts, job.max_attempts), (JobStatus::Failed, 2, 2));
    assert!(job.error.unwrap().contains("gave up after 2 attempts"));
    assert!(store.claim("a", LONG).await.unwrap().is_none());
}

#[tokio::test]
async fn a_live_lease_is_not_reclaimed_but_startup_reclaims_all() {
    let (_dir, store, id) = store_with_job(3).await;
    store.claim("a", LONG).await.unwrap().unwrap();
    assert_eq!(store.reclaim(Reclaim::Expired).await.unwrap(), 0);
    assert_eq!(store.reclaim(Reclaim::All).await.unwrap(), 1);
    let job = store.get(id).await.unwrap().unwrap();
    assert_eq!((job.status, job.progress), (JobStatus::Queued, 0.0));
}

#[tokio::test]
async fn shutdown_requeue_does_not_use_an_attempt_unless_cancel_was_asked() {
    let (_dir, store, id) = store_with_job(3).await;
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    assert!(store.requeue(id, c.attempt).await.unwrap());
    let job = store.get(id).await.unwrap().unwrap();
    assert_eq!((job.status, job.attempts), (JobStatus::Queued, 0));
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    assert_eq!(c.attempt, 1);
    let job = store.cancel(id).await.unwrap().unwrap();
    assert_eq!((job.status, job.cancel_requested), (JobStatus::Running, true));
    assert_eq!(store.heartbeat(id, 1, 0.1, LONG).await.unwrap(), Lease::CancelRequested);
    assert!(store.requeue(id, 1).await.unwrap());
    assert_eq!(store.get(id).await.unwrap().unwrap().status, JobStatus::Cancelled);
}

#[tokio::test]
async fn non_finite_results_are_never_stored() {
    let (_dir, store, id) = store_with_job(3).await;
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    let mut r = tiny_result(id);
    r.t[1] = f64::NAN;
    assert!(matches!(store.complete(id, c.attempt, &r).await, Err(StoreError::NonFinite)));
    assert!(store.result(id).await.unwrap().is_none());
    assert_eq!(store.get(id).await.unwrap().unwrap().status, JobStatus::Running);
}

/// Many claimers at once (threads of one process here, processes in service_multiprocess): each job is
/// claimed exactly once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_claims_take_each_job_once() {
    let (_dir, store, first) = store_with_job(3).await;
    let mut ids = vec![first];
    for _ in 0..39 {
        let id = Uuid::now_v7();
        store.submit(NewJob { id, ..owned("a", None, None) }).await.unwrap();
        ids.push(id);
    }
    let claimers: Vec<_> = (0..8)
        .map(|w| {
            let store = store.clone();
            tokio::spawn(async move {
                let mut got = Vec::new();
                while let Some(c) = store.claim(&format!("w{w}"), LONG).await.unwrap() {
                    assert_eq!(c.attempt, 1);
                    got.push(c.id);
                }
                got
            })
        })
        .collect();
    let mut claimed = Vec::new();
    for c in claimers {
        claimed.extend(c.await.unwrap());
    }
    claimed.sort();
    ids.sort();
    assert_eq!(claimed, ids, "every job claimed once, none twice");
}

/// A block's output tagged by `tag`: its moments and two QoIs' values (what a split run with quantities keeps).
fn block_moments(tag: f64) -> gearuq::uq::monte_carlo::Block {
    let moments = gearuq::uq::statistics::Moments {
        weight: 8192.0,
        count: 8192,
        mean: vec![tag, -tag],
        m2: vec![1.0, 2.0],
        m3: vec![0.5, -0.5],
        m4: vec![3.0, 4.0],
    };
    gearuq::uq::monte_carlo::Block { moments, values: vec![vec![tag, 1e-7, -0.0], vec![2.0 * tag, 3.0, 4.0]] }
}

#[tokio::test]
async fn sample_blocks_are_planned_by_the_job_attempt_claimed_in_order_and_fenced() {
    use gearuq::store::BatchKey;
    let (_dir, store, id) = store_with_job(2).await;
    let job = store.claim("coordinator", LONG).await.unwrap().unwrap();
    // Only the attempt holding the job may plan; planning again keeps what exists.
    assert!(!store.plan_batches(id, job.attempt + 1, 0, 3).await.unwrap());
    assert!(store.plan_batches(id, job.attempt, 0, 3).await.unwrap());
    assert!(store.plan_batches(id, job.attempt, 0, 3).await.unwrap());
    let s = store.batch_summary(id, 0).await.unwrap();
    assert_eq!((s.total, s.done, s.failed, s.exhausted), (3, 0, None, None));

    let b0 = store.claim_batch("a", Duration::from_millis(400), None).await.unwrap().unwrap();
    assert_eq!((b0.key, b0.attempt), (BatchKey { job: id, solver: 0, block: 0 }, 1));
    assert_eq!(b0.spec, job.spec);
    let b1 = store.claim_batch("b", LONG, Some(id)).await.unwrap().unwrap();
    assert_eq!(b1.key.block, 1);
    // Another job's filter finds nothing.
    assert!(store.claim_batch("c", LONG, Some(Uuid::now_v7())).await.unwrap().is_none());
    let b2 = store.claim_batch("c", LONG, None).await.unwrap().unwrap();
    assert_eq!(b2.key.block, 2);

    // Block 0's lease expires: the next claim takes it over, and the first holder is fenced out.
    tokio::time::sleep(Duration::from_millis(450)).await;
    let b0_again = store.claim_batch("d", LONG, None).await.unwrap().unwrap();
    assert_eq!((b0_again.key.block, b0_again.attempt), (0, 2));
    assert_eq!(store.heartbeat_batch(b0.key, 1, LONG).await.unwrap(), Lease::Lost);
    assert!(!store.complete_batch(b0.key, 1, &block_moments(9.0)).await.unwrap());
    assert_eq!(store.heartbeat_batch(b0.key, 2, LONG).await.unwrap(), Lease::Held);
    assert!(store.complete_batch(b0.key, 2, &block_moments(1.0)).await.unwrap());
    assert_eq!(store.batch_block(b0.key).await.unwrap().unwrap(), block_moments(1.0));
    // A block not done has no moments to read.
    assert!(store.batch_block(b1.key).await.unwrap().is_none());

    // A stopping worker gives its block back without spending the attempt.
    assert!(store.release_batch(b1.key, 1).await.unwrap());
    let b1_again = store.claim_batch("e", LONG, None).await.unwrap().unwrap();
    assert_eq!((b1_again.key.block, b1_again.attempt), (1, 1));
    assert!(store.complete_batch(b1.key, 1, &block_moments(2.0)).await.unwrap());
    assert!(store.fail_batch(b2.key, 1, "samples diverged").await.unwrap());
    let s = store.batch_summary(id, 0).await.unwrap();
    assert_eq!((s.total, s.done, s.failed), (3, 2, Some((2, "samples diverged".to_string()))));
    assert!(store.claim_batch("f", LONG, None).await.unwrap().is_none(), "done and failed blocks are not claimed");

    // The job ends: its blocks' moments are freed.
    assert!(store.complete(id, job.attempt, &tiny_result(id)).await.unwrap());
    assert!(store.batch_block(b0.key).await.unwrap().is_none());
}

#[tokio::test]
async fn sample_blocks_of_a_cancelled_job_stop_and_lost_blocks_run_out_of_attempts() {
    let (_dir, store, id) = store_with_job(1).await;
    let job = store.claim("coordinator", LONG).await.unwrap().unwrap();
    assert!(store.plan_batches(id, job.attempt, 0, 2).await.unwrap());
    let b0 = store.claim_batch("a", SHORT, None).await.unwrap().unwrap();
    tokio::time::sleep(Duration::from_millis(10)).await;
    // One attempt allowed, and block 0's worker vanished: nobody claims it again, and the summary says so.
    let b1 = store.claim_batch("b", LONG, None).await.unwrap().unwrap();
    assert_eq!(b1.key.block, 1);
    assert!(store.claim_batch("c", LONG, None).await.unwrap().is_none());
    assert_eq!(store.batch_summary(id, 0).await.unwrap().exhausted, Some((0, 1)));
    // A cancel asked for the job: its blocks' heartbeats are lost and their results refused.
    store.cancel(id).await.unwrap();
    assert_eq!(store.heartbeat_batch(b1.key, 1, LONG).await.unwrap(), Lease::Lost);
    assert!(!store.complete_batch(b1.key, 1, &block_moments(1.0)).await.unwrap());
    assert!(store.heartbeat_batch(b0.key, 1, LONG).await.unwrap() == Lease::Lost);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_block_claims_take_each_block_once() {
    let (_dir, store, id) = store_with_job(3).await;
    let job = store.claim("coordinator", LONG).await.unwrap().unwrap();
    assert!(store.plan_batches(id, job.attempt, 1, 30).await.unwrap());
    let claimers: Vec<_> = (0..6)
        .map(|w| {
            let store = store.clone();
            tokio::spawn(async move {
                let mut got = Vec::new();
                while let Some(b) = store.claim_batch(&format!("w{w}"), LONG, None).await.unwrap() {
                    assert_eq!(b.attempt, 1);
                    got.push(b.key.block);
                }
                got
            })
        })
        .collect();
    let mut claimed = Vec::new();
    for c in claimers {
        claimed.extend(c.await.unwrap());
    }
    claimed.sort();
    assert_eq!(claimed, (0..30).collect::<Vec<u64>>(), "every block claimed once, none twice");
}

async fn submit_one(store: &Arc<dyn JobStore>, max_queue_depth: u64) -> Result<Uuid, StoreError> {
    let id = Uuid::now_v7();
    store.submit(NewJob { id, max_queue_depth, ..owned("a", None, None) }).await?;
    Ok(id)
}

#[tokio::test]
async fn deleting_a_job_removes_it_with_its_result_and_blocks_and_fences_out_its_workers() {
    use gearuq::store::BatchKey;
    let (_dir, store, running) = store_with_job(3).await;
    // A running split job with a claimed block: deleted under its workers.
    let job = store.claim("coordinator", LONG).await.unwrap().unwrap();
    assert!(store.plan_batches(running, job.attempt, 0, 2).await.unwrap());
    let block = store.claim_batch("a", LONG, None).await.unwrap().unwrap();
    assert!(store.delete(running).await.unwrap());
    assert!(store.get(running).await.unwrap().is_none());
    assert_eq!(store.heartbeat(running, job.attempt, 0.5, LONG).await.unwrap(), Lease::Lost);
    assert!(!store.complete(running, job.attempt, &tiny_result(running)).await.unwrap());
    assert!(!store.fail(running, job.attempt, "late").await.unwrap());
    assert!(!store.mark_cancelled(running, job.attempt).await.unwrap());
    assert!(store.result(running).await.unwrap().is_none(), "no result written for a deleted job");
    assert_eq!(store.heartbeat_batch(block.key, block.attempt, LONG).await.unwrap(), Lease::Lost);
    assert!(!store.complete_batch(block.key, block.attempt, &block_moments(1.0)).await.unwrap());
    assert_eq!(store.batch_summary(running, 0).await.unwrap().total, 0, "its blocks are gone");
    assert!(store.claim_batch("b", LONG, None).await.unwrap().is_none());
    assert!(store.batch_block(BatchKey { job: running, solver: 0, block: 0 }).await.unwrap().is_none());

    // A succeeded job: its result goes with it.
    let done = submit_one(&store, 100).await.unwrap();
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    assert!(store.complete(done, c.attempt, &tiny_result(done)).await.unwrap());
    assert!(store.delete(done).await.unwrap());
    assert!(store.result(done).await.unwrap().is_none());
    assert!(!store.delete(done).await.unwrap(), "a second delete finds nothing");
    assert!(!store.delete(Uuid::now_v7()).await.unwrap(), "an unknown id finds nothing");

    // A queued job: deleting it frees its place in the queue.
    let queued = submit_one(&store, 1).await.unwrap();
    assert!(matches!(submit_one(&store, 1).await, Err(StoreError::QueueFull(1))));
    assert!(store.delete(queued).await.unwrap());
    submit_one(&store, 1).await.unwrap();
    let list = store.list(None, 10, None, None).await.unwrap();
    assert_eq!(list.jobs.len(), 1, "only the last job is left: {:?}", list.jobs);
}

#[tokio::test]
async fn purging_removes_only_finished_jobs_that_ended_before_the_cutoff_in_batches() {
    let (_dir, store, first) = store_with_job(1).await;
    let mut old = vec![first];
    for _ in 0..2 {
        old.push(submit_one(&store, 100).await.unwrap());
    }
    // Three old finished jobs, one of each terminal status.
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    assert!(store.complete(c.id, c.attempt, &tiny_result(c.id)).await.unwrap());
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    assert!(store.fail(c.id, c.attempt, "diverged").await.unwrap());
    store.cancel(old[2]).await.unwrap();
    tokio::time::sleep(Duration::from_millis(20)).await;
    let cutoff = chrono::Utc::now();
    tokio::time::sleep(Duration::from_millis(20)).await;
    // After the cutoff: a job that just finished, a running one and a queued one stay.
    let recent = submit_one(&store, 100).await.unwrap();
    let c = store.claim("a", LONG).await.unwrap().unwrap();
    assert!(store.complete(recent, c.attempt, &tiny_result(recent)).await.unwrap());
    let running = submit_one(&store, 100).await.unwrap();
    store.claim("a", LONG).await.unwrap().unwrap();
    let queued = submit_one(&store, 100).await.unwrap();

    assert_eq!(store.purge_finished(cutoff - chrono::Duration::days(1), 500).await.unwrap(), 0);
    assert_eq!(store.purge_finished(cutoff, 2).await.unwrap(), 2, "batches of at most the limit");
    assert_eq!(store.purge_finished(cutoff, 2).await.unwrap(), 1);
    assert_eq!(store.purge_finished(cutoff, 2).await.unwrap(), 0);
    for id in &old {
        assert!(store.get(*id).await.unwrap().is_none(), "old job {id} purged");
        assert!(store.result(*id).await.unwrap().is_none());
    }
    let mut kept = Vec::new();
    for id in [recent, running, queued] {
        kept.push(store.get(id).await.unwrap().expect("kept").status);
    }
    assert_eq!(kept, [JobStatus::Succeeded, JobStatus::Running, JobStatus::Queued]);
    assert_eq!(store.result(recent).await.unwrap().unwrap(), tiny_result(recent));
}

/// A job of `owner`, with an idempotency key when given, under a share of `max_active` (also the other store
/// suites').
pub(crate) fn owned(owner: &str, key: Option<&str>, max_active: Option<u64>) -> NewJob {
    NewJob {
        id: Uuid::now_v7(),
        spec: spec(),
        max_attempts: 3,
        idempotency: key.map(|k| (k.to_string(), LONG)),
        max_queue_depth: 100,
        owner: owner.into(),
        max_active,
    }
}

#[tokio::test]
async fn lists_keys_and_shares_are_per_owner() {
    let dir = tempfile::tempdir().unwrap();
    let store = gearuq::store::open(&crate::common::database_url(&dir.path().join("t.db"))).await.unwrap();
    let a1 = store.submit(owned("alice", Some("k"), None)).await.unwrap();
    let b1 = store.submit(owned("bob", Some("k"), None)).await.unwrap();
    // One key, two principals: two jobs, each its owner's.
    assert!(a1.created && b1.created);
    assert_ne!(a1.job.id, b1.job.id);
    assert_eq!((a1.job.owner.as_str(), b1.job.owner.as_str()), ("alice", "bob"));
    let replay = store.submit(owned("bob", Some("k"), None)).await.unwrap();
    assert!(!replay.created);
    assert_eq!(replay.job.id, b1.job.id);
    let a2 = store.submit(owned("alice", None, None)).await.unwrap();
    assert_eq!(store.get(a2.job.id).await.unwrap().unwrap().owner, "alice");

    let ids = |page: gearuq::store::JobPage| page.jobs.iter().map(|j| j.id).collect::<Vec<_>>();
    assert_eq!(ids(store.list(None, 10, None, Some("alice".into())).await.unwrap()), [a2.job.id, a1.job.id]);
    assert_eq!(ids(store.list(None, 10, None, Some("bob".into())).await.unwrap()), [b1.job.id]);
    assert_eq!(ids(store.list(None, 10, None, None).await.unwrap()), [a2.job.id, b1.job.id, a1.job.id]);
    // A page of one, then the cursor: alice's second page holds only alice's job, never bob's in between.
    let first = store.list(None, 1, None, Some("alice".into())).await.unwrap();
    assert_eq!((ids(first.clone()), first.next), (vec![a2.job.id], Some(a2.job.id)));
    let second = store.list(first.next, 1, None, Some("alice".into())).await.unwrap();
    assert_eq!((ids(second.clone()), second.next), (vec![a1.job.id], None));
    // A cursor naming bob's job bounds alice's ids only.
    assert_eq!(ids(store.list(Some(b1.job.id), 10, None, Some("alice".into())).await.unwrap()), [a1.job.id]);

    // Shares: alice has two active jobs; under a share of two her next is refused, bob's is not.
    assert!(matches!(store.submit(owned("alice", None, Some(2))).await, Err(StoreError::ShareFull(2))));
    assert!(store.submit(owned("bob", None, Some(2))).await.unwrap().created);
    // A running job counts; a finished one does not.
    let claim = store.claim("w", LONG).await.unwrap().unwrap();
    assert_eq!(claim.id, a1.job.id);
    assert!(matches!(store.submit(owned("alice", None, Some(2))).await, Err(StoreError::ShareFull(2))));
    assert!(store.complete(claim.id, claim.attempt, &tiny_result(claim.id)).await.unwrap());
    assert!(store.submit(owned("alice", None, Some(2))).await.unwrap().created);
}

#[tokio::test]
async fn tokens_are_stored_by_hash_found_listed_and_revoked_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let store = gearuq::store::open(&crate::common::database_url(&dir.path().join("t.db"))).await.unwrap();
    let token = |name: &str, role, hash: &str| NewToken {
        name: name.into(),
        role,
        hash: hash.into(),
        expires_at: Some(chrono::Utc::now() + chrono::Duration::days(1)),
    };
    store.create_token(token("alice", Role::Submitter, "h1")).await.unwrap();
    store.create_token(token("alice", Role::Reader, "h2")).await.unwrap();
    store.create_token(token("bob", Role::Admin, "h3")).await.unwrap();
    assert!(matches!(store.create_token(token("carol", Role::Reader, "h1")).await, Err(StoreError::TokenExists)));
    let found = store.find_token("h2").await.unwrap().unwrap();
    assert_eq!((found.name.as_str(), found.role), ("alice", Role::Reader));
    assert!(found.is_live(chrono::Utc::now()));
    assert!(!found.is_live(chrono::Utc::now() + chrono::Duration::days(2)));
    assert!(store.find_token("nope").await.unwrap().is_none());
    assert_eq!(store.tokens().await.unwrap().len(), 3);

    // One token by its handle (rotation), then the rest of the principal's.
    let h2 = store.find_token("h2").await.unwrap().unwrap();
    assert_eq!(store.revoke_tokens("alice", Some(h2.handle())).await.unwrap(), 1);
    assert!(store.find_token("h2").await.unwrap().unwrap().revoked_at.is_some());
    assert!(store.find_token("h1").await.unwrap().unwrap().revoked_at.is_none());
    assert_eq!(store.revoke_tokens("alice", None).await.unwrap(), 1);
    assert_eq!(store.revoke_tokens("alice", None).await.unwrap(), 0);
    let h1 = store.find_token("h1").await.unwrap().unwrap();
    assert!(h1.revoked_at.is_some() && !h1.is_live(chrono::Utc::now()));
    assert!(store.find_token("h3").await.unwrap().unwrap().is_live(chrono::Utc::now()));
}

#[tokio::test]
async fn sweep_points_are_stored_bit_for_bit_fenced_and_freed_with_the_job() {
    use gearuq::jobs::sweep_result::{PointQuantity, PointSolver};
    use gearuq::jobs::PointResult;
    use gearuq::store::{BatchKey, SWEEP_POINTS};
    let (_dir, store, id) = store_with_job(2).await;
    let job = store.claim("coordinator", LONG).await.unwrap().unwrap();
    assert!(store.plan_batches(id, job.attempt, SWEEP_POINTS, 2).await.unwrap());
    let p0 = store.claim_batch("a", LONG, Some(id)).await.unwrap().unwrap();
    assert_eq!(p0.key, BatchKey { job: id, solver: SWEEP_POINTS, block: 0 });
    // Numbers whose shortest decimal forms are long: the stored point must give back the same bits.
    let point = PointResult {
        mesh_frequency_hz: 1000.0 / 3.0,
        natural_frequencies_hz: vec![0.0, 166.8 + 1e-13, f64::MIN_POSITIVE],
        solvers: vec![
            PointSolver {
                elapsed_s: 0.1,
                runs: 5,
                system_size: 8,
                warnings: vec!["far tail".into()],
                quantities: Some(vec![PointQuantity {
                    mean: 0.1 + 0.2,
                    std: 1e-300,
                    quantiles: vec![-0.0, 2.0f64.sqrt()],
                }]),
                diverged: None,
            },
            PointSolver {
                elapsed_s: 0.0,
                runs: 0,
                system_size: 0,
                warnings: vec![],
                quantities: None,
                diverged: Some("3 of 5 runs diverged".into()),
            },
        ],
    };
    assert!(!store.complete_point(p0.key, p0.attempt + 1, &point).await.unwrap(), "a stale attempt is fenced out");
    assert!(store.complete_point(p0.key, p0.attempt, &point).await.unwrap());
    let back = store.batch_point(p0.key).await.unwrap().unwrap();
    assert_eq!(serde_json::to_string(&back).unwrap(), serde_json::to_string(&point).unwrap());
    assert_eq!(back.solvers[0].quantities.as_ref().unwrap()[0].quantiles[0].to_bits(), (-0.0f64).to_bits());
    let s = store.batch_summary(id, SWEEP_POINTS).await.unwrap();
    assert_eq!((s.total, s.done), (2, 1));
    // The sample blocks of solver 0 are another row: they see none of the points.
    assert_eq!(store.batch_summary(id, 0).await.unwrap().total, 0);
    assert!(store.complete(id, job.attempt, &tiny_result(id)).await.unwrap());
    assert!(store.batch_point(p0.key).await.unwrap().is_none());
}
