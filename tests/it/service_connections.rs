//! Slow and idle clients cannot hold the service's connections: the header-read timeout closes a connection
//! that never finishes its request head, the body read timeout answers a trickled body with 408, and past
//! `--max-connections` new connections wait (unserved) until one closes. Raw TCP, short timeouts.

use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::common::{config, TestServer};

fn addr(server: &TestServer) -> String {
    server.base.trim_start_matches("http://").to_string()
}

/// Reads until the server closes the connection (or `limit` passes: then panics), returning what came.
async fn read_until_closed(stream: &mut TcpStream, limit: Duration) -> String {
    let mut got = Vec::new();
    tokio::time::timeout(limit, stream.read_to_end(&mut got)).await.expect("the server closes the connection").ok();
    String::from_utf8_lossy(&got).into_owned()
}

#[tokio::test]
async fn a_request_head_that_never_ends_is_closed_after_the_header_timeout_and_a_slow_body_gets_408() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("t.db"));
    c.workers = Some(0);
    c.header_read_timeout_secs = 1;
    c.body_read_timeout_secs = 1;
    let server = TestServer::start(c).await;

    // Slowloris: a partial header line, then nothing.
    let mut slow = TcpStream::connect(addr(&server)).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: gearuq\r\nX-Slow: ").await.unwrap();
    let started = Instant::now();
    let answer = read_until_closed(&mut slow, Duration::from_secs(5)).await;
    assert!(started.elapsed() >= Duration::from_millis(900), "closed too early: {:?}", started.elapsed());
    assert!(!answer.contains("200 OK"), "no request was served: {answer:?}");

    // A body announced at 100 bytes, 10 sent: 408 problem+json, then the connection closes.
    let mut slow = TcpStream::connect(addr(&server)).await.unwrap();
    slow.write_all(b"POST /v1/jobs HTTP/1.1\r\nHost: gearuq\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"name\": ")
        .await
        .unwrap();
    let answer = read_until_closed(&mut slow, Duration::from_secs(5)).await;
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("application/problem+json") && answer.contains("request-timeout"), "{answer}");

    // Normal requests are unaffected.
    let (status, _) = server.get_json("/healthz").await;
    assert_eq!(status, 200);
    server.stop().await;
}

#[tokio::test]
async fn connections_past_the_cap_wait_until_one_closes() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("t.db"));
    c.workers = Some(0);
    c.max_connections = 2;
    let mut server = TestServer::start(c).await;
    // Drop the start-up client's pooled connection, so the test holds every slot itself.
    server.client = reqwest::Client::new();
    tokio::time::sleep(Duration::from_millis(200)).await;

    let first = TcpStream::connect(addr(&server)).await.unwrap();
    let _second = TcpStream::connect(addr(&server)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut third = TcpStream::connect(addr(&server)).await.unwrap();
    third.write_all(b"GET /healthz HTTP/1.1\r\nHost: gearuq\r\nConnection: close\r\n\r\n").await.unwrap();
    let mut byte = [0u8; 1];
    let early = tokio::time::timeout(Duration::from_millis(500), third.read(&mut byte)).await;
    assert!(early.is_err(), "a connection past the cap was served");

    drop(first);
    let answer = read_until_closed(&mut third, Duration::from_secs(5)).await;
    assert!(answer.contains("200 OK"), "served once a slot freed: {answer:?}");
    drop(_second);
    server.stop().await;
}
