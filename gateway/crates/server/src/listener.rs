//! A listener's connections: accepted within the listener's limits (in all and per address),
//! TLS when asked, HTTP/1 and HTTP/2 through hyper-util with a header timeout, a deadline on
//! each request (a stalled body is cut) and a watchdog that closes a connection left idle or
//! stalled. It knows no route: it serves the `Router` it is given, and never blocks on one
//! connection to accept the next.

use std::collections::HashMap;
use std::convert::Infallible;
use std::net::{IpAddr, Ipv6Addr, SocketAddr};
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use axum::Router;
use axum::extract::ConnectInfo;
use axum::http::{Request, StatusCode};
use axum::response::{IntoResponse, Response};
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::config::Connections;
use crate::http::ApiError;

/// Most HTTP/2 streams one connection may have open at once.
pub const MAX_STREAMS_PER_CONNECTION: u32 = 32;

/// How long open connections may keep a listener alive once it is stopping.
pub const DRAIN_DEADLINE: Duration = Duration::from_secs(5);

/// How long a connection asked to close (idle, or the listener stopping) has before it is
/// dropped: a peer that does not read the goodbye cannot keep it.
const CLOSE_GRACE: Duration = Duration::from_secs(1);

/// One listener's limits, from its `connections` table.
#[derive(Debug, Clone)]
pub struct Limits {
    max: usize,
    max_per_address: usize,
    header_timeout: Duration,
    request_timeout: Duration,
    idle_timeout: Duration,
}

impl From<&Connections> for Limits {
    fn from(c: &Connections) -> Self {
        Self {
            max: c.max,
            max_per_address: c.max_per_address,
            header_timeout: Duration::from_secs_f64(c.header_timeout_s),
            request_timeout: Duration::from_secs_f64(c.request_timeout_s),
            idle_timeout: Duration::from_secs_f64(c.idle_timeout_s),
        }
    }
}

/// The address a connection counts against: an IPv4 address (an IPv4-mapped IPv6 one too) or
/// an IPv6 /64 (one host usually holds a whole /64).
fn address_key(ip: IpAddr) -> IpAddr {
    match ip.to_canonical() {
        IpAddr::V4(v4) => IpAddr::V4(v4),
        IpAddr::V6(v6) => {
            let bits = u128::from(v6) & !((1u128 << 64) - 1);
            IpAddr::V6(Ipv6Addr::from(bits))
        }
    }
}

/// Open connections per address.
#[derive(Debug, Default)]
struct PerAddress(Mutex<HashMap<IpAddr, usize>>);

/// A connection's place in its listener's limits, given back when the connection's socket
/// closes (it travels with the socket, into a WebSocket too).
#[derive(Debug)]
struct Slot {
    _permit: OwnedSemaphorePermit,
    addresses: Arc<PerAddress>,
    key: IpAddr,
}

impl Drop for Slot {
    fn drop(&mut self) {
        if let Ok(mut map) = self.addresses.0.lock()
            && let Some(n) = map.get_mut(&self.key)
        {
            *n -= 1;
            if *n == 0 {
                map.remove(&self.key);
            }
        }
    }
}

/// What a connection's watchdog reads: bytes moving, requests in flight.
#[derive(Debug)]
struct Activity {
    epoch: Instant,
    /// When a byte last moved either way, ms since `epoch`.
    last_io_ms: AtomicU64,
    /// Requests whose answers are not finished.
    in_flight: AtomicUsize,
    /// When the last request in flight finished (or the connection opened), ms since `epoch`.
    idle_since_ms: AtomicU64,
}

impl Activity {
    fn new() -> Self {
        Self {
            epoch: Instant::now(),
            last_io_ms: AtomicU64::new(0),
            in_flight: AtomicUsize::new(0),
            idle_since_ms: AtomicU64::new(0),
        }
    }

    fn now_ms(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_millis()).unwrap_or(u64::MAX)
    }

    fn touch(&self) {
        self.last_io_ms.store(self.now_ms(), Ordering::Relaxed);
    }

    /// When the connection is due to close: `idle` after its last request finished, or, with
    /// a request in flight, `stall` after its last byte moved.
    fn due(&self, idle: Duration, stall: Duration) -> Instant {
        let (from_ms, after) = if self.in_flight.load(Ordering::Acquire) == 0 {
            (self.idle_since_ms.load(Ordering::Acquire), idle)
        } else {
            (self.last_io_ms.load(Ordering::Relaxed), stall)
        };
        self.epoch + Duration::from_millis(from_ms) + after
    }
}

/// A request in flight, until its answer's body is finished or dropped.
struct InFlight(Arc<Activity>);

impl InFlight {
    fn enter(activity: Arc<Activity>) -> Self {
        activity.in_flight.fetch_add(1, Ordering::AcqRel);
        Self(activity)
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0
            .idle_since_ms
            .store(self.0.now_ms(), Ordering::Release);
        self.0.in_flight.fetch_sub(1, Ordering::AcqRel);
    }
}

/// A connection's socket: counts the bytes' movement for the watchdog and holds the
/// connection's [`Slot`] for as long as the socket lives.
struct Tracked<T> {
    inner: T,
    activity: Arc<Activity>,
    _slot: Slot,
}

impl<T: AsyncRead + Unpin> AsyncRead for Tracked<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let polled = Pin::new(&mut self.inner).poll_read(cx, buf);
        if matches!(polled, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.activity.touch();
        }
        polled
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for Tracked<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write(cx, buf);
        if matches!(polled, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.touch();
        }
        polled
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        if matches!(polled, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.touch();
        }
        polled
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Says something about a flood at most once every ten seconds, not once a connection.
#[derive(Debug, Default)]
struct Quiet {
    /// When it may say something next, s since the listener started.
    next_s: AtomicU64,
    /// Times since it last said something.
    count: AtomicU64,
}

impl Quiet {
    /// Counts one; when it is time to say so, how many since the last time.
    fn tick(&self, epoch: Instant) -> Option<u64> {
        self.count.fetch_add(1, Ordering::Relaxed);
        let now = epoch.elapsed().as_secs();
        let next = self.next_s.load(Ordering::Relaxed);
        let due = now >= next
            && self
                .next_s
                .compare_exchange(next, now + 10, Ordering::Relaxed, Ordering::Relaxed)
                .is_ok();
        due.then(|| self.count.swap(0, Ordering::Relaxed))
    }
}

/// Serves `router` on `listener` within `limits`, over TLS when `tls` is given, until `stop`
/// is cancelled; then asks every connection to close and waits up to [`DRAIN_DEADLINE`].
pub async fn serve(
    listener: TcpListener,
    router: Router,
    tls: Option<tokio_rustls::TlsAcceptor>,
    limits: Limits,
    stop: CancellationToken,
) -> std::io::Result<()> {
    let permits = Arc::new(Semaphore::new(limits.max));
    let addresses = Arc::new(PerAddress::default());
    let tracker = TaskTracker::new();
    let epoch = Instant::now();
    let (refused, failed) = (Quiet::default(), Quiet::default());
    loop {
        let (tcp, peer) = tokio::select! {
            () = stop.cancelled() => break,
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    // Out of file descriptors, most likely: wait a little rather than spin.
                    if let Some(n) = failed.tick(epoch) {
                        tracing::warn!(error = %e, times = n, "cannot accept connections");
                    }
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        let Some(slot) = admit(&permits, &addresses, limits.max_per_address, peer.ip()) else {
            if let Some(n) = refused.tick(epoch) {
                tracing::warn!(%peer, refused = n, max = limits.max, max_per_address = limits.max_per_address, "connections over the listener's limits closed");
            }
            drop(tcp);
            continue;
        };
        tracker.spawn(connection(
            tcp,
            slot,
            peer,
            router.clone(),
            tls.clone(),
            limits.clone(),
            stop.clone(),
        ));
    }
    tracker.close();
    let _drained = tokio::time::timeout(DRAIN_DEADLINE + CLOSE_GRACE, tracker.wait())
        .await
        .is_ok();
    Ok(())
}

fn admit(
    permits: &Arc<Semaphore>,
    addresses: &Arc<PerAddress>,
    max_per_address: usize,
    ip: IpAddr,
) -> Option<Slot> {
    let permit = Arc::clone(permits).try_acquire_owned().ok()?;
    let key = address_key(ip);
    let mut map = addresses.0.lock().ok()?;
    let n = map.entry(key).or_insert(0);
    if *n >= max_per_address {
        return None;
    }
    *n += 1;
    drop(map);
    Some(Slot {
        _permit: permit,
        addresses: Arc::clone(addresses),
        key,
    })
}

async fn connection(
    tcp: TcpStream,
    slot: Slot,
    peer: SocketAddr,
    router: Router,
    tls: Option<tokio_rustls::TlsAcceptor>,
    limits: Limits,
    stop: CancellationToken,
) {
    // Frames are small and latency matters: no Nagle delay (it holds frames up to 40 ms).
    if let Err(e) = tcp.set_nodelay(true) {
        tracing::debug!(error = %e, "cannot disable Nagle's algorithm on a connection");
    }
    let activity = Arc::new(Activity::new());
    let io = Tracked {
        inner: tcp,
        activity: Arc::clone(&activity),
        _slot: slot,
    };
    match tls {
        None => http(io, peer, router, limits, activity, stop).await,
        Some(acceptor) => {
            let handshake = tokio::time::timeout(limits.header_timeout, acceptor.accept(io));
            tokio::select! {
                done = handshake => match done {
                    Ok(Ok(tls)) => http(tls, peer, router, limits, activity, stop).await,
                    Ok(Err(e)) => tracing::debug!(%peer, error = %e, "TLS handshake failed"),
                    Err(_) => tracing::debug!(%peer, "TLS handshake timed out"),
                },
                // A handshake in progress does not hold up the listener's stop.
                () = stop.cancelled() => {}
            }
        }
    }
}

/// Serves HTTP/1 or HTTP/2 (hyper-util detects which) on one connection, with the watchdog.
async fn http<I>(
    io: I,
    peer: SocketAddr,
    router: Router,
    limits: Limits,
    activity: Arc<Activity>,
    stop: CancellationToken,
) where
    I: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let request_timeout = limits.request_timeout;
    let requests = Arc::clone(&activity);
    let service = tower::service_fn(move |mut request: Request<hyper::body::Incoming>| {
        let router = router.clone();
        let guard = InFlight::enter(Arc::clone(&requests));
        let http1 = request.version() <= axum::http::Version::HTTP_11;
        request.extensions_mut().insert(ConnectInfo(peer));
        async move {
            let answer =
                tokio::time::timeout(request_timeout, tower::ServiceExt::oneshot(router, request))
                    .await;
            let response: Response = match answer {
                Ok(Ok(r)) => r,
                Ok(Err(never)) => match never {},
                Err(_) => {
                    let mut r = ApiError::new(
                        StatusCode::REQUEST_TIMEOUT,
                        format!(
                            "the request was not complete within {} s",
                            request_timeout.as_secs_f64()
                        ),
                    )
                    .into_response();
                    // Its body is still owed: the connection cannot carry another request.
                    if http1 {
                        r.headers_mut().insert(
                            axum::http::header::CONNECTION,
                            axum::http::HeaderValue::from_static("close"),
                        );
                    }
                    r
                }
            };
            // The request stays in flight until its answer's body has gone (or is dropped).
            Ok::<_, Infallible>(response.map(|body| {
                axum::body::Body::new(http_body_util::BodyExt::map_frame(body, move |frame| {
                    let _in_flight = &guard;
                    frame
                }))
            }))
        }
    });
    let mut builder = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    builder
        .http2()
        .timer(TokioTimer::new())
        .max_concurrent_streams(MAX_STREAMS_PER_CONNECTION);
    let conn = builder.serve_connection_with_upgrades(
        TokioIo::new(io),
        hyper_util::service::TowerToHyperService::new(service),
    );
    tokio::pin!(conn);
    // A request in flight may compute for up to its timeout without a byte moving.
    let stall = limits.idle_timeout.max(limits.request_timeout) + Duration::from_secs(1);
    let mut closing: Option<Instant> = None;
    loop {
        let due = closing.unwrap_or_else(|| activity.due(limits.idle_timeout, stall));
        tokio::select! {
            _ = conn.as_mut() => break,
            () = stop.cancelled(), if closing.is_none() => {
                conn.as_mut().graceful_shutdown();
                // A request in flight may finish; a connection without one has nothing to wait for.
                let wait = if activity.in_flight.load(Ordering::Acquire) == 0 {
                    CLOSE_GRACE
                } else {
                    DRAIN_DEADLINE
                };
                closing = Some(Instant::now() + wait);
            }
            () = tokio::time::sleep_until(due) => {
                if closing.is_some() {
                    break;
                }
                if Instant::now() >= activity.due(limits.idle_timeout, stall) {
                    tracing::debug!(%peer, "closing an idle or stalled connection");
                    conn.as_mut().graceful_shutdown();
                    closing = Some(Instant::now() + CLOSE_GRACE);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn addresses_count_by_ipv4_or_ipv6_slash_64() {
        let k = |s: &str| address_key(s.parse().unwrap());
        assert_eq!(k("::ffff:10.0.0.1"), k("10.0.0.1"));
        assert_eq!(k("2001:db8::1"), k("2001:db8::ffff:1"));
        assert_ne!(k("2001:db8::1"), k("2001:db8:0:1::1"));
    }

    #[tokio::test]
    async fn the_limits_hold_per_address_and_in_all() {
        let permits = Arc::new(Semaphore::new(3));
        let addresses = Arc::new(PerAddress::default());
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let a1 = admit(&permits, &addresses, 2, a).unwrap();
        let _a2 = admit(&permits, &addresses, 2, a).unwrap();
        assert!(
            admit(&permits, &addresses, 2, a).is_none(),
            "two per address"
        );
        let _b1 = admit(&permits, &addresses, 2, b).unwrap();
        assert!(admit(&permits, &addresses, 2, b).is_none(), "three in all");
        drop(a1);
        assert!(admit(&permits, &addresses, 2, a).is_some());
        drop(_b1);
        assert_eq!(
            addresses.0.lock().unwrap().get(&b),
            None,
            "no key left behind"
        );
    }
}
