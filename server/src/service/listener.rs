//! The HTTP accept loop: hyper's HTTP/1 connections over the axum router, with the
//! bounds `axum::serve` does not offer.
//!
//! - **Connection limit** (`max_connections`): past it the loop stops accepting until a
//!   connection closes (further clients wait in the kernel's backlog).
//! - **Header timeout** (`header_timeout_ms`): a request's head (request line and
//!   headers) must arrive within it, or the connection is closed. The timer also runs
//!   while a keep-alive connection waits for its next request, so it bounds idle
//!   connections too.
//! - **Socket wrapper**: each accepted stream goes through the caller's `wrap` before
//!   hyper gets it (the service gives hyper's own refusals the JSON error body there).
//! - **Graceful stop**: when `stop` turns true the listener closes, every connection
//!   finishes the request it is in and closes, and [`serve`] returns once all have.

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, watch};

/// The bounds of the HTTP connections.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// Most connections open at once.
    pub max_connections: usize,
    /// Longest wait for a request's head, on a new or a kept-alive connection.
    pub header_timeout: Duration,
}

/// Resolves when `stop` turns true (or its sender is gone).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

/// Serves `app` on `listener` within `limits` until `stop` turns true, each connection's
/// stream wrapped by `wrap`.
pub async fn serve<IO>(
    listener: TcpListener,
    app: Router,
    limits: ConnectionLimits,
    mut stop: watch::Receiver<bool>,
    wrap: impl Fn(TcpStream) -> IO,
) -> std::io::Result<()>
where
    IO: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let permits = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let graceful = GracefulShutdown::new();
    let mut http1 = hyper::server::conn::http1::Builder::new();
    http1
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout)
        .keep_alive(true);
    loop {
        let permit = tokio::select! {
            () = stopped(&mut stop) => break,
            permit = Arc::clone(&permits).acquire_owned() => {
                permit.expect("the semaphore is never closed")
            }
        };
        let accepted = tokio::select! {
            () = stopped(&mut stop) => break,
            accepted = listener.accept() => accepted,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) => {
                // Out of file descriptors and the like: wait, then try again.
                tracing::warn!("accepting a connection failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let service = TowerToHyperService::new(app.clone());
        let connection =
            graceful.watch(http1.serve_connection(TokioIo::new(wrap(stream)), service));
        tokio::spawn(async move {
            // A client that goes away or times out ends its connection; nothing to report.
            let _ = connection.await;
            drop(permit);
        });
    }
    drop(listener);
    graceful.shutdown().await;
    Ok(())
}
