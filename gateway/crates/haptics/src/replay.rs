//! A recording played back: the stylus exactly as it was, frame by frame, with the loop's own
//! inputs of each frame (syringe, plunger, sliders) and its timing, so that the loop driven by it
//! steps the model exactly as the recorded session did.
//!
//! Timing: the loop's period is the model's time step, so a replay must give the loop the
//! recorded tick times. [`ReplayDevice::clock`] is the clock to build the [`crate::servo::Servo`]
//! with: it reads the time of the frame the next tick will read. (The thread that runs the loop
//! still paces it on the real clock, so a replay runs in real time.)

use nalgebra::Vector3;

use crate::clock::FakeClock;
use crate::device::{Device, DeviceError, DeviceFacts, DeviceState, RecordedInputs};

/// One recorded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayFrame {
    /// When the tick started, ns (the recording's clock).
    pub t_ns: u64,
    /// The period the model was stepped by at this tick, ns.
    pub dt_ns: u64,
    /// The stylus.
    pub state: DeviceState,
    /// The loop's inputs at this frame.
    pub inputs: RecordedInputs,
}

/// A recorded session's device input, played back one frame per tick.
#[derive(Debug, Clone)]
pub struct ReplayDevice {
    facts: DeviceFacts,
    frames: Vec<ReplayFrame>,
    next: usize,
    clock: FakeClock,
    forces_written: u64,
}

impl ReplayDevice {
    /// Plays `frames` with the recorded device's `facts` (backend reported as `replay`).
    pub fn new(mut facts: DeviceFacts, frames: Vec<ReplayFrame>) -> Self {
        facts.backend = "replay";
        facts.owns_clock = false;
        let clock = FakeClock::at(frames.first().map_or(0, |f| f.t_ns));
        Self {
            facts,
            frames,
            next: 0,
            clock,
            forces_written: 0,
        }
    }

    /// The clock the loop must run on: the recorded time of the next frame.
    pub fn clock(&self) -> FakeClock {
        self.clock.clone()
    }

    /// When the tick before the first frame started (give it to
    /// [`crate::servo::Servo::continue_from`]), so that the first step is the recorded one.
    pub fn previous_tick_ns(&self) -> Option<u64> {
        self.frames.first().map(|f| f.t_ns.saturating_sub(f.dt_ns))
    }

    /// How many frames are left.
    pub fn remaining(&self) -> usize {
        self.frames.len() - self.next
    }

    /// How many forces the loop has written (a recording cannot feel them).
    pub fn forces_written(&self) -> u64 {
        self.forces_written
    }
}

impl Device for ReplayDevice {
    fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    fn read(&mut self, _t_ns: u64) -> Result<DeviceState, DeviceError> {
        let frame = self.frames.get(self.next).ok_or(DeviceError::Ended)?;
        let state = frame.state;
        // The next tick starts at the next frame's recorded time (or a nominal period later).
        let next_t = self
            .frames
            .get(self.next + 1)
            .map_or(frame.t_ns + 1_000_000, |f| f.t_ns);
        self.clock.set(next_t);
        self.next += 1;
        Ok(state)
    }

    /// A recording cannot feel: the force is counted, not rendered.
    fn write(&mut self, _force_n: Vector3<f64>) -> Result<(), DeviceError> {
        self.forces_written += 1;
        Ok(())
    }

    fn recorded_inputs(&self) -> RecordedInputs {
        self.next
            .checked_sub(1)
            .and_then(|i| self.frames.get(i))
            .map_or_else(RecordedInputs::default, |f| f.inputs)
    }
}
