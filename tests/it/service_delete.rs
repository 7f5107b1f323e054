//! `DELETE /v1/jobs/{id}` over HTTP: a running job is stopped and removed with nothing written for it, a
//! finished one goes with its result, and every later request about it is a 404 problem.

use std::time::Duration;

use serde_json::Value;

use crate::common::{config, long_spec, small_spec, stored_results, TestServer};

async fn delete(server: &TestServer, id: &str) -> reqwest::Response {
    server.client.delete(server.url(&format!("/v1/jobs/{id}"))).send().await.unwrap()
}

async fn assert_not_found(r: reqwest::Response) {
    assert_eq!(r.status(), 404);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let problem: Value = r.json().await.unwrap();
    assert_eq!(problem["type"], "urn:gearuq:problem:not-found");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delete_stops_a_running_job_removes_finished_ones_with_their_results_and_then_404s() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(1);
    let url = c.database_url.clone();
    let server = TestServer::start(c).await;

    let done = server.submit_ok(&small_spec(1)).await;
    server.wait_for(&done, &["succeeded"], Duration::from_secs(60)).await;
    assert_eq!(stored_results(&url).await, 1);
    let running = server.submit_ok(&long_spec()).await;
    server.wait_for(&running, &["running"], Duration::from_secs(20)).await;

    for id in [&running, &done] {
        let r = delete(&server, id).await;
        assert_eq!(r.status(), 204);
        assert!(r.text().await.unwrap().is_empty());
        assert_not_found(server.client.get(server.url(&format!("/v1/jobs/{id}"))).send().await.unwrap()).await;
        assert_not_found(server.client.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap()).await;
        assert_not_found(delete(&server, id).await).await;
    }
    assert_not_found(delete(&server, "0190a0a0-0000-7000-8000-000000000000").await).await;
    assert_not_found(delete(&server, "not-a-uuid").await).await;

    // The one worker let go of the deleted job: the next job runs, and only its result is stored.
    let next = server.submit_ok(&small_spec(2)).await;
    server.wait_for(&next, &["succeeded"], Duration::from_secs(60)).await;
    assert_eq!(stored_results(&url).await, 1);
    let (_, list) = server.get_json("/v1/jobs").await;
    let ids: Vec<&str> = list["jobs"].as_array().unwrap().iter().map(|j| j["id"].as_str().unwrap()).collect();
    assert_eq!(ids, [next.as_str()]);
    server.stop().await;
}
