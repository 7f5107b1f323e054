//! HTTP behaviour around the API: compression as the client asks, the ETag and caching of a finished result,
//! and a served document that states the service's own limits.

use std::io::Read;
use std::time::Duration;

use crate::common::{config, small_spec, TestServer};
use serde_json::Value;

/// A client that neither asks for nor decodes any coding, so the test sees the bytes on the wire.
fn raw_client() -> reqwest::Client {
    reqwest::Client::builder().no_gzip().no_brotli().no_zstd().timeout(Duration::from_secs(60)).build().unwrap()
}

fn header(r: &reqwest::Response, name: &str) -> Option<String> {
    r.headers().get(name).map(|v| v.to_str().unwrap().to_string())
}

/// A server with a succeeded small job, and the job's id.
async fn server_with_result(dir: &std::path::Path) -> (TestServer, String) {
    let server = TestServer::start(config(&dir.join("jobs.db"))).await;
    let id = server.submit_ok(&small_spec(7)).await;
    server.wait_for(&id, &["succeeded"], Duration::from_secs(60)).await;
    (server, id)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn responses_are_compressed_as_asked_and_decode_to_the_same_body() {
    let dir = tempfile::tempdir().unwrap();
    let (server, id) = server_with_result(dir.path()).await;
    let raw = raw_client();
    let url = server.url(&format!("/v1/jobs/{id}/result"));

    let identity = raw.get(&url).send().await.unwrap();
    assert_eq!(identity.status(), 200);
    assert_eq!(header(&identity, "content-encoding"), None, "no Accept-Encoding, no coding");
    let plain = identity.bytes().await.unwrap();
    assert!(plain.len() > 1000);

    for coding in ["gzip", "br", "zstd"] {
        let r = raw.get(&url).header("accept-encoding", coding).send().await.unwrap();
        assert_eq!(r.status(), 200);
        assert_eq!(header(&r, "content-encoding").as_deref(), Some(coding));
        assert!(header(&r, "vary").unwrap_or_default().to_ascii_lowercase().contains("accept-encoding"));
        let wire = r.bytes().await.unwrap();
        assert!(wire.len() < plain.len(), "{coding}: {} bytes for {}", wire.len(), plain.len());
        let decoded: Vec<u8> = match coding {
            "gzip" => {
                let mut out = Vec::new();
                flate2::read::GzDecoder::new(&wire[..]).read_to_end(&mut out).unwrap();
                out
            }
            // reqwest's own decoders (its brotli and zstd features), asked for one coding at a time.
            _ => {
                let r = reqwest::Client::new().get(&url).header("accept-encoding", coding).send().await.unwrap();
                assert_eq!(header(&r, "content-encoding"), None, "reqwest decoded {coding}");
                r.bytes().await.unwrap().to_vec()
            }
        };
        assert_eq!(decoded, plain, "{coding} decodes to the uncompressed body");
    }
    // The client the other suites use asks for every coding and decodes transparently.
    let (status, body) = server.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(status, 200);
    assert_eq!(body, serde_json::from_slice::<Value>(&plain).unwrap());

    // The event stream is never compressed (an encoder would hold events back), even when asked.
    let r =
        raw.get(server.url(&format!("/v1/jobs/{id}/events"))).header("accept-encoding", "gzip").send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(header(&r, "content-type").unwrap().starts_with("text/event-stream"));
    assert_eq!(header(&r, "content-encoding"), None);
    let events = r.text().await.unwrap();
    assert!(events.contains("succeeded"), "{events}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_finished_result_has_a_strong_etag_and_answers_if_none_match_with_304() {
    let dir = tempfile::tempdir().unwrap();
    let (server, id) = server_with_result(dir.path()).await;
    let raw = raw_client();
    for path in [format!("/v1/jobs/{id}/result"), format!("/v1/jobs/{id}/result.csv")] {
        let url = server.url(&path);
        let r = raw.get(&url).send().await.unwrap();
        assert_eq!(r.status(), 200);
        let etag = header(&r, "etag").expect("an ETag");
        assert!(etag.starts_with('"') && etag.ends_with('"'), "a strong ETag: {etag}");
        assert_eq!(header(&r, "cache-control").as_deref(), Some("private, max-age=31536000, immutable"));

        let r = raw.get(&url).header("if-none-match", &etag).send().await.unwrap();
        assert_eq!(r.status(), 304);
        assert_eq!(header(&r, "etag").as_deref(), Some(etag.as_str()));
        assert_eq!(header(&r, "cache-control").as_deref(), Some("private, max-age=31536000, immutable"));
        assert!(r.bytes().await.unwrap().is_empty(), "a 304 has no body");
        let r = raw.get(&url).header("if-none-match", "\"another\", W/".to_string() + &etag).send().await.unwrap();
        assert_eq!(r.status(), 304, "a list naming the tag (weakly) matches");
        let r = raw.get(&url).header("if-none-match", "\"another\"").send().await.unwrap();
        assert_eq!(r.status(), 200);

        // Another view is another representation with its own tag; the same outputs in another order are not.
        let x1 = header(&raw.get(format!("{url}?outputs=x1")).send().await.unwrap(), "etag").unwrap();
        let both = header(&raw.get(format!("{url}?outputs=x1,y1")).send().await.unwrap(), "etag").unwrap();
        let swapped = header(&raw.get(format!("{url}?outputs=y1,x1")).send().await.unwrap(), "etag").unwrap();
        let fewer = header(&raw.get(format!("{url}?max_points=10")).send().await.unwrap(), "etag").unwrap();
        assert!(x1 != etag && x1 != both && fewer != etag && fewer != x1, "{etag} {x1} {both} {fewer}");
        assert_eq!(both, swapped);

        // A compressed representation has its own strong tag, and If-None-Match with it is a 304 too.
        let r = raw.get(&url).header("accept-encoding", "gzip").send().await.unwrap();
        let gzip_tag = header(&r, "etag").unwrap();
        assert_eq!(gzip_tag, format!("{}-gzip\"", etag.trim_end_matches('"')));
        let r =
            raw.get(&url).header("accept-encoding", "gzip").header("if-none-match", &gzip_tag).send().await.unwrap();
        assert_eq!(r.status(), 304);
        assert_eq!(header(&r, "etag"), Some(gzip_tag));
    }
    let json_tag = header(&raw.get(server.url(&format!("/v1/jobs/{id}/result"))).send().await.unwrap(), "etag");
    let csv_tag = header(&raw.get(server.url(&format!("/v1/jobs/{id}/result.csv"))).send().await.unwrap(), "etag");
    assert_ne!(json_tag, csv_tag);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unfinished_jobs_and_their_result_routes_are_not_cacheable() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0); // the job stays queued
    let server = TestServer::start(c).await;
    let raw = raw_client();
    let id = server.submit_ok(&small_spec(3)).await;
    for path in [
        format!("/v1/jobs/{id}/result"),
        format!("/v1/jobs/{id}/result.csv"),
        format!("/v1/jobs/{id}"),
        "/v1/jobs".to_string(),
    ] {
        let r = raw.get(server.url(&path)).header("if-none-match", "*").send().await.unwrap();
        assert!(r.status() == 200 || r.status() == 409, "{path}: {}", r.status());
        assert_eq!(header(&r, "cache-control").as_deref(), Some("no-store"), "{path}");
        assert_eq!(header(&r, "etag"), None, "{path}");
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_served_document_states_the_service_limits() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0);
    c.max_samples = 20;
    c.max_steps = 10_000;
    c.max_galerkin_size = 64;
    let server = TestServer::start(c).await;
    let (status, doc) = server.get_json("/openapi.json").await;
    assert_eq!(status, 200);
    let solver = |method: &str| -> Value {
        doc["components"]["schemas"]["SolverSpec"]["oneOf"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["properties"]["method"]["enum"][0] == method)
            .unwrap()
            .clone()
    };
    assert_eq!(solver("mc")["properties"]["samples"]["maximum"], 20);
    assert_eq!(solver("pc")["properties"]["order"]["maximum"], 7, "8 x (order + 1) <= 64 in one germ");
    assert_eq!(solver("mc")["additionalProperties"], false);
    let time = &doc["components"]["schemas"]["TimeSpec"]["properties"];
    assert_eq!(time["mesh_periods"]["maximum"], 5000);
    assert_eq!(time["steps_per_period"]["maximum"], 10000);
    // The checked-in document is the one of the default limits.
    let default = gearuq::api::openapi();
    assert_eq!(
        default["components"]["schemas"]["TimeSpec"]["properties"]["mesh_periods"]["maximum"],
        gearuq::jobs::Limits::default().max_steps / 2
    );
    let links = &doc["paths"]["/v1/jobs"]["post"]["responses"]["202"]["links"];
    for (name, operation) in
        [("get", "get_job"), ("result", "get_result"), ("events", "job_events"), ("cancel", "cancel_job")]
    {
        assert_eq!(links[name]["operationId"], operation, "{links}");
        assert_eq!(links[name]["parameters"]["id"], "$response.body#/id");
    }
    server.stop().await;
}
