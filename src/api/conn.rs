//! Accepting HTTP connections with limits against slow and idle clients (hyper's HTTP/1 connection builder
//! under the axum router, instead of `axum::serve`, which has none of them):
//!
//! - **a cap on open connections**: past it the loop stops accepting, so new connections wait in the
//!   kernel's listen backlog (their TCP handshake completes; no byte is read) until one closes;
//! - **a header-read timeout**: hyper closes a connection whose request head is not complete in time. Its
//!   timer starts when the connection begins waiting for a head, so it also bounds how long an idle
//!   keep-alive connection waits for its next request;
//! - **an idle timeout**: a connection on which no byte moved either way for that long is closed
//!   (a stalled client mid-response, for instance); SSE streams send a keep-alive comment every 15 s.
//!
//! The request-body read timeout is the body extractor's (`extract::JsonBody`): a 408 problem.

use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::extract::ConnectInfo;
use axum::Router;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{watch, Semaphore};
use tokio::task::JoinSet;
use tokio::time::Instant;
use tower_http::add_extension::AddExtension;

/// The limits of [`serve`].
#[derive(Debug, Clone, Copy)]
pub(super) struct ConnLimits {
    /// Most time to receive a request's head.
    pub header_read: Duration,
    /// Most time with no byte in or out.
    pub idle: Duration,
    /// Most connections open at once.
    pub max_connections: usize,
}

/// One client connection, HTTP/1.1, served by the router; each request carries the client's address
/// (`ConnectInfo`, which the failed-authentication limit is keyed by).
type Connection =
    http1::Connection<TokioIo<Watched>, TowerToHyperService<AddExtension<Router, ConnectInfo<SocketAddr>>>>;

/// How long the accept loop pauses after a failed accept (e.g. out of file descriptors).
const ACCEPT_RETRY: Duration = Duration::from_millis(100);

/// Serves `app` on `listener` until `shutdown` completes, then stops accepting, lets each connection finish
/// its request in flight (idle ones close at once) and returns once all are closed.
pub(super) async fn serve(
    listener: TcpListener,
    app: Router,
    limits: ConnLimits,
    shutdown: impl Future<Output = ()>,
) -> io::Result<()> {
    let permits = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let closing = watch::channel(false).0;
    let mut builder = http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(limits.header_read).keep_alive(true);
    let mut connections = JoinSet::new();
    tokio::pin!(shutdown);
    loop {
        let permit = tokio::select! {
            p = permits.clone().acquire_owned() => p.expect("the semaphore is never closed"),
            () = &mut shutdown => break,
        };
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) => {
                    tracing::warn!(error = %e, "accepting a connection failed");
                    tokio::time::sleep(ACCEPT_RETRY).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let _ = stream.set_nodelay(true);
        let (io, activity) = Watched::new(stream);
        let conn = builder.serve_connection(
            TokioIo::new(io),
            TowerToHyperService::new(AddExtension::new(app.clone(), ConnectInfo(peer))),
        );
        let closing = closing.subscribe();
        connections.spawn(async move {
            drive(conn, activity, limits.idle, closing).await;
            drop(permit);
        });
        while connections.try_join_next().is_some() {}
    }
    drop(listener);
    closing.send_replace(true);
    while connections.join_next().await.is_some() {}
    Ok(())
}

/// Runs one connection to its end: closed by either side, by the idle timeout, or gracefully on shutdown.
async fn drive(conn: Connection, activity: Arc<Activity>, idle: Duration, mut closing: watch::Receiver<bool>) {
    tokio::pin!(conn);
    let mut shutting_down = false;
    loop {
        let deadline = activity.last() + idle;
        tokio::select! {
            r = conn.as_mut() => {
                if let Err(e) = r {
                    tracing::debug!(error = %e, "connection ended with an error");
                }
                return;
            }
            changed = closing.changed(), if !shutting_down => {
                shutting_down = true;
                if changed.is_ok() {
                    conn.as_mut().graceful_shutdown();
                }
            }
            () = tokio::time::sleep_until(deadline) => {
                if activity.last() + idle <= Instant::now() {
                    tracing::debug!("closing a connection idle for {idle:?}");
                    return;
                }
            }
        }
    }
}

/// When a connection last moved a byte, as milliseconds after its start.
struct Activity {
    start: Instant,
    last_ms: AtomicU64,
}

impl Activity {
    fn touch(&self) {
        self.last_ms.store(self.start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }

    fn last(&self) -> Instant {
        self.start + Duration::from_millis(self.last_ms.load(Ordering::Relaxed))
    }
}

/// A stream that records each read and write in its [`Activity`].
struct Watched {
    stream: TcpStream,
    activity: Arc<Activity>,
}

impl Watched {
    fn new(stream: TcpStream) -> (Watched, Arc<Activity>) {
        let activity = Arc::new(Activity { start: Instant::now(), last_ms: AtomicU64::new(0) });
        (Watched { stream, activity: activity.clone() }, activity)
    }
}

impl AsyncRead for Watched {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.stream).poll_read(cx, buf);
        if buf.filled().len() > before {
            self.activity.touch();
        }
        r
    }
}

impl AsyncWrite for Watched {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
        let r = Pin::new(&mut self.stream).poll_write(cx, data);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.touch();
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.stream).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.stream).poll_shutdown(cx)
    }
}
