//! Who may do what (docs/API.md), over HTTP on whichever engine the run tests: every guarded route refuses
//! a missing, malformed, unknown, revoked or expired token with 401 and the challenge; a reader may not
//! write; one principal learns nothing of another's jobs through any route, list, cursor, idempotency key or
//! event stream; an admin sees all; UM-Bridge takes the token as a Basic-auth password; no secret reaches the server's log; failed authentications are limited
//! per address while `/healthz` stays up; shares of the queue; and `serve` refuses to run open on a public
//! address.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use base64::Engine as _;
use gearuq::auth::{AuthMode, Role, Secret};
use gearuq::store::NewToken;
use serde_json::Value;

use crate::common::{config, free_port, long_spec, small_spec, wait_healthy, TestServer};

/// `gearuq token ARGS --database-url URL`: its standard output, asserting success.
fn token_cli(args: &[&str], url: &str) -> String {
    let out =
        Command::new(crate::common::binary()).arg("token").args(args).args(["--database-url", url]).output().unwrap();
    assert!(out.status.success(), "gearuq token {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// `gearuq token create`: the secret, the last line of its output.
fn create_token(url: &str, name: &str, role: &str, extra: &[&str]) -> String {
    let out = token_cli(&[&["create", "--name", name, "--role", role], extra].concat(), url);
    let secret = out.lines().last().unwrap().to_string();
    assert!(secret.starts_with("gq_") && secret.len() == 67, "{out}");
    assert_eq!(out.matches(&secret).count(), 1, "the secret is printed once");
    secret
}

/// A token made through the store (for in-process servers).
async fn store_token(url: &str, name: &str, role: Role) -> String {
    let store = gearuq::store::open(url).await.unwrap();
    let secret = Secret::generate().unwrap();
    store.create_token(NewToken { name: name.into(), role, hash: secret.hash(), expires_at: None }).await.unwrap();
    secret.expose().to_string()
}

/// A request with an `Authorization` header when given.
fn request(client: &reqwest::Client, method: &str, url: &str, auth: Option<&str>) -> reqwest::RequestBuilder {
    let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
    let builder = client.request(method, url);
    match auth {
        Some(a) => builder.header("authorization", a),
        None => builder,
    }
}

fn bearer(secret: &str) -> String {
    format!("Bearer {secret}")
}

/// The service process, stopped when the test ends however it ends.
struct Service(Child);

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `gearuq serve --auth token` on a free loopback port, its log (debug) into `log`.
async fn serve_with_tokens(url: &str, log: &Path, client: &reqwest::Client) -> (Service, String) {
    let port = free_port();
    let child = Command::new(crate::common::binary())
        .args(["serve", "--auth", "token", "--addr", &format!("127.0.0.1:{port}"), "--workers", "1"])
        .args(["--auth-failures-per-minute", "100000", "--database-url", url])
        .env("GEARUQ_LOG", "debug")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap();
    let base = format!("http://127.0.0.1:{port}");
    wait_healthy(client, &base).await;
    (Service(child), base)
}

/// Every guarded route of job `id`, as (method, path).
fn job_routes(id: &str) -> Vec<(&'static str, String)> {
    vec![
        ("GET", format!("/v1/jobs/{id}")),
        ("GET", format!("/v1/jobs/{id}/result")),
        ("GET", format!("/v1/jobs/{id}/result.csv")),
        ("GET", format!("/v1/jobs/{id}/events")),
        ("POST", format!("/v1/jobs/{id}/cancel")),
        ("DELETE", format!("/v1/jobs/{id}")),
    ]
}

async fn problem(r: reqwest::Response, status: u16, kind: &str) -> Value {
    assert_eq!(r.status(), status, "{}", r.url());
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["type"], format!("urn:gearuq:problem:{kind}"), "{body}");
    body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_roles_and_ownership_hold_on_every_route_and_no_secret_is_logged() {
    let dir = tempfile::tempdir().unwrap();
    let url = crate::common::database_url(&dir.path().join("auth.db"));
    let alice = create_token(&url, "alice", "submitter", &[]);
    let alice_reader = create_token(&url, "alice", "reader", &["--expires-days", "30"]);
    let bob = create_token(&url, "bob", "submitter", &[]);
    let admin = create_token(&url, "root", "admin", &[]);
    let expired = create_token(&url, "eve", "admin", &["--expires-days", "0"]);
    let revoked = create_token(&url, "mallory", "admin", &[]);
    assert!(token_cli(&["revoke", "mallory"], &url).contains("revoked 1 token of mallory"));
    let listed = token_cli(&["list"], &url);
    for secret in [&alice, &alice_reader, &bob, &admin, &expired, &revoked] {
        assert!(!listed.contains(secret.as_str()), "a listing shows no secret");
    }
    assert!(listed.contains("revoked") && listed.contains("expired") && listed.contains("live"), "{listed}");

    let client = reqwest::Client::builder().timeout(Duration::from_secs(60)).build().unwrap();
    let log = dir.path().join("serve.log");
    let (service, base) = serve_with_tokens(&url, &log, &client).await;
    let at = |path: &str| format!("{base}{path}");

    // Alice and Bob submit the same body under the same idempotency key: two jobs, each its owner's.
    let submit = |secret: &str, key: &str, spec: &Value| {
        request(&client, "POST", &at("/v1/jobs"), Some(&bearer(secret))).header("idempotency-key", key).json(spec)
    };
    let spec = small_spec(7);
    let a = submit(&alice, "same-key", &spec).send().await.unwrap();
    assert_eq!(a.status(), 202);
    let a: Value = a.json().await.unwrap();
    let b = submit(&bob, "same-key", &spec).send().await.unwrap();
    assert_eq!(b.status(), 202);
    assert!(b.headers().get("idempotent-replayed").is_none(), "Bob's key does not find Alice's job");
    let b: Value = b.json().await.unwrap();
    let (a_id, b_id) = (a["id"].as_str().unwrap().to_string(), b["id"].as_str().unwrap().to_string());
    assert_ne!(a_id, b_id);
    let replay = submit(&bob, "same-key", &spec).send().await.unwrap();
    assert_eq!(replay.headers()["idempotent-replayed"], "true");
    assert_eq!(replay.json::<Value>().await.unwrap()["id"], b_id.as_str());
    for id in [&a_id, &b_id] {
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            let r = request(&client, "GET", &at(&format!("/v1/jobs/{id}")), Some(&bearer(&admin))).send().await;
            let job: Value = r.unwrap().json().await.unwrap();
            if job["status"] == "succeeded" {
                break;
            }
            assert!(std::time::Instant::now() < deadline, "{job}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    // No usable token: 401 with the challenge on every guarded route.
    let basic_empty = format!("Basic {}", base64::engine::general_purpose::STANDARD.encode("gear:"));
    let bad: Vec<Option<String>> = vec![
        None,
        Some("Bearer".into()),
        Some(format!("Token {alice}")),
        Some(basic_empty),
        Some(bearer("gq_00000000000000000000000000000000")),
        Some(bearer(&revoked)),
        Some(bearer(&expired)),
    ];
    let mut routes = job_routes(&a_id);
    routes.extend([
        ("GET", "/v1/jobs".to_string()),
        ("POST", "/v1/jobs".to_string()),
        ("GET", "/v1/presets/guerine2015".to_string()),
        ("GET", "/metrics".to_string()),
        ("GET", "/umbridge/Info".to_string()),
        ("POST", "/umbridge/Evaluate".to_string()),
    ]);
    for (method, path) in &routes {
        for auth in &bad {
            let r = request(&client, method, &at(path), auth.as_deref()).json(&spec).send().await.unwrap();
            assert_eq!(r.status(), 401, "{method} {path} with {auth:?}");
            assert!(r.headers()["www-authenticate"].to_str().unwrap().starts_with("Bearer"), "{method} {path}");
            let body = problem(r, 401, "unauthorized").await;
            for secret in [&alice, &revoked, &expired] {
                assert!(!body.to_string().contains(secret.as_str()), "a refusal names no token");
            }
        }
    }
    // The open routes stay open.
    for path in ["/healthz", "/openapi.json", "/"] {
        assert_eq!(client.get(at(path)).send().await.unwrap().status(), 200, "{path}");
    }

    // A reader reads its principal's jobs and may not write: 403 (and 404 for Bob's job, which it cannot see).
    let reader = Some(bearer(&alice_reader));
    let r = request(&client, "GET", &at(&format!("/v1/jobs/{a_id}/result")), reader.as_deref()).send().await;
    assert_eq!(r.unwrap().status(), 200);
    let r = request(&client, "POST", &at("/v1/jobs"), reader.as_deref()).json(&spec).send().await.unwrap();
    problem(r, 403, "forbidden").await;
    for (method, path) in [("POST", format!("/v1/jobs/{a_id}/cancel")), ("DELETE", format!("/v1/jobs/{a_id}"))] {
        let r = request(&client, method, &at(&path), reader.as_deref()).send().await.unwrap();
        problem(r, 403, "forbidden").await;
    }
    let r = request(&client, "GET", &at(&format!("/v1/jobs/{b_id}")), reader.as_deref()).send().await.unwrap();
    problem(r, 404, "not-found").await;
    for who in [&alice, &alice_reader] {
        let r = request(&client, "GET", &at("/metrics"), Some(&bearer(who))).send().await.unwrap();
        problem(r, 403, "forbidden").await;
    }

    // Bob learns nothing of Alice's job: each of its routes answers exactly as for a job that does not exist.
    let nobody = "0190a0a0-0000-7000-8000-000000000000";
    for ((method, path), (_, none_path)) in job_routes(&a_id).into_iter().zip(job_routes(nobody)) {
        let r = request(&client, method, &at(&path), Some(&bearer(&bob))).send().await.unwrap();
        let seen = problem(r, 404, "not-found").await.to_string().replace(&a_id, "ID");
        let r = request(&client, method, &at(&none_path), Some(&bearer(&bob))).send().await.unwrap();
        let unseen = problem(r, 404, "not-found").await.to_string().replace(nobody, "ID");
        assert_eq!(seen, unseen, "{method} {path}");
    }
    let list = |secret: &str, query: &str| {
        let r = request(&client, "GET", &at(&format!("/v1/jobs{query}")), Some(&bearer(secret))).send();
        async move {
            let page: Value = r.await.unwrap().json().await.unwrap();
            page["jobs"].as_array().unwrap().iter().map(|j| j["id"].as_str().unwrap().to_string()).collect::<Vec<_>>()
        }
    };
    assert_eq!(list(&bob, "").await, [b_id.as_str()]);
    assert_eq!(list(&bob, "?status=succeeded").await, [b_id.as_str()]);
    assert_eq!(list(&alice, "").await, [a_id.as_str()]);
    assert_eq!(list(&alice_reader, "").await, [a_id.as_str()]);
    // A cursor past Bob's job (his list's own bound) or naming Alice's job shows none of hers.
    assert!(list(&bob, &format!("?cursor={b_id}")).await.is_empty());
    let later = uuid::Uuid::now_v7().to_string();
    assert_eq!(list(&bob, &format!("?cursor={later}&limit=1")).await, [b_id.as_str()]);
    assert!(list(&bob, &format!("?cursor={a_id}")).await.iter().all(|id| *id != a_id));
    // Bob's event stream of his own job names only his job.
    let r = request(&client, "GET", &at(&format!("/v1/jobs/{b_id}/events")), Some(&bearer(&bob))).send().await;
    let events = r.unwrap().text().await.unwrap();
    assert!(events.contains(&b_id) && !events.contains(&a_id), "{events}");

    // The admin sees both, and /metrics; Basic auth with the token as password works as Bearer does.
    let mut both = list(&admin, "").await;
    both.sort();
    let mut want = vec![a_id.clone(), b_id.clone()];
    want.sort();
    assert_eq!(both, want);
    let r = request(&client, "GET", &at("/metrics"), Some(&bearer(&admin))).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let basic = format!("Basic {}", base64::engine::general_purpose::STANDARD.encode(format!("gear:{bob}")));
    let r = request(&client, "GET", &at(&format!("/v1/jobs/{b_id}")), Some(&basic)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    // UM-Bridge clients put the token in the URL: Basic auth on /umbridge.
    let r = request(&client, "GET", &at("/umbridge/Info"), Some(&basic)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    // Bob deletes his job; Alice's stays.
    let r = request(&client, "DELETE", &at(&format!("/v1/jobs/{b_id}")), Some(&bearer(&bob))).send().await;
    assert_eq!(r.unwrap().status(), 204);
    assert_eq!(list(&admin, "").await, [a_id.as_str()]);

    drop(service);
    let log = std::fs::read_to_string(&log).unwrap();
    assert!(log.contains("gearuq serving"), "the log was captured: {log}");
    for secret in [&alice, &alice_reader, &bob, &admin, &expired, &revoked] {
        assert!(!log.contains(secret.as_str()), "a token secret reached the server's log");
        assert!(!log.contains(&secret[3..]), "a token secret reached the server's log");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_bad_tokens_is_limited_per_address_while_healthz_stays_up() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("flood.db"));
    c.auth = AuthMode::Token;
    c.auth_failures_per_minute = 5;
    c.workers = Some(0);
    let server = TestServer::start(c).await;
    let (mut unauthorized, mut limited) = (0, 0);
    for i in 0..200 {
        let auth = bearer(&format!("gq_guess{i}"));
        let r = request(&server.client, "GET", &server.url("/v1/jobs"), Some(&auth)).send().await.unwrap();
        match r.status().as_u16() {
            401 => unauthorized += 1,
            429 => {
                let wait: u64 = r.headers()["retry-after"].to_str().unwrap().parse().unwrap();
                assert!((1..=60).contains(&wait));
                problem(r, 429, "auth-rate-limited").await;
                limited += 1;
            }
            other => panic!("status {other}"),
        }
        if i % 20 == 0 {
            assert_eq!(server.client.get(server.url("/healthz")).send().await.unwrap().status(), 200);
        }
    }
    assert_eq!((unauthorized, limited), (5, 195));
    assert_eq!(server.client.get(server.url("/healthz")).send().await.unwrap().status(), 200);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_principal_past_its_share_gets_429_and_others_still_submit() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("share.db"));
    c.auth = AuthMode::Token;
    c.max_active_jobs_per_principal = Some(1);
    c.workers = Some(1);
    let url = c.database_url.clone();
    let (alice, bob) =
        (store_token(&url, "alice", Role::Submitter).await, store_token(&url, "bob", Role::Submitter).await);
    let server = TestServer::start(c).await;
    let submit = |secret: &str| {
        request(&server.client, "POST", &server.url("/v1/jobs"), Some(&bearer(secret))).json(&long_spec()).send()
    };
    let first = submit(&alice).await.unwrap();
    assert_eq!(first.status(), 202);
    let first: Value = first.json().await.unwrap();
    let r = submit(&alice).await.unwrap();
    assert!(r.headers().contains_key("retry-after"));
    problem(r, 429, "share-full").await;
    assert_eq!(submit(&bob).await.unwrap().status(), 202);
    // Once Alice's job ends, her share has room again.
    let cancel = format!("/v1/jobs/{}/cancel", first["id"].as_str().unwrap());
    let r = request(&server.client, "POST", &server.url(&cancel), Some(&bearer(&alice))).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        let r = submit(&alice).await.unwrap();
        if r.status() == 202 {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "Alice's share never freed");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    server.stop().await;
}

#[test]
fn serve_refuses_a_public_address_without_auth_and_says_how_to_fix_it() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("open.db").display());
    let out = Command::new(crate::common::binary())
        .args(["serve", "--addr", &format!("0.0.0.0:{}", free_port()), "--database-url", &url])
        .env_remove("GEARUQ_AUTH")
        .env_remove("GEARUQ_ALLOW_ANONYMOUS")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not a loopback address"), "{stderr}");
    assert!(stderr.contains("--auth token") && stderr.contains("--allow-anonymous"), "{stderr}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn allow_anonymous_serves_a_public_address_as_one_admin() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("anon.db"));
    c.allow_anonymous = true;
    c.workers = Some(0);
    let listener = tokio::net::TcpListener::bind("0.0.0.0:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(gearuq::api::serve(c, listener, async {
        let _ = rx.await;
    }));
    let client = reqwest::Client::new();
    let base = format!("http://127.0.0.1:{port}");
    wait_healthy(&client, &base).await;
    assert_eq!(client.get(format!("{base}/metrics")).send().await.unwrap().status(), 200);
    let _ = tx.send(());
    task.await.unwrap().unwrap();
}
