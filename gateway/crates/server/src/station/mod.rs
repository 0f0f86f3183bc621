//! The station: the device, the servo loop, and the async side's view of them.
//!
//! The loop's rings are drained by a pump thread every millisecond: each sample goes into a short ring
//! of recent samples (for the plots), its events into a broadcast channel and the session's
//! event log, and the newest sample into a latest-value channel (a slow client skips to the
//! newest state). Commands from the controlling client reach the loop through its command ring.
//! Nothing here ever waits on the servo thread, and the servo thread never waits on anything here.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use tokio::sync::{broadcast, watch};
use tuohy_haptics::device::{DeviceCommand, DeviceFacts, round_to};
use tuohy_haptics::servo::{
    ArmSwitch, Command, Sample, Servo, ServoChannels, ServoConfig, ServoThread, StopReason,
    ThreadOptions,
};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_haptics::stats::LoopStats;
use tuohy_haptics::{Device, clock::MonotonicClock};
use tuohy_model::{
    Events, Influences, Model, ModelConfig, Needle, NeedleAngles, Params, Patient, ScaledStack,
    Stage, Terms, TipType,
};
use tuohy_protocol as proto;

use crate::config::{Config, DeviceChoice, SyringeChoice};
use crate::tissue_path::TissuePathCaster;

mod device;
mod error;
mod pump;
mod recorder;
mod recovery;
mod replay;
mod session;

use device::*;
pub use error::{ReplayError, StartError};
use pump::*;
use recorder::*;
use recovery::*;
use replay::*;
use session::*;

pub use pump::Latest;
pub use replay::ReplayStatus;
pub use session::{BMI_RANGE, patient_view, plausible_patient};

/// A refusal of a client's request, with a stable code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct Refusal {
    /// `bad_value`, `busy`, `no_session`.
    pub code: &'static str,
    /// A sentence.
    pub message: String,
}

impl Refusal {
    fn bad(message: impl Into<String>) -> Self {
        Self {
            code: "bad_value",
            message: message.into(),
        }
    }
}

/// The resolution of forces in samples, N (the Touch renders about 1 mN: its force's DAC steps).
const FORCE_STEP_N: f64 = 1e-3;

/// The resolution of lengths in samples, mm (the Touch resolves about 55 um).
const LENGTH_STEP_MM: f64 = 1e-3;

/// The resolution of pressures in samples, kPa.
const PRESSURE_STEP_KPA: f64 = 1e-3;

/// The station, shared by every connection.
pub struct Station {
    /// The second device holding the syringe's plunger, as the recordings describe it.
    syringe_view: Option<proto::DeviceView>,
    params: Arc<Params>,
    facts: DeviceFacts,
    commands: Mutex<rtrb::Producer<Command>>,
    arm: ArmSwitch,
    models: Mutex<rtrb::Producer<Box<Model>>>,
    /// New patients' backs for palpation, to the loop with their models.
    surfaces: Mutex<rtrb::Producer<Box<dyn tuohy_haptics::servo::Surface>>>,
    stats: Arc<LoopStats>,
    latest: watch::Sender<Option<Arc<Latest>>>,
    health: RwLock<proto::Health>,
    events: broadcast::Sender<proto::Event>,
    sessions: Mutex<Sessions>,
    /// The controlling client's id (0: none).
    controller: Mutex<u64>,
    tool: AtomicU8,
    layer_names: Vec<String>,
    servo_config: ServoConfig,
    pump_stop: Arc<AtomicBool>,
    runner: Mutex<Option<Runner>>,
    pump: Mutex<Option<std::thread::JoinHandle<()>>>,
    started_ns: u64,
    sessions_started: AtomicU32,
    /// Table 15's challenges and the modes.
    catalogue: tuohy_trainer::Catalogue,
    /// To the pump's trainer.
    trainer_tx: std::sync::mpsc::Sender<TrainerMsg>,
    /// The pump's end, until the pump takes it.
    trainer_rx: Mutex<Option<std::sync::mpsc::Receiver<TrainerMsg>>>,
    /// The running attempt's trainer state and anatomy (for snapshots).
    trainer_view: RwLock<Option<TrainerView>>,
    /// Messages for every client besides samples and events (session, trainer, summary), as JSON.
    notices: broadcast::Sender<Arc<str>>,
    /// The replay's own attempt summary, once the recording has been played to its end.
    replay_summary: Mutex<Option<tuohy_trainer::Summary>>,
    /// The recorded session a replay station plays (it takes no commands).
    replaying: Option<proto::SessionView>,
    /// The replay's tick-by-tick comparison with the recording.
    replay_check: Option<ReplayCheck>,
    /// Models sent to the loop: the generation the next session's samples carry.
    models_pushed: AtomicU32,
    /// Where recordings go.
    recordings_dir: std::path::PathBuf,
    /// The session store.
    store: Box<dyn crate::store::SessionStore>,
    /// The feed of the recording in progress (read by the pump once a pass).
    recording_tx: RwLock<Option<std::sync::mpsc::SyncSender<RecMsg>>>,
    recording: Mutex<Option<Recording>>,
    /// Recorder threads finishing their files; joined at shutdown.
    finishing: Mutex<Vec<std::thread::JoinHandle<()>>>,
    /// Samples the recorder had no room for (must stay 0).
    recorder_dropped: std::sync::atomic::AtomicU64,
    /// This station, for the threads it starts.
    this: std::sync::OnceLock<std::sync::Weak<Station>>,
    /// Why the station is degraded (health says so), if it is: the last recording that failed.
    problem: Mutex<Option<String>>,
    /// The force was cut because a recording failed; the next session that records re-arms it.
    disarmed_for_recording: AtomicBool,
}

const TOOLS: [proto::Tool; 5] = [
    proto::Tool::Tuohy,
    proto::Tool::AnaestheticSyringe,
    proto::Tool::Swab,
    proto::Tool::Palpation,
    proto::Tool::Catheter,
];

fn tool_code(t: proto::Tool) -> u8 {
    TOOLS.iter().position(|x| *x == t).unwrap_or(0) as u8
}

fn tool_of(code: u8) -> proto::Tool {
    TOOLS.get(usize::from(code)).copied().unwrap_or_default()
}

impl Station {
    /// Opens the device, builds the idle patient's model and starts the loop and the pump.
    pub fn start(params: Arc<Params>, config: &Config) -> Result<Arc<Self>, StartError> {
        let mut replaying = None;
        let device = match config.device()? {
            DeviceChoice::Sim => Opened::Own(Box::new(SimDevice::new(HandParams::default()))),
            DeviceChoice::SimDemo => {
                let p = &config.idle_patient;
                let idle = Patient::new(p.weight_kg, p.height_m, p.age_years)?;
                let depth = ScaledStack::for_patient(&params.stack, &idle).dse_mm() + 4.0;
                let angles = NeedleAngles {
                    vertical_deg: 12.0,
                    horizontal_deg: 0.0,
                };
                Opened::Own(Box::new(SimDevice::scripted(
                    HandParams::default(),
                    Script::insertion(Vector3::zeros(), angles, depth, 10.0, 0.5).repeated(),
                )))
            }
            DeviceChoice::Touch => {
                let path = (!config.station.libhd.is_empty())
                    .then(|| std::path::PathBuf::from(&config.station.libhd));
                let lib = tuohy_haptics::touch::HdLibrary::load(path.as_deref())
                    .map_err(StartError::Touch)?;
                let dev = tuohy_haptics::touch::TouchDevice::open(lib, None)
                    .map_err(StartError::Touch)?;
                let syringe = match config.syringe()? {
                    Some(SyringeChoice::Touch(name)) => match dev.open_another(&name) {
                        Ok(syringe) => Some(Box::new(syringe)),
                        Err(source) => return Err(StartError::SyringeTouch { name, source }),
                    },
                    None => None,
                };
                Opened::Touch(Box::new(dev), syringe)
            }
            DeviceChoice::Replay(path) => {
                let mut r = Replaying::load(&path)?;
                // The frames go to the device, the expected ticks to the check: neither is copied.
                let frames = std::mem::take(&mut r.frames);
                let device = tuohy_haptics::replay::ReplayDevice::new(r.facts(), frames);
                replaying = Some(r);
                Opened::Replay(Box::new(device))
            }
        };
        // The second device that holds the syringe's plunger, where there is one.
        let syringe_view = match &device {
            Opened::Touch(_, Some(syringe)) => Some(view_of(syringe.facts())),
            _ => replaying
                .as_ref()
                .and_then(|r| r.setup.syringe_device.clone()),
        };
        let facts = match &device {
            Opened::Own(d) => d.facts().clone(),
            Opened::Touch(d, _) => d.facts().clone(),
            Opened::Replay(d) => d.facts().clone(),
        };
        // A replay runs with the recorded parameters and motion scale.
        let params = replaying.as_ref().map_or(params, |r| Arc::clone(&r.params));
        let scale = replaying
            .as_ref()
            .map_or(config.servo.motion_scale, |r| r.setup.motion_scale);
        let servo_config = ServoConfig {
            patient_from_device: nalgebra::Similarity3::from_scaling(scale),
            start_armed: false,
            ..ServoConfig::default()
        };
        let p = &config.idle_patient;
        let idle = Patient::new(p.weight_kg, p.height_m, p.age_years)?;
        let needle = Needle::from_gauge(&params.needles, TipType::Beveled, "18G")?;
        let stiffness = servo_config.model_stiffness_limit_n_per_mm(facts.max_stiffness_n_per_mm);
        let model = match &replaying {
            Some(r) => r.model(stiffness)?,
            None => model_for(&params, &idle, needle, 1, false, stiffness, 0.5)
                .map_err(|e| StartError::Model(e.message))?,
        };
        let options = ThreadOptions {
            realtime_priority: (config.servo.realtime_priority > 0)
                .then_some(config.servo.realtime_priority),
            cpu: usize::try_from(config.servo.cpu).ok(),
        };
        let thread_error = |source| StartError::Thread {
            thread: "servo",
            source,
        };
        let catalogue = tuohy_trainer::Catalogue::builtin();
        let (trainer_tx, trainer_rx) = std::sync::mpsc::channel();
        if let Some(r) = &replaying {
            start_replay_attempt(
                r,
                &catalogue,
                servo_config.patient_from_device.isometry.rotation,
                &trainer_tx,
            )?;
        }
        let (runner, channels) = match device {
            Opened::Replay(device) => {
                // The replay's clock is the recording's: the model steps by the recorded periods.
                let (mut servo, mut channels) =
                    Servo::new(device.clock(), model, &facts, servo_config)?;
                if let Some(t) = device.previous_tick_ns() {
                    servo.continue_from(t);
                }
                // A second device held the plunger: its recorded frames, through its coupling.
                if let Some(view) = &syringe_view {
                    servo.hold_syringe_with(&facts_of(view));
                }
                // The recorded patient's back, for the ticks the trainee palpated.
                if let Some(r) = &replaying {
                    let o = &r.setup.session;
                    let stack = ScaledStack::for_patient(
                        &params.stack,
                        &patient_of(&o.patient.patient).map_err(ReplayError::from)?,
                    );
                    let spine = r
                        .params
                        .session_spine(
                            &stack,
                            o.options.spine_flexion,
                            u64::from(o.options.seed.unwrap_or(0)),
                        )
                        .ok()
                        .flatten();
                    if let Ok(anatomy) = tuohy_trainer::Anatomy::new(
                        &stack,
                        o.options.spine_flexion,
                        spine.as_ref(),
                        o.options.interspace,
                        o.options.sex,
                        u64::from(o.options.seed.unwrap_or(0)),
                    ) {
                        let _pushed = channels.surfaces.push(Box::new(anatomy)).is_ok();
                    }
                }
                let thread = ServoThread::spawn(servo, device, options).map_err(thread_error)?;
                tracing::info!(backend = facts.backend, path = %config.station.device, "replaying a recording");
                (Runner::Thread(thread), channels)
            }
            Opened::Own(device) => {
                let (servo, channels) = Servo::new(MonotonicClock, model, &facts, servo_config)?;
                let thread = ServoThread::spawn(servo, device, options).map_err(thread_error)?;
                tracing::info!(backend = facts.backend, model = %facts.model, serial = %facts.serial, sched = %thread.sched_class(), "device opened, servo loop running");
                (Runner::Thread(thread), channels)
            }
            Opened::Touch(device, syringe) => {
                let (mut servo, channels) =
                    Servo::new(MonotonicClock, model, &facts, servo_config)?;
                let (running, reason) = match syringe {
                    Some(syringe) => {
                        // Its own limits, from its own facts.
                        servo.hold_syringe_with(syringe.facts());
                        tracing::info!(model = %syringe.facts().model, serial = %syringe.facts().serial, "the syringe's Touch opened");
                        device.run_servo_pair(*syringe, servo)
                    }
                    None => device.run_servo(servo),
                }
                .map_err(StartError::Scheduler)?;
                tracing::info!(backend = facts.backend, model = %facts.model, serial = %facts.serial, "device opened, servo loop running in OpenHaptics' scheduler");
                (Runner::Touch(Box::new(running), reason), channels)
            }
        };
        let ServoChannels {
            arm,
            samples,
            commands,
            models,
            retired,
            surfaces,
            retired_surfaces,
            stats,
        } = channels;
        std::fs::create_dir_all(&config.station.data_dir).map_err(|source| {
            StartError::DataDir {
                path: config.station.data_dir.clone(),
                source,
            }
        })?;
        let db = config.station.data_dir.join("tuohy.db");
        let store_error = |source| StartError::Store {
            path: db.clone(),
            source,
        };
        let store: Box<dyn crate::store::SessionStore> =
            Box::new(crate::store::SqliteStore::open(&db).map_err(store_error)?);
        // Only a live station owns the store's running sessions (a replay may run beside one).
        let recovered = if replaying.is_none() {
            store.interrupt_running().map_err(store_error)?
        } else {
            Vec::new()
        };
        let recordings_dir = config.station.data_dir.join("recordings");
        for (id, file) in &recovered {
            recover(store.as_ref(), &recordings_dir, *id, file);
        }
        let (latest, _) = watch::channel(None);
        let (events, _) = broadcast::channel(1024);
        let (notices, _) = broadcast::channel(256);
        let station = Arc::new(Self {
            layer_names: tuohy_model::soft::tissue_names(&params.stack),
            params,
            facts,
            syringe_view,
            commands: Mutex::new(commands),
            arm,
            models: Mutex::new(models),
            surfaces: Mutex::new(surfaces),
            stats,
            latest,
            health: RwLock::new(proto::Health {
                loop_running: true,
                ..proto::Health::default()
            }),
            events,
            sessions: Mutex::new(Sessions::default()),
            controller: Mutex::new(0),
            tool: AtomicU8::new(0),
            servo_config,
            pump_stop: Arc::new(AtomicBool::new(false)),
            runner: Mutex::new(Some(runner)),
            pump: Mutex::new(None),
            started_ns: tuohy_haptics::rt::monotonic_ns(),
            sessions_started: AtomicU32::new(0),
            models_pushed: AtomicU32::new(0),
            replay_check: replaying.as_mut().map(|r| ReplayCheck {
                session: r.setup.session.id,
                syringe_recorded: r.syringe_recorded,
                expected: std::mem::take(&mut r.expected),
                replayed: std::sync::atomic::AtomicU64::new(0),
                mismatched: std::sync::atomic::AtomicU64::new(0),
                first_mismatch: std::sync::atomic::AtomicU64::new(u64::MAX),
            }),
            catalogue,
            trainer_tx,
            trainer_rx: Mutex::new(Some(trainer_rx)),
            trainer_view: RwLock::new(None),
            notices,
            replay_summary: Mutex::new(None),
            replaying: replaying.as_ref().map(|r| r.setup.session.clone()),
            recordings_dir,
            store,
            recording_tx: RwLock::new(None),
            recording: Mutex::new(None),
            finishing: Mutex::new(Vec::new()),
            recorder_dropped: std::sync::atomic::AtomicU64::new(0),
            problem: Mutex::new(None),
            disarmed_for_recording: AtomicBool::new(false),
            this: std::sync::OnceLock::new(),
        });
        let _set = station.this.set(Arc::downgrade(&station)).is_ok();

        let pump = {
            let station = Arc::clone(&station);
            // Below the servo loop, above the web side: the newest sample must not wait for a CPU
            // busy encoding frames.
            let priority = (config.servo.realtime_priority > 10)
                .then_some(config.servo.realtime_priority - 10);
            std::thread::Builder::new()
                .name("pump".into())
                .spawn(move || {
                    if let Some(p) = priority {
                        tuohy_haptics::rt::try_realtime(p);
                    }
                    let trainer = station.trainer_rx.lock().ok().and_then(|mut r| r.take());
                    station.pump(samples, retired, retired_surfaces, trainer)
                })
                .map_err(|source| StartError::Thread {
                    thread: "pump",
                    source,
                })?
        };
        if let Ok(mut slot) = station.pump.lock() {
            *slot = Some(pump);
        }
        Ok(station)
    }

    /// The device's facts.
    pub fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The loop's statistics.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Seconds since the station started.
    pub fn uptime_s(&self) -> f64 {
        tuohy_haptics::rt::monotonic_ns().saturating_sub(self.started_ns) as f64 * 1e-9
    }

    /// Samples the recorder had no room for since the station started (must stay 0).
    pub fn recorder_dropped(&self) -> u64 {
        self.recorder_dropped.load(Ordering::Relaxed)
    }

    /// Sessions started since the station did.
    pub fn sessions_started(&self) -> u32 {
        self.sessions_started.load(Ordering::Relaxed)
    }

    /// The newest sample, as a receiver that wakes on each new one.
    pub fn latest(&self) -> watch::Receiver<Option<Arc<Latest>>> {
        self.latest.subscribe()
    }

    /// The events, as they happen.
    pub fn events(&self) -> broadcast::Receiver<proto::Event> {
        self.events.subscribe()
    }

    /// The device as the welcome describes it.
    pub fn device_view(&self) -> proto::DeviceView {
        view_of(&self.facts)
    }

    /// The second device on the syringe's plunger, as the recordings describe it, if any.
    pub fn syringe_view(&self) -> Option<&proto::DeviceView> {
        self.syringe_view.as_ref()
    }

    /// The loop's health for a client that has missed `events_lagged` events.
    pub fn health(&self, events_lagged: u32) -> proto::Health {
        let cached = self.health.read().map(|h| *h).unwrap_or_default();
        proto::Health {
            events_lagged,
            ..cached
        }
    }

    /// Reads the loop's statistics (their quantiles scan the histograms: the pump does it ten
    /// times a second, not every client every frame).
    fn read_health(&self) -> proto::Health {
        let s = self.stats.snapshot();
        let c = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        proto::Health {
            ticks: c(s.ticks),
            late_ticks: c(s.late_ticks),
            dropped_samples: c(s.dropped_samples),
            period_p99_us: s.period_p99_us,
            events_lagged: 0,
            loop_running: self.loop_running(),
        }
    }

    /// A replay's progress and agreement with its recording; `None` unless replaying.
    pub fn replay_status(&self) -> Option<ReplayStatus> {
        self.replay_check.as_ref().map(ReplayCheck::status)
    }

    /// Whether the servo loop is still running (a busy lock counts as running: the answer is
    /// refreshed ten times a second).
    fn loop_running(&self) -> bool {
        match self.runner.try_lock() {
            Ok(r) => match r.as_ref() {
                Some(Runner::Thread(t)) => !t.is_finished(),
                Some(Runner::Touch(_, why)) => why.get().is_none(),
                None => false,
            },
            Err(_) => true,
        }
    }

    /// The session so far.
    pub fn snapshot(&self) -> proto::ServerMessage {
        let (session, events) = match self.sessions.lock() {
            Ok(s) => (s.current.clone(), s.events.iter().cloned().collect()),
            Err(_) => (None, Vec::new()),
        };
        let view = self.trainer_view.read().ok().and_then(|v| v.clone());
        let view = view.filter(|v| session.as_ref().is_some_and(|s| s.id == v.session));
        proto::ServerMessage::Snapshot {
            session,
            events,
            trainer: view.as_ref().map(|v| v.state.clone()),
            anatomy: view.map(|v| v.anatomy),
        }
    }

    /// Messages for every client besides samples and events (session, trainer, summary).
    pub fn notices(&self) -> broadcast::Receiver<Arc<str>> {
        self.notices.subscribe()
    }

    fn notify(&self, message: &proto::ServerMessage) {
        if let Ok(json) = serde_json::to_string(message) {
            let _nobody = self.notices.send(Arc::from(json)).is_err();
        }
    }

    /// The replay's attempt summary, once the recording has been played to its end.
    pub fn replay_summary(&self) -> Option<tuohy_trainer::Summary> {
        self.replay_summary.lock().ok().and_then(|s| s.clone())
    }

    /// Claims control for client `id`; false if another client has it.
    pub fn claim_control(&self, id: u64) -> bool {
        let Ok(mut c) = self.controller.lock() else {
            return false;
        };
        if *c != 0 && *c != id {
            return false;
        }
        // Armed under the lock: a release racing with this claim cannot disarm the new
        // controller after it has armed.
        *c = id;
        self.arm.arm();
        drop(c);
        tracing::info!(client = id, "controller connected; force armed");
        true
    }

    /// Releases control held by `id`: zero force at once, and the session ends as interrupted.
    pub fn release_control(&self, id: u64) {
        let Ok(mut c) = self.controller.lock() else {
            return;
        };
        if *c != id {
            return;
        }
        *c = 0;
        self.arm.disarm();
        self.command(Command::SetPlunger(false));
        // The session ends under the lock too, so a new controller's session is never the one
        // interrupted.
        self.finish_session(proto::Outcome::Interrupted);
        drop(c);
        tracing::info!(client = id, "controller left; force zeroed");
    }

    /// Why the station is degraded, if it is (`/api/health` says `degraded` with this reason):
    /// the last attempt whose recording could not be written, until a recording starts again.
    pub fn problem(&self) -> Option<String> {
        self.problem.lock().ok().and_then(|p| p.clone())
    }

    /// Whether any client controls the station (its force is armed).
    pub fn controlled(&self) -> bool {
        self.controller.lock().is_ok_and(|c| *c != 0)
    }

    /// Whether `id` controls the station.
    pub fn is_controller(&self, id: u64) -> bool {
        self.controller.lock().is_ok_and(|c| *c == id)
    }

    fn command(&self, command: Command) -> bool {
        match self.commands.lock() {
            Ok(mut q) => q.push(command).is_ok(),
            Err(_) => false,
        }
    }

    /// The session store.
    pub fn store(&self) -> &dyn crate::store::SessionStore {
        self.store.as_ref()
    }

    /// Where recordings are.
    pub fn recordings_dir(&self) -> &std::path::Path {
        &self.recordings_dir
    }

    fn layer_name(&self, layer: Option<usize>) -> Option<String> {
        layer.and_then(|i| self.layer_names.get(i)).cloned()
    }

    fn live_sample(&self, s: &Sample) -> proto::LiveSample {
        live_sample(
            s,
            &self.layer_names,
            tool_of(self.tool.load(Ordering::Relaxed)),
        )
    }

    /// The running session's last `tissue_path` message (JSON), for a client that arrives
    /// mid-session: it follows the snapshot.
    pub fn tissue_path(&self) -> Option<Arc<str>> {
        let running = self
            .sessions
            .lock()
            .ok()
            .and_then(|s| s.current.as_ref().map(|v| v.id));
        let view = self.trainer_view.read().ok()?;
        view.as_ref()
            .filter(|v| Some(v.session) == running)
            .and_then(|v| v.path.clone())
    }

    /// Shuts the station down: force to zero first, the session closed, then the loop and the
    /// pump stopped. Returns why the loop stopped.
    pub fn shutdown(&self) -> Option<StopReason> {
        self.arm.disarm();
        std::thread::sleep(Duration::from_millis(5)); // a few ticks: the disarm has been applied
        self.finish_session(proto::Outcome::Interrupted);
        let reason = self
            .runner
            .lock()
            .ok()
            .and_then(|mut r| r.take())
            .map(|r| match r {
                Runner::Thread(t) => t.stop(),
                Runner::Touch(t, why) => {
                    let stopped = t.stop();
                    match (why.get(), stopped) {
                        (Some(reason), _) => reason.clone(),
                        (None, Ok(())) => StopReason::Requested,
                        (None, Err(e)) => StopReason::DeviceFailed(e.to_string()),
                    }
                }
            });
        self.pump_stop.store(true, Ordering::Relaxed);
        for f in self
            .finishing
            .lock()
            .map(|mut f| std::mem::take(&mut *f))
            .unwrap_or_default()
        {
            let _joined = f.join().is_ok();
        }
        if let Some(p) = self.pump.lock().ok().and_then(|mut p| p.take()) {
            let _joined = p.join().is_ok();
        }
        tracing::info!(?reason, "servo loop stopped with zero force");
        reason
    }
}

/// A servo sample as the HUD and the recording see it: millimetres to 1 um, forces to 1 mN,
/// angles to 1e-3 degree, pressures to 1 Pa, directions to 1e-6.
pub fn live_sample(s: &Sample, layer_names: &[String], tool: proto::Tool) -> proto::LiveSample {
    let m = &s.model;
    let a = m.angles();
    let f = &m.force;
    let mm = |v: f64| round_to(v, LENGTH_STEP_MM);
    let n = |v: f64| round_to(v, FORCE_STEP_N);
    let v3 = |v: &Vector3<f64>, r: &dyn Fn(f64) -> f64| [r(v.x), r(v.y), r(v.z)];
    proto::LiveSample {
        tick: (s.tick % (1u64 << 32)) as u32,
        time: proto::Time::from_ns(s.t_ns),
        in_tissue: m.in_tissue,
        // The tip at the device input's own resolution: with a motion scale of 1 it is the input's
        // position digit for digit, which a recording's compression then stores once.
        tip_mm: v3(&s.tip_mm, &|v| round_to(v, 1e-4)),
        direction: v3(&m.direction, &|v| round_to(v, 1e-6)),
        depth_mm: mm(m.depth_mm),
        front_mm: mm(m.front_mm),
        layer: m.layer.and_then(|i| layer_names.get(i)).cloned(),
        stage: if m.stage == Stage::Pre {
            proto::StageMsg::Pre
        } else {
            proto::StageMsg::Post
        },
        force: proto::ForceParts {
            axial_n: n(f.axial_n),
            stiffness_n: n(f.stiffness_n),
            cutting_friction_n: n(f.cutting_friction_n),
            shaft_friction_n: n(f.shaft_friction_n),
            damping_n: n(f.damping_n),
            bending_n: n(f.bending_n),
        },
        model_force_n: v3(&m.force_n, &n),
        // Towards zero, so that the wire never shows more than the device was sent (at the
        // device's limit, rounding to nearest could add half a millinewton per axis).
        rendered_force_n: v3(&s.rendered_force_n, &|v| {
            (v / FORCE_STEP_N).trunc() * FORCE_STEP_N
        }),
        vertical_deg: round_to(a.vertical_deg, 1e-3),
        horizontal_deg: round_to(a.horizontal_deg, 1e-3),
        pressure_kpa: s
            .plunger_pressed
            .then_some(round_to(m.pressure_kpa, PRESSURE_STEP_KPA)),
        buttons: s.device.buttons,
        syringe_fitted: s.syringe_fitted,
        plunger_pressed: s.plunger_pressed,
        syringe: syringe_state(s),
        tool,
        safety_gain: round_to(s.safety_gain, 1e-4),
    }
}

/// The fitted syringe as the HUD and the recording see it: pressure to 10 Pa, the plunger to
/// 1 um, force to 1 mN, volumes to 0.1 uL (finer than the digits carry meaning, coarse enough
/// that a held plunger's samples repeat and a recording's compression stores them once).
fn syringe_state(s: &Sample) -> Option<proto::SyringeState> {
    let y = &s.syringe;
    s.syringe_fitted.then(|| proto::SyringeState {
        contents: crate::recording::contents_msg(s.syringe_contents),
        pressure_kpa: round_to(y.pressure_kpa, 1e-2),
        plunger_mm: round_to(y.plunger_mm, LENGTH_STEP_MM),
        barrel_ml: round_to(y.barrel_ml, 1e-4),
        force_n: round_to(y.force_n, FORCE_STEP_N),
        injected_ml: round_to(y.injected_ml, 1e-4),
    })
}
