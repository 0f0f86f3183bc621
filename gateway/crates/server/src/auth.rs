//! Who is asking: instructors' passwords (argon2id, PHC strings), sign-in tokens (32 random
//! bytes, base64url, kept in the store only as their SHA-256, valid 12 hours), the limiter of
//! failed sign-ins, the cookies, the sign-in routes and the [`Auth`] extractor every review route
//! takes. What a principal may see is not decided here: the store applies its [`Scope`].
//!
//! [`Scope`]: crate::store::Scope

use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use tokio::time::Instant;

use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};
use axum::Json;
use axum::extract::{ConnectInfo, FromRequestParts, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use base64::Engine as _;
use rand::TryRngCore as _;
use serde::Deserialize;
use sha2::Digest as _;

use crate::App;
use crate::http::{ApiError, Body};
use crate::store::{Principal, PrincipalId, StoreError, Trainee, now_s};
use tuohy_protocol::api::{Me, SignIn, SignedIn, StationTrainee};

/// The instructor's cookie.
pub const SESSION_COOKIE: &str = "tuohy_session";
/// The station trainee's cookie (loopback only).
pub const STATION_COOKIE: &str = "tuohy_station";
/// How long a token lasts, s.
pub const TOKEN_LIFETIME_S: f64 = 12.0 * 3600.0;
/// The shortest password `tuohy instructor add` accepts, characters.
pub const MIN_PASSWORD_CHARS: usize = 10;
/// Failed sign-ins allowed per client address and per name within [`FAILURE_WINDOW`].
pub const MAX_FAILURES: usize = 5;
/// The window of [`MAX_FAILURES`].
pub const FAILURE_WINDOW: Duration = Duration::from_secs(15 * 60);
/// The largest sign-in body, bytes: a name and a password with room to spare. Larger is 413.
pub const MAX_SIGN_IN_BYTES: usize = 4096;

/// A password that cannot be hashed.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    /// Too short.
    #[error("the password must have at least {MIN_PASSWORD_CHARS} characters")]
    TooShort,
    /// The operating system's random source failed.
    #[error("no random bytes from the operating system: {0}")]
    Random(String),
    /// argon2 refused.
    #[error("cannot hash the password: {0}")]
    Hash(String),
}

fn random_bytes<const N: usize>() -> Result<[u8; N], AuthError> {
    let mut b = [0u8; N];
    rand::rngs::OsRng
        .try_fill_bytes(&mut b)
        .map_err(|e| AuthError::Random(e.to_string()))?;
    Ok(b)
}

/// The argon2id PHC string of `password` (argon2's default, memory-hard parameters; a random
/// salt). Slow on purpose (tens of milliseconds): call it off the async threads.
pub fn hash_password(password: &str) -> Result<String, AuthError> {
    if password.chars().count() < MIN_PASSWORD_CHARS {
        return Err(AuthError::TooShort);
    }
    let salt = SaltString::encode_b64(&random_bytes::<16>()?)
        .map_err(|e| AuthError::Hash(e.to_string()))?;
    argon2::Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .map(|h| h.to_string())
        .map_err(|e| AuthError::Hash(e.to_string()))
}

/// Whether `password` matches the PHC string (false for a malformed one).
pub fn verify_password(phc: &str, password: &str) -> bool {
    PasswordHash::new(phc).is_ok_and(|h| {
        argon2::Argon2::default()
            .verify_password(password.as_bytes(), &h)
            .is_ok()
    })
}

/// A hash to verify against when the name is unknown, so that an unknown name takes as long
/// to refuse as a wrong password.
fn decoy_hash() -> &'static str {
    static DECOY: OnceLock<String> = OnceLock::new();
    DECOY.get_or_init(|| hash_password("not anyone's password").unwrap_or_default())
}

/// The SHA-256 of a token: what the store keeps.
pub fn token_sha256(token: &str) -> [u8; 32] {
    sha2::Sha256::digest(token.as_bytes()).into()
}

/// A new token: 32 random bytes, base64url without padding.
pub fn new_token() -> Result<String, AuthError> {
    Ok(base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(random_bytes::<32>()?))
}

/// A limiter key: the first 16 bytes of the SHA-256 of `ip:ADDRESS` or `name:NAME`, so a key
/// takes 16 bytes whatever the name's length (a 4 kB name costs what `ada` costs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LimitKey([u8; 16]);

impl LimitKey {
    fn of(kind: &str, value: &[u8]) -> Self {
        let mut h = sha2::Sha256::new();
        h.update(kind.as_bytes());
        h.update(b":");
        h.update(value);
        let digest: [u8; 32] = h.finalize().into();
        let mut key = [0u8; 16];
        key.copy_from_slice(&digest[..16]);
        Self(key)
    }

    /// A client's address. An IPv6 address counts by its /64 (one host usually holds a whole
    /// /64, and could otherwise take a fresh address for every guess); an IPv4-mapped IPv6
    /// address counts as its IPv4 address.
    pub fn address(ip: std::net::IpAddr) -> Self {
        match ip.to_canonical() {
            std::net::IpAddr::V4(v4) => Self::of("ip", &v4.octets()),
            std::net::IpAddr::V6(v6) => Self::of("ip6/64", &v6.octets()[..8]),
        }
    }

    /// An instructor's name, as typed.
    pub fn name(name: &str) -> Self {
        Self::of("name", name.as_bytes())
    }
}

/// Sign-ins per key (a client's address, a name) within [`FAILURE_WINDOW`]: each attempt is
/// reserved, atomically with the check, before its password is verified, and stays counted as a
/// failure unless it succeeds. So however many guesses arrive at once, at most [`MAX_FAILURES`]
/// are checked per key in the window. Takes the time as an argument, so a test can move it.
#[derive(Debug, Default)]
pub struct Limiter {
    /// Each key's attempts (failed, or being checked), oldest first, with the attempt's id.
    attempts: Mutex<Attempts>,
}

#[derive(Debug, Default)]
struct Attempts {
    by_key: HashMap<LimitKey, VecDeque<(Instant, u64)>>,
    next_id: u64,
    /// When keys whose attempts have all aged out were last dropped.
    pruned: Option<Instant>,
}

impl Attempts {
    /// Drops the keys whose attempts have all aged out (at most once a second: it walks them all).
    fn prune(&mut self, now: Instant) {
        if self
            .pruned
            .is_some_and(|t| now.saturating_duration_since(t) < Duration::from_secs(1))
        {
            return;
        }
        self.pruned = Some(now);
        self.by_key.retain(|_, q| {
            q.back()
                .is_some_and(|(t, _)| now.saturating_duration_since(*t) < FAILURE_WINDOW)
        });
    }
}

/// A sign-in attempt the [`Limiter`] has let through: it counts as a failure against its keys
/// unless [`Attempt::succeeded`] is called (so a request cancelled while its password is being
/// checked still counts).
#[derive(Debug)]
pub struct Attempt<'a> {
    limiter: &'a Limiter,
    keys: Vec<LimitKey>,
    id: u64,
}

impl Attempt<'_> {
    /// The password was right: the attempt no longer counts (a success does not reset the
    /// failures before it).
    pub fn succeeded(self) {
        if let Ok(mut a) = self.limiter.attempts.lock() {
            for k in &self.keys {
                if let Some(q) = a.by_key.get_mut(k) {
                    q.retain(|(_, id)| *id != self.id);
                }
            }
        }
    }
}

impl Limiter {
    /// Lets an attempt through and counts it against every key, or says how long until one of
    /// `keys` may try again (it has [`MAX_FAILURES`] failed or pending attempts in the window).
    /// The check and the count are one step under one lock: concurrent attempts cannot all
    /// pass the check before any is counted.
    pub fn reserve(&self, keys: &[LimitKey], now: Instant) -> Result<Attempt<'_>, Duration> {
        // A poisoned lock (a panic while it was held) refuses everyone rather than no one.
        let Ok(mut a) = self.attempts.lock() else {
            return Err(FAILURE_WINDOW);
        };
        a.prune(now);
        let mut wait: Option<Duration> = None;
        for k in keys {
            let Some(q) = a.by_key.get_mut(k) else {
                continue;
            };
            while q
                .front()
                .is_some_and(|(t, _)| now.saturating_duration_since(*t) >= FAILURE_WINDOW)
            {
                q.pop_front();
            }
            if q.len() >= MAX_FAILURES {
                let until = q[q.len() - MAX_FAILURES].0 + FAILURE_WINDOW;
                let w = until.saturating_duration_since(now);
                wait = Some(wait.map_or(w, |x| x.max(w)));
            }
        }
        if let Some(w) = wait {
            return Err(w);
        }
        a.next_id += 1;
        let id = a.next_id;
        for k in keys {
            a.by_key.entry(*k).or_default().push_back((now, id));
        }
        Ok(Attempt {
            limiter: self,
            keys: keys.to_vec(),
            id,
        })
    }

    /// The keys held now.
    pub fn keys(&self) -> usize {
        self.attempts.lock().map_or(0, |a| a.by_key.len())
    }

    /// The memory the limiter's keys and attempts take, bytes: the map's slots (key and queue)
    /// and each queue's buffer. What `scripts/bench-abuse` reports as `limiter_key_mb`.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        self.attempts.lock().map_or(0, |a| {
            let slot = size_of::<LimitKey>() + size_of::<VecDeque<(Instant, u64)>>() + 8;
            a.by_key.capacity() * slot
                + a.by_key
                    .values()
                    .map(|q| q.capacity() * size_of::<(Instant, u64)>())
                    .sum::<usize>()
        })
    }
}

/// How many passwords argon2 verifies at once: the threads of the [`Verifier`]'s pool.
pub const VERIFY_THREADS: usize = 2;

/// How many passwords may wait for a verifying thread; more wait to be queued (each holding
/// only its small request).
const VERIFY_QUEUE: usize = 64;

/// A password to verify against a PHC string (none: the decoy), and where its answer goes.
type VerifyJob = (Option<String>, String, tokio::sync::oneshot::Sender<bool>);

/// The bounded pool passwords are verified on: [`VERIFY_THREADS`] threads of its own, fed by a
/// bounded queue, so a burst of sign-ins waits its turn. Each verification takes argon2's 19 MiB;
/// on threads of its own that memory is reused by the next verification, where tokio's blocking
/// pool would spread it over a new thread (and a new allocator arena) for many of them: 350 MB
/// kept after 500 failures on this machine. Counts every password checked.
#[derive(Debug)]
pub struct Verifier {
    jobs: tokio::sync::mpsc::Sender<VerifyJob>,
    checked: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl Default for Verifier {
    fn default() -> Self {
        let (jobs, queue) = tokio::sync::mpsc::channel::<VerifyJob>(VERIFY_QUEUE);
        let queue = std::sync::Arc::new(Mutex::new(queue));
        let checked = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        for n in 0..VERIFY_THREADS {
            let queue = std::sync::Arc::clone(&queue);
            let checked = std::sync::Arc::clone(&checked);
            let spawned = std::thread::Builder::new()
                .name(format!("tuohy-argon2-{n}"))
                .spawn(move || {
                    // Ends when the verifier (every sender) is gone.
                    while let Some((phc, password, answer)) = next_job(&queue) {
                        if answer.is_closed() {
                            continue; // the sign-in was abandoned while it waited
                        }
                        checked.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        // The decoy is hashed here too, the first time: never on an async thread.
                        let phc: &str = match &phc {
                            Some(h) => h,
                            None => decoy_hash(),
                        };
                        let _gone = answer.send(verify_password(phc, &password)).is_err();
                    }
                });
            if let Err(e) = spawned {
                tracing::error!(error = %e, "cannot start a password-checking thread");
            }
        }
        Self { jobs, checked }
    }
}

fn next_job(queue: &Mutex<tokio::sync::mpsc::Receiver<VerifyJob>>) -> Option<VerifyJob> {
    queue.lock().ok()?.blocking_recv()
}

impl Verifier {
    /// Whether `password` matches the PHC string (none: an unknown name, checked against a decoy
    /// so that it takes as long), verified when a thread of the pool is free.
    pub async fn verify(&self, phc: Option<String>, password: String) -> Result<bool, ApiError> {
        let (answer, answered) = tokio::sync::oneshot::channel();
        self.jobs
            .send((phc, password, answer))
            .await
            .map_err(|_| ApiError::internal("the password checker has stopped"))?;
        answered
            .await
            .map_err(|_| ApiError::internal("the password checker has stopped"))
    }

    /// Passwords verified since the server started (unknown names' decoys included).
    pub fn checked(&self) -> u64 {
        self.checked.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// How long a principal is taken from the cache before it is read from the store again (ours:
/// a change made to the store by another process, such as `tuohy cohort place`, reaches
/// signed-in principals within this; one a minute per signed-in client costs nothing).
pub const TOKEN_CACHE_S: u64 = 60;

/// Tokens already checked against the store, so a request costs no query (sign-out removes its
/// token here and in the store). A principal carries their cohorts, so a roster change clears it
/// ([`Self::clear`]), and one read from the store while a change happened is not kept.
#[derive(Debug, Default)]
pub struct TokenCache {
    /// SHA-256 of a token to its principal, its expiry and when it was cached.
    tokens: Mutex<HashMap<[u8; 32], (Principal, f64, std::time::Instant)>>,
    /// Bumped by every clear: a principal read before one is stale.
    generation: std::sync::atomic::AtomicU64,
}

impl TokenCache {
    fn get(&self, sha: &[u8; 32], now_s: f64) -> Option<Principal> {
        let map = self.tokens.lock().ok()?;
        map.get(sha)
            .filter(|(_, exp, at)| {
                *exp > now_s && at.elapsed() < std::time::Duration::from_secs(TOKEN_CACHE_S)
            })
            .map(|(p, _, _)| p.clone())
    }

    /// The generation now: a principal read from the store after this is kept only if no clear
    /// came in between ([`Self::put_if`]).
    fn generation(&self) -> u64 {
        self.generation.load(std::sync::atomic::Ordering::Acquire)
    }

    fn put(&self, sha: [u8; 32], principal: Principal, expires_at_s: f64) {
        self.put_if(self.generation(), sha, principal, expires_at_s);
    }

    fn put_if(&self, generation: u64, sha: [u8; 32], principal: Principal, expires_at_s: f64) {
        if let Ok(mut map) = self.tokens.lock() {
            // Under the lock, which clear takes too: a clear after the read is seen here.
            if self.generation() != generation {
                return;
            }
            let now = now_s();
            map.retain(|_, (_, exp, _)| *exp > now);
            map.insert(sha, (principal, expires_at_s, std::time::Instant::now()));
        }
    }

    /// Forgets every token: the next request of each reads its principal from the store again
    /// (after a roster change, whose cohorts a principal carries).
    pub(crate) fn clear(&self) {
        if let Ok(mut map) = self.tokens.lock() {
            self.generation
                .fetch_add(1, std::sync::atomic::Ordering::AcqRel);
            map.clear();
        }
    }

    fn remove(&self, sha: &[u8; 32]) {
        if let Ok(mut map) = self.tokens.lock() {
            map.remove(sha);
        }
    }
}

/// Marks a request as having come to the remote listener (an extension its router adds): the
/// station's cookie means nothing there, and its cookies are `Secure` when it speaks TLS.
#[derive(Debug, Clone, Copy)]
pub struct Remote {
    /// Whether the listener speaks TLS.
    pub tls: bool,
}

/// The value of cookie `name` among a request's cookies.
pub fn cookie<'a>(headers: &'a HeaderMap, name: &str) -> Option<&'a str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// A request's `Authorization: Bearer` token.
pub fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
        .map(str::trim)
}

/// The tokens a request carries, best first: a Bearer token, the instructor's cookie, and on the
/// loopback listener the station's cookie.
fn tokens(parts_headers: &HeaderMap, remote: bool) -> Vec<&str> {
    let mut out: Vec<&str> = Vec::new();
    out.extend(bearer(parts_headers));
    out.extend(cookie(parts_headers, SESSION_COOKIE));
    if !remote {
        out.extend(cookie(parts_headers, STATION_COOKIE));
    }
    out
}

async fn lookup(app: &App, token: &str) -> Result<Option<Principal>, ApiError> {
    let sha = token_sha256(token);
    let now = now_s();
    if let Some(p) = app.tokens().get(&sha, now) {
        return Ok(Some(p));
    }
    let generation = app.tokens().generation();
    let found = app
        .on_store(move |store| store.token_principal(&sha, now).map_err(ApiError::internal))
        .await?;
    Ok(found.map(|(p, exp)| {
        app.tokens().put_if(generation, sha, p.clone(), exp);
        p
    }))
}

/// The principal of a request: every review route takes it, and answers 401 without one.
#[derive(Debug, Clone)]
pub struct Auth(pub Principal);

impl FromRequestParts<App> for Auth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, app: &App) -> Result<Self, Self::Rejection> {
        let remote = parts.extensions.get::<Remote>().is_some();
        for t in tokens(&parts.headers, remote) {
            match lookup(app, t).await? {
                // The station trainee is signed in by the station's own page and is the
                // station's alone: their token, however it arrives, means nothing remotely.
                Some(Principal::Trainee(_)) if remote => {}
                Some(p) => return Ok(Self(p)),
                None => {}
            }
        }
        Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "sign in first: this route needs an instructor's or the station trainee's sign-in",
        ))
    }
}

/// A `Set-Cookie` of an HttpOnly, SameSite=Strict cookie for the whole site (`Secure` when
/// `secure`); a `max_age_s` of 0 clears it.
pub fn set_cookie(name: &str, value: &str, max_age_s: u64, secure: bool) -> HeaderValue {
    let secure = if secure { "; Secure" } else { "" };
    HeaderValue::from_str(&format!(
        "{name}={value}; HttpOnly; SameSite=Strict; Path=/; Max-Age={max_age_s}{secure}"
    ))
    .unwrap_or_else(|_| HeaderValue::from_static(""))
}

/// A JSON body as `T`, or 400 with what was wrong.
pub(crate) fn json_body<T: for<'de> Deserialize<'de>>(body: &[u8]) -> Result<T, ApiError> {
    serde_json::from_slice(body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!("the body is not the JSON this route takes: {e}"),
        )
    })
}

/// Checks an instructor's password, within the limiter: the attempt is reserved against the
/// client's address and the name (429 with `Retry-After` where either has too many failures),
/// `find` gives the name's owner and PHC string, and the password is verified on the bounded
/// pool (an unknown name against the decoy, so it takes as long). The owner when it matches;
/// 401 `bad_credentials` otherwise, the attempt counted. The station's and the hub's sign-ins.
pub async fn check_password<T>(
    limiter: &Limiter,
    verifier: &Verifier,
    peer: std::net::IpAddr,
    name: &str,
    password: String,
    find: impl Future<Output = Result<Option<(T, String)>, ApiError>>,
) -> Result<T, ApiError> {
    let keys = [LimitKey::address(peer), LimitKey::name(name)];
    let attempt = limiter.reserve(&keys, Instant::now()).map_err(|wait| {
        let secs = wait.as_secs().max(1);
        ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!("too many failed sign-ins; try again in {secs} s"),
        )
        .retry_after(secs)
    })?;
    let found = find.await?;
    let phc = found.as_ref().map(|(_, h)| h.clone());
    let ok = verifier.verify(phc, password).await?;
    match found {
        Some((owner, _)) if ok => {
            attempt.succeeded();
            Ok(owner)
        }
        // The attempt stays counted: dropping it is the failure.
        _ => Err(
            ApiError::new(StatusCode::UNAUTHORIZED, "wrong name or password")
                .code("bad_credentials"),
        ),
    }
}

/// An instructor signs in.
#[utoipa::path(
    post,
    path = "/api/auth/sign-in",
    request_body = SignIn,
    responses(
        (status = 200, description = "Signed in; the cookie tuohy_session is set", body = SignedIn),
        (status = 401, description = "Unknown name or wrong password (code bad_credentials)", body = crate::http::ErrorBody),
        (status = 429, description = "Too many failures from this address or for this name (Retry-After)", body = crate::http::ErrorBody),
    )
)]
pub async fn sign_in(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    remote: Option<axum::Extension<Remote>>,
    Body(body): Body<MAX_SIGN_IN_BYTES>,
) -> Result<Response, ApiError> {
    let SignIn { name, password } = json_body(&body)?;
    let asked = name.clone();
    let find = app.on_store(move |store| {
        store
            .instructor_credentials(&asked)
            .map_err(ApiError::internal)
    });
    let instructor = check_password(
        app.limiter(),
        app.verifier(),
        peer.ip(),
        &name,
        password,
        find,
    )
    .await?;
    let token = new_token().map_err(ApiError::internal)?;
    let sha = token_sha256(&token);
    let expires_at_s = now_s() + TOKEN_LIFETIME_S;
    let id = PrincipalId::Instructor(instructor.id);
    app.on_store(move |store| {
        store
            .put_token(&sha, id, expires_at_s)
            .map_err(ApiError::internal)
    })
    .await?;
    app.tokens()
        .put(sha, Principal::Instructor(instructor.clone()), expires_at_s);
    tracing::info!(instructor = %instructor.name, "instructor signed in");
    let secure = remote.is_some_and(|r| r.tls);
    let cookie = set_cookie(SESSION_COOKIE, &token, TOKEN_LIFETIME_S as u64, secure);
    Ok((
        [(header::SET_COOKIE, cookie)],
        Json(SignedIn {
            token,
            instructor,
            expires_at_s,
        }),
    )
        .into_response())
}

async fn revoke(app: &App, token: &str) -> Result<(), ApiError> {
    let sha = token_sha256(token);
    app.tokens().remove(&sha);
    app.on_store(move |store| store.revoke_token(&sha).map_err(ApiError::internal))
        .await
}

/// An instructor signs out: the token is revoked and the cookie cleared.
#[utoipa::path(post, path = "/api/auth/sign-out", responses((status = 204, description = "Signed out")))]
pub async fn sign_out(
    State(app): State<App>,
    remote: Option<axum::Extension<Remote>>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    for t in bearer(&headers)
        .into_iter()
        .chain(cookie(&headers, SESSION_COOKIE))
    {
        revoke(&app, t).await?;
    }
    let secure = remote.is_some_and(|r| r.tls);
    Ok((
        StatusCode::NO_CONTENT,
        [(
            header::SET_COOKIE,
            set_cookie(SESSION_COOKIE, "", 0, secure),
        )],
    )
        .into_response())
}

/// The principal of this request.
#[utoipa::path(
    get,
    path = "/api/auth/me",
    responses(
        (status = 200, description = "Who is signed in", body = Me),
        (status = 401, description = "Nobody", body = crate::http::ErrorBody),
    )
)]
pub async fn me(Auth(p): Auth) -> Json<Me> {
    Json(match p {
        Principal::Instructor(instructor) => Me::Instructor {
            instructor,
            hub: false,
        },
        Principal::Trainee(trainee) => Me::Trainee { trainee },
    })
}

fn printable(what: &str, s: &str, min: usize) -> Result<(), ApiError> {
    let n = s.chars().count();
    if n < min || n > 64 || s.chars().any(char::is_control) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("{what} must be {min} to 64 printable characters"),
        ));
    }
    Ok(())
}

/// The station's own page, from the station itself: the Origin (when a browser sends one) must
/// be the station's, as on the live socket, and the client must be on this machine.
fn station_only(app: &App, peer: SocketAddr, headers: &HeaderMap) -> Result<(), ApiError> {
    if !crate::is_loopback(peer.ip()) {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "only the station itself signs its trainee in",
        ));
    }
    match headers
        .get(header::ORIGIN)
        .map(|o| o.to_str().unwrap_or(""))
    {
        Some(origin) if !app.origin_allowed(origin) => Err(ApiError::new(
            StatusCode::FORBIDDEN,
            format!("origin `{origin}` is not the station's"),
        )),
        _ => Ok(()),
    }
}

/// The trainee at the station signs in (creating them if new).
#[utoipa::path(
    put,
    path = "/api/station/trainee",
    request_body = StationTrainee,
    responses(
        (status = 200, description = "Signed in; the cookie tuohy_station is set", body = Trainee),
        (status = 403, description = "Not the station's own page, or a cohort other than the trainee's (only an instructor places a trainee)", body = crate::http::ErrorBody),
        (status = 422, description = "A bad name, cohort or alias", body = crate::http::ErrorBody),
    )
)]
pub async fn station_sign_in(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    headers: HeaderMap,
    Body(body): Body<MAX_SIGN_IN_BYTES>,
) -> Result<Response, ApiError> {
    station_only(&app, peer, &headers)?;
    let StationTrainee {
        name,
        cohort,
        alias,
    } = json_body(&body)?;
    let name = name.trim().to_owned();
    printable("name", &name, 1)?;
    let cohort = cohort.map(|c| c.trim().to_owned());
    if let Some(c) = &cohort {
        printable("cohort", c, 1)?;
    }
    if let Some(a) = &alias {
        printable("alias", a.trim(), 0)?;
    }
    let token = new_token().map_err(ApiError::internal)?;
    let sha = token_sha256(&token);
    let expires_at_s = now_s() + TOKEN_LIFETIME_S;
    let trainee = app
        .on_store(move |store| {
            let trainee = store
                .sign_in_trainee(&name, cohort.as_deref(), alias.as_deref())
                .map_err(|e| match e {
                    // The roster is the instructors': the station cannot move a trainee, nor
                    // start a cohort.
                    StoreError::Refused(m) => ApiError::new(StatusCode::FORBIDDEN, m),
                    StoreError::NotFound(m) => ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, m),
                    other => ApiError::internal(other),
                })?;
            store
                .put_token(&sha, PrincipalId::Trainee(trainee.id), expires_at_s)
                .map_err(ApiError::internal)?;
            Ok(trainee)
        })
        .await?;
    // The trainee signed in before is signed out only now: a refused sign-in (a cohort the
    // roster lacks, another trainee's cohort) leaves them as they were.
    if let Some(old) = cookie(&headers, STATION_COOKIE) {
        revoke(&app, old).await?;
    }
    app.tokens()
        .put(sha, Principal::Trainee(trainee.clone()), expires_at_s);
    let cookie = set_cookie(STATION_COOKIE, &token, TOKEN_LIFETIME_S as u64, false);
    Ok(([(header::SET_COOKIE, cookie)], Json(trainee)).into_response())
}

/// The trainees the station's set-up offers to pick from (the station itself only).
#[utoipa::path(
    get,
    path = "/api/station/trainees",
    responses(
        (status = 200, description = "Every trainee, by name", body = Vec<Trainee>),
        (status = 403, description = "Not the station's own page", body = crate::http::ErrorBody),
    )
)]
pub async fn station_trainees(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    headers: HeaderMap,
) -> Result<Json<Vec<Trainee>>, ApiError> {
    station_only(&app, peer, &headers)?;
    app.on_store(|store| store.all_trainees().map(Json).map_err(ApiError::internal))
        .await
}

/// The station's trainee signs out.
#[utoipa::path(delete, path = "/api/station/trainee", responses((status = 204, description = "Signed out")))]
pub async fn station_sign_out(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    station_only(&app, peer, &headers)?;
    if let Some(old) = cookie(&headers, STATION_COOKIE) {
        revoke(&app, old).await?;
    }
    Ok((
        StatusCode::NO_CONTENT,
        [(header::SET_COOKIE, set_cookie(STATION_COOKIE, "", 0, false))],
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_password_hashes_to_argon2id_and_verifies() {
        assert!(matches!(hash_password("short"), Err(AuthError::TooShort)));
        let h = hash_password("correct horse battery").unwrap();
        assert!(h.starts_with("$argon2id$"), "{h}");
        assert!(verify_password(&h, "correct horse battery"));
        assert!(!verify_password(&h, "correct horse battery!"));
        assert!(!verify_password("not a hash", "x"));
        assert_ne!(h, hash_password("correct horse battery").unwrap(), "salted");
    }

    #[test]
    fn tokens_are_32_random_bytes_and_kept_as_their_hash() {
        let a = new_token().unwrap();
        assert_eq!(a.len(), 43);
        assert_ne!(a, new_token().unwrap());
        assert_eq!(token_sha256(&a), token_sha256(&a));
    }

    #[test]
    fn the_limiter_allows_five_failures_in_fifteen_minutes() {
        let l = Limiter::default();
        let ip = LimitKey::address("127.0.0.1".parse().unwrap());
        let ada = LimitKey::name("ada");
        let keys = [ip, ada];
        let t0 = Instant::now();
        for i in 0..5 {
            // Dropped without success: a failure.
            drop(l.reserve(&keys, t0 + Duration::from_secs(i * 60)).unwrap());
        }
        let now = t0 + Duration::from_secs(5 * 60);
        // The first failure ages out 15 minutes after it: 10 minutes from now.
        assert_eq!(l.reserve(&keys, now).unwrap_err(), Duration::from_secs(600));
        // Another name from the same address is limited too; the same name from elsewhere too.
        assert!(l.reserve(&[ip, LimitKey::name("bo")], now).is_err());
        let elsewhere = LimitKey::address("10.0.0.9".parse().unwrap());
        assert!(l.reserve(&[elsewhere, ada], now).is_err());
        l.reserve(&[elsewhere, LimitKey::name("bo")], now)
            .unwrap()
            .succeeded();
        assert!(l.reserve(&keys, t0 + FAILURE_WINDOW).is_ok());
    }

    #[test]
    fn the_limiter_reserves_before_the_check_and_a_success_gives_its_place_back() {
        let l = Limiter::default();
        let keys = [
            LimitKey::address("10.1.2.3".parse().unwrap()),
            LimitKey::name("ida"),
        ];
        let t0 = Instant::now();
        // Five attempts in flight at once (none has finished): the sixth is refused already.
        let pending: Vec<_> = (0..5).map(|_| l.reserve(&keys, t0).unwrap()).collect();
        assert!(
            l.reserve(&keys, t0).is_err(),
            "a sixth while five are checked"
        );
        let mut pending = pending.into_iter();
        pending.next().unwrap().succeeded();
        let sixth = l.reserve(&keys, t0).unwrap();
        drop(pending);
        drop(sixth);
        assert!(l.reserve(&keys, t0).is_err(), "five failures now");
    }

    #[test]
    fn limiter_keys_are_bounded_whatever_the_name() {
        let l = Limiter::default();
        let t0 = Instant::now();
        let long = "n".repeat(2 << 20);
        for i in 0..100u8 {
            let ip = LimitKey::address(std::net::IpAddr::from([10, 0, 0, i]));
            drop(l.reserve(&[ip, LimitKey::name(&format!("{long}{i}"))], t0));
        }
        assert_eq!(l.keys(), 200);
        // 200 keys of 16 bytes, each with one attempt: tens of kilobytes, not 200 MB.
        assert!(l.memory_bytes() < 64 * 1024, "{}", l.memory_bytes());
        // IPv6 counts by /64; an IPv4-mapped address as its IPv4 address.
        let a: std::net::IpAddr = "2001:db8:1:2::1".parse().unwrap();
        let b: std::net::IpAddr = "2001:db8:1:2:ffff::9".parse().unwrap();
        assert_eq!(LimitKey::address(a), LimitKey::address(b));
        let mapped: std::net::IpAddr = "::ffff:10.0.0.1".parse().unwrap();
        assert_eq!(
            LimitKey::address(mapped),
            LimitKey::address("10.0.0.1".parse().unwrap())
        );
    }

    #[test]
    fn cookies_are_read_among_others() {
        let mut h = HeaderMap::new();
        h.insert(
            header::COOKIE,
            HeaderValue::from_static("a=1; tuohy_session=tok; b=2"),
        );
        assert_eq!(cookie(&h, SESSION_COOKIE), Some("tok"));
        assert_eq!(cookie(&h, STATION_COOKIE), None);
        assert_eq!(
            set_cookie(SESSION_COOKIE, "t", 43200, true),
            "tuohy_session=t; HttpOnly; SameSite=Strict; Path=/; Max-Age=43200; Secure"
        );
    }
}
