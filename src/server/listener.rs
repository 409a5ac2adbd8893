//! Connection hygiene: a bounded set of HTTP connections that no client can hold hostage.
//!
//! Without it, ~1,000 idle TCP connections (slowloris: open, send a header
//! byte now and then, never finish) use up the process's file descriptors,
//! and the API and `/healthz` stop answering. This listener wraps the TCP
//! listener that `axum::serve` accepts from:
//!
//! - at most `max_connections` are open at once; when full, the connection
//!   that has waited longest **without a request in progress** is closed to
//!   make room, so a new client (a health probe, the dashboard) always gets
//!   in while any connection is idle. When every connection is busy the new
//!   one is still admitted on one of [`PROBE_HEADROOM`] extra connections that
//!   serve only `/healthz`, `/readyz` and `/metrics` (503 for anything else),
//!   so the probes answer even then; beyond that it is closed at once instead
//!   of queueing in the kernel;
//! - a request's headers must arrive within `header_timeout` (of the
//!   connection's first byte, or of the accept for a new connection); a
//!   keep-alive connection with nothing in progress is closed after
//!   `idle_timeout`;
//! - WebSocket connections, once upgraded, are never reaped (they are capped
//!   by `max_websocket_clients` at the upgrade instead);
//! - running out of descriptors at `accept` evicts an idle connection
//!   instead of spinning.
//!
//! A connection is closed by making its reads return end-of-file: hyper then
//! drops it the way it drops a client that hung up.

use axum::body::{Body, HttpBody};
use axum::extract::{ConnectInfo, Request};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::serve::IncomingStream;
use std::collections::HashMap;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{Context, Poll, Waker};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};

/// Connections beyond `max_connections`, for the probes only, while every other one is busy.
pub const PROBE_HEADROOM: usize = 16;

/// The probes: the paths a headroom connection serves, and that answer under any Host ([`super::guard`]).
pub const PROBES: [&str; 3] = ["/healthz", "/readyz", "/metrics"];

/// The limits, from `ServeConfig`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub max_connections: usize,
    pub header_timeout: Duration,
    pub idle_timeout: Duration,
}

/// Why the listener closed a connection (the `reason` label of
/// `smagrip_http_connections_closed_total`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloseReason {
    /// Made room for a new connection.
    Evicted,
    /// Headers did not arrive in time.
    HeaderTimeout,
    /// Keep-alive connection idle too long.
    IdleTimeout,
    /// Every slot busy with a request in progress: the new connection was closed.
    Refused,
}

impl CloseReason {
    pub const ALL: [CloseReason; 4] = [
        CloseReason::Evicted,
        CloseReason::HeaderTimeout,
        CloseReason::IdleTimeout,
        CloseReason::Refused,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            CloseReason::Evicted => "evicted",
            CloseReason::HeaderTimeout => "header_timeout",
            CloseReason::IdleTimeout => "idle_timeout",
            CloseReason::Refused => "refused",
        }
    }
}

/// Where the listener reports its counts (metrics).
pub trait ConnObserver: Send + Sync {
    fn open(&self, connections: usize);
    fn closed(&self, reason: CloseReason);
}

#[derive(Debug, Clone, Copy)]
enum Waiting {
    /// A new connection: its first request's headers are due within `header_timeout`.
    FirstRequest,
    /// Between requests; the next request's first byte arrived at `Some(t)`.
    KeepAlive(Option<Instant>),
}

#[derive(Debug)]
struct Activity {
    in_flight: usize,
    upgraded: bool,
    since: Instant,
    waiting: Waiting,
}

/// One connection's state, shared by its stream, its requests and the reaper.
#[derive(Debug)]
pub struct Conn {
    id: u64,
    /// Admitted beyond `max_connections`: serves the probes only.
    headroom: bool,
    activity: Mutex<Activity>,
    killed: AtomicBool,
    read_waker: Mutex<Option<Waker>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Conn {
    fn kill(&self) {
        self.killed.store(true, Ordering::Release);
        if let Some(w) = lock(&self.read_waker).take() {
            w.wake();
        }
    }

    fn killed(&self) -> bool {
        self.killed.load(Ordering::Acquire)
    }

    fn bytes_read(&self) {
        let mut a = lock(&self.activity);
        if a.in_flight == 0
            && let Waiting::KeepAlive(None) = a.waiting
        {
            a.waiting = Waiting::KeepAlive(Some(Instant::now()));
        }
    }

    /// Whether it may be closed for another, and since when it has waited.
    fn evictable_since(&self) -> Option<Instant> {
        let a = lock(&self.activity);
        (a.in_flight == 0 && !a.upgraded && !self.killed()).then_some(a.since)
    }

    /// The timeout it has overrun, if any.
    fn overdue(&self, limits: &Limits, now: Instant) -> Option<CloseReason> {
        let a = lock(&self.activity);
        if a.in_flight > 0 || a.upgraded || self.killed() {
            return None;
        }
        match a.waiting {
            Waiting::FirstRequest if now - a.since > limits.header_timeout => {
                Some(CloseReason::HeaderTimeout)
            }
            Waiting::KeepAlive(Some(first)) if now - first > limits.header_timeout => {
                Some(CloseReason::HeaderTimeout)
            }
            Waiting::KeepAlive(None) if now - a.since > limits.idle_timeout => {
                Some(CloseReason::IdleTimeout)
            }
            _ => None,
        }
    }
}

/// A handle on the connection a request came in on (`ConnectInfo<ConnHandle>`).
#[derive(Debug, Clone)]
pub struct ConnHandle(Arc<Conn>);

impl ConnHandle {
    /// The connection becomes a WebSocket: it is never reaped from now on.
    pub fn upgraded(&self) {
        lock(&self.0.activity).upgraded = true;
    }

    fn begin(&self) -> InFlight {
        let mut a = lock(&self.0.activity);
        a.in_flight += 1;
        InFlight(self.0.clone())
    }
}

/// A request in progress; dropping it (the response body is done, or the client left) ends it.
struct InFlight(Arc<Conn>);

impl Drop for InFlight {
    fn drop(&mut self) {
        let mut a = lock(&self.0.activity);
        a.in_flight = a.in_flight.saturating_sub(1);
        if a.in_flight == 0 {
            a.since = Instant::now();
            a.waiting = Waiting::KeepAlive(None);
        }
    }
}

struct Registry {
    limits: Limits,
    conns: Mutex<HashMap<u64, Arc<Conn>>>,
    next_id: AtomicU64,
    observer: Option<Arc<dyn ConnObserver>>,
}

impl Registry {
    fn report_open(&self, n: usize) {
        if let Some(o) = &self.observer {
            o.open(n);
        }
    }

    fn report_closed(&self, reason: CloseReason) {
        if let Some(o) = &self.observer {
            o.closed(reason);
        }
    }

    /// Register a new connection, evicting the longest-waiting idle one when full.
    fn admit(&self) -> Option<Arc<Conn>> {
        let mut conns = lock(&self.conns);
        let mut live = conns.values().filter(|c| !c.killed()).count();
        if live >= self.limits.max_connections {
            match oldest_evictable(&conns) {
                Some(c) => {
                    c.kill();
                    live -= 1;
                    self.report_closed(CloseReason::Evicted);
                }
                None if live < self.limits.max_connections + PROBE_HEADROOM => {}
                None => {
                    self.report_closed(CloseReason::Refused);
                    return None;
                }
            }
        }
        let headroom = live >= self.limits.max_connections;
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let conn = Arc::new(Conn {
            id,
            headroom,
            activity: Mutex::new(Activity {
                in_flight: 0,
                upgraded: false,
                since: Instant::now(),
                waiting: Waiting::FirstRequest,
            }),
            killed: AtomicBool::new(false),
            read_waker: Mutex::new(None),
        });
        conns.insert(id, conn.clone());
        self.report_open(conns.len());
        Some(conn)
    }

    fn remove(&self, id: u64) {
        let mut conns = lock(&self.conns);
        conns.remove(&id);
        self.report_open(conns.len());
    }

    /// Close every connection past its timeout.
    fn reap(&self) {
        let now = Instant::now();
        for c in lock(&self.conns).values() {
            if let Some(reason) = c.overdue(&self.limits, now) {
                c.kill();
                self.report_closed(reason);
            }
        }
    }

    /// Out of descriptors: close one idle connection.
    fn evict_one(&self) {
        if let Some(c) = oldest_evictable(&lock(&self.conns)) {
            c.kill();
            self.report_closed(CloseReason::Evicted);
        }
    }
}

/// The connection that has waited longest with no request in progress.
fn oldest_evictable(conns: &HashMap<u64, Arc<Conn>>) -> Option<Arc<Conn>> {
    conns
        .values()
        .filter_map(|c| c.evictable_since().map(|t| (t, c)))
        .min_by_key(|(t, _)| *t)
        .map(|(_, c)| c.clone())
}

/// The TCP listener with the limits applied.
pub struct Listener {
    tcp: TcpListener,
    registry: Arc<Registry>,
}

impl Listener {
    pub fn new(
        tcp: TcpListener,
        limits: Limits,
        observer: Option<Arc<dyn ConnObserver>>,
    ) -> Listener {
        let registry = Arc::new(Registry {
            limits,
            conns: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(0),
            observer,
        });
        // The reaper holds the registry weakly: it ends by itself once the
        // listener and its last connection are gone.
        let weak = Arc::downgrade(&registry);
        let period = (limits.header_timeout.min(limits.idle_timeout) / 4)
            .clamp(Duration::from_millis(20), Duration::from_millis(500));
        tokio::spawn(async move {
            let mut every = tokio::time::interval(period);
            every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                every.tick().await;
                match weak.upgrade() {
                    Some(r) => r.reap(),
                    None => break,
                }
            }
        });
        Listener { tcp, registry }
    }
}

fn out_of_descriptors(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EMFILE) | Some(libc::ENFILE))
}

impl axum::serve::Listener for Listener {
    type Io = Stream;
    type Addr = ConnHandle;

    async fn accept(&mut self) -> (Stream, ConnHandle) {
        loop {
            match self.tcp.accept().await {
                Ok((tcp, _peer)) => {
                    let _ = tcp.set_nodelay(true);
                    let Some(conn) = self.registry.admit() else {
                        drop(tcp);
                        continue;
                    };
                    let handle = ConnHandle(conn.clone());
                    return (
                        Stream {
                            tcp,
                            conn,
                            registry: self.registry.clone(),
                        },
                        handle,
                    );
                }
                Err(e) if out_of_descriptors(&e) => {
                    tracing::warn!("accept: {e}; closing an idle connection");
                    self.registry.evict_one();
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
                // The peer gave up before we accepted: nothing to do.
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::ConnectionAborted
                            | io::ErrorKind::ConnectionReset
                            | io::ErrorKind::ConnectionRefused
                    ) => {}
                Err(e) => {
                    tracing::error!("accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            }
        }
    }

    fn local_addr(&self) -> io::Result<ConnHandle> {
        // axum asks only for logging; the socket address is `Daemon::addr`.
        Err(io::Error::other("the listener's address is Daemon::addr"))
    }
}

impl axum::extract::connect_info::Connected<IncomingStream<'_, Listener>> for ConnHandle {
    fn connect_info(stream: IncomingStream<'_, Listener>) -> ConnHandle {
        stream.remote_addr().clone()
    }
}

/// An accepted connection: a TCP stream the listener can close.
pub struct Stream {
    tcp: TcpStream,
    conn: Arc<Conn>,
    registry: Arc<Registry>,
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.registry.remove(self.conn.id);
    }
}

impl AsyncRead for Stream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        if this.conn.killed() {
            return Poll::Ready(Ok(()));
        }
        let before = buf.filled().len();
        match Pin::new(&mut this.tcp).poll_read(cx, buf) {
            Poll::Ready(Ok(())) => {
                if buf.filled().len() > before {
                    this.conn.bytes_read();
                }
                Poll::Ready(Ok(()))
            }
            Poll::Pending => {
                *lock(&this.conn.read_waker) = Some(cx.waker().clone());
                // Killed between the check and storing the waker: do not sleep through it.
                if this.conn.killed() {
                    return Poll::Ready(Ok(()));
                }
                Poll::Pending
            }
            other => other,
        }
    }
}

impl AsyncWrite for Stream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().tcp).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().tcp).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().tcp).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().tcp).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.tcp.is_write_vectored()
    }
}

/// Middleware: a request is in progress on its connection until its response body is done.
pub async fn track_requests(req: Request, next: Next) -> Response {
    let Some(ConnectInfo(conn)) = req.extensions().get::<ConnectInfo<ConnHandle>>().cloned() else {
        return next.run(req).await;
    };
    if conn.0.headroom && !PROBES.contains(&req.uri().path()) {
        return super::error::ApiError::unavailable(
            "the daemon is at max_connections with every connection busy; only /healthz, /readyz and /metrics are served until one frees up",
        )
        .into_response();
    }
    let in_flight = conn.begin();
    let response = next.run(req).await;
    if response.status() == axum::http::StatusCode::SWITCHING_PROTOCOLS {
        conn.upgraded();
    }
    response.map(|body| {
        Body::new(TrackedBody {
            inner: body,
            _in_flight: in_flight,
        })
    })
}

/// A response body that ends its request when it is finished or dropped.
struct TrackedBody {
    inner: Body,
    _in_flight: InFlight,
}

impl HttpBody for TrackedBody {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.get_mut().inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn registry(max: usize) -> Registry {
        Registry {
            limits: Limits {
                max_connections: max,
                header_timeout: Duration::from_millis(50),
                idle_timeout: Duration::from_millis(200),
            },
            conns: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(0),
            observer: None,
        }
    }

    #[test]
    fn a_full_set_evicts_the_longest_idle_and_never_a_busy_one() {
        let r = registry(2);
        let a = r.admit().unwrap();
        std::thread::sleep(Duration::from_millis(2));
        let b = r.admit().unwrap();
        let busy = ConnHandle(a.clone()).begin();
        // Full: b is the only idle one, so b goes, a (busy) stays.
        let c = r.admit().unwrap();
        assert!(b.killed() && !a.killed() && !c.killed());
        r.remove(b.id);
        // Full of a busy and a new connection that is itself evictable.
        let d = r.admit().unwrap();
        assert!(c.killed() && !a.killed());
        r.remove(c.id);
        ConnHandle(d.clone()).upgraded();
        // Everything busy or upgraded: newcomers get the probes-only headroom
        // (idle ones there make room for each other), then are refused.
        let first_extra = r.admit().unwrap();
        assert!(first_extra.headroom);
        let second_extra = r.admit().unwrap();
        assert!(second_extra.headroom && first_extra.killed());
        r.remove(first_extra.id);
        let mut extras = vec![ConnHandle(second_extra).begin()];
        for _ in 1..PROBE_HEADROOM {
            let c = r.admit().unwrap();
            assert!(c.headroom);
            extras.push(ConnHandle(c).begin());
        }
        assert!(r.admit().is_none());
        drop(busy);
        // a is idle again: it makes room, and the newcomer is still beyond the cap.
        assert!(r.admit().is_some_and(|c| c.headroom) && a.killed());
        drop(extras);
    }

    #[tokio::test]
    async fn a_headroom_connection_serves_only_the_probes() {
        use tower::ServiceExt;
        // max 0: every connection is beyond the cap.
        let r = registry(0);
        let conn = ConnHandle(r.admit().unwrap());
        assert!(conn.0.headroom);
        let app = axum::Router::new()
            .route("/healthz", axum::routing::get(|| async { "ok" }))
            .route("/api/v1/status", axum::routing::get(|| async { "status" }))
            .layer(axum::middleware::from_fn(track_requests));
        let req = |path: &str| {
            let mut q = Request::builder().uri(path).body(Body::empty()).unwrap();
            q.extensions_mut().insert(ConnectInfo(conn.clone()));
            q
        };
        assert_eq!(
            app.clone().oneshot(req("/healthz")).await.unwrap().status(),
            200
        );
        assert_eq!(
            app.oneshot(req("/api/v1/status")).await.unwrap().status(),
            503
        );
    }

    #[test]
    fn slow_headers_and_idle_keepalives_are_reaped_requests_are_not() {
        let r = registry(10);
        let slow = r.admit().unwrap();
        let working = r.admit().unwrap();
        let keepalive = r.admit().unwrap();
        let _busy = ConnHandle(working.clone()).begin();
        drop(ConnHandle(keepalive.clone()).begin());
        std::thread::sleep(Duration::from_millis(80));
        r.reap();
        assert!(slow.killed(), "headers overdue");
        assert!(!working.killed(), "a request in progress is never reaped");
        assert!(!keepalive.killed(), "idle, but within the idle timeout");
        keepalive.bytes_read();
        std::thread::sleep(Duration::from_millis(80));
        r.reap();
        assert!(keepalive.killed(), "its next request's headers are overdue");
    }
}
