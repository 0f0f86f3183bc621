//! The server's configuration: `config/tuohy.toml` (every option, documented there), then the
//! command line's overrides. A bad file or value is refused with the key and the problem.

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
    #[serde(default)]
    pub remote: RemoteConfig,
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
    /// Most live sockets at once.
    pub max_clients: usize,
    /// Largest message a client may send, bytes.
    pub max_message_bytes: usize,
    /// Most messages a client may send per second.
    pub max_messages_per_second: u32,
    /// State frames per second when a client does not ask.
    pub default_rate_hz: u32,
}

/// `[station]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// `sim`, `touch` or `replay:FILE`.
    pub device: String,
    /// Where sessions live.
    pub data_dir: PathBuf,
    /// libHD's path, or empty.
    pub libhd: String,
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

/// The repository's own configuration file, embedded: the defaults.
pub const DEFAULT_TOML: &str = include_str!("../../../../config/tuohy.toml");

impl Config {
    /// The defaults (the repository's `config/tuohy.toml`).
    pub fn defaults() -> Self {
        #[allow(clippy::expect_used)]
        Self::parse("config/tuohy.toml", DEFAULT_TOML)
            .expect("the shipped configuration is valid (tested)")
    }

    /// Parses and checks a configuration file's text.
    pub fn parse(path: &str, text: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.message().to_owned()
                + &e.span()
                    .map(|s| format!(" (at byte {})", s.start))
                    .unwrap_or_default(),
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
        if !(1..=10_000).contains(&s.max_clients) {
            return bad(
                "server.max_clients",
                format!("{} must be 1 to 10000", s.max_clients),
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
        if !(v.motion_scale.is_finite() && (0.25..=4.0).contains(&v.motion_scale)) {
            return bad(
                "servo.motion_scale",
                format!("{} must be 0.25 to 4", v.motion_scale),
            );
        }
        let p = &self.idle_patient;
        tuohy_model::Patient::new(p.weight_kg, p.height_m, p.age_years).map_err(|e| {
            ConfigError::Value {
                key: "idle_patient",
                message: e.to_string(),
            }
        })?;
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
        let text = DEFAULT_TOML.replace("weight_kg = 70.0", "weight_kg = 7.0");
        assert!(
            Config::parse("x.toml", &text)
                .unwrap_err()
                .to_string()
                .starts_with("idle_patient: weight_kg 7")
        );
    }
}
