//! Live watching (`docs/hub.md`, "Live watching"): each station's relay (`/api/hub/v1/live`, its
//! token) brings its live socket's messages at 30 Hz and who is training; the hub fans them out,
//! lossy, to the instructors whose grants hold the running attempt
//! (`/api/hub/v1/live/stations/{id}`, a WebSocket, read-only). A watcher who joins gets the
//! station's welcome, its last snapshot and what followed it, then the frames as they come; one
//! too slow for them skips to the next snapshot. Nothing a watcher sends reaches a station: the
//! hub answers it, and sends the station nothing.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::Router;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use futures_util::StreamExt;
use tokio::sync::broadcast;
use tokio::sync::broadcast::error::RecvError;
use tuohy_protocol::hub::{LIVE_PATH, LiveAttempt, LiveAttemptInfo, LiveStation};
use tuohy_server::ApiError;

use crate::Hub;
use crate::identity::Station;
use crate::instructors::Instructor;
use crate::review::Signed;

/// What follows a snapshot that a joining watcher is sent, at most (the station sends a fresh
/// snapshot every 10 s, which starts it again).
const LOG_MAX: usize = 2000;
/// Frames a watcher may fall behind before it skips to the last snapshot.
const FANOUT: usize = 256;
/// How long one frame may take to reach a watcher before it is dropped.
const SEND_DEADLINE: std::time::Duration = std::time::Duration::from_secs(2);
/// Messages a watcher may send (each refused) before it is closed.
const WATCHER_MESSAGES: u32 = 100;

/// What the fan-out carries.
#[derive(Debug, Clone)]
enum Item {
    /// A message of the station's live socket, as it sent it.
    Frame(Utf8Bytes),
    /// The running attempt changed (none: between attempts).
    Attempt(Option<LiveAttemptInfo>),
    /// The station's relay stopped.
    Gone,
}

/// One station's feed: what a joining watcher is sent, and the fan-out.
struct Feed {
    station: Station,
    items: broadcast::Sender<Item>,
    state: Mutex<FeedState>,
}

#[derive(Default)]
struct FeedState {
    /// Which relay of the station feeds it now (a newer one takes over from a stale one).
    relay: u64,
    connected: bool,
    welcome: Option<Utf8Bytes>,
    /// The last snapshot and what followed it (not the state frames).
    log: VecDeque<Utf8Bytes>,
    attempt: Option<LiveAttemptInfo>,
}

/// The stations' feeds, by station id.
#[derive(Default)]
pub struct Feeds {
    by_station: Mutex<HashMap<i64, Arc<Feed>>>,
    next_relay: std::sync::atomic::AtomicU64,
}

impl Feeds {
    fn feed(&self, station: &Station) -> Arc<Feed> {
        let mut map = self
            .by_station
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        Arc::clone(map.entry(station.id).or_insert_with(|| {
            Arc::new(Feed {
                station: station.clone(),
                items: broadcast::channel(FANOUT).0,
                state: Mutex::default(),
            })
        }))
    }

    fn get(&self, id: i64) -> Option<Arc<Feed>> {
        self.by_station
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .get(&id)
            .cloned()
    }

    fn all(&self) -> Vec<Arc<Feed>> {
        self.by_station
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .values()
            .cloned()
            .collect()
    }
}

impl Feed {
    fn state(&self) -> std::sync::MutexGuard<'_, FeedState> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The routes of live watching.
pub fn routes() -> Router<Hub> {
    Router::new()
        .route(LIVE_PATH, get(relay))
        .route("/api/hub/v1/live/stations", get(stations))
        .route("/api/hub/v1/live/stations/{id}", get(watch))
}

/// Whether `attempt` at `feed`'s site is within the instructor's grants.
fn within(i: &Instructor, site: &str, attempt: &LiveAttemptInfo) -> bool {
    i.grants.iter().any(|g| {
        g.site.as_deref().is_none_or(|s| s == site)
            && g.cohort.as_deref().is_none_or(|c| c == attempt.cohort)
    })
}

// ---- The stations' side. -------------------------------------------------------------------

/// A station's relay: its token, then the WebSocket.
async fn relay(
    State(hub): State<Hub>,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Result<Response, crate::Failure> {
    let station = crate::identity::station(&hub, &headers).await?;
    Ok(upgrade
        .max_message_size(1 << 20)
        .on_upgrade(move |socket| take_relay(hub, station, socket)))
}

#[derive(serde::Deserialize)]
struct Tag<'a> {
    #[serde(rename = "type", borrow)]
    kind: std::borrow::Cow<'a, str>,
}

async fn take_relay(hub: Hub, station: Station, mut socket: WebSocket) {
    let feed = hub.live.feed(&station);
    let me = hub
        .live
        .next_relay
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        + 1;
    {
        let mut s = feed.state();
        s.relay = me;
        s.connected = true;
    }
    tracing::info!(site = %station.site, station = %station.name, "a station's live relay is up");
    while let Some(Ok(message)) = socket.next().await {
        let Message::Text(text) = message else {
            if matches!(message, Message::Close(_)) {
                break;
            }
            continue;
        };
        let Ok(tag) = serde_json::from_str::<Tag<'_>>(&text) else {
            continue;
        };
        let mut s = feed.state();
        if s.relay != me {
            break; // a newer relay of the station took over
        }
        let item = match tag.kind.as_ref() {
            "hub_attempt" => match serde_json::from_str::<LiveAttempt>(&text) {
                Ok(a) => {
                    s.attempt.clone_from(&a.attempt);
                    Item::Attempt(a.attempt)
                }
                Err(_) => continue,
            },
            "welcome" => {
                s.welcome = Some(text);
                continue;
            }
            "state" => Item::Frame(text),
            kind => {
                if kind == "snapshot" {
                    s.log.clear();
                }
                if s.log.len() >= LOG_MAX {
                    s.log.pop_front();
                }
                s.log.push_back(text.clone());
                Item::Frame(text)
            }
        };
        drop(s);
        // No watcher is no error.
        let _none = feed.items.send(item).is_err();
    }
    let mut s = feed.state();
    if s.relay == me {
        s.connected = false;
        s.attempt = None;
        s.welcome = None;
        s.log.clear();
        drop(s);
        let _none = feed.items.send(Item::Gone).is_err();
        tracing::info!(site = %station.site, station = %station.name, "a station's live relay stopped");
    }
}

// ---- The watchers' side. -------------------------------------------------------------------

/// The stations with a running attempt within the instructor's grants.
async fn stations(Signed(i): Signed, State(hub): State<Hub>) -> Json<Vec<LiveStation>> {
    let mut out: Vec<LiveStation> = hub
        .live
        .all()
        .into_iter()
        .filter_map(|f| {
            let s = f.state();
            let attempt = s
                .attempt
                .clone()
                .filter(|a| s.connected && within(&i, &f.station.site, a))?;
            Some(LiveStation {
                id: f.station.id,
                site: f.station.site.clone(),
                station: f.station.name.clone(),
                attempt,
            })
        })
        .collect();
    out.sort_by(|a, b| (&a.site, &a.station).cmp(&(&b.site, &b.station)));
    Json(out)
}

/// An instructor watches a station's running attempt: 404 unless one runs there within their
/// grants (as for a station that does not exist).
async fn watch(
    Signed(i): Signed,
    State(hub): State<Hub>,
    Path(id): Path<String>,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let not_here = || {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no attempt to watch at station {id} within your grants"),
        )
    };
    let feed = id
        .parse::<i64>()
        .ok()
        .and_then(|n| hub.live.get(n))
        .ok_or_else(not_here)?;
    let attempt = {
        let s = feed.state();
        s.attempt
            .clone()
            .filter(|a| s.connected && within(&i, &feed.station.site, a))
            .ok_or_else(not_here)?
    };
    audit_watch(&hub, &i, &attempt).await?;
    Ok(upgrade
        .max_message_size(64 * 1024)
        .on_upgrade(move |socket| watching(hub, i, feed, socket))
        .into_response())
}

async fn audit_watch(hub: &Hub, i: &Instructor, attempt: &LiveAttemptInfo) -> Result<(), ApiError> {
    let client = hub.db.get().await.map_err(crate::Failure::from)?;
    client
        .execute(
            "INSERT INTO audit_events (actor, action, target) VALUES ($1, 'attempt.watch', $2)",
            &[&i.actor(), &format!("attempt:{}", attempt.uuid)],
        )
        .await
        .map_err(crate::Failure::from)?;
    Ok(())
}

async fn put(socket: &mut WebSocket, m: Message) -> bool {
    matches!(
        tokio::time::timeout(SEND_DEADLINE, socket.send(m)).await,
        Ok(Ok(()))
    )
}

fn close(code: u16, reason: &str) -> Message {
    Message::Close(Some(CloseFrame {
        code,
        reason: reason.into(),
    }))
}

/// The welcome, the last snapshot and what followed it.
fn joining(feed: &Feed) -> Vec<Utf8Bytes> {
    let s = feed.state();
    s.welcome.iter().chain(s.log.iter()).cloned().collect()
}

async fn watching(hub: Hub, i: Instructor, feed: Arc<Feed>, mut socket: WebSocket) {
    // Subscribed before the joining messages are copied: nothing falls between them.
    let mut items = feed.items.subscribe();
    let mut ok = true;
    for m in joining(&feed) {
        ok = ok && put(&mut socket, Message::Text(m)).await;
    }
    let mut refused = 0u32;
    while ok {
        tokio::select! {
            item = items.recv() => match item {
                Ok(Item::Frame(text)) => ok = put(&mut socket, Message::Text(text)).await,
                Ok(Item::Attempt(Some(a))) => {
                    if !within(&i, &feed.station.site, &a) {
                        let _gone = put(&mut socket, close(4403, "the station's next attempt is not within your grants")).await;
                        break;
                    }
                    ok = audit_watch(&hub, &i, &a).await.is_ok();
                }
                Ok(Item::Attempt(None)) => {}
                Ok(Item::Gone) | Err(RecvError::Closed) => {
                    let _gone = put(&mut socket, close(1001, "the station's relay stopped")).await;
                    break;
                }
                Err(RecvError::Lagged(_)) => {
                    // Lossy: the frames missed are gone; the session so far comes again.
                    for m in joining(&feed) {
                        ok = ok && put(&mut socket, Message::Text(m)).await;
                    }
                }
            },
            incoming = socket.next() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    // The web app says hello as to a station; anything else is refused.
                    if serde_json::from_str::<Tag<'_>>(&text).is_ok_and(|t| t.kind == "hello") {
                        continue;
                    }
                    refused += 1;
                    if refused > WATCHER_MESSAGES {
                        let _gone = put(&mut socket, close(1008, "only watching here: too many messages")).await;
                        break;
                    }
                    let error = serde_json::json!({
                        "type": "error", "code": "not_controller",
                        "message": "the hub only watches: nothing here reaches the station",
                    });
                    ok = put(&mut socket, Message::Text(error.to_string().into())).await;
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
        }
    }
}
