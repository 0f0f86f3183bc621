//! The servo loop: one tick reads the device, advances the model, renders the force and
//! publishes a sample; a dedicated thread runs it at 1 kHz on absolute deadlines (or
//! OpenHaptics' scheduler does, for a Touch).
//!
//! What a tick must never do: allocate, lock, log, or make a system call beyond the device call
//! and the clock. Everything it uses is built by [`Servo::new`]; it talks to the rest of the
//! gateway only through bounded lock-free rings ([`ServoChannels`]): samples out (a full ring
//! counts the sample as dropped, the tick never waits), commands in, and new models in (the old
//! one goes back out, so that it is freed off the servo thread).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use nalgebra::{Similarity3, Vector3};
use tuohy_model::syringe::{Contents, SyringeError, SyringeFile};
use tuohy_model::{Influences, Model, ModelInput, ModelOutput};

use crate::clock::Clock;
use crate::device::{BUTTON_1, BUTTON_2, Device, DeviceCommand, DeviceError};
use crate::render::{FaultCause, ForceMap, Safety, SafetyConfig, SafetyState};
use crate::rt::{self, SchedClass};
use crate::stats::LoopStats;
use crate::syringe::{Coupling, DEVICE_PRESS_N, SyringeHand};

pub use tuohy_tick::{Sample, Surface};

/// What the gateway can ask of the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// New slider positions (already checked with [`Influences::check`]).
    SetInfluences(Influences),
    /// Fits a full syringe (true) or removes it (the keyboard's equivalent of button 1).
    SetSyringe(bool),
    /// What the next syringe fitted holds (the fitted one keeps its contents).
    SetContents(Contents),
    /// Presses or releases the plunger (the keyboard's equivalent of holding button 2).
    SetPlunger(bool),
    /// How hard the simulated thumb presses while the plunger is pressed, 0..1 (a gamepad
    /// trigger's travel; 1, a full press, for the keys and the buttons). Checked by the sender.
    SetPress(f64),
    /// Feels the patient's surface (palpation, swabbing) instead of the needle model, or back.
    SetPalpation(bool),
    /// For the device itself (the simulated hand's target).
    Device(DeviceCommand),
}

/// Why the loop stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// Asked to.
    Requested,
    /// The device's input ended (a replay or a script).
    Ended,
    /// The device failed.
    DeviceFailed(String),
    /// The tick panicked; force was zeroed.
    Panicked,
}

/// The loop's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoConfig {
    /// The tick period, ns.
    pub period_ns: u64,
    /// A tick later than this after the previous one is late, ns.
    pub late_threshold_ns: u64,
    /// This many late ticks in a row cut the force.
    pub late_streak_limit: u32,
    /// The device frame into the patient frame (rotation, translation and a motion scale:
    /// patient mm per device mm).
    pub patient_from_device: Similarity3<f64>,
    /// The safety layer's settings.
    pub safety: SafetyConfig,
    /// Whether force is allowed from the start, or only after [`ArmSwitch::arm`].
    pub start_armed: bool,
    /// Capacity of the sample ring (samples).
    pub sample_capacity: usize,
    /// Capacity of the command ring.
    pub command_capacity: usize,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            period_ns: 1_000_000,
            late_threshold_ns: 1_500_000,
            late_streak_limit: 3,
            patient_from_device: Similarity3::identity(),
            safety: SafetyConfig::default(),
            start_armed: true,
            sample_capacity: 8192,
            command_capacity: 256,
        }
    }
}

impl ServoConfig {
    /// The restriction spring's ceiling for the model, N per patient mm: the device's stable
    /// stiffness seen through the motion scale.
    pub fn model_stiffness_limit_n_per_mm(&self, device_max_stiffness_n_per_mm: f64) -> f64 {
        device_max_stiffness_n_per_mm / self.patient_from_device.scaling()
    }
}

/// Allows or forbids force, read by every tick (one atomic: a disarm never waits behind queued
/// commands). Cloneable; the server holds one per station.
#[derive(Debug, Clone)]
pub struct ArmSwitch(Arc<AtomicBool>);

impl ArmSwitch {
    /// Allows force: it ramps in once the model's force is small.
    pub fn arm(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Zero force from the next tick on (the controlling client left, or asked).
    pub fn disarm(&self) {
        self.0.store(false, Ordering::SeqCst);
    }

    /// Whether force is allowed.
    pub fn is_armed(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// A loop that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServoError {
    /// The period is not 0.1 to 100 ms.
    #[error("servo period {0} ns must be 100,000 to 100,000,000 ns")]
    Period(u64),
    /// The model's restriction spring could exceed what the device renders stably.
    #[error(
        "the model allows a restriction stiffness of {model} N/mm, above the device's {device} N/mm at this motion scale"
    )]
    Stiffness {
        /// The model's ceiling.
        model: f64,
        /// The device's, through the motion scale.
        device: f64,
    },
    /// The syringe cannot be built for the model.
    #[error("the syringe: {0}")]
    Syringe(#[from] SyringeError),
}

/// The gateway's ends of the loop's rings.
pub struct ServoChannels {
    /// Allows or forbids force.
    pub arm: ArmSwitch,
    /// Every tick's sample, in order.
    pub samples: rtrb::Consumer<Sample>,
    /// Commands to the loop.
    pub commands: rtrb::Producer<Command>,
    /// A new model (a new patient or session); it takes effect at the next tick.
    pub models: rtrb::Producer<Box<Model>>,
    /// Models the loop has replaced, to be dropped here.
    pub retired: rtrb::Consumer<Box<Model>>,
    /// A new patient's surface for palpation; it takes effect with the next model.
    pub surfaces: rtrb::Producer<Box<dyn Surface>>,
    /// Surfaces the loop has replaced, to be dropped here.
    pub retired_surfaces: rtrb::Consumer<Box<dyn Surface>>,
    /// The loop's statistics.
    pub stats: Arc<LoopStats>,
}

/// What the tick decided.
#[derive(Debug, Clone, PartialEq)]
pub enum TickOutcome {
    /// Go on.
    Continue,
    /// Stop the loop.
    Stop(StopReason),
}

/// The servo tick's state.
pub struct Servo<C: Clock> {
    clock: C,
    model: Box<Model>,
    config: ServoConfig,
    map: ForceMap,
    safety: Safety,
    samples: rtrb::Producer<Sample>,
    commands: rtrb::Consumer<Command>,
    models: rtrb::Consumer<Box<Model>>,
    retired: rtrb::Producer<Box<Model>>,
    surface: Option<Box<dyn Surface>>,
    surfaces: rtrb::Consumer<Box<dyn Surface>>,
    retired_surfaces: rtrb::Producer<Box<dyn Surface>>,
    palpating: bool,
    stats: Arc<LoopStats>,
    armed: ArmSwitch,
    last_in_tissue: bool,
    tick: u64,
    last_start_ns: Option<u64>,
    late_streak: u32,
    syringe: SyringeHand,
    /// A second device holding the syringe's plunger: its coupling and its force limits.
    syringe_device: Option<(Coupling, ForceMap)>,
    /// Whether that device pushed the plunger at the end of the last tick.
    device_pressing: bool,
    /// How hard the simulated thumb presses while the plunger is pressed, 0..1.
    thumb_press: f64,
    plunger_command: bool,
    last_buttons: u8,
    model_generation: u32,
}

/// The most commands a tick applies; the rest wait for the next tick.
const COMMANDS_PER_TICK: usize = 16;

impl<C: Clock> Servo<C> {
    /// A loop for `model` on a device with these facts.
    pub fn new(
        clock: C,
        model: Model,
        facts: &crate::device::DeviceFacts,
        config: ServoConfig,
    ) -> Result<(Self, ServoChannels), ServoError> {
        if !(100_000..=100_000_000).contains(&config.period_ns) {
            return Err(ServoError::Period(config.period_ns));
        }
        let device = config.model_stiffness_limit_n_per_mm(facts.max_stiffness_n_per_mm);
        let asked = model.config().max_stable_stiffness_n_per_mm;
        if asked.is_nan() || asked > device * (1.0 + 1e-9) {
            return Err(ServoError::Stiffness {
                model: asked,
                device,
            });
        }
        let (samples_tx, samples_rx) = rtrb::RingBuffer::new(config.sample_capacity.max(1));
        let (commands_tx, commands_rx) = rtrb::RingBuffer::new(config.command_capacity.max(1));
        let (models_tx, models_rx) = rtrb::RingBuffer::new(2);
        let (retired_tx, retired_rx) = rtrb::RingBuffer::new(4);
        let (surfaces_tx, surfaces_rx) = rtrb::RingBuffer::new(2);
        let (retired_surfaces_tx, retired_surfaces_rx) = rtrb::RingBuffer::new(4);
        let syringe = SyringeHand::new(SyringeFile::builtin(), &model)?;
        let stats = Arc::new(LoopStats::default());
        let armed = ArmSwitch(Arc::new(AtomicBool::new(config.start_armed)));
        let servo = Self {
            map: ForceMap::for_device(facts),
            safety: Safety::new(config.safety, config.start_armed),
            armed: armed.clone(),
            last_in_tissue: false,
            clock,
            model: Box::new(model),
            config,
            samples: samples_tx,
            commands: commands_rx,
            models: models_rx,
            retired: retired_tx,
            surface: None,
            surfaces: surfaces_rx,
            retired_surfaces: retired_surfaces_tx,
            palpating: false,
            stats: Arc::clone(&stats),
            tick: 0,
            last_start_ns: None,
            late_streak: 0,
            syringe,
            syringe_device: None,
            device_pressing: false,
            thumb_press: 1.0,
            plunger_command: false,
            last_buttons: 0,
            model_generation: 0,
        };
        let channels = ServoChannels {
            arm: armed,
            samples: samples_rx,
            commands: commands_tx,
            models: models_tx,
            retired: retired_rx,
            surfaces: surfaces_tx,
            retired_surfaces: retired_surfaces_rx,
            stats,
        };
        Ok((servo, channels))
    }

    /// The loop's statistics.
    pub fn stats(&self) -> &Arc<LoopStats> {
        &self.stats
    }

    /// A second device holds the syringe's plunger (a Touch with the printed barrel, or its
    /// replay): ticks then take it ([`Servo::tick_pair`], or a replay's recorded frames), couple
    /// it to the plunger at its own stable stiffness and render the plunger's force on it. The
    /// keys' and buttons' plunger is ignored from then on.
    pub fn hold_syringe_with(&mut self, facts: &crate::device::DeviceFacts) {
        self.syringe_device = Some((
            Coupling::for_stiffness(facts.max_stiffness_n_per_mm),
            ForceMap::for_device(facts),
        ));
    }

    /// Takes the previous tick to have started at `t_ns`, so that the first tick's period (the
    /// model's first step) is a recorded one rather than the nominal period: for a replay.
    pub fn continue_from(&mut self, t_ns: u64) {
        self.last_start_ns = Some(t_ns);
    }

    /// The safety layer's state.
    pub fn safety_state(&self) -> SafetyState {
        self.safety.state
    }

    fn cut(&mut self, cause: FaultCause) {
        if self.safety.fault(cause) {
            self.stats.faults.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn apply_commands(&mut self, device: &mut dyn Device) {
        // The arm switch first: a disarm never waits behind queued commands. A gateway that has
        // gone (the command ring abandoned) leaves no force on.
        if self.commands.is_abandoned() {
            self.armed.disarm();
        }
        let armed = self.armed.is_armed();
        let disarmed = self.safety.state == SafetyState::Disarmed;
        if !armed && !disarmed {
            let _not_a_fault = self.safety.fault(FaultCause::Disarmed);
        } else if armed && disarmed {
            self.safety.arm();
        }
        for _ in 0..COMMANDS_PER_TICK {
            let Ok(command) = self.commands.pop() else {
                break;
            };
            match command {
                Command::SetInfluences(i) => {
                    // Checked by the sender; a bad one is refused here too, never applied.
                    let _refused = self.model.set_influences(i).is_err();
                }
                Command::SetSyringe(on) => self.syringe.fit(on),
                Command::SetContents(c) => self.syringe.set_contents(c),
                Command::SetPlunger(on) => self.plunger_command = on,
                Command::SetPress(p) => {
                    if (0.0..=1.0).contains(&p) {
                        self.thumb_press = p;
                    }
                }
                Command::SetPalpation(on) => self.palpating = on,
                Command::Device(c) => device.command(&c),
            }
        }
        // A waiting model replaces the current one only with the needle out of the tissue (a
        // swap mid-insertion would drop the force, a false loss of resistance), and only if the
        // old one can be handed back to be freed off this thread.
        if !self.last_in_tissue
            && self.retired.slots() > 0
            && let Ok(new) = self.models.pop()
        {
            let old = std::mem::replace(&mut self.model, new);
            self.model_generation = self.model_generation.wrapping_add(1);
            // Checked by the sender (`syringe::check_model`); one that is not keeps the old table.
            let _covered = self.syringe.take_model(&self.model);
            self.take_surface();
            if let Err(rtrb::PushError::Full(old)) = self.retired.push(old) {
                // Cannot happen (a slot was free); never free a model here: leak it instead.
                std::mem::forget(old);
            }
        }
    }

    /// A waiting surface replaces the current one, the old one handed back to be freed off this
    /// thread (and kept, never freed here, if it cannot be).
    fn take_surface(&mut self) {
        if self.retired_surfaces.slots() == 0 {
            return;
        }
        if let Ok(new) = self.surfaces.pop()
            && let Some(old) = self.surface.replace(new)
            && let Err(rtrb::PushError::Full(old)) = self.retired_surfaces.push(old)
        {
            std::mem::forget(old);
        }
    }

    /// One tick, on whatever thread drives the device. Writes exactly one force to the device
    /// for every successful read.
    pub fn tick(&mut self, device: &mut dyn Device) -> TickOutcome {
        self.tick_devices(device, None)
    }

    /// One tick of two devices, the needle's and the syringe's (which [`Servo::hold_syringe_with`]
    /// declared), read in that order and written in that order. Each device read is written once
    /// (zero if the other failed); a failure on either is a fault for both.
    pub fn tick_pair(&mut self, needle: &mut dyn Device, syringe: &mut dyn Device) -> TickOutcome {
        self.tick_devices(needle, Some(syringe))
    }

    fn tick_devices(
        &mut self,
        device: &mut dyn Device,
        mut syringe_device: Option<&mut dyn Device>,
    ) -> TickOutcome {
        // The loop keeps time in whole microseconds: far finer than its jitter, and a recording
        // holds each tick's time in a few digits.
        let start_ns = self.clock.now_ns() / 1000 * 1000;
        let period_ns = self
            .last_start_ns
            .map_or(self.config.period_ns, |last| start_ns.saturating_sub(last));
        self.last_start_ns = Some(start_ns);
        if self.tick > 0 {
            self.stats.period.record(period_ns);
            if period_ns > self.config.late_threshold_ns {
                self.stats.late_ticks.fetch_add(1, Ordering::Relaxed);
                self.late_streak = self.late_streak.saturating_add(1);
                if self.late_streak >= self.config.late_streak_limit {
                    self.cut(FaultCause::LateStreak);
                }
            } else {
                self.late_streak = 0;
            }
        }
        self.apply_commands(device);

        let state = match device.read(start_ns) {
            Ok(s) => s.quantized(),
            Err(e) => {
                let _ = device.write(Vector3::zeros()).is_ok(); // the frame must end; the read's error is the one reported
                return self.device_error(e);
            }
        };
        let syringe_state = match syringe_device.as_deref_mut().map(|d| d.read(start_ns)) {
            None => None,
            Some(Ok(s)) => Some(s.quantized()),
            Some(Err(e)) => {
                // Both frames end with zero force; the syringe's error is the one reported.
                let _ = device.write(Vector3::zeros()).is_ok();
                if let Some(d) = syringe_device {
                    let _ = d.write(Vector3::zeros()).is_ok();
                }
                return self.device_error(e);
            }
        };
        let xf = self.config.patient_from_device;
        let tip_mm = xf.transform_point(&state.position_mm.into()).coords;
        let direction = xf.isometry.rotation * state.direction();
        let velocity_mm_s = xf.isometry.rotation * state.velocity_mm_s * xf.scaling();
        let pressed_1 = state.buttons & BUTTON_1 != 0 && self.last_buttons & BUTTON_1 == 0;
        if pressed_1 {
            self.syringe.fit(!self.syringe.is_fitted());
        }
        self.last_buttons = state.buttons;
        let mut plunger_pressed = self.plunger_command || state.buttons & BUTTON_2 != 0;
        let recorded = device.recorded_inputs();
        if let Some(contents) = recorded.syringe_contents {
            self.syringe.set_contents(contents);
        }
        if let Some(fitted) = recorded.syringe_fitted {
            self.syringe.fit(fitted);
        }
        if let Some(pressed) = recorded.plunger_pressed {
            plunger_pressed = pressed;
        }
        if let Some(p) = recorded.thumb_press {
            self.thumb_press = p;
        }
        // A device on the plunger presses it, not the keys: the model hears the press as the
        // device's coupling had it at the end of the last tick (a replay rebuilds it from the
        // recorded frames of that device, not from the recorded flag).
        if self.syringe_device.is_some() {
            plunger_pressed = self.device_pressing;
        }
        if let Some(influences) = recorded.influences {
            let _refused = self.model.set_influences(influences).is_err();
        }
        if let Some(on) = recorded.palpating {
            self.palpating = on;
        }
        // The syringe device: the live one, or a replay's recorded frame of it.
        let syringe_state = syringe_state.or(recorded.syringe_device);
        if self.surface.is_none() {
            self.take_surface(); // the first one needs no model to come with it
        }
        let palpating = self.palpating && self.surface.is_some();
        let dt_s = period_ns.min(100_000_000) as f64 * 1e-9;
        let input = ModelInput {
            dt_s,
            tip_mm,
            direction,
            velocity_mm_s,
            syringe_fitted: self.syringe.is_fitted(),
            plunger_pressed,
        };
        let limit = self.map.limit_n(state.motor_temperature);
        let (out, mut force_patient, clamped, model_force) = match &self.surface {
            // Palpating: the finger feels the back's surface; the needle model is not stepped.
            Some(surface) if palpating => {
                let f = surface.force_n(&tip_mm);
                let (rendered, clamped) = self.map.render(0.0, &Vector3::zeros(), &f, limit);
                let out = ModelOutput {
                    direction: if direction.norm() > 1e-9 {
                        direction.normalize()
                    } else {
                        direction
                    },
                    force_n: f,
                    ..ModelOutput::default()
                };
                (out, rendered, clamped, f.norm())
            }
            _ => {
                let out = self.model.step(&input);
                if out.flags.0 != 0 {
                    // Bad input or a quarantined model force: cut, and re-engage only once small.
                    self.cut(FaultCause::NonFinite);
                }
                // Bone's spring is at the device's own stiffness already: it passes through.
                let lateral = out.restriction_n + out.skin_friction_n + out.bone_n;
                let (rendered, clamped) =
                    self.map
                        .render(out.force.axial_n, &out.axis, &lateral, limit);
                let model_force = out.force_n.norm();
                (out, rendered, clamped, model_force)
            }
        };
        self.last_in_tissue = out.in_tissue;
        let (syringe, syringe_force) = match (self.syringe_device, &syringe_state) {
            (Some((coupling, map)), Some(held)) => {
                let (y, f) = self.syringe.step_device(dt_s, &out, held, coupling);
                // A device on the plunger presses it when it pushes; the keys do not.
                self.device_pressing = y.device_force_n > DEVICE_PRESS_N;
                plunger_pressed = self.device_pressing;
                let (f, _clamped) = map.limit(f, map.limit_n(held.motor_temperature));
                (y, f)
            }
            _ => (
                self.syringe.step(
                    dt_s,
                    &out,
                    if plunger_pressed {
                        self.thumb_press
                    } else {
                        0.0
                    },
                ),
                Vector3::zeros(),
            ),
        };
        if !force_patient.iter().all(|f| f.is_finite()) || !model_force.is_finite() {
            self.cut(FaultCause::NonFinite);
            force_patient = Vector3::zeros();
        }
        let gain = self.safety.gain(
            start_ns,
            if model_force.is_finite() {
                model_force
            } else {
                f64::INFINITY
            },
        );
        let force_device = xf.isometry.rotation.inverse() * force_patient * gain;
        if clamped {
            self.stats.clamped_ticks.fetch_add(1, Ordering::Relaxed);
        }
        let write = device.write(force_device);
        // The syringe's device after the needle's, with the same safety gain: a fault on either
        // cuts both.
        let syringe_write = syringe_device.map_or(Ok(()), |d| d.write(syringe_force * gain));
        let write = write.and(syringe_write);

        let sample = Sample {
            tick: self.tick,
            t_ns: start_ns,
            dt_ns: period_ns,
            model_generation: self.model_generation,
            influences: self.model.config().influences,
            device: state,
            // The needle as drawn: where bone stopped it, not inside the bone with the device.
            tip_mm: if palpating { tip_mm } else { out.tip_mm },
            model: out,
            rendered_force_n: force_device,
            syringe_fitted: self.syringe.is_fitted(),
            plunger_pressed,
            syringe,
            syringe_contents: self.syringe.contents(),
            syringe_device: syringe_state,
            thumb_press: self.thumb_press,
            palpating,
            safety_gain: gain,
            force_cut: gain == 0.0,
            clamped,
        };
        if self.samples.push(sample).is_err() {
            self.stats.dropped_samples.fetch_add(1, Ordering::Relaxed);
        }
        self.tick += 1;
        self.stats.ticks.fetch_add(1, Ordering::Relaxed);
        self.stats
            .compute
            .record(self.clock.now_ns().saturating_sub(start_ns));
        match write {
            Ok(()) => TickOutcome::Continue,
            Err(e) => self.device_error(e),
        }
    }

    fn device_error(&mut self, e: DeviceError) -> TickOutcome {
        match e {
            DeviceError::Force(_) => {
                self.cut(FaultCause::DeviceForce);
                TickOutcome::Continue
            }
            DeviceError::Fatal(message) => TickOutcome::Stop(StopReason::DeviceFailed(message)),
            DeviceError::Ended => TickOutcome::Stop(StopReason::Ended),
        }
    }

    /// Zero force, for shutdown and after a panic: one more frame with nothing in it, written
    /// even if the read fails.
    pub fn zero(&mut self, device: &mut dyn Device) -> Result<(), DeviceError> {
        self.armed.disarm();
        let _not_a_fault = self.safety.fault(FaultCause::Disarmed);
        let read = device.read(self.clock.now_ns()).map(|_| ());
        device.write(Vector3::zeros()).and(read)
    }

    /// Marks a panic (the thread's boundary caught it): the force is cut.
    pub fn panicked(&mut self) {
        self.cut(FaultCause::Panic);
    }
}

/// How to run the loop's thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreadOptions {
    /// Ask for SCHED_FIFO at this priority (falls back quietly).
    pub realtime_priority: Option<i32>,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
}

impl Default for ThreadOptions {
    fn default() -> Self {
        Self {
            realtime_priority: Some(80),
            cpu: None,
        }
    }
}

/// A running loop thread.
pub struct ServoThread {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<StopReason>,
    sched: SchedClass,
    stats: Arc<LoopStats>,
}

impl ServoThread {
    /// Starts the loop on its own thread, ticking `device` every `period_ns` on absolute
    /// deadlines (start + n * period) of the monotonic clock. A tick that runs past the next
    /// deadline does not make the loop burst: it re-anchors on the next deadline in the future.
    pub fn spawn<C: Clock + 'static>(
        servo: Servo<C>,
        device: Box<dyn Device>,
        options: ThreadOptions,
    ) -> std::io::Result<Self> {
        Self::spawn_with(servo, device, None, options)
    }

    /// As [`ServoThread::spawn`], with a second device holding the syringe's plunger (declared to
    /// the loop with [`Servo::hold_syringe_with`]): both are ticked together ([`Servo::tick_pair`])
    /// and both are left with zero force.
    pub fn spawn_pair<C: Clock + 'static>(
        servo: Servo<C>,
        needle: Box<dyn Device>,
        syringe: Box<dyn Device>,
        options: ThreadOptions,
    ) -> std::io::Result<Self> {
        Self::spawn_with(servo, needle, Some(syringe), options)
    }

    fn spawn_with<C: Clock + 'static>(
        mut servo: Servo<C>,
        mut device: Box<dyn Device>,
        mut syringe: Option<Box<dyn Device>>,
        options: ThreadOptions,
    ) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::clone(servo.stats());
        let (sched_tx, sched_rx) = std::sync::mpsc::sync_channel(1);
        let flag = Arc::clone(&stop);
        let period = servo.config.period_ns;
        let handle = std::thread::Builder::new()
            .name("servo".into())
            .spawn(move || {
                if let Some(cpu) = options.cpu {
                    rt::pin_to_cpu(cpu);
                }
                let sched = options
                    .realtime_priority
                    .map_or(SchedClass::Other, rt::try_realtime);
                // The receiver waits for this before spawn returns; it cannot be gone.
                let _sent = sched_tx.send(sched).is_ok();
                let start = rt::monotonic_ns();
                let mut n: u64 = 0;
                let reason = loop {
                    if flag.load(Ordering::Relaxed) {
                        break StopReason::Requested;
                    }
                    n += 1;
                    rt::sleep_until(start + n * period);
                    let tick = || match syringe.as_deref_mut() {
                        Some(s) => servo.tick_pair(device.as_mut(), s),
                        None => servo.tick(device.as_mut()),
                    };
                    match catch_unwind(AssertUnwindSafe(tick)) {
                        Ok(TickOutcome::Continue) => {}
                        Ok(TickOutcome::Stop(reason)) => break reason,
                        Err(payload) => {
                            // A payload's destructor may panic too; it must not skip the zeroing.
                            let _dropped =
                                catch_unwind(AssertUnwindSafe(move || drop(payload))).is_ok();
                            servo.panicked();
                            break StopReason::Panicked;
                        }
                    }
                    let now = rt::monotonic_ns();
                    if now > start + (n + 1) * period {
                        n = (now - start) / period;
                    }
                };
                // Whatever stopped the loop, the last word to the device is zero force.
                let _zeroed =
                    catch_unwind(AssertUnwindSafe(|| servo.zero(device.as_mut()))).is_ok();
                if let Some(s) = syringe.as_deref_mut() {
                    let _zeroed = catch_unwind(AssertUnwindSafe(|| servo.zero(s))).is_ok();
                }
                reason
            })?;
        let sched = sched_rx.recv().unwrap_or(SchedClass::Other);
        Ok(Self {
            stop,
            handle,
            sched,
            stats,
        })
    }

    /// The scheduling class the thread got.
    pub fn sched_class(&self) -> SchedClass {
        self.sched
    }

    /// The loop's statistics.
    pub fn stats(&self) -> &Arc<LoopStats> {
        &self.stats
    }

    /// Whether the loop has stopped by itself.
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stops the loop (force zeroed first) and says why it stopped.
    pub fn stop(self) -> StopReason {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or(StopReason::Panicked)
    }
}
