//! The server's configuration: `config/tuohy.toml` (every option, documented there), then the
//! command line's overrides. A file holds only what it changes (the rest takes the shipped
//! defaults); a bad file or value is refused with the key and the problem.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Everything `tuohy serve` runs with.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The HTTP side.
    pub server: ServerConfig,
    /// The device and data.
    pub station: StationConfig,
    /// The servo loop.
    pub servo: ServoSettings,
    /// The patient between sessions.
    pub idle_patient: IdlePatient,
    /// The remote review listener (off unless enabled).
    pub remote: RemoteConfig,
    /// The hub the station sends its attempts to (none unless a URL is set).
    pub hub: HubLink,
}

/// `[hub]`: where the station sends its ended attempts (`docs/hub.md`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HubLink {
    /// The hub's URL (`https://host:port`); empty: no hub.
    pub url: String,
    /// The station's token (`$TUOHY_HUB_TOKEN` takes its place when set).
    pub token: String,
    /// The size of a recording's pieces, bytes.
    pub piece_bytes: usize,
}

impl HubLink {
    /// The station's token: `$TUOHY_HUB_TOKEN`, else the file's.
    pub fn token(&self) -> String {
        std::env::var("TUOHY_HUB_TOKEN")
            .ok()
            .filter(|t| !t.is_empty())
            .unwrap_or_else(|| self.token.clone())
    }
}

/// `[remote]`: a second listener for instructors' remote review: the web app, health, sign-in
/// and the review routes, never the live socket or anything that drives the station.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteConfig {
    /// Whether to listen at all.
    pub enabled: bool,
    /// Where.
    pub listen: SocketAddr,
    /// TLS (rustls) with `tls_cert` and `tls_key`; false serves plain HTTP for a reverse proxy
    /// on the same host that terminates TLS (the server warns).
    pub tls: bool,
    /// The certificate chain, PEM.
    pub tls_cert: PathBuf,
    /// The private key, PEM.
    pub tls_key: PathBuf,
    /// Host names served; empty: any (sign-in guards every review route).
    pub allowed_hosts: Vec<String>,
    /// Its connections' limits and timeouts.
    pub connections: Connections,
}

/// `[server.connections]` and `[remote.connections]`: how many connections a listener holds,
/// from one address and in all, and how long each may take. A connection over a limit is
/// closed as soon as it is accepted; one that overstays a timeout is closed.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Connections {
    /// Most connections open at once on the listener (WebSockets included).
    pub max: usize,
    /// Most connections open at once from one address (an IPv6 address by its /64).
    pub max_per_address: usize,
    /// Seconds a client has to send a request's headers (and to finish the TLS handshake).
    pub header_timeout_s: f64,
    /// Seconds from a request's headers to its answer: a body that stalls is cut (408).
    pub request_timeout_s: f64,
    /// Seconds a connection may stay open with no request in flight (HTTP/1 keep-alive and
    /// HTTP/2 alike), or with one in flight that moves no byte.
    pub idle_timeout_s: f64,
}

impl Connections {
    /// The remote listener's defaults.
    pub fn remote_defaults() -> Self {
        Self {
            max: 512,
            max_per_address: 16,
            header_timeout_s: 10.0,
            request_timeout_s: 10.0,
            idle_timeout_s: 10.0,
        }
    }

    fn check(&self, key: &'static str) -> Result<(), ConfigError> {
        let bad = |message: String| Err(ConfigError::Value { key, message });
        if !(1..=100_000).contains(&self.max) {
            return bad(format!("max = {} must be 1 to 100000", self.max));
        }
        if !(1..=self.max).contains(&self.max_per_address) {
            return bad(format!(
                "max_per_address = {} must be 1 to max ({})",
                self.max_per_address, self.max
            ));
        }
        for (name, v) in [
            ("header_timeout_s", self.header_timeout_s),
            ("request_timeout_s", self.request_timeout_s),
            ("idle_timeout_s", self.idle_timeout_s),
        ] {
            if !(v.is_finite() && (0.1..=3600.0).contains(&v)) {
                return bad(format!("{name} = {v} must be 0.1 to 3600 seconds"));
            }
        }
        Ok(())
    }
}

impl Default for RemoteConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            listen: SocketAddr::from(([0, 0, 0, 0], 8443)),
            tls: true,
            tls_cert: PathBuf::new(),
            tls_key: PathBuf::new(),
            allowed_hosts: Vec::new(),
            connections: Connections::remote_defaults(),
        }
    }
}

/// `[server]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Where to listen.
    pub listen: SocketAddr,
    /// Extra origins allowed on the live socket.
    pub allowed_origins: Vec<String>,
    /// Extra Host names accepted.
    pub allowed_hosts: Vec<String>,
    /// The built web app.
    pub web_dir: PathBuf,
    /// Most live sockets at once, the controller's place included (so `max_clients - 1`
    /// watchers at most).
    pub max_clients: usize,
    /// Most live sockets at once that have not said hello yet (a budget of their own).
    pub max_pending_clients: usize,
    /// Largest message a client may send, bytes.
    pub max_message_bytes: usize,
    /// Most messages a client may send per second.
    pub max_messages_per_second: u32,
    /// State frames per second when a client does not ask.
    pub default_rate_hz: u32,
    /// The listener's connections' limits and timeouts.
    pub connections: Connections,
}

/// `[station]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// `sim`, `touch` or `replay:FILE`.
    pub device: String,
    /// The second device, on the syringe's plunger: empty for none, or `touch:NAME`.
    pub syringe: String,
    /// Where sessions live.
    pub data_dir: PathBuf,
    /// libHD's path, or empty.
    pub libhd: String,
}

impl StationConfig {
    /// The session store's database in the data directory.
    pub fn database(&self) -> PathBuf {
        self.data_dir.join("tuohy.db")
    }

    /// The sessions' recordings in the data directory.
    pub fn recordings(&self) -> PathBuf {
        self.data_dir.join("recordings")
    }
}

/// `[servo]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSettings {
    /// SCHED_FIFO priority, 0 for none.
    pub realtime_priority: i32,
    /// CPU to pin to, -1 for none.
    pub cpu: i32,
    /// Patient mm per device mm.
    pub motion_scale: f64,
}

/// `[idle_patient]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdlePatient {
    /// kg.
    pub weight_kg: f64,
    /// m.
    pub height_m: f64,
    /// years.
    pub age_years: f64,
}

/// Which device to drive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceChoice {
    /// The simulated hand, driven by the controlling client.
    Sim,
    /// The simulated hand inserting to the epidural space and back, over and over (a
    /// demonstration, and the load of the live benchmark).
    SimDemo,
    /// A Touch through OpenHaptics.
    Touch,
    /// A recording's device input.
    Replay(PathBuf),
}

/// The second device, on the syringe's plunger.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SyringeChoice {
    /// A second Touch, by its configuration name in Touch Setup, served with the needle's.
    Touch(String),
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// Which file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid.
    #[error("{path}: {message}")]
    Parse {
        /// Which file.
        path: String,
        /// What is wrong (with the key).
        message: String,
    },
    /// A value is out of range.
    #[error("{key}: {message}")]
    Value {
        /// Which key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// Lays `over`'s keys onto `base`, table by table (a value replaces; a table merges).
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// The repository's own configuration file, embedded: the defaults.
pub const DEFAULT_TOML: &str = include_str!("../../../../config/tuohy.toml");

impl Config {
    /// The defaults (the repository's `config/tuohy.toml`).
    pub fn defaults() -> Self {
        #[allow(clippy::expect_used)]
        Self::parse("config/tuohy.toml", DEFAULT_TOML)
            .expect("the shipped configuration is valid (tested)")
    }

    /// Parses and checks a configuration file's text. A key the file leaves out takes its
    /// default (the shipped file's value): a file may hold only what it changes. Unknown keys
    /// are refused with their path.
    pub fn parse(path: &str, text: &str) -> Result<Self, ConfigError> {
        let parse_error = |message: String| ConfigError::Parse {
            path: path.to_owned(),
            message,
        };
        let syntax = |e: toml::de::Error| {
            parse_error(
                e.message().to_owned()
                    + &e.span()
                        .map(|s| format!(" (at byte {})", s.start))
                        .unwrap_or_default(),
            )
        };
        let given: toml::Table = toml::from_str(text).map_err(syntax)?;
        let mut merged: toml::Table = toml::from_str(DEFAULT_TOML).map_err(syntax)?;
        merge(&mut merged, given);
        let config: Config =
            serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
                let at = e.path().to_string();
                let inner = e.into_inner().message().to_owned();
                parse_error(if at == "." {
                    inner
                } else {
                    format!("{at}: {inner}")
                })
            })?;
        config.check()?;
        Ok(config)
    }

    /// Reads a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&path.display().to_string(), &text)
    }

    /// Checks every value's range.
    pub fn check(&self) -> Result<(), ConfigError> {
        let s = &self.server;
        let bad = |key, message: String| Err(ConfigError::Value { key, message });
        if !(2..=10_000).contains(&s.max_clients) {
            return bad(
                "server.max_clients",
                format!(
                    "{} must be 2 to 10000 (the controller's place and a watcher's)",
                    s.max_clients
                ),
            );
        }
        if !(1..=1_000).contains(&s.max_pending_clients) {
            return bad(
                "server.max_pending_clients",
                format!("{} must be 1 to 1000", s.max_pending_clients),
            );
        }
        s.connections.check("server.connections")?;
        self.remote.connections.check("remote.connections")?;
        let h = &self.hub;
        if !h.url.is_empty() {
            let ok = url_scheme(&h.url).is_some_and(|s| s == "https" || s == "http");
            if !ok {
                return bad(
                    "hub.url",
                    format!("{:?} is not an http:// or https:// URL", h.url),
                );
            }
            if h.token().is_empty() {
                return bad(
                    "hub.token",
                    "a hub needs the station's token (`tuohy hub enrol` prints it), or $TUOHY_HUB_TOKEN".into(),
                );
            }
        }
        if !(64 * 1024..=tuohy_protocol::hub::MAX_CHUNK_BYTES).contains(&h.piece_bytes) {
            return bad(
                "hub.piece_bytes",
                format!("{} must be 65536 to 8388608", h.piece_bytes),
            );
        }
        if !(256..=1_048_576).contains(&s.max_message_bytes) {
            return bad(
                "server.max_message_bytes",
                format!("{} must be 256 to 1048576", s.max_message_bytes),
            );
        }
        if !(1..=10_000).contains(&s.max_messages_per_second) {
            return bad(
                "server.max_messages_per_second",
                format!("{} must be 1 to 10000", s.max_messages_per_second),
            );
        }
        if !(30..=240).contains(&s.default_rate_hz) {
            return bad(
                "server.default_rate_hz",
                format!("{} must be 30 to 240", s.default_rate_hz),
            );
        }
        self.device()?;
        self.syringe()?;
        let r = &self.remote;
        if r.enabled
            && r.tls
            && (r.tls_cert.as_os_str().is_empty() || r.tls_key.as_os_str().is_empty())
        {
            return bad(
                "remote",
                "TLS needs remote.tls_cert and remote.tls_key (PEM files), or remote.tls = false behind a reverse proxy".into(),
            );
        }
        if r.enabled && r.listen == s.listen && r.listen.port() != 0 {
            return bad(
                "remote.listen",
                format!(
                    "{} is server.listen's address; the remote listener needs its own",
                    r.listen
                ),
            );
        }
        let v = &self.servo;
        if !(0..=99).contains(&v.realtime_priority) {
            return bad(
                "servo.realtime_priority",
                format!("{} must be 0 to 99", v.realtime_priority),
            );
        }
        if v.cpu < -1 {
            return bad("servo.cpu", format!("{} must be -1 or a CPU number", v.cpu));
        }
        let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
        if usize::try_from(v.cpu).is_ok_and(|c| c >= cpus) {
            return bad(
                "servo.cpu",
                format!(
                    "{} is not a CPU of this machine, which has {cpus} (0 to {}); -1 does not pin",
                    v.cpu,
                    cpus - 1
                ),
            );
        }
        if !(v.motion_scale.is_finite() && (0.25..=4.0).contains(&v.motion_scale)) {
            return bad(
                "servo.motion_scale",
                format!("{} must be 0.25 to 4", v.motion_scale),
            );
        }
        let p = &self.idle_patient;
        crate::station::plausible_patient(p.weight_kg, p.height_m, p.age_years).map_err(
            |message| ConfigError::Value {
                key: "idle_patient",
                message,
            },
        )?;
        Ok(())
    }

    /// The device asked for.
    pub fn device(&self) -> Result<DeviceChoice, ConfigError> {
        match self.station.device.as_str() {
            "sim" => Ok(DeviceChoice::Sim),
            "sim-demo" => Ok(DeviceChoice::SimDemo),
            "touch" => Ok(DeviceChoice::Touch),
            other => match other.strip_prefix("replay:") {
                Some(file) if !file.is_empty() => Ok(DeviceChoice::Replay(PathBuf::from(file))),
                _ => Err(ConfigError::Value {
                    key: "station.device",
                    message: format!("`{other}` is not sim, sim-demo, touch or replay:FILE"),
                }),
            },
        }
    }

    /// The device on the syringe's plunger asked for, if any. A second Touch needs the needle's
    /// to be a Touch too: both run in OpenHaptics' one scheduler.
    pub fn syringe(&self) -> Result<Option<SyringeChoice>, ConfigError> {
        let value = self.station.syringe.as_str();
        if value.is_empty() {
            return Ok(None);
        }
        let bad = |message: String| ConfigError::Value {
            key: "station.syringe",
            message,
        };
        let Some(name) = value.strip_prefix("touch:") else {
            return Err(bad(format!(
                "`{value}` is not touch:NAME (a second Touch by its name in Touch Setup) or empty \
                 for none"
            )));
        };
        if name.trim().is_empty() {
            return Err(bad(
                "touch: needs the second Touch's name as Touch Setup gives it, e.g. touch:Syringe"
                    .into(),
            ));
        }
        if self.device()? != DeviceChoice::Touch {
            return Err(bad(format!(
                "`{value}` needs the needle's device to be a Touch too (device touch): both are \
                 served in one OpenHaptics scheduler"
            )));
        }
        Ok(Some(SyringeChoice::Touch(name.to_owned())))
    }
}

/// The scheme of `url` (what comes before `://`), if it has one.
fn url_scheme(url: &str) -> Option<&str> {
    let (scheme, rest) = url.split_once("://")?;
    (!scheme.is_empty() && !rest.is_empty()).then_some(scheme)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_is_valid_and_listens_on_loopback() {
        let c = Config::defaults();
        assert!(c.server.listen.ip().is_loopback());
        assert!(
            !c.remote.enabled,
            "the remote listener is off unless asked for"
        );
        assert_eq!(c.remote, RemoteConfig::default());
        assert_eq!(c.device().unwrap(), DeviceChoice::Sim);
        assert_eq!(
            c.syringe().unwrap(),
            None,
            "no second device unless asked for"
        );
    }

    #[test]
    fn a_second_touch_is_named_after_touch() {
        let text = "[station]\ndevice = \"touch\"\nsyringe = \"touch:Right Touch\"\n";
        let c = Config::parse("x.toml", text).unwrap();
        assert_eq!(
            c.syringe().unwrap(),
            Some(SyringeChoice::Touch("Right Touch".into()))
        );
    }

    #[test]
    fn a_partial_file_takes_the_defaults_for_what_it_leaves_out() {
        let c = Config::parse("x.toml", "[station]\ndevice = \"sim-demo\"\n").unwrap();
        assert_eq!(c.device().unwrap(), DeviceChoice::SimDemo);
        let defaults = Config::defaults();
        assert_eq!(c.server, defaults.server);
        assert_eq!(c.station.data_dir, defaults.station.data_dir);
        let c = Config::parse("x.toml", "[remote.connections]\nmax = 64\n").unwrap();
        assert_eq!(c.remote.connections.max, 64);
        assert_eq!(c.remote.connections.max_per_address, 16);
        assert_eq!(Config::parse("empty.toml", "").unwrap(), defaults);
    }

    #[test]
    fn bad_values_name_their_key() {
        let text = DEFAULT_TOML.replace("default_rate_hz = 120", "default_rate_hz = 1000");
        let err = Config::parse("x.toml", &text).unwrap_err();
        assert_eq!(
            err.to_string(),
            "server.default_rate_hz: 1000 must be 30 to 240"
        );
        let text = DEFAULT_TOML.replace("device = \"sim\"", "device = \"joystick\"");
        assert!(
            Config::parse("x.toml", &text)
                .unwrap_err()
                .to_string()
                .contains("`joystick` is not sim, sim-demo, touch or replay:FILE")
        );
        let text = DEFAULT_TOML.replace("max_clients = 256", "max_clients = 256\ncolour = 1");
        assert!(
            Config::parse("x.toml", &text)
                .unwrap_err()
                .to_string()
                .contains("unknown field `colour`")
        );
        let err = Config::parse("x.toml", "[servo]\ncpu = 4096\n").unwrap_err();
        assert!(
            err.to_string()
                .starts_with("servo.cpu: 4096 is not a CPU of this machine"),
            "{err}"
        );
        let err =
            Config::parse("x.toml", "[remote.connections]\nmax_per_address = 0\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "remote.connections: max_per_address = 0 must be 1 to max (512)"
        );
        let err = Config::parse("x.toml", "[server]\nmax_clients = \"many\"\n").unwrap_err();
        assert!(
            err.to_string()
                .starts_with("x.toml: server.max_clients: invalid type"),
            "{err}"
        );
        let err = Config::parse("x.toml", "[station]\nsyringe = \"foo\"\n").unwrap_err();
        assert!(
            err.to_string()
                .starts_with("station.syringe: `foo` is not touch:NAME"),
            "{err}"
        );
        let err = Config::parse("x.toml", "[station]\nsyringe = \"touch:Syringe\"\n").unwrap_err();
        assert!(
            err.to_string()
                .contains("needs the needle's device to be a Touch too"),
            "{err}"
        );
        let err = Config::parse(
            "x.toml",
            "[station]\ndevice = \"touch\"\nsyringe = \"touch:\"\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("e.g. touch:Syringe"), "{err}");
        let text = "[idle_patient]\nweight_kg = 30.0\nheight_m = 2.2\n";
        assert!(
            Config::parse("x.toml", text)
                .unwrap_err()
                .to_string()
                .starts_with("idle_patient: a BMI of 6.2"),
        );
        let text = DEFAULT_TOML.replace("weight_kg = 70.0", "weight_kg = 7.0");
        assert!(
            Config::parse("x.toml", &text)
                .unwrap_err()
                .to_string()
                .starts_with("idle_patient: weight_kg 7")
        );
    }
}
