//! Opening the station's device: its own thread's (sim, replay) or a Touch in OpenHaptics' scheduler.

use super::*;

/// Where the station's loop runs.
pub(super) enum Runner {
    /// Our own thread (sim, replay).
    Thread(ServoThread),
    /// OpenHaptics' scheduler (touch), and why the tick stopped it, if it did.
    Touch(
        Box<tuohy_haptics::touch::RunningTouch>,
        Arc<std::sync::OnceLock<StopReason>>,
    ),
}

/// A device, opened.
pub(super) enum Opened {
    Own(Box<dyn Device>),
    /// A Touch, and the syringe's second Touch if there is one.
    Touch(
        Box<tuohy_haptics::touch::TouchDevice>,
        Option<Box<tuohy_haptics::touch::TouchDevice>>,
    ),
    Replay(Box<tuohy_haptics::replay::ReplayDevice>),
}

/// A device as the welcome and the recordings describe it.
pub(super) fn view_of(f: &DeviceFacts) -> proto::DeviceView {
    proto::DeviceView {
        backend: f.backend.to_owned(),
        model: f.model.clone(),
        serial: f.serial.clone(),
        nominal_max_force_n: f.nominal_max_force_n,
        max_continuous_force_n: f.max_continuous_force_n,
        max_stiffness_n_per_mm: f.max_stiffness_n_per_mm,
    }
}

/// A recorded device's facts: the limits its view keeps, a Touch's for the rest.
pub(super) fn facts_of(d: &proto::DeviceView) -> DeviceFacts {
    DeviceFacts {
        model: d.model.clone(),
        serial: d.serial.clone(),
        nominal_max_force_n: d.nominal_max_force_n,
        max_continuous_force_n: d.max_continuous_force_n,
        max_stiffness_n_per_mm: d.max_stiffness_n_per_mm,
        ..SimDevice::touch_like_facts()
    }
}
