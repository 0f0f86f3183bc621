//! The OpenHaptics backend against a fake libHD (`tests/fake_hd/fake_hd.c`, compiled here with
//! the system C compiler): call order, facts, the 1 kHz servo callback, forces, error classes,
//! panics, retries, calibration, missing libraries, the doctor, and two devices (the needle's
//! and the syringe's) in one callback.
//!
//! Each test loads its own copy of the fake (a separate file, so a separate instance with its
//! own state) and so the tests run in parallel.

#![allow(unsafe_code)] // calling the fake's fake_hd_* control functions
#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::HashMap;
use std::ffi::{CString, c_char, c_double, c_int, c_long, c_uint};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use libloading::Library;
use nalgebra::Vector3;
use tuohy_haptics::device::{BUTTON_1, BUTTON_2, Device, DeviceError, DeviceFacts, DeviceState};
use tuohy_haptics::touch::ffi::*;
use tuohy_haptics::touch::{CheckStatus, HdLibrary, TouchDevice, TouchError, TouchFrame, doctor};

// ---------------------------------------------------------------------------------------------
// Counting the servo thread's allocations

thread_local! {
    /// Set on a thread whose allocations are counted.
    static WATCH: Cell<bool> = const { Cell::new(false) };
}
static WATCHED_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

struct Counting;

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if WATCH.try_with(Cell::get).unwrap_or(false) {
            WATCHED_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract is passed on as it is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

// ---------------------------------------------------------------------------------------------
// Building and loading the fake

/// Compiles the fake once per set of `defines`, returning the built library.
fn build(defines: &[&str]) -> PathBuf {
    static BUILT: OnceLock<Mutex<HashMap<String, PathBuf>>> = OnceLock::new();
    let key = defines.join(" ");
    let mut built = BUILT.get_or_init(Default::default).lock().unwrap();
    if let Some(p) = built.get(&key) {
        return p.clone();
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fake_hd/fake_hd.c");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("fake_hd")
        .join(format!("build{}", key.replace(['-', '=', ' '], "_")));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("libHD.so");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Command::new(&cc)
        .args(["-shared", "-fPIC", "-O2", "-pthread", "-Wall"])
        .args(defines)
        .arg(&src)
        .arg("-o")
        .arg(&out)
        .arg("-lm")
        .status()
        .unwrap_or_else(|e| {
            panic!(
                "the C compiler `{cc}` could not be run ({e}): the touch tests compile a fake \
                 libHD from {}; install a C compiler (e.g. apt-get install gcc) or set CC",
                src.display()
            )
        });
    assert!(
        status.success(),
        "`{cc}` failed to compile {}",
        src.display()
    );
    built.insert(key, out.clone());
    out
}

/// One test's private copy of the fake libHD, with its control functions for one of its devices
/// (the default device, or the second one: [`Fake::syringe`]).
struct Fake {
    path: PathBuf,
    lib: Arc<Library>,
    /// The device the per-device control functions act on: 0 (the default), 1 ("Syringe").
    dev: c_int,
}

fn fake(test: &str) -> Fake {
    fake_variant(test, &[])
}

fn fake_variant(test: &str, defines: &[&str]) -> Fake {
    let built = build(defines);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("fake_hd")
        .join(test);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("libHD.so");
    let _ = std::fs::remove_file(&path);
    std::fs::copy(built, &path).unwrap();
    // SAFETY: the fake is our own C library with no initialisers.
    let lib = Arc::new(unsafe { Library::new(&path) }.unwrap());
    Fake { path, lib, dev: 0 }
}

macro_rules! control {
    ($self:ident, $name:literal, fn($($t:ty),* $(,)?) $(-> $r:ty)?) => {{
        // SAFETY: the fake exports `$name` with exactly this C signature (fake_hd.c).
        let f = unsafe { $self.lib.get::<unsafe extern "C" fn($($t),*) $(-> $r)?>($name) }
            .unwrap();
        *f
    }};
}

// SAFETY (for every `unsafe` call below): the control functions take plain values or pointers
// to buffers of the documented size, which the callers provide.
impl Fake {
    /// The same fake's second device, configured as "Syringe".
    fn syringe(&self) -> Fake {
        Fake {
            path: self.path.clone(),
            lib: Arc::clone(&self.lib),
            dev: 1,
        }
    }

    fn hd(&self) -> HdLibrary {
        HdLibrary::load(Some(&self.path)).unwrap()
    }

    fn open(&self) -> TouchDevice {
        TouchDevice::open(self.hd(), None).unwrap()
    }

    fn call_log(&self) -> String {
        let f = control!(self, "fake_hd_call_log", fn(*mut c_char, usize) -> usize);
        let mut buf = vec![0u8; 1 << 16];
        let n = unsafe { f(buf.as_mut_ptr().cast(), buf.len()) };
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[allow(clippy::too_many_arguments)]
    fn set_facts(
        &self,
        model: &str,
        serial: &str,
        max_force: f64,
        max_continuous: f64,
        stiffness: f64,
        damping: f64,
        workspace: [f64; 6],
        dof: (c_int, c_int),
    ) {
        let f = control!(
            self,
            "fake_hd_set_facts",
            fn(
                c_int,
                *const c_char,
                *const c_char,
                c_double,
                c_double,
                c_double,
                c_double,
                *const c_double,
                c_int,
                c_int,
            )
        );
        let (m, s) = (CString::new(model).unwrap(), CString::new(serial).unwrap());
        unsafe {
            f(
                self.dev,
                m.as_ptr(),
                s.as_ptr(),
                max_force,
                max_continuous,
                stiffness,
                damping,
                workspace.as_ptr(),
                dof.0,
                dof.1,
            )
        }
    }

    fn set_temperature(&self, t: [f64; 6], supported: bool) {
        let f = control!(
            self,
            "fake_hd_set_temperature",
            fn(c_int, *const c_double, c_int)
        );
        unsafe { f(self.dev, t.as_ptr(), c_int::from(supported)) }
    }

    fn set_poses(&self, poses: &[([f64; 16], [f64; 3], c_int)]) {
        let f = control!(
            self,
            "fake_hd_set_poses",
            fn(c_int, *const c_double, *const c_double, *const c_int, c_int)
        );
        let m: Vec<f64> = poses.iter().flat_map(|p| p.0).collect();
        let v: Vec<f64> = poses.iter().flat_map(|p| p.1).collect();
        let b: Vec<c_int> = poses.iter().map(|p| p.2).collect();
        unsafe {
            f(
                self.dev,
                m.as_ptr(),
                v.as_ptr(),
                b.as_ptr(),
                poses.len() as c_int,
            )
        }
    }

    fn fail_init(&self, code: u32, times: c_int) {
        let f = control!(self, "fake_hd_fail_init", fn(c_uint, c_int));
        unsafe { f(code, times) }
    }

    fn set_calibration(&self, status: u32, after_update: u32, styles: c_int) {
        let f = control!(
            self,
            "fake_hd_set_calibration",
            fn(c_int, c_uint, c_uint, c_int)
        );
        unsafe { f(self.dev, status, after_update, styles) }
    }

    fn error_at_frame(&self, code: u32, frame: c_long) {
        let f = control!(self, "fake_hd_error_at_frame", fn(c_int, c_uint, c_long));
        unsafe { f(self.dev, code, frame) }
    }

    fn fail_schedule(&self, code: u32) {
        let f = control!(self, "fake_hd_fail_schedule", fn(c_uint));
        unsafe { f(code) }
    }

    fn fail_start(&self, code: u32) {
        let f = control!(self, "fake_hd_fail_start", fn(c_uint));
        unsafe { f(code) }
    }

    /// A value of the whole library (its scheduler, error stack, init calls).
    fn global(&self, name: &str) -> c_int {
        // SAFETY: every `fake_hd_*` queried through here is `int fake_hd_x(void)` (fake_hd.c).
        let f = unsafe { self.lib.get::<unsafe extern "C" fn() -> c_int>(name) }.unwrap();
        unsafe { f() }
    }

    /// A value of this device.
    fn int(&self, name: &str) -> c_int {
        // SAFETY: every `fake_hd_*` queried through here is `int fake_hd_x(int dev)`.
        let f = unsafe { self.lib.get::<unsafe extern "C" fn(c_int) -> c_int>(name) }.unwrap();
        unsafe { f(self.dev) }
    }

    fn long(&self, name: &str) -> c_long {
        // SAFETY: every `fake_hd_*` queried through here is `long fake_hd_x(int dev)`.
        let f = unsafe { self.lib.get::<unsafe extern "C" fn(c_int) -> c_long>(name) }.unwrap();
        unsafe { f(self.dev) }
    }

    fn double(&self, name: &str) -> f64 {
        // SAFETY: every `fake_hd_*` queried through here is `double fake_hd_x(int dev)`.
        let f = unsafe {
            self.lib
                .get::<unsafe extern "C" fn(c_int) -> c_double>(name)
        }
        .unwrap();
        unsafe { f(self.dev) }
    }

    fn is_enabled(&self, cap: u32) -> bool {
        let f = control!(self, "fake_hd_is_enabled", fn(c_int, c_uint) -> c_int);
        unsafe { f(self.dev, cap) != 0 }
    }

    fn last_priority(&self) -> u32 {
        let f = control!(self, "fake_hd_last_priority", fn() -> c_uint);
        unsafe { f() }
    }

    fn frames(&self) -> c_long {
        self.long("fake_hd_frames")
    }

    fn force_count(&self) -> c_long {
        self.long("fake_hd_force_count")
    }

    /// The forces rendered in frames `first..first + n`.
    fn forces(&self, first: c_long, n: c_long) -> Vec<Vector3<f64>> {
        let f = control!(
            self,
            "fake_hd_forces",
            fn(c_int, c_long, c_long, *mut c_double) -> c_long
        );
        let mut buf = vec![0.0; 3 * n as usize];
        let got = unsafe { f(self.dev, first, n, buf.as_mut_ptr()) };
        buf.chunks(3)
            .take(got as usize)
            .map(|c| Vector3::new(c[0], c[1], c[2]))
            .collect()
    }
}

fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    cond()
}

/// Asserts that `lines` appear in `log` in this order (other lines may come between).
fn assert_in_order(log: &str, lines: &[&str]) {
    let mut rest = log.lines();
    for want in lines {
        assert!(
            rest.any(|l| l == *want),
            "`{want}` missing or out of order in the call log:\n{log}"
        );
    }
}

/// A tick that reads and writes zero force, forever.
fn idle(frame: &mut TouchFrame<'_>) -> bool {
    if frame.read(0).is_ok() {
        let _ = frame.write(Vector3::zeros());
    }
    true
}

const IDENTITY: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

// ---------------------------------------------------------------------------------------------
// Tests

#[test]
fn open_start_stop_call_the_hd_api_in_order() {
    let f = fake("call_order");
    let device = f.open();
    for cap in [
        HD_FORCE_OUTPUT,
        HD_MAX_FORCE_CLAMPING,
        HD_FORCE_RAMPING,
        HD_SOFTWARE_FORCE_LIMIT,
    ] {
        assert!(f.is_enabled(cap), "capability 0x{cap:04x} not enabled");
    }
    let running = device.start(idle).unwrap();
    assert!(wait_until(Duration::from_secs(2), || running.frames() >= 20));
    assert!(running.is_running());
    running.stop().unwrap();

    assert_in_order(
        &f.call_log(),
        &[
            "hdInitDevice(HD_DEFAULT_DEVICE) @0",
            "hdEnable(HD_MAX_FORCE_CLAMPING) @0",
            "hdEnable(HD_SOFTWARE_FORCE_LIMIT) @0",
            "hdEnable(HD_FORCE_RAMPING) @0",
            "hdEnable(HD_FORCE_OUTPUT) @0",
            "hdCheckCalibration @0",
            "hdScheduleAsynchronous(priority=65535)",
            "hdStartScheduler",
            "hdStopScheduler",
            "hdUnschedule",
            "hdDisable(HD_FORCE_OUTPUT) @0",
            "hdDisableDevice @0",
        ],
    );
    assert_eq!(f.last_priority(), u32::from(HD_MAX_SCHEDULER_PRIORITY));
    assert_eq!(f.global("fake_hd_scheduler_running"), 0);
    assert_eq!(f.global("fake_hd_scheduled"), 0);
    assert_eq!(f.int("fake_hd_initialised"), 0);
    assert_eq!(f.int("fake_hd_in_frame"), 0);
    assert!(!f.is_enabled(HD_FORCE_OUTPUT));
    assert_eq!(f.global("fake_hd_pending_errors"), 0, "{}", f.call_log());
}

#[test]
fn facts_are_the_devices_own() {
    let f = fake("facts");
    f.set_facts(
        "Fake Touch 2.7",
        "SN-31337",
        2.7,
        0.61,
        0.93,
        0.0041,
        [-101.0, -52.0, -43.0, 99.0, 58.0, 47.0],
        (6, 3),
    );
    let device = f.open();
    let expected = DeviceFacts {
        backend: "touch",
        model: "Fake Touch 2.7".into(),
        serial: "SN-31337".into(),
        nominal_max_force_n: 2.7,
        max_continuous_force_n: 0.61,
        max_stiffness_n_per_mm: 0.93,
        max_damping_n_s_per_mm: 0.0041,
        workspace_min_mm: Vector3::new(-101.0, -52.0, -43.0),
        workspace_max_mm: Vector3::new(99.0, 58.0, 47.0),
        dof_in: 6,
        dof_out: 3,
        owns_clock: true,
    };
    assert_eq!(device.facts(), &expected);
    let running = device.start(|frame| {
        assert_eq!(Device::facts(frame).nominal_max_force_n, 2.7);
        idle(frame)
    });
    let running = running.unwrap();
    assert_eq!(running.facts(), &expected);
    assert!(wait_until(Duration::from_secs(2), || running.frames() >= 3));
    assert!(!running.panicked());
    running.stop().unwrap();
}

#[test]
fn servo_callback_runs_at_1_khz() {
    let f = fake("rate");
    let ticks = Arc::new(AtomicU64::new(0));
    let counter = Arc::clone(&ticks);
    let running = f
        .open()
        .start(move |frame| {
            counter.fetch_add(1, Ordering::Relaxed);
            idle(frame)
        })
        .unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let (t0, f0) = (ticks.load(Ordering::Relaxed), f.frames());
    std::thread::sleep(Duration::from_millis(300));
    let (t1, f1) = (ticks.load(Ordering::Relaxed), f.frames());
    running.stop().unwrap();
    let n = t1 - t0;
    assert!((200..=400).contains(&n), "{n} ticks in 300 ms");
    assert!(
        (200..=400).contains(&(f1 - f0)),
        "{} frames in 300 ms",
        f1 - f0
    );
}

#[test]
fn forces_written_in_the_tick_are_rendered() {
    let f = fake("forces");
    let force = |i: u64| Vector3::new(0.01 * i as f64, -0.02 * i as f64, 0.5);
    let running = f
        .open()
        .start(move |frame| {
            let i = frame.tick_index();
            frame.read(0).unwrap();
            frame.write(force(i)).unwrap();
            i < 99
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    assert_eq!(running.frames(), 100);
    // The 100 forces the tick wrote, then the zero frame that always ends a stop.
    assert_eq!(f.force_count(), 101);
    let rendered = f.forces(0, 101);
    let mut expected: Vec<_> = (0..100).map(force).collect();
    expected.push(Vector3::zeros());
    assert_eq!(rendered, expected);
    assert!((f.double("fake_hd_max_force_norm") - force(99).norm()).abs() < 1e-12);
    assert_eq!(
        f.global("fake_hd_scheduled"),
        0,
        "DONE unschedules the callback"
    );
    assert!(!running.panicked());
    running.stop().unwrap();
}

#[test]
fn the_servo_path_allocates_nothing() {
    let f = fake("no_allocation");
    // A force error in the middle: its path must not allocate either.
    f.error_at_frame(HD_WARM_MOTORS, 100);
    let running = f
        .open()
        .start(|frame| {
            // Watch from the first tick on: read, write and the trampoline between ticks.
            WATCH.with(|w| w.set(true));
            let s = frame.read(0).unwrap();
            let written = frame.write(s.velocity_mm_s * -0.001);
            assert!(
                written.is_ok() || matches!(written, Err(DeviceError::Force("HD_WARM_MOTORS")))
            );
            frame.tick_index() < 199
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    assert_eq!(f.force_count(), 201, "200 ticks and the closing zero frame");
    assert_eq!(WATCHED_ALLOCATIONS.load(Ordering::SeqCst), 0);
}

#[test]
fn the_vendors_max_force_clamp_is_on() {
    let f = fake("clamp");
    f.set_facts(
        "Fake",
        "1",
        2.7,
        0.9,
        1.0,
        0.002,
        [-1.0, -1.0, -1.0, 1.0, 1.0, 1.0],
        (6, 3),
    );
    let running = f
        .open()
        .start(|frame| {
            frame.read(0).unwrap();
            frame.write(Vector3::new(10.0, 0.0, 0.0)).unwrap();
            frame.tick_index() < 4
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    assert_eq!(f.double("fake_hd_max_requested_force_norm"), 10.0);
    assert!((f.double("fake_hd_max_force_norm") - 2.7).abs() < 1e-12);
    assert!((f.forces(0, 1)[0] - Vector3::new(2.7, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn read_builds_the_stylus_state() {
    let f = fake("read");
    // 90 degrees about +X (y -> z, z -> -y), column-major, tip at (12, -34, 56) mm.
    let rotated = [
        1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 12.0, -34.0, 56.0, 1.0,
    ];
    let mut moved = IDENTITY;
    moved[12..15].copy_from_slice(&[1.0, 2.0, 3.0]);
    f.set_poses(&[
        (
            rotated,
            [1.0, -2.0, 3.5],
            HD_DEVICE_BUTTON_1 | HD_DEVICE_BUTTON_2,
        ),
        (moved, [0.0, 0.0, 0.0], HD_DEVICE_BUTTON_2),
    ]);
    f.set_temperature([0.1, 0.7, 0.2, 0.3, 0.0, 0.0], true);
    let states: Arc<Mutex<Vec<DeviceState>>> = Arc::default();
    let seen = Arc::clone(&states);
    let running = f
        .open()
        .start(move |frame| {
            let s = frame.read(0).unwrap();
            frame.write(Vector3::zeros()).unwrap();
            seen.lock().unwrap().push(s);
            frame.tick_index() < 1
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    let states = states.lock().unwrap();
    assert_eq!(states.len(), 2);
    let s = &states[0];
    assert_eq!(s.position_mm, Vector3::new(12.0, -34.0, 56.0));
    assert!((s.rotation * Vector3::y() - Vector3::z()).norm() < 1e-12);
    assert!(
        (s.direction() - Vector3::y()).norm() < 1e-12,
        "-Z maps to +Y"
    );
    assert_eq!(s.velocity_mm_s, Vector3::new(1.0, -2.0, 3.5));
    assert_eq!(s.buttons, BUTTON_1 | BUTTON_2);
    assert_eq!(s.motor_temperature, Some(0.7));
    let s = &states[1];
    assert_eq!(s.position_mm, Vector3::new(1.0, 2.0, 3.0));
    assert!(s.rotation.angle() < 1e-12);
    assert_eq!(s.buttons, BUTTON_2);
}

#[test]
fn missing_motor_temperature_reads_none() {
    let f = fake("no_temperature");
    f.set_temperature([0.0; 6], false);
    let states: Arc<Mutex<Vec<DeviceState>>> = Arc::default();
    let seen = Arc::clone(&states);
    let running = f
        .open()
        .start(move |frame| {
            let s = frame.read(0).unwrap();
            frame.write(Vector3::zeros()).unwrap();
            seen.lock().unwrap().push(s);
            frame.tick_index() < 2
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    let states = states.lock().unwrap();
    assert_eq!(states.len(), 3);
    assert!(states.iter().all(|s| s.motor_temperature.is_none()));
}

type Seen = Arc<Mutex<Vec<(u64, DeviceError)>>>;

/// Starts a tick that records every read or write error with its tick, stopping on Fatal.
fn record_errors(f: &Fake) -> (tuohy_haptics::touch::RunningTouch, Seen) {
    let seen: Seen = Arc::default();
    let errors = Arc::clone(&seen);
    let running = f
        .open()
        .start(move |frame| {
            let i = frame.tick_index();
            let result = frame
                .read(0)
                .and_then(|_| frame.write(Vector3::new(0.0, 0.1, 0.0)));
            match result {
                Ok(()) => true,
                Err(e) => {
                    let fatal = matches!(e, DeviceError::Fatal(_));
                    errors.lock().unwrap().push((i, e));
                    !fatal
                }
            }
        })
        .unwrap();
    (running, seen)
}

#[test]
fn a_force_error_is_force_and_a_comm_error_is_fatal() {
    let f = fake("error_classes");
    f.error_at_frame(HD_EXCEEDED_MAX_FORCE, 20);
    f.error_at_frame(HD_WARM_MOTORS, 25);
    f.error_at_frame(HD_COMM_ERROR, 40);
    let (running, seen) = record_errors(&f);
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 3, "{seen:?}");
    let (i, DeviceError::Force(m)) = &seen[0] else {
        panic!("{seen:?}")
    };
    assert_eq!(*i, 20);
    assert_eq!(*m, "HD_EXCEEDED_MAX_FORCE");
    assert!(matches!(&seen[1], (25, DeviceError::Force(m)) if m.contains("HD_WARM_MOTORS")));
    assert!(matches!(&seen[2], (40, DeviceError::Fatal(m)) if m.contains("HD_COMM_ERROR")));
    assert_eq!(
        f.frames(),
        42,
        "the tick stopped at the fatal error, then one zero frame"
    );
    assert_eq!(f.forces(f.force_count() - 1, 1)[0], Vector3::zeros());
}

#[test]
fn a_fatal_error_outranks_a_force_error_in_the_same_frame() {
    let f = fake("fatal_outranks");
    f.error_at_frame(HD_EXCEEDED_MAX_VELOCITY, 7);
    f.error_at_frame(HD_DEVICE_FAULT, 7);
    f.error_at_frame(HD_SCHEDULER_FULL, 300); // never reached
    let (running, seen) = record_errors(&f);
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 1, "{seen:?}");
    assert!(
        matches!(&seen[0], (7, DeviceError::Fatal(m)) if m.contains("HD_DEVICE_FAULT") && m.contains("1 more")),
        "{seen:?}"
    );
}

#[test]
fn a_panic_in_the_tick_is_caught_and_renders_zero_force() {
    let f = fake("panic_after_read");
    let running = f
        .open()
        .start(|frame| {
            frame.read(0).unwrap();
            if frame.tick_index() == 10 {
                panic!("deliberate panic in the servo tick (expected by this test)");
            }
            frame.write(Vector3::new(0.3, 0.0, 0.0)).unwrap();
            true
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    assert!(running.panicked());
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(f.frames(), 11, "the callback stopped after the panic");
    assert_eq!(f.force_count(), 11);
    let forces = f.forces(9, 2);
    assert_eq!(forces, vec![Vector3::new(0.3, 0.0, 0.0), Vector3::zeros()]);
    assert_eq!(f.int("fake_hd_in_frame"), 0, "the frame was ended");
    assert_eq!(f.global("fake_hd_scheduled"), 0);
    running.stop().unwrap();
    assert_eq!(f.int("fake_hd_initialised"), 0);
}

#[test]
fn a_panic_before_read_still_renders_zero_force() {
    let f = fake("panic_before_read");
    let running = f
        .open()
        .start(|frame| {
            if frame.tick_index() == 5 {
                panic!("deliberate panic before read (expected by this test)");
            }
            frame.read(0).unwrap();
            frame.write(Vector3::new(0.0, 0.0, -0.4)).unwrap();
            true
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    assert!(running.panicked());
    assert_eq!(f.frames(), 6);
    assert_eq!(f.forces(5, 1), vec![Vector3::zeros()]);
    running.stop().unwrap();
}

#[test]
fn already_initiated_is_retried() {
    let f = fake("retry");
    f.fail_init(HD_DEVICE_ALREADY_INITIATED, 2);
    let device = f.open();
    assert_eq!(f.global("fake_hd_init_calls"), 3);
    drop(device);
    assert_eq!(
        f.int("fake_hd_initialised"),
        0,
        "dropping an unstarted device disables it"
    );

    let f = fake("retry_exhausted");
    f.fail_init(HD_DEVICE_ALREADY_INITIATED, 100);
    let e = TouchDevice::open(f.hd(), None).unwrap_err();
    let TouchError::Init { code, message } = &e else {
        panic!("{e}")
    };
    assert_eq!(*code, HD_DEVICE_ALREADY_INITIATED);
    assert!(message.contains("5 attempts"), "{message}");
    assert_eq!(f.global("fake_hd_init_calls"), 5);
}

#[test]
fn init_errors_say_what_to_do() {
    let f = fake("licence");
    f.fail_init(HD_INVALID_LICENSE, 1);
    let e = TouchDevice::open(f.hd(), Some("Left Touch")).unwrap_err();
    assert!(matches!(e, TouchError::Init { code: 0x600, .. }), "{e}");
    assert!(e.to_string().contains("licence"), "{e}");
    assert!(f.call_log().contains("hdInitDevice(Left Touch)"));

    let f = fake("no_config");
    f.fail_init(HD_COMM_CONFIG_ERROR, 1);
    let e = TouchDevice::open(f.hd(), None).unwrap_err().to_string();
    for hint in [
        "HD_COMM_CONFIG_ERROR",
        "Touch_Setup",
        "GTDD_HOME",
        "/dev/ttyACM",
        "dialout",
    ] {
        assert!(e.contains(hint), "`{hint}` missing from: {e}");
    }
}

#[test]
fn calibration_needing_the_inkwell_refuses_to_open() {
    let f = fake("calibration_manual");
    f.set_calibration(
        HD_CALIBRATION_NEEDS_MANUAL_INPUT,
        HD_CALIBRATION_OK,
        HD_CALIBRATION_INKWELL,
    );
    let e = TouchDevice::open(f.hd(), None).unwrap_err();
    assert!(
        matches!(&e, TouchError::Calibration { status: HD_CALIBRATION_NEEDS_MANUAL_INPUT, message } if message.contains("inkwell")),
        "{e}"
    );
    assert_eq!(
        f.int("fake_hd_initialised"),
        0,
        "a refused device is disabled again"
    );
    assert!(!f.call_log().contains("hdScheduleAsynchronous"));
}

#[test]
fn calibration_needing_an_update_is_updated_with_the_supported_style() {
    let f = fake("calibration_update");
    f.set_calibration(
        HD_CALIBRATION_NEEDS_UPDATE,
        HD_CALIBRATION_OK,
        HD_CALIBRATION_INKWELL | HD_CALIBRATION_ENCODER_RESET,
    );
    let _device = f.open();
    assert_eq!(f.int("fake_hd_last_update_style"), HD_CALIBRATION_INKWELL);
    assert_in_order(
        &f.call_log(),
        &[
            "hdCheckCalibration @0",
            "hdUpdateCalibration(4) @0",
            "hdCheckCalibration @0",
        ],
    );

    let f = fake("calibration_update_fails");
    f.set_calibration(
        HD_CALIBRATION_NEEDS_UPDATE,
        HD_CALIBRATION_NEEDS_MANUAL_INPUT,
        HD_CALIBRATION_AUTO | HD_CALIBRATION_INKWELL,
    );
    let e = TouchDevice::open(f.hd(), None).unwrap_err();
    assert_eq!(f.int("fake_hd_last_update_style"), HD_CALIBRATION_AUTO);
    assert!(e.to_string().contains("inkwell"), "{e}");
}

#[test]
fn a_missing_library_lists_what_was_tried() {
    let missing = Path::new("/nonexistent/tuohy/libHD.so");
    let e = HdLibrary::load(Some(missing)).unwrap_err();
    let TouchError::LibraryNotFound { tried } = &e else {
        panic!("{e}")
    };
    assert_eq!(tried.len(), 1);
    assert!(
        tried[0].contains("/nonexistent/tuohy/libHD.so"),
        "{tried:?}"
    );
    assert!(e.to_string().contains("TUOHY_LIBHD"), "{e}");

    // The search list, unless this machine has OpenHaptics or points TUOHY_LIBHD somewhere.
    if std::env::var_os("TUOHY_LIBHD").is_none() {
        match HdLibrary::load(None) {
            Ok(lib) => eprintln!("a real libHD is installed at {}", lib.path()),
            Err(TouchError::LibraryNotFound { tried }) => {
                for want in [
                    "libHD.so (",
                    "libHD.so.3.4 (",
                    "/usr/lib/libHD.so (",
                    "/opt/OpenHaptics/Developer/3.4-0/lib64/libHD.so (",
                ] {
                    assert!(
                        tried.iter().any(|t| t.starts_with(want)),
                        "{want} not in {tried:?}"
                    );
                }
            }
            Err(e) => eprintln!("libHD found but unusable: {e}"),
        }
    }

    // A file that is not a library.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fake_hd/not_a_library");
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("libHD.so");
    std::fs::write(&junk, b"not an ELF file").unwrap();
    let e = HdLibrary::load(Some(&junk)).unwrap_err();
    assert!(
        matches!(&e, TouchError::LibraryLoad { path, .. } if path == &junk),
        "{e}"
    );
}

#[test]
fn a_library_without_an_hd_function_is_refused() {
    let f = fake_variant("missing_symbol", &["-DFAKE_HD_OMIT_END_FRAME"]);
    let e = HdLibrary::load(Some(&f.path)).unwrap_err();
    assert!(
        matches!(
            &e,
            TouchError::MissingSymbol {
                symbol: "hdEndFrame",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn scheduler_errors_fail_start_and_shut_the_device_down() {
    let f = fake("schedule_full");
    f.fail_schedule(HD_SCHEDULER_FULL);
    let e = f.open().start(idle).unwrap_err();
    assert!(
        matches!(
            e,
            TouchError::Scheduler {
                code: HD_SCHEDULER_FULL,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(f.int("fake_hd_initialised"), 0);
    assert_eq!(f.global("fake_hd_scheduled"), 0);

    let f = fake("start_fails");
    f.fail_start(HD_TIMER_ERROR);
    let e = f.open().start(idle).unwrap_err();
    assert!(
        matches!(
            e,
            TouchError::Scheduler {
                code: HD_TIMER_ERROR,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(
        f.global("fake_hd_scheduled"),
        0,
        "unscheduled after the failed start"
    );
    assert_eq!(f.int("fake_hd_initialised"), 0);
    assert_eq!(f.frames(), 0);
}

#[test]
fn dropping_the_running_loop_stops_it() {
    let f = fake("drop_running");
    let running = f.open().start(idle).unwrap();
    assert!(wait_until(Duration::from_secs(2), || running.frames() >= 5));
    drop(running);
    assert_eq!(f.global("fake_hd_scheduler_running"), 0);
    assert_eq!(f.int("fake_hd_initialised"), 0);
    assert_in_order(
        &f.call_log(),
        &[
            "hdStopScheduler",
            "hdUnschedule",
            "hdDisable(HD_FORCE_OUTPUT) @0",
            "hdDisableDevice @0",
        ],
    );
}

#[test]
fn doctor_passes_the_library_device_and_calibration() {
    let f = fake("doctor");
    f.set_facts(
        "Doctor's Touch",
        "D-1",
        3.3,
        0.88,
        1.26,
        0.0023,
        [-80.0, -60.0, -35.0, 80.0, 60.0, 35.0],
        (6, 3),
    );
    let checks = doctor(Some(&f.path), None);
    let get = |name: &str| {
        checks
            .iter()
            .find(|c| c.name == name)
            .unwrap_or_else(|| panic!("no `{name}` check in {checks:?}"))
    };
    let lib = get("libHD");
    assert_eq!(lib.status, CheckStatus::Ok, "{lib}");
    assert!(lib.message.contains(&f.path.display().to_string()), "{lib}");
    let init = get("device initialises");
    assert_eq!(init.status, CheckStatus::Ok, "{init}");
    assert!(
        init.message.contains("Doctor's Touch") && init.message.contains("3.3 N"),
        "{init}"
    );
    assert_eq!(get("calibration").status, CheckStatus::Ok);
    for name in [
        "device configuration",
        "device permissions",
        "Touch driver library",
    ] {
        assert!(!get(name).message.is_empty());
    }
    assert_eq!(
        f.int("fake_hd_initialised"),
        0,
        "the doctor disables the device again"
    );
    assert!(
        !f.call_log().contains("hdEnable(HD_FORCE_OUTPUT)"),
        "no forces from the doctor"
    );

    let f = fake("doctor_inkwell");
    f.set_calibration(
        HD_CALIBRATION_NEEDS_MANUAL_INPUT,
        HD_CALIBRATION_OK,
        HD_CALIBRATION_INKWELL,
    );
    let checks = doctor(Some(&f.path), None);
    let cal = checks.iter().find(|c| c.name == "calibration").unwrap();
    assert_eq!(cal.status, CheckStatus::Fail);
    assert!(cal.message.contains("inkwell"), "{cal}");

    let checks = doctor(Some(Path::new("/nonexistent/libHD.so")), None);
    assert!(
        checks
            .iter()
            .filter(|c| ["libHD", "device initialises", "calibration"].contains(&c.name))
            .all(|c| c.status == CheckStatus::Fail),
        "{checks:?}"
    );
}

#[test]
fn doctor_checks_the_syringes_touch_by_its_name() {
    let f = fake("doctor_pair");
    f.syringe().set_facts(
        "Syringe Touch",
        "S-9",
        2.5,
        0.7,
        0.9,
        0.002,
        [-70.0, -50.0, -30.0, 70.0, 50.0, 30.0],
        (6, 3),
    );
    let checks = doctor(Some(&f.path), Some("Syringe"));
    let get = |checks: &[tuohy_haptics::touch::Check], name: &str| {
        checks
            .iter()
            .find(|c| c.name == name)
            .cloned()
            .unwrap_or_else(|| panic!("no `{name}` check in {checks:?}"))
    };
    assert_eq!(get(&checks, "device initialises").status, CheckStatus::Ok);
    let init = get(&checks, "syringe device initialises");
    assert_eq!(init.status, CheckStatus::Ok, "{init}");
    assert!(
        init.message
            .starts_with("`Syringe`: Syringe Touch (serial S-9): 2.5 N peak"),
        "{init}"
    );
    assert_eq!(get(&checks, "syringe calibration").status, CheckStatus::Ok);
    for d in [&f, &f.syringe()] {
        assert_eq!(d.int("fake_hd_initialised"), 0, "the doctor disables both");
    }
    assert!(!f.call_log().contains("hdEnable(HD_FORCE_OUTPUT)"));

    let f = fake("doctor_pair_inkwell");
    f.syringe().set_calibration(
        HD_CALIBRATION_NEEDS_MANUAL_INPUT,
        HD_CALIBRATION_OK,
        HD_CALIBRATION_INKWELL,
    );
    let checks = doctor(Some(&f.path), Some("Syringe"));
    assert_eq!(get(&checks, "calibration").status, CheckStatus::Ok);
    let cal = get(&checks, "syringe calibration");
    assert_eq!(cal.status, CheckStatus::Fail);
    assert!(
        cal.message.starts_with("`Syringe`: ") && cal.message.contains("inkwell"),
        "{cal}"
    );

    let f = fake("doctor_pair_unknown");
    let checks = doctor(Some(&f.path), Some("Left Syringe"));
    assert_eq!(get(&checks, "device initialises").status, CheckStatus::Ok);
    let init = get(&checks, "syringe device initialises");
    assert_eq!(init.status, CheckStatus::Fail);
    assert!(
        init.message.starts_with("`Left Syringe`: ")
            && init.message.contains("HD_COMM_CONFIG_ERROR"),
        "{init}"
    );
    assert_eq!(
        get(&checks, "syringe calibration").status,
        CheckStatus::Fail
    );
    assert_eq!(f.int("fake_hd_initialised"), 0);

    let checks = doctor(Some(Path::new("/nonexistent/libHD.so")), Some("Syringe"));
    for name in ["syringe device initialises", "syringe calibration"] {
        assert_eq!(get(&checks, name).status, CheckStatus::Fail);
    }
}

#[test]
fn the_servo_loop_runs_in_the_scheduler_and_renders_within_the_devices_limit() {
    use tuohy_haptics::clock::MonotonicClock;
    use tuohy_haptics::servo::{Servo, ServoConfig};
    use tuohy_model::{
        Influences, Model, ModelConfig, Needle, Params, Patient, ScaledStack, Terms, TipType,
    };

    let f = fake("servo_loop");
    // The stylus comes down through the skin along -z at 20 mm/s, 1 mm per 50 frames.
    let poses: Vec<([f64; 16], [f64; 3], c_int)> = (0..1500)
        .map(|i| {
            let mut m = [0.0; 16];
            m[0] = 1.0;
            m[5] = 1.0;
            m[10] = 1.0;
            m[15] = 1.0;
            m[14] = 5.0 - 0.02 * i as f64;
            (m, [0.0, 0.0, -20.0], 0)
        })
        .collect();
    f.set_poses(&poses);
    let device = f.open();
    let facts = device.facts().clone();
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.7, 30.0).unwrap());
    let config = ModelConfig {
        needle: Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 1,
        false_lor: false,
        max_stable_stiffness_n_per_mm: facts.max_stiffness_n_per_mm,
    };
    let model = Model::training(&p, stack, config).unwrap();
    let (servo, mut ch) =
        Servo::new(MonotonicClock, model, &facts, ServoConfig::default()).unwrap();
    let (running, reason) = device.run_servo(servo).unwrap();
    std::thread::sleep(Duration::from_millis(1700));
    running.stop().unwrap();
    assert!(reason.get().is_none(), "stopped by us, not by the tick");
    let mut samples = Vec::new();
    while let Ok(s) = ch.samples.pop() {
        samples.push(s);
    }
    assert!(samples.len() > 1200, "{} samples", samples.len());
    let deepest = samples.iter().map(|s| s.model.depth_mm).fold(0.0, f64::max);
    assert!(deepest > 24.0, "{deepest}");
    let rendered = f.forces(0, f.force_count().min(4096));
    let max = rendered.iter().map(|v| v.norm()).fold(0.0, f64::max);
    assert!(
        max > 0.5 && max <= facts.nominal_max_force_n + 1e-9,
        "max rendered {max} N, limit {}",
        facts.nominal_max_force_n
    );
    assert!(
        samples
            .iter()
            .any(|s| s.model.events.has(tuohy_model::Events::PUNCTURE))
    );
}

#[test]
fn a_fatal_error_in_the_servo_loop_is_reported_and_ends_on_zero_force() {
    use tuohy_haptics::clock::MonotonicClock;
    use tuohy_haptics::servo::{Servo, ServoConfig, StopReason};
    use tuohy_model::{
        Influences, Model, ModelConfig, Needle, Params, Patient, ScaledStack, Terms, TipType,
    };

    let f = fake("servo_fatal");
    f.error_at_frame(HD_COMM_ERROR, 30);
    let device = f.open();
    let facts = device.facts().clone();
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.7, 30.0).unwrap());
    let config = ModelConfig {
        needle: Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 1,
        false_lor: false,
        max_stable_stiffness_n_per_mm: facts.max_stiffness_n_per_mm,
    };
    let model = Model::training(&p, stack, config).unwrap();
    let (servo, _ch) = Servo::new(MonotonicClock, model, &facts, ServoConfig::default()).unwrap();
    let (running, reason) = device.run_servo(servo).unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    assert!(
        matches!(reason.get(), Some(StopReason::DeviceFailed(m)) if m.contains("HD_COMM_ERROR")),
        "{:?}",
        reason.get()
    );
    let n = f.force_count();
    assert_eq!(
        f.forces(n - 1, 1)[0],
        Vector3::zeros(),
        "the last frame renders zero"
    );
    running.stop().unwrap();
}

// ---------------------------------------------------------------------------------------------
// Two devices: the needle's Touch and the syringe's, in one scheduler callback

impl Fake {
    fn log_servo_ticks(&self, ticks: c_long) {
        let f = control!(self, "fake_hd_log_servo_ticks", fn(c_long));
        unsafe { f(ticks) }
    }

    /// The needle's device (the default one) and the syringe's ("Syringe"), both open.
    fn open_pair(&self) -> (TouchDevice, TouchDevice) {
        let needle = self.open();
        let syringe = needle.open_another("Syringe").unwrap();
        (needle, syringe)
    }
}

/// The calls logged after the line `from` up to (not including) the line `to`.
fn log_between(log: &str, from: &str, to: &str) -> Vec<String> {
    log.lines()
        .skip_while(|l| *l != from)
        .skip(1)
        .take_while(|l| *l != to)
        .map(str::to_owned)
        .collect()
}

/// A pair tick that reads both and renders `needle` and `syringe` newtons along x, forever.
fn idle_pair(needle: &mut TouchFrame<'_>, syringe: &mut TouchFrame<'_>) -> bool {
    if needle.read(0).is_ok() && syringe.read(0).is_ok() {
        let _ = needle.write(Vector3::zeros());
        let _ = syringe.write(Vector3::zeros());
    }
    true
}

#[test]
fn a_second_device_opens_by_its_name_with_its_own_handle_and_facts() {
    let f = fake("pair_open");
    f.syringe().set_facts(
        "Fake Touch (syringe)",
        "SYR-2",
        2.5,
        0.7,
        0.9,
        0.002,
        [-70.0, -50.0, -30.0, 70.0, 50.0, 30.0],
        (6, 3),
    );
    let (needle, syringe) = f.open_pair();
    assert_ne!(needle.handle(), syringe.handle());
    assert_eq!(syringe.facts().model, "Fake Touch (syringe)");
    assert_eq!(syringe.facts().nominal_max_force_n, 2.5);
    assert_eq!(
        needle.facts().nominal_max_force_n,
        3.3,
        "the needle keeps its own"
    );
    for d in [&f, &f.syringe()] {
        assert_eq!(d.int("fake_hd_initialised"), 1);
        assert!(d.is_enabled(HD_FORCE_OUTPUT) && d.is_enabled(HD_MAX_FORCE_CLAMPING));
    }
    let log = f.call_log();
    assert_in_order(
        &log,
        &[
            "hdInitDevice(HD_DEFAULT_DEVICE) @0",
            "hdEnable(HD_FORCE_OUTPUT) @0",
            "hdInitDevice(Syringe) @1",
            "hdMakeCurrentDevice @1",
            "hdGetDoublev(0x2603) @1",
            "hdEnable(HD_FORCE_OUTPUT) @1",
            "hdCheckCalibration @1",
        ],
    );
    drop(syringe);
    assert_eq!(f.syringe().int("fake_hd_initialised"), 0);
    assert_eq!(
        f.int("fake_hd_initialised"),
        1,
        "closing the syringe's device leaves the needle's"
    );
    drop(needle);
    assert_eq!(f.int("fake_hd_initialised"), 0);
    assert_eq!(f.global("fake_hd_pending_errors"), 0, "{}", f.call_log());
}

#[test]
fn a_name_the_library_does_not_know_is_a_clear_refusal() {
    let f = fake("pair_unknown_name");
    let needle = f.open();
    let e = needle.open_another("Left Syringe").unwrap_err();
    assert!(
        matches!(
            &e,
            TouchError::Init {
                code: HD_COMM_CONFIG_ERROR,
                ..
            }
        ),
        "{e}"
    );
    let text = e.to_string();
    for want in [
        "Left Syringe",
        "HD_COMM_CONFIG_ERROR",
        "Touch_Setup",
        "tuohy doctor",
    ] {
        assert!(text.contains(want), "`{want}` missing from: {text}");
    }
    assert_eq!(f.syringe().int("fake_hd_initialised"), 0);
    assert_eq!(
        f.int("fake_hd_initialised"),
        1,
        "the needle's device is untouched"
    );
    assert!(f.is_enabled(HD_FORCE_OUTPUT));
}

#[test]
fn a_two_device_tick_makes_each_device_current_in_turn() {
    let f = fake("pair_order");
    f.log_servo_ticks(3);
    let (needle, syringe) = f.open_pair();
    let running = needle
        .start_pair(syringe, |n, s| {
            let i = n.tick_index();
            assert_eq!(s.tick_index(), i);
            n.read(0).unwrap();
            s.read(0).unwrap();
            n.write(Vector3::new(0.1 * (i + 1) as f64, 0.0, 0.0))
                .unwrap();
            s.write(Vector3::new(0.0, 0.0, -0.05 * (i + 1) as f64))
                .unwrap();
            i < 9
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();

    let log = f.call_log();
    let want: Vec<String> = [
        "hdMakeCurrentDevice @0",
        "hdBeginFrame @0",
        "hdGetDoublev(0x2052) @0",
        "hdGetDoublev(0x2051) @0",
        "hdGetIntegerv(0x2000) @0",
        "hdGetDoublev(0x2605) @0",
        "hdMakeCurrentDevice @1",
        "hdBeginFrame @1",
        "hdGetDoublev(0x2052) @1",
        "hdGetDoublev(0x2051) @1",
        "hdGetIntegerv(0x2000) @1",
        "hdGetDoublev(0x2605) @1",
        "hdMakeCurrentDevice @0",
        "hdSetDoublev(0x2700) @0",
        "hdEndFrame @0",
        "hdMakeCurrentDevice @1",
        "hdSetDoublev(0x2700) @1",
        "hdEndFrame @1",
    ]
    .map(String::from)
    .to_vec();
    assert_eq!(log_between(&log, "tick 1", "tick 2"), want, "{log}");
    assert_eq!(
        log.matches("hdScheduleAsynchronous").count(),
        1,
        "one callback for both"
    );
    // Each device rendered its own forces: 10 ticks, then the zero frame of the stop.
    let rendered = |force: fn(f64) -> Vector3<f64>| {
        let mut v: Vec<_> = (1..=10).map(|i| force(f64::from(i))).collect();
        v.push(Vector3::zeros());
        v
    };
    assert_eq!(
        f.forces(0, 11),
        rendered(|i| Vector3::new(0.1 * i, 0.0, 0.0))
    );
    assert_eq!(
        f.syringe().forces(0, 11),
        rendered(|i| Vector3::new(0.0, 0.0, -0.05 * i))
    );
    assert_eq!(f.frames(), 11);
    assert_eq!(f.syringe().frames(), 11);
}

#[test]
fn a_device_the_tick_leaves_alone_still_gets_a_zero_frame() {
    let f = fake("pair_unframed");
    let (needle, syringe) = f.open_pair();
    let running = needle
        .start_pair(syringe, |n, s| {
            let i = n.tick_index();
            n.read(0).unwrap();
            n.write(Vector3::new(0.2, 0.0, 0.0)).unwrap();
            // As the servo does when the needle's read fails: the syringe is not touched.
            if i != 5 {
                s.read(0).unwrap();
                s.write(Vector3::new(0.0, 0.3, 0.0)).unwrap();
            }
            i < 9
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    let s = f.syringe();
    assert_eq!(
        s.frames(),
        11,
        "a frame every tick, and the closing zero frame"
    );
    let forces = s.forces(4, 3);
    assert_eq!(
        forces,
        vec![
            Vector3::new(0.0, 0.3, 0.0),
            Vector3::zeros(),
            Vector3::new(0.0, 0.3, 0.0)
        ]
    );
    assert_eq!(s.int("fake_hd_in_frame"), 0);
    assert_eq!(f.global("fake_hd_pending_errors"), 0, "{}", f.call_log());
}

#[test]
fn stopping_two_devices_stops_the_scheduler_once_and_disables_both() {
    let f = fake("pair_shutdown");
    let (needle, syringe) = f.open_pair();
    let running = needle.start_pair(syringe, idle_pair).unwrap();
    assert!(wait_until(Duration::from_secs(2), || running.frames() >= 20));
    assert_eq!(running.syringe_facts().unwrap().serial, "FAKE-0002");
    let before = f.call_log().len();
    running.stop().unwrap();
    let log = f.call_log()[before..].to_owned();
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(
        lines,
        [
            "hdStopScheduler",
            "hdUnschedule",
            "hdMakeCurrentDevice @0",
            "hdDisable(HD_FORCE_OUTPUT) @0",
            "hdMakeCurrentDevice @1",
            "hdDisable(HD_FORCE_OUTPUT) @1",
            "hdDisableDevice @1",
            "hdDisableDevice @0",
        ],
        "{log}"
    );
    for d in [&f, &f.syringe()] {
        assert_eq!(d.int("fake_hd_initialised"), 0);
        assert_eq!(d.int("fake_hd_in_frame"), 0);
        assert!(!d.is_enabled(HD_FORCE_OUTPUT));
    }
    assert_eq!(f.global("fake_hd_scheduler_running"), 0);
    assert_eq!(f.global("fake_hd_scheduled"), 0);
    assert_eq!(f.global("fake_hd_pending_errors"), 0, "{}", f.call_log());
}

/// The training model for a device's facts.
fn training_model(facts: &DeviceFacts) -> tuohy_model::Model {
    use tuohy_model::{
        Influences, Model, ModelConfig, Needle, Params, Patient, ScaledStack, Terms, TipType,
    };
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.7, 30.0).unwrap());
    let config = ModelConfig {
        needle: Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 1,
        false_lor: false,
        max_stable_stiffness_n_per_mm: facts.max_stiffness_n_per_mm,
    };
    Model::training(&p, stack, config).unwrap()
}

/// The needle's stylus entering the skin along -z at 20 mm/s from 1 mm above it.
fn inserting() -> Vec<([f64; 16], [f64; 3], c_int)> {
    (0..1500)
        .map(|i| {
            let mut m = IDENTITY;
            m[14] = 1.0 - 0.02 * i as f64;
            (m, [0.0, 0.0, -20.0], 0)
        })
        .collect()
}

#[test]
fn a_fault_on_the_syringes_device_zeroes_both_and_a_fatal_one_stops_both() {
    use tuohy_haptics::clock::MonotonicClock;
    use tuohy_haptics::servo::{Servo, ServoConfig, StopReason};

    let f = fake("pair_fault");
    f.set_poses(&inserting());
    let s = f.syringe();
    s.error_at_frame(HD_EXCEEDED_MAX_FORCE, 400);
    s.error_at_frame(HD_COMM_ERROR, 700);
    let (needle, syringe) = f.open_pair();
    let facts = needle.facts().clone();
    let (mut servo, _ch) = Servo::new(
        MonotonicClock,
        training_model(&facts),
        &facts,
        ServoConfig::default(),
    )
    .unwrap();
    servo.hold_syringe_with(syringe.facts());
    let (running, reason) = needle.run_servo_pair(syringe, servo).unwrap();
    assert!(wait_until(Duration::from_secs(3), || !running.is_running()));
    assert!(
        matches!(reason.get(), Some(StopReason::DeviceFailed(m))
            if m.contains("HD_COMM_ERROR") && m.contains("syringe")),
        "{:?}",
        reason.get()
    );
    running.stop().unwrap();

    let needle_forces = f.forces(0, f.force_count());
    assert!(
        needle_forces[300..400].iter().any(|v| v.norm() > 0.05),
        "the needle pushed back before the fault"
    );
    // The syringe's force error cuts the needle's force from the next tick.
    assert!(
        needle_forces[401..451]
            .iter()
            .all(|v| *v == Vector3::zeros()),
        "{:?}",
        &needle_forces[401..451]
    );
    // The fatal error ends both on zero force, each frame closed.
    assert_eq!(f.frames(), s.frames(), "one frame each, every tick");
    assert_eq!(f.frames(), 702, "701 ticks and the closing zero frame");
    for d in [&f, &s] {
        let n = d.force_count();
        assert_eq!(d.forces(n - 1, 1)[0], Vector3::zeros());
        assert_eq!(d.int("fake_hd_in_frame"), 0);
        assert_eq!(d.int("fake_hd_initialised"), 0);
    }
}

#[test]
fn the_pair_path_allocates_nothing() {
    let f = fake("pair_no_allocation");
    f.syringe().error_at_frame(HD_WARM_MOTORS, 100);
    let (needle, syringe) = f.open_pair();
    let running = needle
        .start_pair(syringe, |n, s| {
            WATCH.with(|w| w.set(true));
            let a = n.read(0).unwrap();
            let b = s.read(0).unwrap();
            let _ = n.write(a.velocity_mm_s * -0.001);
            let written = s.write(b.velocity_mm_s * -0.001);
            assert!(
                written.is_ok() || matches!(written, Err(DeviceError::Force("HD_WARM_MOTORS")))
            );
            n.tick_index() < 199
        })
        .unwrap();
    assert!(wait_until(Duration::from_secs(2), || !running.is_running()));
    running.stop().unwrap();
    assert_eq!(f.syringe().force_count(), 201);
    assert_eq!(WATCHED_ALLOCATIONS.load(Ordering::SeqCst), 0);
}
