//! The OpenHaptics backend (3D Systems / Geomagic Touch), through the HD API in `libHD.so`.
//!
//! `libHD` is loaded at run time ([`HdLibrary::load`]), so nothing of the SDK is needed to build;
//! a missing library, licence or device gives a message that says what to do. [`TouchDevice::open`]
//! initialises the device, reads its [`DeviceFacts`], keeps the vendor's force clamping on,
//! enables force output and refuses to arm unless the device is calibrated.
//! [`TouchDevice::start`] schedules our tick in OpenHaptics' own 1 kHz servo thread
//! (`hdScheduleAsynchronous` at `HD_MAX_SCHEDULER_PRIORITY`): each tick gets a [`TouchFrame`],
//! a [`Device`] whose `read` makes its device current and begins the HD frame and whose `write`
//! makes it current again, renders the force, ends the frame and classifies `hdGetError` into
//! [`DeviceError::Force`] or [`DeviceError::Fatal`]. A second Touch (the syringe's, opened by its
//! configuration name with [`TouchDevice::open_another`]) runs in the same callback
//! ([`TouchDevice::start_pair`]): one scheduler, a frame for each device every tick, both
//! stopped and disabled together. [`doctor`] checks the installation step by step.
//!
//! Nothing on the servo path allocates, locks or formats, except to describe an error.

#![allow(unsafe_code)] // FFI to libHD; every unsafe block carries a SAFETY comment.

mod doctor;
pub mod ffi;

use std::ffi::{CStr, CString, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use libloading::Library;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::clock::Clock;
use crate::device::{Device, DeviceError, DeviceFacts, DeviceState};
use crate::servo::{Servo, StopReason, TickOutcome};
pub use doctor::{Check, CheckStatus, doctor};
use ffi::*;

/// The environment variable naming the `libHD.so` to load.
pub const LIBHD_ENV: &str = "TUOHY_LIBHD";

/// How many times `hdInitDevice` is tried while it reports `HD_DEVICE_ALREADY_INITIATED`.
pub const INIT_ATTEMPTS: u32 = 5;
/// The pause between those attempts.
pub const INIT_RETRY_DELAY: Duration = Duration::from_millis(200);

/// The most errors popped from the HD error stack at once.
const ERROR_DRAIN_LIMIT: usize = 32;

/// The library names tried through the loader's search path, in order.
const LIBRARY_NAMES: [&str; 3] = ["libHD.so", "libHD.so.3.4", "libHD.so.3"];

/// Directories where OpenHaptics' installers put `libHD.so`, tried after the names.
const LIBRARY_DIRS: [&str; 8] = [
    "/usr/lib",
    "/usr/lib64",
    "/usr/local/lib",
    "/usr/lib/x86_64-linux-gnu",
    "/opt/OpenHaptics/Developer/3.4-0/lib64",
    "/opt/OpenHaptics/Developer/3.4-0/lib",
    "/opt/OpenHaptics/Academic/3.4-0/lib64",
    "/opt/OpenHaptics/Developer/lib",
];

/// What can go wrong opening, starting or stopping the device; each message says what to do.
#[derive(Debug, thiserror::Error)]
pub enum TouchError {
    /// No candidate `libHD` could be loaded.
    #[error(
        "OpenHaptics' libHD was not found (tried: {}). Install OpenHaptics 3.4 and the Touch \
         device driver, add libHD's folder to LD_LIBRARY_PATH, or set {LIBHD_ENV} to the full \
         path of libHD.so",
        .tried.join("; ")
    )]
    LibraryNotFound {
        /// Each candidate, with the loader's reason.
        tried: Vec<String>,
    },
    /// A `libHD` file exists but the loader refused it.
    #[error(
        "{} exists but could not be loaded: {reason}. Install what it needs (the Touch driver's \
         libPhantomIOLib42.so in /usr/lib, ncurses) or set {LIBHD_ENV} to a working libHD.so",
        .path.display()
    )]
    LibraryLoad {
        /// The file.
        path: PathBuf,
        /// The loader's reason.
        reason: String,
    },
    /// The library lacks a function of the HD API.
    #[error(
        "{path} has no {symbol} ({reason}): it is not OpenHaptics' libHD 3.x; set {LIBHD_ENV} \
         to the real libHD.so"
    )]
    MissingSymbol {
        /// The missing function.
        symbol: &'static str,
        /// The library.
        path: String,
        /// The loader's reason.
        reason: String,
    },
    /// `hdInitDevice` failed.
    #[error("the haptic device did not initialise: {message}")]
    Init {
        /// The HD error code (`HD_INVALID_HANDLE` if none was reported).
        code: u32,
        /// What happened and what to do.
        message: String,
    },
    /// The device's reported facts could not be read or make no sense.
    #[error("the device's facts are unusable: {message}")]
    Facts {
        /// What happened.
        message: String,
    },
    /// Force output or one of the vendor's force limits could not be enabled.
    #[error("refusing to arm the device: could not enable {capability}: {message}")]
    Capability {
        /// The capability (`HD_FORCE_OUTPUT`, `HD_MAX_FORCE_CLAMPING`, ...).
        capability: &'static str,
        /// What happened.
        message: String,
    },
    /// The device is not calibrated.
    #[error("refusing to arm the device: {message}")]
    Calibration {
        /// The last `hdCheckCalibration` result.
        status: u32,
        /// What happened and what to do.
        message: String,
    },
    /// Scheduling the servo callback or starting the scheduler failed.
    #[error("the OpenHaptics servo scheduler failed: {message}")]
    Scheduler {
        /// The HD error code.
        code: u32,
        /// What happened and what to do.
        message: String,
    },
    /// Shutting down reported errors (every step was still taken).
    #[error("shutting the device down reported errors: {message}")]
    Shutdown {
        /// The errors.
        message: String,
    },
}

/// The HD API's function pointers, copied out of the loaded library.
#[derive(Clone, Copy)]
struct HdFns {
    init_device: FnInitDevice,
    disable_device: FnDevice,
    make_current_device: FnDevice,
    begin_frame: FnDevice,
    end_frame: FnDevice,
    get_error: FnGetError,
    get_error_string: Option<FnGetErrorString>,
    enable: FnCap,
    disable: FnCap,
    is_enabled: FnIsEnabled,
    get_integerv: FnGetIntegerv,
    get_doublev: FnGetDoublev,
    get_string: FnGetString,
    set_doublev: FnSetDoublev,
    check_calibration: FnCheckCalibration,
    update_calibration: FnCap,
    start_scheduler: FnScheduler,
    stop_scheduler: FnScheduler,
    schedule_asynchronous: FnScheduleAsynchronous,
    unschedule: FnUnschedule,
}

impl HdFns {
    /// Pops the most recent error, if any. Does not allocate.
    fn pop_error(&self) -> Option<HdErrorInfo> {
        // SAFETY: `hdGetError()` takes nothing and returns `HDErrorInfo` by value (hdDevice.h);
        // `HdErrorInfo` is `repr(C)` with the same three fields.
        let e = unsafe { (self.get_error)() };
        (e.error_code != HD_SUCCESS).then_some(e)
    }

    /// Pops every pending error (bounded).
    fn drain_errors(&self) -> Vec<HdErrorInfo> {
        std::iter::from_fn(|| self.pop_error())
            .take(ERROR_DRAIN_LIMIT)
            .collect()
    }

    /// The vendor's text for an error code, if the library has `hdGetErrorString`.
    fn error_string(&self, code: HdError) -> Option<String> {
        let f = self.get_error_string?;
        // SAFETY: `hdGetErrorString(HDerror)` returns a static NUL-terminated string or null.
        let p = unsafe { f(code) };
        // SAFETY: checked non-null; the library keeps the string alive (it is static text).
        (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    /// "HD_NAME (0x0201, internal 7): vendor text".
    fn describe(&self, e: &HdErrorInfo) -> String {
        let mut s = format!(
            "{} (0x{:04x}, internal {})",
            error_name(e.error_code),
            e.error_code,
            e.internal_error_code
        );
        if let Some(text) = self.error_string(e.error_code).filter(|t| !t.is_empty()) {
            s.push_str(": ");
            s.push_str(&text);
        }
        s
    }

    /// Describes every pending error, or `None` if there is none.
    fn describe_pending(&self) -> Option<String> {
        let errors = self.drain_errors();
        (!errors.is_empty()).then(|| {
            errors
                .iter()
                .map(|e| self.describe(e))
                .collect::<Vec<_>>()
                .join("; ")
        })
    }

    /// Classifies the pending errors of a servo frame: none, all force errors, or fatal.
    /// Allocates only to describe an error.
    fn frame_errors(&self) -> Result<(), DeviceError> {
        let Some(first) = self.pop_error() else {
            return Ok(());
        };
        let mut worst = first;
        let mut fatal = !is_force_error(first.error_code);
        let mut more = 0usize;
        for _ in 0..ERROR_DRAIN_LIMIT {
            let Some(e) = self.pop_error() else { break };
            more += 1;
            if !fatal && !is_force_error(e.error_code) {
                fatal = true;
                worst = e;
            }
        }
        if !fatal {
            // Named, not described: no allocation on the servo thread for an error that may
            // repeat every frame while the motors stay warm.
            return Err(DeviceError::Force(error_name(worst.error_code)));
        }
        // Fatal: the loop stops here, once; a full description is worth its allocation.
        let mut message = self.describe(&worst);
        if more > 0 {
            message.push_str(&format!(" (and {more} more error(s) this frame)"));
        }
        Err(DeviceError::Fatal(message))
    }

    fn enable_cap(&self, cap: HdEnum) {
        // SAFETY: `hdEnable(HDenum)` (hdDevice.h); any value is accepted (bad ones set an error).
        unsafe { (self.enable)(cap) }
    }

    fn disable_cap(&self, cap: HdEnum) {
        // SAFETY: `hdDisable(HDenum)` (hdDevice.h).
        unsafe { (self.disable)(cap) }
    }

    fn is_cap_enabled(&self, cap: HdEnum) -> bool {
        // SAFETY: `hdIsEnabled(HDenum)` returns an `HDboolean` (hdDevice.h).
        unsafe { (self.is_enabled)(cap) != HD_FALSE }
    }

    /// `hdGetDoublev` into `out`. The caller passes an array at least as long as the parameter.
    fn get_doubles<const N: usize>(&self, pname: HdEnum, out: &mut [f64; N]) {
        // SAFETY: `hdGetDoublev(HDenum, HDdouble *)` writes the parameter's values; every call
        // site passes an array of the size hdDefines.h gives for `pname` (or larger).
        unsafe { (self.get_doublev)(pname, out.as_mut_ptr()) }
    }

    fn get_integer(&self, pname: HdEnum) -> HdInt {
        let mut v: HdInt = 0;
        // SAFETY: `hdGetIntegerv(HDenum, HDint *)`; every call site asks for a one-value
        // parameter, and `v` has room for one.
        unsafe { (self.get_integerv)(pname, &mut v) };
        v
    }

    fn get_string(&self, pname: HdEnum) -> String {
        // SAFETY: `hdGetString(HDenum)` returns a NUL-terminated string owned by the library, or
        // null.
        let p = unsafe { (self.get_string)(pname) };
        if p.is_null() {
            return String::new();
        }
        // SAFETY: non-null and NUL-terminated; copied before any other HD call.
        unsafe { CStr::from_ptr(p) }
            .to_string_lossy()
            .trim()
            .to_owned()
    }

    fn check_calibration(&self) -> HdEnum {
        // SAFETY: `HDenum hdCheckCalibration()` (hdDevice.h).
        unsafe { (self.check_calibration)() }
    }

    fn disable_device(&self, hhd: Hhd) {
        // SAFETY: `hdDisableDevice(HHD)` with the handle `hdInitDevice` returned.
        unsafe { (self.disable_device)(hhd) }
    }

    /// Makes `hhd` the device that `hdGet*`, `hdSet*`, `hdEnable` and the calibration calls act on.
    fn make_current(&self, hhd: Hhd) {
        // SAFETY: `hdMakeCurrentDevice(HHD)` with a handle `hdInitDevice` returned (a bad one
        // sets an error).
        unsafe { (self.make_current_device)(hhd) }
    }
}

/// The loaded `libHD` and its HD API function pointers.
pub struct HdLibrary {
    fns: HdFns,
    path: String,
    // Last: the pointers above stay valid while this is alive.
    _library: Library,
}

impl std::fmt::Debug for HdLibrary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HdLibrary")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl HdLibrary {
    /// Loads libHD: `path` if given, else `$TUOHY_LIBHD`, else the names `libHD.so`,
    /// `libHD.so.3.4` and `libHD.so.3` through the loader's search path, then
    /// `$OH_SDK_BASE/lib64` and `$OH_SDK_BASE/lib`, then the usual install folders (`/usr/lib`,
    /// `/usr/lib64`, `/opt/OpenHaptics/Developer/3.4-0/lib64`, ...). A missing library gives
    /// [`TouchError::LibraryNotFound`] listing what was tried and how to fix it.
    pub fn load(path: Option<&Path>) -> Result<Self, TouchError> {
        let candidates = match path {
            Some(p) => vec![p.to_path_buf()],
            None => match std::env::var_os(LIBHD_ENV).filter(|v| !v.is_empty()) {
                Some(p) => vec![PathBuf::from(p)],
                None => default_candidates(),
            },
        };
        let mut tried = Vec::with_capacity(candidates.len());
        let mut broken: Option<(PathBuf, String)> = None;
        for candidate in candidates {
            // SAFETY: loading libHD runs its initialisers; we load only files named libHD (or
            // the one the user pointed us at), which are plain C shared libraries.
            match unsafe { Library::new(&candidate) } {
                Ok(library) => return Self::from_library(library, candidate.display().to_string()),
                Err(e) => {
                    let reason = e.to_string();
                    if broken.is_none() && candidate.is_absolute() && candidate.is_file() {
                        broken = Some((candidate.clone(), reason.clone()));
                    }
                    tried.push(format!("{} ({reason})", candidate.display()));
                }
            }
        }
        match broken {
            Some((path, reason)) => Err(TouchError::LibraryLoad { path, reason }),
            None => Err(TouchError::LibraryNotFound { tried }),
        }
    }

    /// Where the library was loaded from (a path, or a name the loader resolved).
    pub fn path(&self) -> &str {
        &self.path
    }

    fn from_library(library: Library, path: String) -> Result<Self, TouchError> {
        fn get<T: Copy>(
            library: &Library,
            path: &str,
            symbol: &'static str,
        ) -> Result<T, TouchError> {
            // SAFETY: every call below names `T` as the function-pointer type hdDevice.h or
            // hdScheduler.h declares for `symbol` (see `ffi`); the pointer is copied out and used
            // only while `HdLibrary` keeps `library` loaded.
            unsafe { library.get::<T>(symbol) }
                .map(|s| *s)
                .map_err(|e| TouchError::MissingSymbol {
                    symbol,
                    path: path.to_owned(),
                    reason: e.to_string(),
                })
        }
        let l = &library;
        let p = path.as_str();
        let fns = HdFns {
            init_device: get(l, p, "hdInitDevice")?,
            disable_device: get(l, p, "hdDisableDevice")?,
            make_current_device: get(l, p, "hdMakeCurrentDevice")?,
            begin_frame: get(l, p, "hdBeginFrame")?,
            end_frame: get(l, p, "hdEndFrame")?,
            get_error: get(l, p, "hdGetError")?,
            get_error_string: get(l, p, "hdGetErrorString").ok(),
            enable: get(l, p, "hdEnable")?,
            disable: get(l, p, "hdDisable")?,
            is_enabled: get(l, p, "hdIsEnabled")?,
            get_integerv: get(l, p, "hdGetIntegerv")?,
            get_doublev: get(l, p, "hdGetDoublev")?,
            get_string: get(l, p, "hdGetString")?,
            set_doublev: get(l, p, "hdSetDoublev")?,
            check_calibration: get(l, p, "hdCheckCalibration")?,
            update_calibration: get(l, p, "hdUpdateCalibration")?,
            start_scheduler: get(l, p, "hdStartScheduler")?,
            stop_scheduler: get(l, p, "hdStopScheduler")?,
            schedule_asynchronous: get(l, p, "hdScheduleAsynchronous")?,
            unschedule: get(l, p, "hdUnschedule")?,
        };
        tracing::debug!(path = %path, "loaded libHD");
        Ok(Self {
            fns,
            path,
            _library: library,
        })
    }
}

/// The candidates tried when neither a path nor `$TUOHY_LIBHD` is given.
fn default_candidates() -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = LIBRARY_NAMES.iter().map(PathBuf::from).collect();
    if let Some(base) = std::env::var_os("OH_SDK_BASE").filter(|v| !v.is_empty()) {
        let base = PathBuf::from(base);
        out.push(base.join("lib64").join("libHD.so"));
        out.push(base.join("lib").join("libHD.so"));
    }
    out.extend(LIBRARY_DIRS.iter().map(|d| Path::new(d).join("libHD.so")));
    out
}

/// An initialised, calibrated device with force output and the vendor's force limits enabled.
///
/// Dropping it unstarted disables force output and the device.
pub struct TouchDevice {
    lib: Arc<HdLibrary>,
    hhd: Hhd,
    facts: DeviceFacts,
    has_temperature: bool,
    /// Whether dropping this must shut the device down (false once started).
    owns_device: bool,
}

impl std::fmt::Debug for TouchDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TouchDevice")
            .field("hhd", &self.hhd)
            .field("facts", &self.facts)
            .finish_non_exhaustive()
    }
}

impl TouchDevice {
    /// Initialises the device `config_name` (the name given in Touch Setup; `None` for the
    /// default device), reads its facts, enables the vendor's force ramping, max-force clamping
    /// and software force limit and then force output, and checks calibration (updating it if
    /// the device can do so by itself). Refuses to open an uncalibrated device.
    pub fn open(lib: HdLibrary, config_name: Option<&str>) -> Result<Self, TouchError> {
        Self::open_in(Arc::new(lib), config_name)
    }

    /// Opens a second device, `config_name` (its name in Touch Setup), in the same library, as
    /// [`TouchDevice::open`] does: the syringe's Touch beside the needle's, for
    /// [`TouchDevice::start_pair`].
    pub fn open_another(&self, config_name: &str) -> Result<Self, TouchError> {
        Self::open_in(Arc::clone(&self.lib), Some(config_name))
    }

    fn open_in(lib: Arc<HdLibrary>, config_name: Option<&str>) -> Result<Self, TouchError> {
        let hhd = init_device(&lib.fns, config_name)?;
        // hdInitDevice made it current; said again so that nothing below depends on it.
        lib.fns.make_current(hhd);
        let armed = (|| {
            let facts = read_facts(&lib.fns)?;
            enable_force_output(&lib.fns)?;
            ensure_calibrated(&lib.fns)?;
            let has_temperature = probe_temperature(&lib.fns);
            if let Some(stale) = lib.fns.describe_pending() {
                tracing::warn!(errors = %stale, "libHD reported errors while opening the device");
            }
            Ok((facts, has_temperature))
        })();
        match armed {
            Ok((facts, has_temperature)) => Ok(Self {
                lib,
                hhd,
                facts,
                has_temperature,
                owns_device: true,
            }),
            Err(e) => {
                shutdown_devices(&lib.fns, &[hhd]);
                Err(e)
            }
        }
    }

    /// The device's facts.
    pub fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    /// The HD device handle.
    pub fn handle(&self) -> u32 {
        self.hhd
    }

    /// Runs the servo loop inside OpenHaptics' scheduler: one [`Servo::tick`] per servo frame,
    /// the device's clock driving it. The loop stops when the tick says so (a fatal device error:
    /// the returned cell then holds why, set once) or when the handle is stopped.
    pub fn run_servo<C: Clock + 'static>(
        self,
        mut servo: Servo<C>,
    ) -> Result<(RunningTouch, Arc<OnceLock<StopReason>>), TouchError> {
        let reason = Arc::new(OnceLock::new());
        let cell = Arc::clone(&reason);
        let running = self.start(move |frame| go_on(servo.tick(frame), &cell))?;
        Ok((running, reason))
    }

    /// As [`TouchDevice::run_servo`], with `syringe` (the second Touch, which the servo was told
    /// of with [`Servo::hold_syringe_with`]) on the plunger: one [`Servo::tick_pair`] per servo
    /// frame, in the one scheduler callback of [`TouchDevice::start_pair`].
    pub fn run_servo_pair<C: Clock + 'static>(
        self,
        syringe: TouchDevice,
        mut servo: Servo<C>,
    ) -> Result<(RunningTouch, Arc<OnceLock<StopReason>>), TouchError> {
        let reason = Arc::new(OnceLock::new());
        let cell = Arc::clone(&reason);
        let running = self.start_pair(syringe, move |needle, syringe| {
            go_on(servo.tick_pair(needle, syringe), &cell)
        })?;
        Ok((running, reason))
    }

    /// Schedules `tick` at `HD_MAX_SCHEDULER_PRIORITY` and starts the scheduler. `tick` runs once
    /// per servo frame on OpenHaptics' servo thread with a [`TouchFrame`]; it returns true to
    /// continue and false to stop (`HD_CALLBACK_DONE`). A panic in `tick` is caught: zero force
    /// is rendered, the callback stops and [`RunningTouch::panicked`] becomes true.
    pub fn start<F>(self, mut tick: F) -> Result<RunningTouch, TouchError>
    where
        F: FnMut(&mut TouchFrame<'_>) -> bool + Send + 'static,
    {
        self.schedule(None, move |needle, _| tick(needle))
    }

    /// As [`TouchDevice::start`] with two devices in the one callback: `tick` gets this
    /// device's frame and `syringe`'s, each acting on its own device (made current in turn).
    /// Every device has one frame every tick: one `tick` did not read or left open is ended
    /// with zero force. Stopping stops the scheduler once, then turns force output off on both
    /// devices before disabling them (the syringe's first).
    pub fn start_pair<F>(
        self,
        syringe: TouchDevice,
        mut tick: F,
    ) -> Result<RunningTouch, TouchError>
    where
        F: FnMut(&mut TouchFrame<'_>, &mut TouchFrame<'_>) -> bool + Send + 'static,
    {
        if !Arc::ptr_eq(&self.lib, &syringe.lib) {
            return Err(TouchError::Scheduler {
                code: HD_INVALID_OPERATION,
                message: "the two devices were opened in different libHD instances; open the \
                          second with TouchDevice::open_another"
                    .into(),
            });
        }
        self.schedule(Some(syringe), move |needle, syringe| {
            syringe.is_some_and(|syringe| tick(needle, syringe))
        })
    }

    fn schedule<F>(
        mut self,
        mut syringe: Option<TouchDevice>,
        tick: F,
    ) -> Result<RunningTouch, TouchError>
    where
        F: FnMut(&mut TouchFrame<'_>, Option<&mut TouchFrame<'_>>) -> bool + Send + 'static,
    {
        let fns = self.lib.fns;
        let shared = Arc::new(Shared {
            running: AtomicBool::new(true),
            panicked: AtomicBool::new(false),
            frames: AtomicU64::new(0),
        });
        let ctx = Box::new(CallbackCtx {
            lib: Arc::clone(&self.lib),
            needle: Framed::of(&self, syringe.as_ref().map(|_| "the needle's Touch")),
            syringe: syringe
                .as_ref()
                .map(|s| Framed::of(s, Some("the syringe's Touch"))),
            shared: Arc::clone(&shared),
            finished: false,
            tick,
        });
        let ctx = CtxBox {
            ptr: Box::into_raw(ctx).cast::<c_void>(),
            free: free_ctx::<F>,
        };
        if let Some(stale) = fns.describe_pending() {
            tracing::warn!(errors = %stale, "libHD reported errors before scheduling");
        }
        // SAFETY: `trampoline::<F>` has the `HDSchedulerCallback` signature and expects a
        // `CallbackCtx<F>`, which `ctx.ptr` is; the box is freed only after the scheduler is
        // stopped and the callback unscheduled (or here, if scheduling failed).
        let handle = unsafe {
            (fns.schedule_asynchronous)(trampoline::<F>, ctx.ptr, HD_MAX_SCHEDULER_PRIORITY)
        };
        if let Some(e) = fns.pop_error() {
            let message = scheduler_message(&fns, "hdScheduleAsynchronous", &e);
            // SAFETY: the callback was not scheduled and the scheduler has not been started by
            // us, so nothing else holds the pointer.
            unsafe { ctx.free() };
            return Err(TouchError::Scheduler {
                code: e.error_code,
                message,
            });
        }
        // SAFETY: `hdStartScheduler()` takes nothing (hdScheduler.h).
        unsafe { (fns.start_scheduler)() };
        if let Some(e) = fns.pop_error() {
            let message = scheduler_message(&fns, "hdStartScheduler", &e);
            // SAFETY: plain HD calls; stopping and unscheduling guarantee the callback is no
            // longer running or scheduled before its context is freed.
            unsafe {
                (fns.stop_scheduler)();
                (fns.unschedule)(handle);
                ctx.free();
            }
            fns.drain_errors();
            return Err(TouchError::Scheduler {
                code: e.error_code,
                message,
            });
        }
        let syringe = syringe.as_mut().map(|s| {
            s.owns_device = false;
            (s.hhd, s.facts.clone())
        });
        match &syringe {
            Some((_, f)) => tracing::info!(
                model = %self.facts.model,
                syringe_model = %f.model,
                "OpenHaptics servo loop started with two devices"
            ),
            None => tracing::info!(model = %self.facts.model, "OpenHaptics servo loop started"),
        }
        self.owns_device = false;
        Ok(RunningTouch {
            lib: Arc::clone(&self.lib),
            hhd: self.hhd,
            facts: self.facts.clone(),
            syringe,
            handle,
            ctx: Some(ctx),
            shared,
        })
    }
}

/// Whether the loop goes on after a tick's outcome; the first reason to stop is kept in `cell`.
fn go_on(outcome: TickOutcome, cell: &OnceLock<StopReason>) -> bool {
    match outcome {
        TickOutcome::Continue => true,
        TickOutcome::Stop(why) => {
            let _first = cell.set(why).is_ok();
            false
        }
    }
}

impl Drop for TouchDevice {
    fn drop(&mut self) {
        if self.owns_device {
            shutdown_devices(&self.lib.fns, &[self.hhd]);
        }
    }
}

/// `hdInitDevice`, retried while the device is `HD_DEVICE_ALREADY_INITIATED`.
fn init_device(fns: &HdFns, config_name: Option<&str>) -> Result<Hhd, TouchError> {
    let name = config_name
        .map(CString::new)
        .transpose()
        .map_err(|_| TouchError::Init {
            code: HD_INVALID_VALUE,
            message: "the device name contains a NUL byte; use the name given in Touch Setup"
                .into(),
        })?;
    let name_ptr = name.as_ref().map_or(HD_DEFAULT_DEVICE, |n| n.as_ptr());
    let shown = config_name.unwrap_or("the default device");
    if let Some(stale) = fns.describe_pending() {
        tracing::debug!(errors = %stale, "stale libHD errors before hdInitDevice");
    }
    for attempt in 1..=INIT_ATTEMPTS {
        // SAFETY: `hdInitDevice(HDstring)` takes null (`HD_DEFAULT_DEVICE`) or a NUL-terminated
        // name; `name` outlives the call.
        let hhd = unsafe { (fns.init_device)(name_ptr) };
        let error = fns.pop_error();
        fns.drain_errors();
        match error {
            None if hhd != HD_INVALID_HANDLE => {
                tracing::debug!(hhd, attempt, device = shown, "hdInitDevice succeeded");
                return Ok(hhd);
            }
            None => {
                return Err(TouchError::Init {
                    code: HD_INVALID_HANDLE,
                    message: format!(
                        "hdInitDevice({shown}) returned HD_INVALID_HANDLE without an error. {}",
                        config_hint(shown)
                    ),
                });
            }
            Some(e) if e.error_code == HD_DEVICE_ALREADY_INITIATED && attempt < INIT_ATTEMPTS => {
                tracing::warn!(attempt, "hdInitDevice: device already initiated; retrying");
                std::thread::sleep(INIT_RETRY_DELAY);
            }
            Some(e) => {
                if hhd != HD_INVALID_HANDLE && e.error_code != HD_DEVICE_ALREADY_INITIATED {
                    fns.disable_device(hhd);
                    fns.drain_errors();
                }
                return Err(TouchError::Init {
                    code: e.error_code,
                    message: init_message(fns, &e, shown, attempt),
                });
            }
        }
    }
    unreachable!("the last attempt always returns")
}

/// What to do about a failed `hdInitDevice`.
fn init_message(fns: &HdFns, e: &HdErrorInfo, shown: &str, attempts: u32) -> String {
    let what = fns.describe(e);
    match e.error_code {
        HD_DEVICE_ALREADY_INITIATED => format!(
            "{what}, {attempts} attempts: another program (Touch Setup, Touch Diagnostic, another \
             tuohy) or an earlier device in this one holds {shown}; close it and try again"
        ),
        HD_INVALID_LICENSE => format!(
            "{what}: OpenHaptics has no valid licence on this machine; install the OpenHaptics \
             (Developer or Academic edition) licence and try again"
        ),
        _ => format!("{what}. {}", config_hint(shown)),
    }
}

/// How to make a device reachable.
fn config_hint(shown: &str) -> String {
    format!(
        "Check that {shown} is powered and plugged in; pair it with Touch_Setup (or \
         Touch_HeadlessSetup) so its configuration is saved under $GTDD_HOME/config; make sure \
         GTDD_HOME is set in this environment (e.g. /usr/share/3DSystems) and that /dev/ttyACM* \
         is readable and writable by you (join the dialout group). `tuohy doctor` checks each step"
    )
}

fn scheduler_message(fns: &HdFns, call: &str, e: &HdErrorInfo) -> String {
    format!(
        "{call}: {}; another haptics program may be running its servo loop, close it and try \
         again",
        fns.describe(e)
    )
}

/// Runs `f` (one HD read) and turns any error it raised into [`TouchError::Facts`].
fn checked<T>(fns: &HdFns, what: &str, f: impl FnOnce() -> T) -> Result<T, TouchError> {
    let v = f();
    match fns.describe_pending() {
        None => Ok(v),
        Some(e) => Err(TouchError::Facts {
            message: format!("reading {what}: {e}"),
        }),
    }
}

/// Reads the device's facts; no number is assumed.
fn read_facts(fns: &HdFns) -> Result<DeviceFacts, TouchError> {
    let model = checked(fns, "HD_DEVICE_MODEL_TYPE", || {
        fns.get_string(HD_DEVICE_MODEL_TYPE)
    })?;
    let serial = checked(fns, "HD_DEVICE_SERIAL_NUMBER", || {
        fns.get_string(HD_DEVICE_SERIAL_NUMBER)
    })?;
    let double = |pname: HdEnum, what: &str| {
        checked(fns, what, || {
            let mut v = [f64::NAN];
            fns.get_doubles(pname, &mut v);
            v[0]
        })
    };
    let max_force = double(HD_NOMINAL_MAX_FORCE, "HD_NOMINAL_MAX_FORCE")?;
    let continuous = double(
        HD_NOMINAL_MAX_CONTINUOUS_FORCE,
        "HD_NOMINAL_MAX_CONTINUOUS_FORCE",
    )?;
    let stiffness = double(HD_NOMINAL_MAX_STIFFNESS, "HD_NOMINAL_MAX_STIFFNESS")?;
    let damping = double(HD_NOMINAL_MAX_DAMPING, "HD_NOMINAL_MAX_DAMPING")?;
    let workspace = checked(fns, "HD_USABLE_WORKSPACE_DIMENSIONS", || {
        let mut w = [f64::NAN; 6];
        fns.get_doubles(HD_USABLE_WORKSPACE_DIMENSIONS, &mut w);
        w
    })?;
    let dof_in = checked(fns, "HD_INPUT_DOF", || fns.get_integer(HD_INPUT_DOF))?;
    let dof_out = checked(fns, "HD_OUTPUT_DOF", || fns.get_integer(HD_OUTPUT_DOF))?;

    let bad = |what: &str, v: String| TouchError::Facts {
        message: format!(
            "the device reports {what} = {v}; reinstall the Touch driver or try Touch_Diagnostic"
        ),
    };
    for (what, v, positive) in [
        ("HD_NOMINAL_MAX_FORCE", max_force, true),
        ("HD_NOMINAL_MAX_CONTINUOUS_FORCE", continuous, true),
        ("HD_NOMINAL_MAX_STIFFNESS", stiffness, false),
        ("HD_NOMINAL_MAX_DAMPING", damping, false),
    ] {
        if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
            return Err(bad(what, v.to_string()));
        }
    }
    if workspace.iter().any(|v| !v.is_finite()) || (0..3).any(|i| workspace[i] >= workspace[i + 3])
    {
        return Err(bad(
            "HD_USABLE_WORKSPACE_DIMENSIONS",
            format!("{workspace:?}"),
        ));
    }
    let dof = |what: &str, v: HdInt| u8::try_from(v).map_err(|_| bad(what, v.to_string()));
    let facts = DeviceFacts {
        backend: "touch",
        model: if model.is_empty() {
            "unknown".into()
        } else {
            model
        },
        serial: if serial.is_empty() {
            "unknown".into()
        } else {
            serial
        },
        nominal_max_force_n: max_force,
        max_continuous_force_n: continuous,
        max_stiffness_n_per_mm: stiffness,
        max_damping_n_s_per_mm: damping,
        workspace_min_mm: Vector3::new(workspace[0], workspace[1], workspace[2]),
        workspace_max_mm: Vector3::new(workspace[3], workspace[4], workspace[5]),
        dof_in: dof("HD_INPUT_DOF", dof_in)?,
        dof_out: dof("HD_OUTPUT_DOF", dof_out)?,
        owns_clock: true,
    };
    tracing::info!(
        model = %facts.model,
        serial = %facts.serial,
        max_force_n = facts.nominal_max_force_n,
        max_continuous_force_n = facts.max_continuous_force_n,
        max_stiffness_n_per_mm = facts.max_stiffness_n_per_mm,
        max_damping_n_s_per_mm = facts.max_damping_n_s_per_mm,
        workspace_min_mm = ?facts.workspace_min_mm.as_slice(),
        workspace_max_mm = ?facts.workspace_max_mm.as_slice(),
        dof_in = facts.dof_in,
        dof_out = facts.dof_out,
        "OpenHaptics device"
    );
    Ok(facts)
}

/// The capabilities enabled before arming, in order: the vendor's limits, then force output.
const ARMING_CAPABILITIES: [(HdEnum, &str); 4] = [
    (HD_MAX_FORCE_CLAMPING, "HD_MAX_FORCE_CLAMPING"),
    (HD_SOFTWARE_FORCE_LIMIT, "HD_SOFTWARE_FORCE_LIMIT"),
    (HD_FORCE_RAMPING, "HD_FORCE_RAMPING"),
    (HD_FORCE_OUTPUT, "HD_FORCE_OUTPUT"),
];

/// Keeps the vendor's force clamping on and enables force output.
fn enable_force_output(fns: &HdFns) -> Result<(), TouchError> {
    for (cap, capability) in ARMING_CAPABILITIES {
        fns.enable_cap(cap);
        if let Some(e) = fns.describe_pending() {
            return Err(TouchError::Capability {
                capability,
                message: e,
            });
        }
        if !fns.is_cap_enabled(cap) {
            return Err(TouchError::Capability {
                capability,
                message: "hdIsEnabled still reports it disabled; check the device with \
                          Touch_Diagnostic"
                    .into(),
            });
        }
    }
    Ok(())
}

/// The message for a device that needs the user to calibrate it.
fn manual_calibration_message() -> String {
    "the device needs calibrating by hand: put the stylus in the inkwell (the Touch's stylus \
     holder), wait a moment and start again (Touch_Diagnostic can also calibrate it)"
        .into()
}

/// Refuses unless `hdCheckCalibration` says `HD_CALIBRATION_OK`, updating it once if the device
/// can do so itself.
fn ensure_calibrated(fns: &HdFns) -> Result<(), TouchError> {
    let check = || -> Result<HdEnum, TouchError> {
        let status = fns.check_calibration();
        match fns.describe_pending() {
            None => Ok(status),
            Some(e) => Err(TouchError::Calibration {
                status,
                message: format!("hdCheckCalibration failed: {e}"),
            }),
        }
    };
    let refuse = |status: HdEnum, after_update: bool| -> TouchError {
        let message = match status {
            HD_CALIBRATION_NEEDS_MANUAL_INPUT => manual_calibration_message(),
            HD_CALIBRATION_NEEDS_UPDATE if after_update => {
                "calibration still needs an update after hdUpdateCalibration: put the stylus in \
                 the inkwell and start again, or calibrate with Touch_Diagnostic"
                    .into()
            }
            other => format!(
                "hdCheckCalibration returned an unknown status 0x{other:04x}; calibrate with \
                 Touch_Diagnostic"
            ),
        };
        TouchError::Calibration { status, message }
    };
    match check()? {
        HD_CALIBRATION_OK => Ok(()),
        HD_CALIBRATION_NEEDS_UPDATE => {
            let supported = fns.get_integer(HD_CALIBRATION_STYLE);
            fns.drain_errors();
            // As OpenHaptics' Calibration example: auto over inkwell over encoder reset.
            let style = [
                HD_CALIBRATION_AUTO,
                HD_CALIBRATION_INKWELL,
                HD_CALIBRATION_ENCODER_RESET,
            ]
            .into_iter()
            .find(|s| supported & s != 0)
            .ok_or_else(|| TouchError::Calibration {
                status: HD_CALIBRATION_NEEDS_UPDATE,
                message: format!(
                    "calibration needs an update but the device reports no calibration style \
                     (HD_CALIBRATION_STYLE = {supported}); calibrate with Touch_Diagnostic"
                ),
            })?;
            tracing::info!(style, "updating the device's calibration");
            // SAFETY: `hdUpdateCalibration(HDenum style)` with a style the device supports.
            unsafe { (fns.update_calibration)(style as HdEnum) };
            if let Some(e) = fns.describe_pending() {
                return Err(TouchError::Calibration {
                    status: HD_CALIBRATION_NEEDS_UPDATE,
                    message: format!("hdUpdateCalibration failed: {e}"),
                });
            }
            match check()? {
                HD_CALIBRATION_OK => Ok(()),
                status => Err(refuse(status, true)),
            }
        }
        status => Err(refuse(status, false)),
    }
}

/// Whether the device reports `HD_MOTOR_TEMPERATURE` (read each frame only if it does).
fn probe_temperature(fns: &HdFns) -> bool {
    let mut t = [f64::NAN; 6];
    fns.get_doubles(HD_MOTOR_TEMPERATURE, &mut t);
    match fns.describe_pending() {
        None => true,
        Some(e) => {
            tracing::info!(error = %e, "the device does not report motor temperature");
            false
        }
    }
}

/// Turns force output off on each device, in order, then disables them in the reverse order
/// (the last opened first); logs and returns the errors. Every step is taken.
fn shutdown_devices(fns: &HdFns, hhds: &[Hhd]) -> Vec<String> {
    let mut errors = Vec::new();
    for &hhd in hhds {
        fns.make_current(hhd);
        fns.disable_cap(HD_FORCE_OUTPUT);
        if let Some(e) = fns.describe_pending() {
            errors.push(format!("hdDisable(HD_FORCE_OUTPUT) on device {hhd}: {e}"));
        }
    }
    for &hhd in hhds.iter().rev() {
        fns.disable_device(hhd);
        if let Some(e) = fns.describe_pending() {
            errors.push(format!("hdDisableDevice({hhd}): {e}"));
        }
    }
    for e in &errors {
        tracing::warn!(error = %e, "shutting the device down");
    }
    errors
}

/// State shared between the servo callback and [`RunningTouch`].
struct Shared {
    running: AtomicBool,
    panicked: AtomicBool,
    frames: AtomicU64,
}

/// One device's per-frame state on the servo thread.
struct FrameState {
    /// Its handle: every frame call makes it current first.
    hhd: Hhd,
    /// Whether an HD frame is open (begun, not yet ended).
    in_frame: bool,
    /// Whether this tick has begun a frame on it (a device left without one gets a zero frame).
    framed: bool,
    tick: u64,
}

/// One device of the servo callback: what its [`TouchFrame`] is made of.
struct Framed {
    facts: DeviceFacts,
    has_temperature: bool,
    state: FrameState,
    /// Which device, in its fatal errors' messages when there are two.
    role: Option<&'static str>,
}

impl Framed {
    fn of(device: &TouchDevice, role: Option<&'static str>) -> Self {
        Self {
            facts: device.facts.clone(),
            has_temperature: device.has_temperature,
            state: FrameState {
                hhd: device.hhd,
                in_frame: false,
                framed: false,
                tick: 0,
            },
            role,
        }
    }

    fn frame<'a>(&'a mut self, fns: &'a HdFns) -> TouchFrame<'a> {
        TouchFrame {
            fns,
            facts: &self.facts,
            has_temperature: self.has_temperature,
            state: &mut self.state,
            role: self.role,
        }
    }
}

/// What the servo callback's `pUserData` points at.
struct CallbackCtx<F> {
    lib: Arc<HdLibrary>,
    needle: Framed,
    /// The second device, on the syringe's plunger, if there is one.
    syringe: Option<Framed>,
    shared: Arc<Shared>,
    finished: bool,
    tick: F,
}

/// The boxed `CallbackCtx<F>`, type-erased.
struct CtxBox {
    ptr: *mut c_void,
    free: unsafe fn(*mut c_void),
}

impl CtxBox {
    /// Frees the context.
    ///
    /// # Safety
    /// The callback must not be running or scheduled any more.
    unsafe fn free(self) {
        // SAFETY: `free` is `free_ctx::<F>` for the `F` `ptr` was boxed with; the caller
        // guarantees no other user.
        unsafe { (self.free)(self.ptr) }
    }
}

// SAFETY: the context holds an `F: Send`, `Arc`s of `Send + Sync` data and plain values; it is
// touched by the servo thread only while scheduled and by the owner only after that.
unsafe impl Send for CtxBox {}

/// # Safety
/// `ptr` must come from `Box::<CallbackCtx<F>>::into_raw` and have no other user.
unsafe fn free_ctx<F>(ptr: *mut c_void) {
    // SAFETY: as the function's contract.
    drop(unsafe { Box::from_raw(ptr.cast::<CallbackCtx<F>>()) });
}

/// Renders zero force on the frame's device and ends the frame, beginning one if none is open.
fn zero_force_frame(fns: &HdFns, frame: &mut FrameState) {
    let zero = [0.0f64; 3];
    fns.make_current(frame.hhd);
    // SAFETY: HD frame calls on the servo thread with the device's own handle, made current;
    // `hdSetDoublev(HD_CURRENT_FORCE, ..)` reads 3 doubles from `zero`.
    unsafe {
        if !frame.in_frame {
            (fns.begin_frame)(frame.hhd);
        }
        (fns.set_doublev)(HD_CURRENT_FORCE, zero.as_ptr());
        (fns.end_frame)(frame.hhd);
    }
    frame.in_frame = false;
    frame.framed = true;
}

/// After a tick: a frame left open is ended with zero force, and a device this tick gave no
/// frame gets one of zero force (the syringe's, when the needle's read failed).
fn end_tick(fns: &HdFns, frame: &mut FrameState) {
    if frame.in_frame || !frame.framed {
        zero_force_frame(fns, frame);
    }
    frame.framed = false;
    frame.tick += 1;
}

/// Runs `f` on the needle's frame state, then the syringe's.
fn each_device(
    needle: &mut Framed,
    syringe: &mut Option<Framed>,
    mut f: impl FnMut(&mut FrameState),
) {
    f(&mut needle.state);
    if let Some(s) = syringe {
        f(&mut s.state);
    }
}

/// The `HDSchedulerCallback` that runs the tick.
///
/// # Safety
/// `user_data` must be the `CallbackCtx<F>` given to `hdScheduleAsynchronous` by
/// [`TouchDevice::start`] or [`TouchDevice::start_pair`].
unsafe extern "C" fn trampoline<F>(user_data: *mut c_void) -> HdCallbackCode
where
    F: FnMut(&mut TouchFrame<'_>, Option<&mut TouchFrame<'_>>) -> bool,
{
    if user_data.is_null() {
        return HD_CALLBACK_DONE;
    }
    // SAFETY: `user_data` is the live `CallbackCtx<F>` start() scheduled; OpenHaptics calls it
    // from its one servo thread, never concurrently, and it is freed only after the scheduler
    // is stopped and the callback unscheduled.
    let ctx = unsafe { &mut *user_data.cast::<CallbackCtx<F>>() };
    if ctx.finished {
        return HD_CALLBACK_DONE;
    }
    let CallbackCtx {
        lib,
        needle,
        syringe,
        shared,
        finished,
        tick,
    } = ctx;
    let fns = &lib.fns;
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        let mut n = needle.frame(fns);
        match syringe.as_mut() {
            Some(s) => tick(&mut n, Some(&mut s.frame(fns))),
            None => tick(&mut n, None),
        }
    }));
    shared.frames.fetch_add(1, Ordering::Relaxed);
    match outcome {
        Ok(go_on) => {
            // A frame read but not written (e.g. after a read error) renders nothing.
            each_device(needle, syringe, |frame| end_tick(fns, frame));
            if go_on {
                return HD_CALLBACK_CONTINUE;
            }
            // Stopping: whatever the last frame rendered, one more frame of zero force.
            each_device(needle, syringe, |frame| zero_force_frame(fns, frame));
        }
        Err(payload) => {
            each_device(needle, syringe, |frame| {
                zero_force_frame(fns, frame);
                frame.tick += 1;
            });
            for _ in 0..ERROR_DRAIN_LIMIT {
                if fns.pop_error().is_none() {
                    break;
                }
            }
            shared.panicked.store(true, Ordering::SeqCst);
            // A payload's destructor may itself panic; never let that cross into C.
            let _ = catch_unwind(AssertUnwindSafe(move || drop(payload)));
        }
    }
    *finished = true;
    shared.running.store(false, Ordering::SeqCst);
    HD_CALLBACK_DONE
}

/// One servo frame of one device on OpenHaptics' servo thread: [`Device::read`] makes the
/// device current, begins its HD frame and reads the stylus; [`Device::write`] makes it current
/// again, renders the force, ends the frame and classifies errors.
pub struct TouchFrame<'a> {
    fns: &'a HdFns,
    facts: &'a DeviceFacts,
    has_temperature: bool,
    state: &'a mut FrameState,
    role: Option<&'static str>,
}

impl TouchFrame<'_> {
    /// This tick's number, from 0 at the first servo tick.
    pub fn tick_index(&self) -> u64 {
        self.state.tick
    }

    /// Whether an HD frame is open (read without write yet).
    pub fn in_frame(&self) -> bool {
        self.state.in_frame
    }

    /// The HD handle of this frame's device.
    pub fn handle(&self) -> u32 {
        self.state.hhd
    }

    /// This frame's errors, a fatal one naming the device when there are two (allocating only
    /// then).
    fn errors(&self) -> Result<(), DeviceError> {
        self.fns.frame_errors().map_err(|e| match (e, self.role) {
            (DeviceError::Fatal(m), Some(role)) => DeviceError::Fatal(format!("{role}: {m}")),
            (e, _) => e,
        })
    }
}

impl Device for TouchFrame<'_> {
    fn facts(&self) -> &DeviceFacts {
        self.facts
    }

    fn read(&mut self, _t_ns: u64) -> Result<DeviceState, DeviceError> {
        let fns = self.fns;
        fns.make_current(self.state.hhd);
        if !self.state.in_frame {
            // SAFETY: HD frame calls on the servo thread with the device's own handle
            // (hdDevice.h).
            unsafe { (fns.begin_frame)(self.state.hhd) };
            self.state.in_frame = true;
            self.state.framed = true;
        }
        let mut m = [0.0f64; 16];
        fns.get_doubles(HD_CURRENT_TRANSFORM, &mut m);
        let mut v = [0.0f64; 3];
        fns.get_doubles(HD_CURRENT_VELOCITY, &mut v);
        let buttons = fns.get_integer(HD_CURRENT_BUTTONS);
        let motor_temperature = if self.has_temperature {
            let mut t = [f64::NAN; 6];
            fns.get_doubles(HD_MOTOR_TEMPERATURE, &mut t);
            t.into_iter().filter(|x| x.is_finite()).reduce(f64::max)
        } else {
            None
        };
        self.errors()?;
        state_from(&m, &v, buttons, motor_temperature)
    }

    fn write(&mut self, force_n: Vector3<f64>) -> Result<(), DeviceError> {
        if !self.state.in_frame {
            return Err(DeviceError::Fatal(
                "TouchFrame::write without a read in this frame".into(),
            ));
        }
        let finite = force_n.iter().all(|x| x.is_finite());
        let f = if finite {
            [force_n.x, force_n.y, force_n.z]
        } else {
            [0.0; 3]
        };
        self.fns.make_current(self.state.hhd);
        // SAFETY: `hdSetDoublev(HD_CURRENT_FORCE, ..)` reads 3 doubles from `f` and acts on the
        // device just made current; `hdEndFrame` closes the frame `read` began, with the same
        // handle.
        unsafe {
            (self.fns.set_doublev)(HD_CURRENT_FORCE, f.as_ptr());
            (self.fns.end_frame)(self.state.hhd);
        }
        self.state.in_frame = false;
        self.errors()?;
        if finite {
            Ok(())
        } else {
            Err(DeviceError::Force("non-finite force; rendered zero"))
        }
    }
}

/// Builds the stylus state from `HD_CURRENT_TRANSFORM` (column-major, mm),
/// `HD_CURRENT_VELOCITY`, `HD_CURRENT_BUTTONS` and the hottest motor.
fn state_from(
    m: &[f64; 16],
    v: &[f64; 3],
    buttons: HdInt,
    motor_temperature: Option<f64>,
) -> Result<DeviceState, DeviceError> {
    if m.iter().chain(v.iter()).any(|x| !x.is_finite()) {
        return Err(DeviceError::Fatal(format!(
            "the device reported a non-finite stylus state (transform {m:?}, velocity {v:?})"
        )));
    }
    // Column-major: element (row r, column c) is m[4c + r].
    let r = Matrix3::new(m[0], m[4], m[8], m[1], m[5], m[9], m[2], m[6], m[10]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let rotation = UnitQuaternion::new_normalize(q.into_inner());
    if !rotation.coords.iter().all(|x| x.is_finite()) {
        return Err(DeviceError::Fatal(format!(
            "the device reported a transform with no rotation ({m:?})"
        )));
    }
    let mut b = 0u8;
    if buttons & HD_DEVICE_BUTTON_1 != 0 {
        b |= crate::device::BUTTON_1;
    }
    if buttons & HD_DEVICE_BUTTON_2 != 0 {
        b |= crate::device::BUTTON_2;
    }
    Ok(DeviceState {
        position_mm: Vector3::new(m[12], m[13], m[14]),
        rotation,
        velocity_mm_s: Vector3::new(v[0], v[1], v[2]),
        buttons: b,
        motor_temperature,
    })
}

/// The servo loop running in OpenHaptics' scheduler. Dropping it stops it as [`Self::stop`].
pub struct RunningTouch {
    lib: Arc<HdLibrary>,
    hhd: Hhd,
    facts: DeviceFacts,
    /// The syringe's device, when two run in the callback: its handle and facts.
    syringe: Option<(Hhd, DeviceFacts)>,
    handle: HdSchedulerHandle,
    ctx: Option<CtxBox>,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for RunningTouch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunningTouch")
            .field("hhd", &self.hhd)
            .field("syringe_hhd", &self.syringe.as_ref().map(|s| s.0))
            .field("running", &self.is_running())
            .field("panicked", &self.panicked())
            .field("frames", &self.frames())
            .finish_non_exhaustive()
    }
}

impl RunningTouch {
    /// Whether the tick panicked (the panic was caught, zero force rendered, the callback
    /// stopped).
    pub fn panicked(&self) -> bool {
        self.shared.panicked.load(Ordering::SeqCst)
    }

    /// Whether the callback is still scheduled (it has not returned `HD_CALLBACK_DONE` and the
    /// loop has not been stopped).
    pub fn is_running(&self) -> bool {
        self.shared.running.load(Ordering::SeqCst)
    }

    /// How many servo ticks have run.
    pub fn frames(&self) -> u64 {
        self.shared.frames.load(Ordering::Relaxed)
    }

    /// The device's facts (the needle's, when there are two).
    pub fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    /// The syringe's device's facts, when it runs in the callback too.
    pub fn syringe_facts(&self) -> Option<&DeviceFacts> {
        self.syringe.as_ref().map(|s| &s.1)
    }

    /// Stops in order: stop the scheduler, unschedule the callback, disable force output (on
    /// each device), disable the device (the syringe's, then the needle's). Every step is taken
    /// even if one reports an error.
    pub fn stop(mut self) -> Result<(), TouchError> {
        let errors = self.shutdown();
        if errors.is_empty() {
            Ok(())
        } else {
            Err(TouchError::Shutdown {
                message: errors.join("; "),
            })
        }
    }

    fn shutdown(&mut self) -> Vec<String> {
        let Some(ctx) = self.ctx.take() else {
            return Vec::new();
        };
        let fns = &self.lib.fns;
        let mut errors = Vec::new();
        // SAFETY: `hdStopScheduler()` takes nothing; it returns once the servo thread has
        // stopped calling callbacks.
        unsafe { (fns.stop_scheduler)() };
        if let Some(e) = fns.describe_pending() {
            errors.push(format!("hdStopScheduler: {e}"));
        }
        let finished_itself = !self.shared.running.load(Ordering::SeqCst);
        // SAFETY: `hdUnschedule(HDSchedulerHandle)` with the handle hdScheduleAsynchronous gave.
        unsafe { (fns.unschedule)(self.handle) };
        if let Some(e) = fns.describe_pending() {
            // Unscheduling a callback that already returned DONE may be reported; it is moot.
            if finished_itself {
                tracing::debug!(error = %e, "hdUnschedule of a finished callback");
            } else {
                errors.push(format!("hdUnschedule: {e}"));
            }
        }
        self.shared.running.store(false, Ordering::SeqCst);
        // SAFETY: the scheduler is stopped and the callback unscheduled: nothing calls it again.
        unsafe { ctx.free() };
        let devices = [Some(self.hhd), self.syringe.as_ref().map(|s| s.0)];
        let devices: Vec<Hhd> = devices.into_iter().flatten().collect();
        errors.extend(shutdown_devices(fns, &devices));
        if self.panicked() {
            tracing::error!(
                "the servo tick panicked; zero force was rendered and the loop stopped"
            );
        }
        tracing::info!(frames = self.frames(), "OpenHaptics servo loop stopped");
        errors
    }
}

impl Drop for RunningTouch {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transform_translation_and_rotation() {
        // 90 degrees about +X: y -> z, z -> -y. Column-major.
        let m = [
            1.0, 0.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, -1.0, 0.0, 0.0, //
            12.0, -34.0, 56.0, 1.0,
        ];
        let s = state_from(&m, &[1.0, 2.0, 3.0], 3, Some(0.5)).unwrap();
        assert_eq!(s.position_mm, Vector3::new(12.0, -34.0, 56.0));
        let y = s.rotation * Vector3::y();
        assert!((y - Vector3::z()).norm() < 1e-12, "{y}");
        assert!((s.direction() - Vector3::y()).norm() < 1e-12);
        assert_eq!(s.buttons, crate::device::BUTTON_1 | crate::device::BUTTON_2);
        assert_eq!(s.velocity_mm_s, Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(s.motor_temperature, Some(0.5));
    }

    #[test]
    fn force_errors_are_the_0x02_block() {
        for code in [0x200, 0x201, 0x202, 0x203, 0x204] {
            assert!(is_force_error(code));
        }
        for code in [0x0, 0x100, 0x300, 0x302, 0x304, 0x402, 0x501, 0x600] {
            assert!(!is_force_error(code));
        }
    }
}
