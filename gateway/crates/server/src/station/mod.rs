//! The station: the device, the servo loop, and the async side's view of them.
//!
//! Three threads besides the servo loop's own, none waiting on it and none on the async side:
//! - the **station thread** ([`Station`]) owns the session's state alone: who controls, the
//!   session and its event log, the recording, the loop's command, model and surface rings. The
//!   async side reaches it through a [`StationHandle`]: requests over a channel, each answered on
//!   a one-shot channel, so a session's end (which waits for the pump, writes the store and
//!   reads the trainee's history) never blocks a tokio worker.
//! - the **pump** ([`pump`]) drains the loop's sample ring every millisecond: each sample goes
//!   to the trainer, the recorder, a short window of recent samples (for the plots) and a
//!   latest-value channel (a slow client skips to the newest state); its events to a broadcast
//!   channel and to the station thread's log.
//! - a **recorder** per session writes its MCAP file from a bounded queue.
//!
//! What every side reads without asking ([`Shared`]) is set once at the start or kept in atomics
//! and channels: no lock is shared between threads.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock, mpsc};
use std::time::{Duration, Instant};

use nalgebra::{UnitQuaternion, Vector3};
use tokio::sync::{broadcast, oneshot, watch};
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
use crate::store::SessionStore;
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

    /// The station thread has stopped (the server is shutting down).
    fn stopped() -> Self {
        Self {
            code: "stopped",
            message: "the station is shutting down".into(),
        }
    }
}

/// The resolution of forces in samples, N (the Touch renders about 1 mN: its force's DAC steps).
const FORCE_STEP_N: f64 = 1e-3;

/// The resolution of lengths in samples, mm (the Touch resolves about 55 um).
const LENGTH_STEP_MM: f64 = 1e-3;

/// The resolution of pressures in samples, kPa.
const PRESSURE_STEP_KPA: f64 = 1e-3;

/// How often the station thread reads the loop's health (its quantiles scan the histograms:
/// ten times a second, not every client every frame).
const HEALTH_PERIOD: Duration = Duration::from_millis(100);

/// What every thread of the station reads without asking the station thread: set at the start,
/// or atomics and channels.
pub(super) struct Shared {
    /// The parameter files the station runs on (a replay's are the recording's).
    params: Arc<Params>,
    /// The needle's device.
    facts: DeviceFacts,
    /// The second device holding the syringe's plunger, as the recordings describe it.
    syringe_view: Option<proto::DeviceView>,
    /// The stack's tissue names, by layer index.
    layer_names: Vec<String>,
    /// The loop's configuration (the motion scale, the stiffness limit).
    servo_config: ServoConfig,
    /// The loop's force switch: armed while a client controls the station.
    arm: ArmSwitch,
    /// The loop's statistics, written by the servo thread.
    stats: Arc<LoopStats>,
    /// Where recordings go.
    recordings_dir: std::path::PathBuf,
    /// The session store.
    store: Arc<dyn SessionStore>,
    /// Rung when an ended session's recording is sealed for the hub.
    hub_wake: Arc<crate::hub_link::Wake>,
    /// The newest sample (the pump's).
    latest: watch::Sender<Option<Arc<Latest>>>,
    /// The loop's health (the station thread's, ten times a second).
    health: watch::Sender<proto::Health>,
    /// The loop's and the sessions' events, as they happen.
    events: broadcast::Sender<proto::Event>,
    /// Messages for every client besides samples and events (session, trainer, summary), as JSON.
    notices: broadcast::Sender<Arc<str>>,
    /// Why the station is degraded (health says so), if it is: the last recording that failed.
    problem: watch::Sender<Option<String>>,
    /// The controlling client's id (0: none); written by the station thread alone.
    controller: AtomicU64,
    /// The controller whose release is on its way to the station thread (0: none): its handle
    /// has cut the force, and nothing may arm it again for that client.
    releasing: AtomicU64,
    /// Set by the handle's shutdown: nothing arms the force or takes control any more.
    stopping: AtomicBool,
    /// The session whose recording runs (0: none): a recorder that fails cuts the force only
    /// while its attempt is the one running.
    recording_session: AtomicU32,
    /// The tool in hand, as [`tool_code`] numbers it.
    tool: AtomicU8,
    /// Sessions started since the station did.
    sessions_started: AtomicU32,
    /// Samples the recorder had no room for (must stay 0).
    recorder_dropped: AtomicU64,
    /// The recorded session a replay station plays (it takes no commands).
    replaying: Option<proto::SessionView>,
    /// The replay's tick-by-tick comparison with the recording.
    replay_check: Option<ReplayCheck>,
    /// The replay's own attempt summary, once the recording has been played to its end.
    replay_summary: OnceLock<tuohy_trainer::Summary>,
}

impl Shared {
    fn notify(&self, message: &proto::ServerMessage) {
        if let Ok(json) = serde_json::to_string(message) {
            let _nobody = self.notices.send(Arc::from(json)).is_err();
        }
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
}

/// What the station thread is asked, by the async side, the pump and the recorders.
pub(super) enum Request {
    /// Client `client` takes control (force on); false if another has it.
    Claim {
        client: u64,
        reply: oneshot::Sender<bool>,
    },
    /// Client `client` lets go: the session ends as interrupted.
    Release { client: u64 },
    /// A controller's message (other than hello).
    Control {
        client: u64,
        message: proto::ClientMessage,
        reply: oneshot::Sender<Result<(), Refusal>>,
    },
    /// The session so far, for a client that arrives or has fallen behind.
    Snapshot { reply: oneshot::Sender<Snapshot> },
    /// The recording of `session` could not be written; `disarmed` if its recorder cut the force
    /// (its attempt was the one running).
    RecordingFailed {
        session: u32,
        error: String,
        disarmed: bool,
    },
    /// An event of the loop's, for the running session's log (the pump).
    Logged(proto::Event),
    /// The attempt's trainer state changed (the pump).
    TrainerState {
        session: u32,
        state: tuohy_trainer::TrainerState,
    },
    /// The attempt's `tissue_path` message, as JSON (the pump).
    TissuePath { session: u32, json: Arc<str> },
    /// Force to zero, the session closed, the loop, the pump and the recorders stopped.
    Shutdown {
        reply: mpsc::SyncSender<Option<StopReason>>,
    },
}

/// The session so far: the `snapshot` message and, while an attempt has one, its last
/// `tissue_path` message (JSON), which follows the snapshot.
pub struct Snapshot {
    /// The `snapshot` message.
    pub message: proto::ServerMessage,
    /// The running attempt's last `tissue_path`.
    pub tissue_path: Option<Arc<str>>,
}

/// The async side's station: cheap to clone. Reads go to what every side shares; anything that
/// changes the session is a request to the station thread.
#[derive(Clone)]
pub struct StationHandle {
    /// What every side reads.
    shared: Arc<Shared>,
    /// To the station thread.
    requests: mpsc::Sender<Request>,
}

/// The station thread's own state: nothing here is shared.
pub(super) struct Station {
    /// What every side reads.
    shared: Arc<Shared>,
    /// Its requests: the async side's, the pump's and the recorders'.
    requests: mpsc::Receiver<Request>,
    /// A sender of its own requests, for the recorders it starts (their failures).
    to_self: mpsc::Sender<Request>,
    /// Requests that came while a session was ending, answered after.
    deferred: VecDeque<Request>,
    /// To the servo loop: commands.
    commands: rtrb::Producer<Command>,
    /// To the servo loop: each session's model.
    models: rtrb::Producer<Box<Model>>,
    /// New patients' backs for palpation, to the loop with their models.
    surfaces: rtrb::Producer<Box<dyn tuohy_haptics::servo::Surface>>,
    /// The running (or last) session and its event log.
    sessions: Sessions,
    /// The running attempt's trainer state and anatomy (for snapshots).
    trainer_view: Option<TrainerView>,
    /// Models sent to the loop: the generation the next session's samples carry.
    models_pushed: u32,
    /// Table 15's challenges and the modes.
    catalogue: tuohy_trainer::Catalogue,
    /// To the pump.
    to_pump: mpsc::Sender<PumpMsg>,
    /// The running session's recording.
    recording: Option<Recording>,
    /// Recorder threads finishing their files; joined at shutdown.
    finishing: Vec<std::thread::JoinHandle<()>>,
    /// The force was cut because a recording failed; the next session that records re-arms it.
    disarmed_for_recording: bool,
    /// The servo loop's thread or OpenHaptics' scheduler, until shut down.
    runner: Option<Runner>,
    /// The pump's thread, until shut down.
    pump: Option<std::thread::JoinHandle<()>>,
    /// Tells the pump to stop.
    pump_stop: Arc<AtomicBool>,
    /// When the loop's health was last read.
    health_read: Instant,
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

impl StationHandle {
    /// Opens the device, builds the idle patient's model and starts the loop, the pump and the
    /// station thread, with its sessions in `store`.
    pub fn start(
        params: Arc<Params>,
        config: &Config,
        store: Arc<dyn SessionStore>,
    ) -> Result<Self, StartError> {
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
        let (to_pump, pump_rx) = mpsc::channel();
        if let Some(r) = &replaying {
            start_replay_attempt(
                r,
                &catalogue,
                servo_config.patient_from_device.isometry.rotation,
                &to_pump,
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
        // Only a live station owns the store's running sessions (a replay may run beside one).
        let recovered = if replaying.is_none() {
            store
                .interrupt_running()
                .map_err(|source| StartError::Store {
                    path: config.station.database(),
                    source,
                })?
        } else {
            Vec::new()
        };
        let recordings_dir = config.station.recordings();
        for (id, file) in &recovered {
            recover(store.as_ref(), &recordings_dir, *id, file);
        }
        // Rows left unsealed when the station stopped (a recording closed, or repaired, since).
        if replaying.is_none() {
            crate::hub_link::seal_left_over(store.as_ref(), &recordings_dir);
        }
        let (latest, _) = watch::channel(None);
        let (events, _) = broadcast::channel(1024);
        let (notices, _) = broadcast::channel(256);
        let (health, _) = watch::channel(proto::Health {
            loop_running: true,
            ..proto::Health::default()
        });
        let (problem, _) = watch::channel(None);
        let shared = Arc::new(Shared {
            layer_names: tuohy_model::soft::tissue_names(&params.stack),
            params,
            facts,
            syringe_view,
            servo_config,
            arm,
            stats,
            recordings_dir,
            store,
            hub_wake: Arc::default(),
            latest,
            health,
            events,
            notices,
            problem,
            controller: AtomicU64::new(0),
            releasing: AtomicU64::new(0),
            stopping: AtomicBool::new(false),
            recording_session: AtomicU32::new(0),
            tool: AtomicU8::new(0),
            sessions_started: AtomicU32::new(0),
            recorder_dropped: AtomicU64::new(0),
            replaying: replaying.as_ref().map(|r| r.setup.session.clone()),
            replay_check: replaying.as_mut().map(|r| ReplayCheck {
                session: r.setup.session.id,
                syringe_recorded: r.syringe_recorded,
                expected: std::mem::take(&mut r.expected),
                replayed: AtomicU64::new(0),
                mismatched: AtomicU64::new(0),
                first_mismatch: AtomicU64::new(u64::MAX),
            }),
            replay_summary: OnceLock::new(),
        });
        let (requests_tx, requests) = mpsc::channel();
        let pump_stop = Arc::new(AtomicBool::new(false));
        let pump = Pump::new(
            Arc::clone(&shared),
            requests_tx.clone(),
            pump_rx,
            Arc::clone(&pump_stop),
        );
        // Below the servo loop, above the web side: the newest sample must not wait for a CPU
        // busy encoding frames.
        let priority =
            (config.servo.realtime_priority > 10).then_some(config.servo.realtime_priority - 10);
        let pump = std::thread::Builder::new()
            .name("pump".into())
            .spawn(move || {
                if let Some(p) = priority {
                    tuohy_haptics::rt::try_realtime(p);
                }
                pump.run(samples, retired, retired_surfaces);
            })
            .map_err(|source| StartError::Thread {
                thread: "pump",
                source,
            })?;
        let station = Station {
            shared: Arc::clone(&shared),
            requests,
            to_self: requests_tx.clone(),
            deferred: VecDeque::new(),
            commands,
            models,
            surfaces,
            sessions: Sessions::default(),
            trainer_view: None,
            models_pushed: 0,
            catalogue,
            to_pump,
            recording: None,
            finishing: Vec::new(),
            disarmed_for_recording: false,
            runner: Some(runner),
            pump: Some(pump),
            pump_stop,
            health_read: Instant::now(),
        };
        std::thread::Builder::new()
            .name("station".into())
            .spawn(move || station.run())
            .map_err(|source| StartError::Thread {
                thread: "station",
                source,
            })?;
        Ok(Self {
            shared,
            requests: requests_tx,
        })
    }

    /// Asks the station thread; `None` once it has stopped.
    async fn ask<T>(&self, request: impl FnOnce(oneshot::Sender<T>) -> Request) -> Option<T> {
        let (reply, answer) = oneshot::channel();
        self.requests.send(request(reply)).ok()?;
        answer.await.ok()
    }

    /// What the hub's sender waits on: rung when an ended session's recording is sealed.
    pub fn hub_wake(&self) -> Arc<crate::hub_link::Wake> {
        Arc::clone(&self.shared.hub_wake)
    }

    /// The device's facts.
    pub fn facts(&self) -> &DeviceFacts {
        &self.shared.facts
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.shared.params
    }

    /// The loop's statistics.
    pub fn stats(&self) -> &LoopStats {
        &self.shared.stats
    }

    /// Samples the recorder had no room for since the station started (must stay 0).
    pub fn recorder_dropped(&self) -> u64 {
        self.shared.recorder_dropped.load(Ordering::Relaxed)
    }

    /// Sessions started since the station did.
    pub fn sessions_started(&self) -> u32 {
        self.shared.sessions_started.load(Ordering::Relaxed)
    }

    /// The newest sample, as a receiver that wakes on each new one.
    pub fn latest(&self) -> watch::Receiver<Option<Arc<Latest>>> {
        self.shared.latest.subscribe()
    }

    /// The events, as they happen.
    pub fn events(&self) -> broadcast::Receiver<proto::Event> {
        self.shared.events.subscribe()
    }

    /// Messages for every client besides samples and events (session, trainer, summary).
    pub fn notices(&self) -> broadcast::Receiver<Arc<str>> {
        self.shared.notices.subscribe()
    }

    /// The device as the welcome describes it.
    pub fn device_view(&self) -> proto::DeviceView {
        view_of(&self.shared.facts)
    }

    /// The second device on the syringe's plunger, as the recordings describe it, if any.
    pub fn syringe_view(&self) -> Option<&proto::DeviceView> {
        self.shared.syringe_view.as_ref()
    }

    /// The loop's health for a client that has missed `events_lagged` events.
    pub fn health(&self, events_lagged: u32) -> proto::Health {
        proto::Health {
            events_lagged,
            ..*self.shared.health.borrow()
        }
    }

    /// A replay's progress and agreement with its recording; `None` unless replaying.
    pub fn replay_status(&self) -> Option<ReplayStatus> {
        self.shared.replay_check.as_ref().map(ReplayCheck::status)
    }

    /// The replay's attempt summary, once the recording has been played to its end.
    pub fn replay_summary(&self) -> Option<tuohy_trainer::Summary> {
        self.shared.replay_summary.get().cloned()
    }

    /// Why the station is degraded, if it is (`/api/health` says `degraded` with this reason):
    /// the last attempt whose recording could not be written, until a recording starts again.
    pub fn problem(&self) -> Option<String> {
        self.shared.problem.borrow().clone()
    }

    /// Whether any client controls the station (its force is armed).
    pub fn controlled(&self) -> bool {
        self.shared.controller.load(Ordering::SeqCst) != 0
    }

    /// Whether `id` controls the station.
    pub fn is_controller(&self, id: u64) -> bool {
        self.shared.controller.load(Ordering::SeqCst) == id
    }

    /// Claims control for client `id` (force on); false if another client has it.
    pub async fn claim_control(&self, id: u64) -> bool {
        self.ask(|reply| Request::Claim { client: id, reply })
            .await
            .unwrap_or(false)
    }

    /// Releases control held by `id`: zero force at once, here, and the session ends as
    /// interrupted on the station thread. No other client can have armed meanwhile: the station
    /// thread gives control to nobody else while `id` holds it.
    pub fn release_control(&self, id: u64) {
        if self.is_controller(id) {
            self.shared.releasing.store(id, Ordering::SeqCst);
            self.shared.arm.disarm();
        }
        let _stopped = self.requests.send(Request::Release { client: id }).is_err();
    }

    /// Applies a controller's message (other than hello) from connection `client`, and
    /// records it in the session's recording, refused or not.
    pub async fn control(&self, client: u64, message: proto::ClientMessage) -> Result<(), Refusal> {
        self.ask(|reply| Request::Control {
            client,
            message,
            reply,
        })
        .await
        .unwrap_or_else(|| Err(Refusal::stopped()))
    }

    /// The session so far, with the running attempt's last `tissue_path`.
    pub async fn snapshot(&self) -> Snapshot {
        self.ask(|reply| Request::Snapshot { reply })
            .await
            .unwrap_or_else(|| Snapshot {
                message: proto::ServerMessage::Snapshot {
                    session: None,
                    events: Vec::new(),
                    trainer: None,
                    anatomy: None,
                },
                tissue_path: None,
            })
    }

    /// Shuts the station down: force to zero first, the session closed, then the loop and the
    /// pump stopped. Blocks until done (call it off the async workers). Returns why the loop
    /// stopped; `None` if the station had already stopped.
    pub fn shutdown(&self) -> Option<StopReason> {
        self.shared.stopping.store(true, Ordering::SeqCst);
        self.shared.arm.disarm();
        let (reply, done) = mpsc::sync_channel(1);
        self.requests.send(Request::Shutdown { reply }).ok()?;
        done.recv().ok().flatten()
    }
}

impl Station {
    /// Answers requests until shut down; reads the loop's health between them.
    fn run(mut self) {
        loop {
            let request = match self.deferred.pop_front() {
                Some(r) => Some(r),
                None => match self.requests.recv_timeout(HEALTH_PERIOD) {
                    Ok(r) => Some(r),
                    Err(mpsc::RecvTimeoutError::Timeout) => None,
                    Err(mpsc::RecvTimeoutError::Disconnected) => return,
                },
            };
            if self.health_read.elapsed() >= HEALTH_PERIOD {
                self.read_health();
            }
            if let Some(r) = request
                && !self.handle(r)
            {
                return;
            }
        }
    }

    /// Answers one request; false once the station has shut down.
    fn handle(&mut self, request: Request) -> bool {
        match request {
            Request::Claim { client, reply } => {
                let _gone = reply.send(self.claim_control(client)).is_err();
            }
            Request::Release { client } => self.release_control(client),
            Request::Control {
                client,
                message,
                reply,
            } => {
                let _gone = reply.send(self.control(client, message)).is_err();
            }
            Request::Snapshot { reply } => {
                let _gone = reply.send(self.snapshot()).is_err();
            }
            Request::RecordingFailed {
                session,
                error,
                disarmed,
            } => self.recording_failed(session, &error, disarmed),
            Request::Logged(event) => self.log(event),
            Request::TrainerState { session, state } => {
                if let Some(v) = self.trainer_view.as_mut().filter(|v| v.session == session) {
                    v.state = state;
                }
            }
            Request::TissuePath { session, json } => {
                if let Some(v) = self.trainer_view.as_mut().filter(|v| v.session == session) {
                    v.path = Some(json);
                }
            }
            Request::Shutdown { reply } => {
                let reason = self.shutdown();
                let _gone = reply.send(reason).is_err();
                return false;
            }
        }
        true
    }

    /// Takes in what the pump has already sent (its events, the trainer's state): a session
    /// that ends stores what was published before its end. Anything else waits its turn.
    fn take_from_pump(&mut self) {
        while let Ok(r) = self.requests.try_recv() {
            match r {
                r @ (Request::Logged(_)
                | Request::TrainerState { .. }
                | Request::TissuePath { .. }) => {
                    let _running = self.handle(r);
                }
                other => self.deferred.push_back(other),
            }
        }
    }

    /// Reads the loop's statistics and whether it runs.
    fn read_health(&mut self) {
        let s = self.shared.stats.snapshot();
        let c = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        let health = proto::Health {
            ticks: c(s.ticks),
            late_ticks: c(s.late_ticks),
            dropped_samples: c(s.dropped_samples),
            period_p99_us: s.period_p99_us,
            events_lagged: 0,
            loop_running: match &self.runner {
                Some(Runner::Thread(t)) => !t.is_finished(),
                Some(Runner::Touch(_, why)) => why.get().is_none(),
                None => false,
            },
        };
        self.shared.health.send_replace(health);
        self.health_read = Instant::now();
    }

    fn command(&mut self, command: Command) -> bool {
        self.commands.push(command).is_ok()
    }

    /// Arms the force for the controlling client, if there is one that is not leaving and the
    /// station is not stopping.
    fn arm_controller(&self) {
        let s = &self.shared;
        let c = s.controller.load(Ordering::SeqCst);
        if c != 0 && c != s.releasing.load(Ordering::SeqCst) && !s.stopping.load(Ordering::SeqCst) {
            s.arm.arm();
        }
    }

    /// Force to zero first, the session closed, then the loop and the pump stopped. Returns why
    /// the loop stopped.
    fn shutdown(&mut self) -> Option<StopReason> {
        self.shared.arm.disarm();
        std::thread::sleep(Duration::from_millis(5)); // a few ticks: the disarm has been applied
        self.finish_session(proto::Outcome::Interrupted);
        let reason = self.runner.take().map(|r| match r {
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
        self.shared.controller.store(0, Ordering::SeqCst);
        self.read_health();
        self.pump_stop.store(true, Ordering::Relaxed);
        for f in std::mem::take(&mut self.finishing) {
            let _joined = f.join().is_ok();
        }
        if let Some(p) = self.pump.take() {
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
