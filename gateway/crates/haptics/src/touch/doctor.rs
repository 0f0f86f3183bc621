//! `tuohy doctor`'s checks of an OpenHaptics installation, one step at a time.

use std::fmt;
use std::path::{Path, PathBuf};

use super::ffi::Hhd;
use super::{HdFns, HdLibrary, LIBHD_ENV, ensure_calibrated, init_device, read_facts};

/// How a check went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckStatus {
    /// Fine.
    Ok,
    /// Possibly a problem; the device may still work.
    Warn,
    /// The device will not work until this is fixed.
    Fail,
}

/// One check: its name, how it went, and a sentence on what was found or what to fix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Check {
    /// What was checked (see [`doctor`] for the names).
    pub name: &'static str,
    /// How it went.
    pub status: CheckStatus,
    /// What was found (when Ok) or what to fix.
    pub message: String,
}

impl Check {
    fn new(name: &'static str, status: CheckStatus, message: impl Into<String>) -> Self {
        Self {
            name,
            status,
            message: message.into(),
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let tag = match self.status {
            CheckStatus::Ok => "ok",
            CheckStatus::Warn => "warn",
            CheckStatus::Fail => "FAIL",
        };
        write!(f, "[{tag}] {}: {}", self.name, self.message)
    }
}

/// Where the Touch driver keeps its device configuration when `GTDD_HOME` is not set.
const DRIVER_HOMES: [&str; 2] = ["/usr/share/3DSystems", "/opt/geomagic_touch_device_driver"];

/// Where the Touch driver's `libPhantomIOLib42.so` usually lives.
const DRIVER_LIB_DIRS: [&str; 6] = [
    "/usr/lib",
    "/usr/lib64",
    "/usr/local/lib",
    "/usr/lib/x86_64-linux-gnu",
    "/opt/geomagic_touch_device_driver/lib",
    "/opt/OpenHaptics/Developer/3.4-0/lib64",
];

/// Checks, in order: `libHD` (found, and where), `Touch driver library`
/// (`libPhantomIOLib42.so`), `device configuration` (`$GTDD_HOME/config/*.config`, written by
/// Touch Setup), `device permissions` (`/dev/ttyACM*` readable and writable), `device
/// initialises` (`hdInitDevice` and the device's facts) and `calibration`; with `syringe` (the
/// second Touch's name in Touch Setup) also `syringe device initialises` and `syringe
/// calibration`, with the needle's device still held, as `tuohy serve` holds both. The devices
/// are initialised and disabled again; force output is never enabled.
pub fn doctor(path: Option<&Path>, syringe: Option<&str>) -> Vec<Check> {
    let mut checks = Vec::new();
    let lib = match HdLibrary::load(path) {
        Ok(lib) => {
            checks.push(Check::new(
                "libHD",
                CheckStatus::Ok,
                format!("loaded {}", lib.path()),
            ));
            Some(lib)
        }
        Err(e) => {
            checks.push(Check::new("libHD", CheckStatus::Fail, e.to_string()));
            None
        }
    };
    checks.push(driver_library_check());
    checks.push(configuration_check());
    checks.push(permissions_check());

    let needle = DeviceChecks {
        config_name: None,
        initialises: "device initialises",
        calibration: "calibration",
    };
    let syringe = syringe.map(|name| DeviceChecks {
        config_name: Some(name),
        initialises: "syringe device initialises",
        calibration: "syringe calibration",
    });
    let Some(lib) = lib else {
        let skipped = format!("not checked: libHD was not loaded (set {LIBHD_ENV} or install it)");
        for device in std::iter::once(&needle).chain(&syringe) {
            for name in [device.initialises, device.calibration] {
                checks.push(Check::new(name, CheckStatus::Fail, skipped.clone()));
            }
        }
        return checks;
    };
    let fns = &lib.fns;
    let held: Vec<Hhd> = std::iter::once(&needle)
        .chain(&syringe)
        .filter_map(|device| device.check(fns, &mut checks))
        .collect();
    for &hhd in held.iter().rev() {
        fns.disable_device(hhd);
        fns.drain_errors();
    }
    checks
}

/// One device's checks: which configuration, and the checks' names.
struct DeviceChecks<'a> {
    /// Its name in Touch Setup; `None` for the default device.
    config_name: Option<&'a str>,
    initialises: &'static str,
    calibration: &'static str,
}

impl DeviceChecks<'_> {
    /// Initialises the device and checks its facts and calibration; returns its handle, still
    /// initialised, if it initialised.
    fn check(&self, fns: &HdFns, checks: &mut Vec<Check>) -> Option<Hhd> {
        // A named device's messages start with its name.
        let named = |m: String| match self.config_name {
            Some(name) => format!("`{name}`: {m}"),
            None => m,
        };
        let hhd = match init_device(fns, self.config_name) {
            Err(e) => {
                checks.push(Check::new(
                    self.initialises,
                    CheckStatus::Fail,
                    named(e.to_string()),
                ));
                checks.push(Check::new(
                    self.calibration,
                    CheckStatus::Fail,
                    named("not checked: the device did not initialise".into()),
                ));
                return None;
            }
            Ok(hhd) => hhd,
        };
        fns.make_current(hhd);
        checks.push(match read_facts(fns) {
            Ok(f) => Check::new(
                self.initialises,
                CheckStatus::Ok,
                named(format!(
                    "{} (serial {}): {} N peak, {} N continuous, {} in / {} out DOF",
                    f.model,
                    f.serial,
                    f.nominal_max_force_n,
                    f.max_continuous_force_n,
                    f.dof_in,
                    f.dof_out
                )),
            ),
            Err(e) => Check::new(self.initialises, CheckStatus::Fail, named(e.to_string())),
        });
        checks.push(match ensure_calibrated(fns) {
            Ok(()) => Check::new(
                self.calibration,
                CheckStatus::Ok,
                named("calibrated".into()),
            ),
            Err(e) => Check::new(self.calibration, CheckStatus::Fail, named(e.to_string())),
        });
        Some(hhd)
    }
}

/// The `*.config` files in `home/config`.
fn config_files(home: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(home.join("config")) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "config") && p.is_file())
        .collect();
    files.sort();
    files
}

fn list(files: &[PathBuf]) -> String {
    files
        .iter()
        .map(|f| format!("'{}'", f.display()))
        .collect::<Vec<_>>()
        .join(", ")
}

fn configuration_check() -> Check {
    const NAME: &str = "device configuration";
    let gtdd = std::env::var_os("GTDD_HOME").filter(|v| !v.is_empty());
    if let Some(home) = gtdd {
        let home = PathBuf::from(home);
        let files = config_files(&home);
        return if files.is_empty() {
            Check::new(
                NAME,
                CheckStatus::Fail,
                format!(
                    "GTDD_HOME={} has no config/*.config: run Touch_Setup (or \
                     Touch_HeadlessSetup) to pair the Touch and save its configuration",
                    home.display()
                ),
            )
        } else {
            Check::new(
                NAME,
                CheckStatus::Ok,
                format!("GTDD_HOME={}: {}", home.display(), list(&files)),
            )
        };
    }
    let mut homes: Vec<PathBuf> = DRIVER_HOMES.iter().map(PathBuf::from).collect();
    if let Some(user) = std::env::var_os("HOME") {
        homes.push(PathBuf::from(user).join(".3dsystems"));
    }
    match homes.iter().find(|h| !config_files(h).is_empty()) {
        Some(home) => Check::new(
            NAME,
            CheckStatus::Warn,
            format!(
                "GTDD_HOME is not set, but {} is in {}: export GTDD_HOME={} (e.g. in \
                 /etc/profile.d/3ds-touch-drivers.sh) so OpenHaptics finds it",
                list(&config_files(home)),
                home.display(),
                home.display()
            ),
        ),
        None => Check::new(
            NAME,
            CheckStatus::Fail,
            format!(
                "GTDD_HOME is not set and no device configuration was found in {}: install the \
                 Touch driver, set GTDD_HOME (e.g. /usr/share/3DSystems, with a config folder) \
                 and run Touch_Setup",
                homes
                    .iter()
                    .map(|h| h.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ),
    }
}

fn driver_library_check() -> Check {
    const NAME: &str = "Touch driver library";
    const LIB: &str = "libPhantomIOLib42.so";
    let mut dirs: Vec<PathBuf> = std::env::var_os("LD_LIBRARY_PATH")
        .map(|v| std::env::split_paths(&v).collect())
        .unwrap_or_default();
    dirs.extend(DRIVER_LIB_DIRS.iter().map(PathBuf::from));
    match dirs.iter().map(|d| d.join(LIB)).find(|p| p.is_file()) {
        Some(p) => Check::new(NAME, CheckStatus::Ok, format!("found {}", p.display())),
        None => Check::new(
            NAME,
            CheckStatus::Warn,
            format!(
                "{LIB} was not found in LD_LIBRARY_PATH or the usual folders: install the Touch \
                 device driver (it copies {LIB} to /usr/lib); libHD needs it to reach a Touch"
            ),
        ),
    }
}

#[cfg(unix)]
fn permissions_check() -> Check {
    use std::os::unix::fs::MetadataExt;
    const NAME: &str = "device permissions";
    let mut ports: Vec<PathBuf> = std::fs::read_dir("/dev")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with("ttyACM"))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    ports.sort();
    if ports.is_empty() {
        return Check::new(
            NAME,
            CheckStatus::Warn,
            "no /dev/ttyACM* device: plug the Touch in by USB and power it (an Ethernet-connected \
             Touch does not use one)",
        );
    }
    let mut denied = Vec::new();
    for port in &ports {
        let Ok(c) = std::ffi::CString::new(port.as_os_str().as_encoded_bytes()) else {
            continue;
        };
        // SAFETY: `access(2)` reads a NUL-terminated path that outlives the call.
        let ok = unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) } == 0;
        if !ok {
            let gid = std::fs::metadata(port).map(|m| m.gid()).ok();
            denied.push((port, gid));
        }
    }
    if denied.is_empty() {
        Check::new(
            NAME,
            CheckStatus::Ok,
            format!("readable and writable: {}", list(&ports)),
        )
    } else {
        let which = denied
            .iter()
            .map(|(p, gid)| match gid {
                Some(g) => format!("{} (group id {g})", p.display()),
                None => p.display().to_string(),
            })
            .collect::<Vec<_>>()
            .join(", ");
        Check::new(
            NAME,
            CheckStatus::Fail,
            format!(
                "{which} not readable and writable by you: join the group that owns it (usually \
                 dialout: sudo usermod -aG dialout $USER), then log out and in"
            ),
        )
    }
}

#[cfg(not(unix))]
fn permissions_check() -> Check {
    Check::new(
        "device permissions",
        CheckStatus::Warn,
        "not checked on this platform",
    )
}
