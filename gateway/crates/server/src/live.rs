//! `/api/live`: one task per WebSocket client. The client says hello (version, role, rate);
//! then it gets state frames at its rate (the newest sample, never a backlog), events as they
//! happen (a slow client that misses some gets a fresh snapshot and the count), and, if it
//! controls the station, its commands reach the loop. Every refusal is an error message or a
//! close with a reason; nothing a client sends can reach the loop unchecked.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket};
use futures_util::{SinkExt, StreamExt};
use tokio::sync::broadcast::error::RecvError;
use tuohy_protocol::{self as proto, ClientMessage, Role, ServerMessage, close};

use crate::App;

/// How long one frame may take to leave: a client that stops reading is dropped (and, if it
/// controls the station, released: force off) rather than stalling its task.
const SEND_DEADLINE: Duration = Duration::from_secs(1);

/// Sends one message within [`SEND_DEADLINE`]; false if the client is gone or stuck.
async fn put(
    tx: &mut futures_util::stream::SplitSink<WebSocket, Message>,
    message: Message,
) -> bool {
    matches!(
        tokio::time::timeout(SEND_DEADLINE, tx.send(message)).await,
        Ok(Ok(()))
    )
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
fn state_frame(
    sample_json: &str,
    recent: &proto::SampleColumns,
    health: &proto::Health,
) -> Message {
    let recent = serde_json::to_string(recent).unwrap_or_default();
    let health = serde_json::to_string(health).unwrap_or_default();
    Message::Text(Utf8Bytes::from(format!(
        r#"{{"type":"state","sample":{sample_json},"recent":{recent},"health":{health}}}"#
    )))
}

fn error(code: &str, message: impl Into<String>) -> Message {
    encode(&ServerMessage::Error {
        code: code.to_owned(),
        message: message.into(),
    })
}

fn close_frame(code: u16, reason: &str) -> Message {
    Message::Close(Some(CloseFrame {
        code,
        reason: Utf8Bytes::from(reason),
    }))
}

/// A token bucket: `rate` messages per second with a burst of `rate`.
struct Bucket {
    rate: f64,
    tokens: f64,
    last: Instant,
    refused: u32,
}

impl Bucket {
    fn new(rate: u32) -> Self {
        Self {
            rate: f64::from(rate),
            tokens: f64::from(rate),
            last: Instant::now(),
            refused: 0,
        }
    }

    /// Takes a token; false if none is left.
    fn take(&mut self) -> bool {
        let now = Instant::now();
        self.tokens =
            (self.tokens + now.duration_since(self.last).as_secs_f64() * self.rate).min(self.rate);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            self.refused = 0;
            true
        } else {
            self.refused += 1;
            false
        }
    }
}

/// Runs one client until it leaves, misbehaves or the server shuts down.
pub async fn client(app: App, socket: WebSocket, peer: SocketAddr) {
    let id = app.next_client_id();
    let (mut tx, mut rx) = socket.split();
    let station = Arc::clone(app.station());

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
    if role == Role::Control {
        if !peer.ip().is_loopback() {
            let _gone = tx
                .send(close_frame(
                    close::CONTROL_NOT_LOCAL,
                    "control is accepted only from the station itself; connect with role watch",
                ))
                .await
                .is_err();
            return;
        }
        if !station.claim_control(id) {
            let _gone = tx
                .send(close_frame(
                    close::CONTROL_TAKEN,
                    "another client controls the station; connect with role watch to follow it",
                ))
                .await
                .is_err();
            return;
        }
    }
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
    let mut ok =
        put(&mut tx, encode(&welcome)).await && put(&mut tx, encode(&station.snapshot())).await;

    let mut frames = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate_hz)));
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_seq = latest.borrow().as_ref().map_or(0, |l| l.seq);
    let mut last_tick = None;
    let mut last_sent = tokio::time::Instant::now();
    let mut lagged: u32 = 0;
    let mut bucket = Bucket::new(app.config().server.max_messages_per_second);
    let cancel = app.cancel_token();
    while ok {
        tokio::select! {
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
                ok = put(&mut tx, state_frame(&sample.json, &recent, &station.health(lagged))).await;
            }
            notice = notices.recv() => match notice {
                Ok(json) => ok = put(&mut tx, Message::Text(json.as_ref().into())).await,
                Err(RecvError::Lagged(_)) => ok = put(&mut tx, encode(&station.snapshot())).await,
                Err(RecvError::Closed) => break,
            },
            event = events.recv() => match event {
                Ok(event) => ok = put(&mut tx, encode(&ServerMessage::Event { event })).await,
                Err(RecvError::Lagged(n)) => {
                    lagged = lagged.saturating_add(u32::try_from(n).unwrap_or(u32::MAX));
                    tracing::warn!(client = id, missed = n, "slow client missed events; sending a snapshot");
                    ok = put(&mut tx, encode(&station.snapshot())).await;
                }
                Err(RecvError::Closed) => break,
            },
            incoming = rx.next() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    if !bucket.take() {
                        if bucket.refused > app.config().server.max_messages_per_second {
                            let _gone = !put(&mut tx, close_frame(close::LIMIT, "too many messages")).await;
                            break;
                        }
                        ok = put(&mut tx, error("rate_limited", format!("at most {} messages a second", app.config().server.max_messages_per_second))).await;
                        continue;
                    }
                    let reply = match decode(&text) {
                        Err(e) => Some(error("bad_message", e)),
                        Ok(ClientMessage::Hello { .. }) => Some(error("bad_message", "hello is only the first message")),
                        Ok(_) if !controller => Some(error("not_controller", "this client watches; only the controlling client may send commands")),
                        Ok(m) => station.control(id, m).err().map(|r| error(r.code, r.message)),
                    };
                    if let Some(reply) = reply {
                        ok = put(&mut tx, reply).await;
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    if !bucket.take() && bucket.refused > app.config().server.max_messages_per_second {
                        let _gone = !put(&mut tx, close_frame(close::LIMIT, "too many messages")).await;
                        break;
                    }
                    ok = put(&mut tx, error("bad_message", "binary frames are not accepted; send JSON text")).await;
                }
                Some(Ok(Message::Close(_))) | None => break,
                Some(Ok(_)) => {} // ping and pong are answered by the socket itself
                Some(Err(e)) => {
                    let _gone = !put(&mut tx, close_frame(close::LIMIT, &format!("bad frame: {e}"))).await;
                    break;
                }
            },
        }
    }
    if controller {
        station.release_control(id);
    }
    tracing::info!(client = id, "client disconnected");
}
