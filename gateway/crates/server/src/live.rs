//! `/api/live`: one task per WebSocket client. The client says hello (version, role, rate);
//! then it gets state frames at its rate (the newest sample, never a backlog), events as they
//! happen (a slow client that misses some gets a fresh snapshot and the count), and, if it
//! controls the station, its commands reach the loop. Every refusal is an error message or a
//! close with a reason; nothing a client sends can reach the loop unchecked.

use std::net::SocketAddr;
use std::time::Duration;

use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket};
use futures_util::{Sink, SinkExt, Stream, StreamExt};
// tokio's clock, not std's: a test pauses and moves it (`tokio::time::pause`), and every timer
// here (the frames, the pings, the hello's deadline) already runs on it.
use tokio::sync::broadcast::error::RecvError;
use tokio::time::Instant;
use tuohy_protocol::{self as proto, ClientMessage, Role, ServerMessage, close};

use crate::{App, StationHandle};

/// How long one frame may take to leave: a client that stops reading is dropped (and, if it
/// controls the station, released: force off) rather than stalling its task.
const SEND_DEADLINE: Duration = Duration::from_secs(1);

/// Sends one message within [`SEND_DEADLINE`]; false if the client is gone or stuck.
async fn put<Tx: Sink<Message> + Unpin>(tx: &mut Tx, message: Message) -> bool {
    matches!(
        tokio::time::timeout(SEND_DEADLINE, tx.send(message)).await,
        Ok(Ok(()))
    )
}

/// Sends the session so far and, while the attempt has one, its last `tissue_path`.
async fn put_snapshot<Tx: Sink<Message> + Unpin>(tx: &mut Tx, station: &StationHandle) -> bool {
    let snapshot = station.snapshot().await;
    let mut ok = put(tx, encode(&snapshot.message)).await;
    if let Some(path) = snapshot.tissue_path {
        ok = ok && put(tx, Message::Text(path.as_ref().into())).await;
    }
    ok
}

/// How long a client has to say hello.
const HELLO_TIMEOUT: Duration = Duration::from_secs(5);

/// Decodes a client's text frame, with an error a person can read.
pub fn decode(text: &str) -> Result<ClientMessage, String> {
    serde_json::from_str(text).map_err(|e| format!("not a valid message: {e}"))
}

fn encode(msg: &ServerMessage) -> Message {
    Message::Text(Utf8Bytes::from(
        serde_json::to_string(msg).unwrap_or_default(),
    ))
}

/// A [`ServerMessage::State`] around a sample encoded once by the pump.
fn state_message(
    sample_json: &str,
    recent: &proto::SampleColumns,
    health: &proto::Health,
) -> Message {
    Message::Text(Utf8Bytes::from(state_frame(sample_json, recent, health)))
}

/// A `state` message's text around a sample encoded once by the pump (the hub's relay sends it
/// too).
pub(crate) fn state_frame(
    sample_json: &str,
    recent: &proto::SampleColumns,
    health: &proto::Health,
) -> String {
    let recent = serde_json::to_string(recent).unwrap_or_default();
    let health = serde_json::to_string(health).unwrap_or_default();
    format!(r#"{{"type":"state","sample":{sample_json},"recent":{recent},"health":{health}}}"#)
}

fn error(code: &str, message: impl Into<String>) -> Message {
    encode(&ServerMessage::Error {
        code: code.to_owned(),
        message: message.into(),
    })
}

/// The longest close reason a WebSocket close frame carries, bytes (125 less the code's two).
pub const MAX_CLOSE_REASON_BYTES: usize = 123;

/// `reason` cut to at most [`MAX_CLOSE_REASON_BYTES`] on a character boundary, with an
/// ellipsis when cut: a longer reason would make the close frame itself invalid.
pub fn close_reason(reason: &str) -> &str {
    if reason.len() <= MAX_CLOSE_REASON_BYTES {
        return reason;
    }
    let mut end = MAX_CLOSE_REASON_BYTES;
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    &reason[..end]
}

fn close_frame(code: u16, reason: &str) -> Message {
    Message::Close(Some(CloseFrame {
        code,
        reason: Utf8Bytes::from(close_reason(reason)),
    }))
}

/// How long the controlling client may send nothing at all (no message, no pong to the pings
/// it is sent every [`CONTROLLER_PING`]) before it loses control and the force goes to zero: a
/// stopped browser or process must not keep the device armed.
pub const CONTROLLER_SILENCE: Duration = Duration::from_secs(2);

/// How often the controlling client is pinged (a browser answers pings by itself).
const CONTROLLER_PING: Duration = Duration::from_millis(500);

/// How long a client may stay over its message rate before it is closed.
pub const SUSTAINED_OVER: Duration = Duration::from_secs(1);

/// What the [`Bucket`] says to one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Within the rate: handle it.
    Pass,
    /// Over the rate: refuse it with an error, the socket stays.
    Refuse,
    /// Over the rate for too long, or by too much at once: close the socket with this reason.
    Close(&'static str),
}

/// A token bucket: `rate` messages a second with a burst of `rate`. Two limits close the
/// socket: a burst (more than `rate` messages refused in a row) and a sustained excess (a
/// client refused again [`SUSTAINED_OVER`] after its first refusal, without the bucket having
/// refilled to half in between). A client at five times the rate is closed after a second, not
/// sent an error for each message for ever. Takes the time as an argument, so a test can move it.
#[derive(Debug)]
pub struct Bucket {
    rate: f64,
    tokens: f64,
    last: Instant,
    refused_in_row: u32,
    over_since: Option<Instant>,
}

impl Bucket {
    /// A full bucket of `rate` messages a second.
    pub fn new(rate: u32, now: Instant) -> Self {
        Self {
            rate: f64::from(rate),
            tokens: f64::from(rate),
            last: now,
            refused_in_row: 0,
            over_since: None,
        }
    }

    /// Takes a token for one message at `now`.
    pub fn take(&mut self, now: Instant) -> Verdict {
        self.tokens = (self.tokens
            + now.saturating_duration_since(self.last).as_secs_f64() * self.rate)
            .min(self.rate);
        self.last = now;
        if self.tokens >= self.rate / 2.0 {
            self.over_since = None;
        }
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            self.refused_in_row = 0;
            return Verdict::Pass;
        }
        self.refused_in_row += 1;
        let since = *self.over_since.get_or_insert(now);
        if f64::from(self.refused_in_row) > self.rate {
            Verdict::Close("too many messages at once")
        } else if now.saturating_duration_since(since) >= SUSTAINED_OVER {
            Verdict::Close("over the message rate for a second")
        } else {
            Verdict::Refuse
        }
    }
}

/// Runs one client until it leaves, misbehaves or the server shuts down.
pub(crate) async fn client(
    app: App,
    station: StationHandle,
    socket: WebSocket,
    peer: SocketAddr,
    pending: crate::ClientSlot,
) {
    let (tx, rx) = socket.split();
    serve(app, station, tx, rx, peer, pending).await;
}

/// [`client`] over any pair of message sink and stream: a socket's halves, or channels in a test
/// (what the client sends comes out of `rx`; what it is sent goes into `tx`).
pub(crate) async fn serve<Tx, Rx, E>(
    app: App,
    station: StationHandle,
    mut tx: Tx,
    mut rx: Rx,
    peer: SocketAddr,
    pending: crate::ClientSlot,
) where
    Tx: Sink<Message> + Unpin,
    Rx: Stream<Item = Result<Message, E>> + Unpin,
    E: std::fmt::Display,
{
    let id = app.next_client_id();

    // The hello.
    let hello = match tokio::time::timeout(HELLO_TIMEOUT, rx.next()).await {
        Ok(Some(Ok(Message::Text(t)))) => decode(&t),
        Ok(Some(Ok(_))) => Err("the first message must be a hello (JSON text)".to_owned()),
        Ok(_) => return,
        Err(_) => Err(format!("no hello within {} s", HELLO_TIMEOUT.as_secs())),
    };
    let (role, rate_hz) = match hello {
        Ok(ClientMessage::Hello {
            version,
            role,
            rate_hz,
        }) => {
            if version != proto::VERSION {
                let reason = format!(
                    "protocol version {version} is not supported; this server speaks {}",
                    proto::VERSION
                );
                let _gone = tx
                    .send(close_frame(close::UNSUPPORTED_VERSION, &reason))
                    .await
                    .is_err();
                return;
            }
            let rate = rate_hz.unwrap_or(app.config().server.default_rate_hz);
            if !(30..=240).contains(&rate) {
                let _gone = tx
                    .send(close_frame(
                        close::HELLO_EXPECTED,
                        &format!("rate_hz {rate} must be 30 to 240"),
                    ))
                    .await
                    .is_err();
                return;
            }
            (role, rate)
        }
        Ok(_) => {
            let _gone = tx
                .send(close_frame(
                    close::HELLO_EXPECTED,
                    "the first message must be a hello",
                ))
                .await
                .is_err();
            return;
        }
        Err(reason) => {
            let _gone = tx
                .send(close_frame(close::HELLO_EXPECTED, &reason))
                .await
                .is_err();
            return;
        }
    };
    // Said hello: out of the waiting budget, into the watchers' or the controller's.
    drop(pending);
    let refuse = |code: u16, reason: String| close_frame(code, &reason);
    let (_slot, _control) = match role {
        Role::Watch => match app.admit(crate::SlotKind::Watcher) {
            Some(slot) => (slot, None),
            None => {
                let reason = format!(
                    "the station has its {} watchers; try again later",
                    app.config().server.max_clients - 1
                );
                let _gone = tx.send(refuse(close::LIMIT, reason)).await.is_err();
                return;
            }
        },
        Role::Control => {
            if !crate::is_loopback(peer.ip()) {
                let reason =
                    "control is accepted only from the station itself; connect with role watch";
                let _gone = tx
                    .send(refuse(close::CONTROL_NOT_LOCAL, reason.to_owned()))
                    .await
                    .is_err();
                return;
            }
            let taken = "another client controls the station; connect with role watch to follow it";
            let Some(slot) = app.admit(crate::SlotKind::Controller) else {
                let _gone = tx
                    .send(refuse(close::CONTROL_TAKEN, taken.to_owned()))
                    .await
                    .is_err();
                return;
            };
            if !station.claim_control(id).await {
                let _gone = tx
                    .send(refuse(close::CONTROL_TAKEN, taken.to_owned()))
                    .await
                    .is_err();
                return;
            }
            (
                slot,
                Some(Control {
                    station: station.clone(),
                    client: id,
                }),
            )
        }
    };
    tracing::info!(client = id, %peer, ?role, rate_hz, "client connected");
    let controller = role == Role::Control;
    let welcome = ServerMessage::Welcome {
        version: proto::VERSION,
        role,
        rate_hz,
        device: station.device_view(),
    };
    let mut events = station.events();
    let mut notices = station.notices();
    let mut latest = station.latest();
    let mut ok = put(&mut tx, encode(&welcome)).await && put_snapshot(&mut tx, &station).await;

    let mut frames = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate_hz)));
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_seq = latest.borrow().as_ref().map_or(0, |l| l.seq);
    let mut last_tick = None;
    let mut last_sent = tokio::time::Instant::now();
    let mut lagged: u32 = 0;
    let max_rate = app.config().server.max_messages_per_second;
    let mut bucket = Bucket::new(max_rate, Instant::now());
    let mut pings = tokio::time::interval(CONTROLLER_PING);
    pings.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last_heard = Instant::now();
    let cancel = app.cancel_token();
    while ok {
        tokio::select! {
            _ = pings.tick(), if controller => {
                if last_heard.elapsed() >= CONTROLLER_SILENCE {
                    tracing::warn!(client = id, "the controlling client has sent nothing for {} s; releasing control", CONTROLLER_SILENCE.as_secs());
                    let _gone = !put(&mut tx, close_frame(close::SILENT, &format!("nothing from the controlling client for {} s: control released, force off", CONTROLLER_SILENCE.as_secs()))).await;
                    break;
                }
                ok = put(&mut tx, Message::Ping(Default::default())).await;
            }
            () = cancel.cancelled() => {
                let _gone = !put(&mut tx, close_frame(close::SHUTDOWN, "the server is shutting down")).await;
                break;
            }
            _ = frames.tick() => {
                let sample = latest.borrow_and_update().clone();
                let Some(sample) = sample else { continue };
                // A loop that has stopped sends no new samples: the same one goes out once a
                // second with the health that says so, so that no HUD freezes unexplained.
                if last_tick == Some(sample.tick) && last_sent.elapsed() < Duration::from_secs(1) {
                    continue;
                }
                last_tick = Some(sample.tick);
                last_sent = tokio::time::Instant::now();
                let (recent, seq) = sample.recent_since(last_seq);
                last_seq = seq;
                ok = put(&mut tx, state_message(&sample.json, &recent, &station.health(lagged))).await;
            }
            notice = notices.recv() => match notice {
                Ok(json) => ok = put(&mut tx, Message::Text(json.as_ref().into())).await,
                Err(RecvError::Lagged(_)) => ok = put_snapshot(&mut tx, &station).await,
                Err(RecvError::Closed) => break,
            },
            event = events.recv() => match event {
                Ok(event) => ok = put(&mut tx, encode(&ServerMessage::Event { event })).await,
                Err(RecvError::Lagged(n)) => {
                    lagged = lagged.saturating_add(u32::try_from(n).unwrap_or(u32::MAX));
                    tracing::warn!(client = id, missed = n, "slow client missed events; sending a snapshot");
                    ok = put(&mut tx, encode(&station.snapshot().await.message)).await;
                }
                Err(RecvError::Closed) => break,
            },
            incoming = rx.next() => {
                last_heard = Instant::now();
                // Every frame but the pongs to our pings costs a token.
                let verdict = match &incoming {
                    Some(Ok(Message::Pong(_))) => Verdict::Pass,
                    Some(Ok(_)) => bucket.take(last_heard),
                    _ => Verdict::Pass,
                };
                match verdict {
                    Verdict::Pass => {}
                    Verdict::Close(why) => {
                        tracing::warn!(client = id, why, "closing a client over its message rate");
                        let _gone = !put(&mut tx, close_frame(close::LIMIT, &format!("{why}: at most {max_rate} messages a second"))).await;
                        break;
                    }
                    Verdict::Refuse => {
                        ok = put(&mut tx, error("rate_limited", format!("at most {max_rate} messages a second"))).await;
                        continue;
                    }
                }
                match incoming {
                    Some(Ok(Message::Text(text))) => {
                        let reply = match decode(&text) {
                            Err(e) => Some(error("bad_message", e)),
                            Ok(ClientMessage::Hello { .. }) => Some(error("bad_message", "hello is only the first message")),
                            Ok(_) if !controller => Some(error("not_controller", "this client watches; only the controlling client may send commands")),
                            Ok(m) => station.control(id, m).await.err().map(|r| error(r.code, r.message)),
                        };
                        if let Some(reply) = reply {
                            ok = put(&mut tx, reply).await;
                        }
                    }
                    Some(Ok(Message::Binary(_))) => {
                        ok = put(&mut tx, error("bad_message", "binary frames are not accepted; send JSON text")).await;
                    }
                    Some(Ok(Message::Close(_))) | None => break,
                    Some(Ok(_)) => {} // ping and pong are answered by the socket itself
                    Some(Err(e)) => {
                        let _gone = !put(&mut tx, close_frame(close::LIMIT, &format!("bad frame: {e}"))).await;
                        break;
                    }
                }
            }
        }
    }
    tracing::info!(client = id, "client disconnected");
}

/// The controlling client's hold on the station: let go when its task ends, however it ends
/// (a task dropped at an await included), before its place among the sockets is given back.
struct Control {
    station: StationHandle,
    client: u64,
}

impl Drop for Control {
    fn drop(&mut self) {
        self.station.release_control(self.client);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;

    /// A station on the simulated device with its own data folder, and a client served over
    /// channels: what the test sends in, and what the client is sent.
    struct Rig {
        app: App,
        data: std::path::PathBuf,
        to_client: tokio::sync::mpsc::Sender<Message>,
        from_client: tokio::sync::mpsc::Receiver<Message>,
        task: tokio::task::JoinHandle<()>,
    }

    impl Rig {
        fn start(name: &str, role: Role) -> Self {
            let data =
                std::env::temp_dir().join(format!("tuohy-live-{name}-{}", std::process::id()));
            let mut config = crate::config::Config::defaults();
            config.servo.realtime_priority = 0;
            config.station.data_dir = data.clone();
            let app = App::start(config, Arc::new(tuohy_model::Params::builtin()), 0)
                .expect("a station on the simulated device");
            let (to_client, rx) = tokio::sync::mpsc::channel::<Message>(64);
            let (tx, from_client) = tokio::sync::mpsc::channel::<Message>(1024);
            let rx = futures_util::stream::unfold(rx, |mut rx| async move {
                rx.recv()
                    .await
                    .map(|m| (Ok::<_, std::convert::Infallible>(m), rx))
            });
            let tx = futures_util::sink::unfold(tx, |tx, m: Message| async move {
                tx.send(m).await.map(|()| tx)
            });
            let slot = app.admit(crate::SlotKind::Pending).expect("a pending slot");
            let hello = ClientMessage::Hello {
                version: proto::VERSION,
                role,
                rate_hz: Some(30),
            };
            to_client
                .try_send(Message::Text(serde_json::to_string(&hello).unwrap().into()))
                .unwrap();
            let peer: SocketAddr = "127.0.0.1:50000".parse().unwrap();
            let station = app.station().unwrap().clone();
            let task = tokio::spawn(serve(
                app.clone(),
                station,
                Box::pin(tx),
                Box::pin(rx),
                peer,
                slot,
            ));
            Self {
                app,
                data,
                to_client,
                from_client,
                task,
            }
        }

        /// The next message the client is sent that `keep` keeps.
        async fn next(&mut self, keep: impl Fn(&Message) -> bool) -> Message {
            loop {
                let m = self
                    .from_client
                    .recv()
                    .await
                    .expect("the client's task is alive");
                if keep(&m) {
                    return m;
                }
            }
        }

        fn stop(self) {
            drop(self);
        }
    }

    /// The station stopped and its folder removed however the test ends, failed ones too.
    impl Drop for Rig {
        fn drop(&mut self) {
            self.task.abort();
            let _stopped = self.app.station().map(StationHandle::shutdown);
            let _ = std::fs::remove_dir_all(&self.data);
        }
    }

    fn closed(m: &Message) -> Option<(u16, String)> {
        match m {
            Message::Close(Some(f)) => Some((f.code, f.reason.to_string())),
            _ => None,
        }
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn a_silent_controller_is_pinged_then_released_after_two_seconds_of_the_clock() {
        let mut rig = Rig::start("silent", Role::Control);
        let t0 = Instant::now();
        rig.next(|m| matches!(m, Message::Text(t) if t.contains("\"welcome\"")))
            .await;
        // Nothing from the client: pings every 500 ms, then the close, all on the paused clock
        // (the test takes no real two seconds).
        let mut pings = 0;
        let close = loop {
            match rig
                .next(|m| matches!(m, Message::Ping(_) | Message::Close(_)))
                .await
            {
                Message::Ping(_) => pings += 1,
                m => break closed(&m).expect("a close frame"),
            }
        };
        let after = Instant::now().duration_since(t0);
        assert_eq!(close.0, close::SILENT, "{close:?}");
        assert!(close.1.contains("control released, force off"), "{close:?}");
        assert!(pings >= 3, "{pings} pings");
        assert!(
            after >= CONTROLLER_SILENCE && after < CONTROLLER_SILENCE + CONTROLLER_PING * 2,
            "{after:?}"
        );
        // Control is free again, once the station thread has taken the release (sent after
        // the close frame).
        let mut claimed = false;
        for _ in 0..100 {
            claimed = rig.app.station().unwrap().claim_control(999).await;
            if claimed {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        assert!(claimed, "control was not released");
        rig.stop();
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn a_client_over_its_rate_is_refused_then_closed_a_second_later() {
        let mut rig = Rig::start("flood", Role::Watch);
        // The snapshot, which the station thread answers in real time, comes before the client's
        // bucket is filled and its loop starts.
        rig.next(|m| matches!(m, Message::Text(t) if t.contains("\"snapshot\"")))
            .await;
        let rate = rig.app.config().server.max_messages_per_second;
        // Twice the rate: a message every half a period of the clock.
        let every = Duration::from_secs_f64(0.5 / f64::from(rate));
        let t0 = Instant::now();
        let (mut refusals, mut close) = (0u32, None);
        while close.is_none() {
            assert!(
                Instant::now().duration_since(t0) < Duration::from_secs(10),
                "never closed"
            );
            let m = Message::Text(r#"{"type":"end_session"}"#.into());
            rig.to_client.send(m).await.unwrap();
            tokio::time::advance(every).await;
            tokio::task::yield_now().await;
            while let Ok(m) = rig.from_client.try_recv() {
                if matches!(&m, Message::Text(t) if t.contains("rate_limited")) {
                    refusals += 1;
                }
                close = close.or_else(|| closed(&m));
            }
        }
        let (code, reason) = close.unwrap();
        assert_eq!(code, close::LIMIT, "{reason}");
        assert!(
            reason.starts_with("over the message rate for a second"),
            "{reason}"
        );
        // The full bucket lasts a second at twice the rate; the close comes a second after the
        // first refusal.
        let at = Instant::now().duration_since(t0).as_secs_f64();
        assert!((1.9..2.2).contains(&at), "closed after {at} s");
        assert!(refusals > rate / 2, "{refusals} refusals");
        rig.stop();
    }

    #[test]
    fn a_long_close_reason_is_cut_on_a_character_boundary() {
        assert_eq!(close_reason("short"), "short");
        let long = "é".repeat(100); // 200 bytes
        let cut = close_reason(&long);
        assert_eq!(
            cut.len(),
            122,
            "61 two-byte characters, not half of the 62nd"
        );
        assert!(long.starts_with(cut));
    }

    #[test]
    fn the_bucket_closes_a_sustained_excess_and_a_burst() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        // Five times the rate (200 a second): one message every millisecond.
        let mut b = Bucket::new(200, t0);
        let mut refused = 0;
        let closed_at = (0..3000u64).find_map(|i| match b.take(ms(i)) {
            Verdict::Pass => None,
            Verdict::Refuse => {
                refused += 1;
                None
            }
            Verdict::Close(why) => Some((i, why)),
        });
        let (at, why) = closed_at.expect("closed");
        assert_eq!(why, "over the message rate for a second");
        // The burst of 200 lasts 250 ms at this pace; closed a second after the first refusal.
        assert!((1240..=1260).contains(&at), "closed at {at} ms");
        assert!(refused > 700);

        // At the rate itself, never.
        let mut b = Bucket::new(200, t0);
        assert!((0..10_000u64).all(|i| b.take(ms(i * 5)) == Verdict::Pass));

        // A short burst over the limit, then calm: refused, not closed, and forgiven.
        let mut b = Bucket::new(200, t0);
        let verdicts: Vec<_> = (0..250).map(|_| b.take(t0)).collect();
        assert_eq!(
            verdicts.iter().filter(|v| **v == Verdict::Refuse).count(),
            50
        );
        assert_eq!(b.take(ms(2000)), Verdict::Pass);
        assert_eq!(b.take(ms(2001)), Verdict::Pass);

        // More than the rate refused in a row: closed at once.
        let mut b = Bucket::new(200, t0);
        let first_close = (0..1000).position(|_| matches!(b.take(t0), Verdict::Close(_)));
        assert_eq!(first_close, Some(400));
    }
}
