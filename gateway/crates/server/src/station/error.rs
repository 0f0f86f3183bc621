//! Why a station could not start, and why a recording could not be replayed: each a sentence
//! that says what to fix.

use std::path::PathBuf;

use tuohy_haptics::servo::ServoError;
use tuohy_haptics::touch::TouchError;
use tuohy_model::ParamError;
use tuohy_model::needle::NeedleError;
use tuohy_model::patient::PatientError;
use tuohy_model::spine::SpineError;
use tuohy_trainer::TrainerError;

use crate::config::ConfigError;
use crate::recording::ReadError;
use crate::store::StoreError;

/// What `tuohy doctor` is for.
const FIX: &str = "run `tuohy doctor` to see what to fix";

/// Why the station could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The configuration names a device or a syringe it cannot have.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// libHD or the Touch would not open.
    #[error("{0}; {FIX}")]
    Touch(#[source] TouchError),
    /// The syringe's second Touch would not open.
    #[error("the syringe's Touch `{name}`: {source}; {FIX}")]
    SyringeTouch {
        /// Its OpenHaptics configuration name.
        name: String,
        /// What libHD said.
        source: TouchError,
    },
    /// OpenHaptics' scheduler would not run the loop.
    #[error(transparent)]
    Scheduler(TouchError),
    /// The recording to replay.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The configuration's idle patient.
    #[error(transparent)]
    IdlePatient(#[from] PatientError),
    /// The idle patient's needle.
    #[error(transparent)]
    Needle(#[from] NeedleError),
    /// The idle patient's model.
    #[error("{0}")]
    Model(String),
    /// The loop refused the device or the model.
    #[error(transparent)]
    Servo(#[from] ServoError),
    /// A thread of the station's would not start.
    #[error("cannot start the {thread} thread: {source}")]
    Thread {
        /// Which: servo, pump, station.
        thread: &'static str,
        /// The system's reason.
        source: std::io::Error,
    },
    /// The data directory cannot be made.
    #[error("cannot create the data directory {}: {source}", path.display())]
    DataDir {
        /// Where it was to be.
        path: PathBuf,
        /// The system's reason.
        source: std::io::Error,
    },
    /// The session store would not open, or not recover.
    #[error("{}: {source}", path.display())]
    Store {
        /// The database.
        path: PathBuf,
        /// What the store said.
        source: StoreError,
    },
}

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file is not a readable recording.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// It holds no device input.
    #[error("{} has no device input to replay (no /tuohy/input messages)", path.display())]
    NoInput {
        /// The recording.
        path: PathBuf,
    },
    /// Its parameter files no longer parse.
    #[error("{}: the recorded parameter files do not parse: {source}", path.display())]
    Params {
        /// The recording.
        path: PathBuf,
        /// Why.
        source: ParamError,
    },
    /// A recorded sample does not decode.
    #[error("{}: sample {index} does not decode: {source}", path.display())]
    Sample {
        /// The recording.
        path: PathBuf,
        /// Which sample.
        index: usize,
        /// Why.
        source: serde_json::Error,
    },
    /// The recording has no pressure seed (it cannot build the same patient).
    #[error("the recording has no pressure seed")]
    NoSeed,
    /// The recorded patient is outside the model's range.
    #[error(transparent)]
    Patient(#[from] PatientError),
    /// The recorded needle is not one the parameters have.
    #[error(transparent)]
    Needle(#[from] NeedleError),
    /// The recorded spine cannot be built.
    #[error(transparent)]
    Spine(#[from] SpineError),
    /// The recorded attempt's trainer cannot be set up.
    #[error(transparent)]
    Trainer(#[from] TrainerError),
    /// The recorded model cannot be built.
    #[error("{0}")]
    Model(String),
}
