//! Device input read back from a recording: the stylus exactly as it was, frame by frame.
//! (The sessions issue adds the file format; this takes the frames however they were read.)

use nalgebra::Vector3;

use crate::device::{Device, DeviceError, DeviceFacts, DeviceState};

/// A recorded session's device input, played back one frame per tick.
#[derive(Debug, Clone)]
pub struct ReplayDevice {
    facts: DeviceFacts,
    frames: Vec<DeviceState>,
    next: usize,
    forces_written: u64,
}

impl ReplayDevice {
    /// Plays `frames` with the recorded device's `facts` (backend reported as `replay`).
    pub fn new(mut facts: DeviceFacts, frames: Vec<DeviceState>) -> Self {
        facts.backend = "replay";
        facts.owns_clock = false;
        Self {
            facts,
            frames,
            next: 0,
            forces_written: 0,
        }
    }

    /// How many frames are left.
    pub fn remaining(&self) -> usize {
        self.frames.len() - self.next
    }
}

impl Device for ReplayDevice {
    fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    fn read(&mut self, _t_ns: u64) -> Result<DeviceState, DeviceError> {
        let frame = self
            .frames
            .get(self.next)
            .copied()
            .ok_or(DeviceError::Ended)?;
        self.next += 1;
        Ok(frame)
    }

    /// A recording cannot feel: the force is counted, not rendered.
    fn write(&mut self, _force_n: Vector3<f64>) -> Result<(), DeviceError> {
        self.forces_written += 1;
        Ok(())
    }
}
