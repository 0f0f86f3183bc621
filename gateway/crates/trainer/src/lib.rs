//! The trainer: the procedure's steps, the 23 challenges of the thesis's table 15, scoring and
//! metrics, judged in the gateway from the servo's samples and the trainee's commands, so that a
//! browser cannot award itself points.
//!
//! Pure logic: no I/O besides parsing the challenges file's text, no threads, no clock (time is
//! the samples' `t_ns`), no randomness but a seed. The server runs one [`Trainer`] per attempt off
//! the servo thread and feeds it, in order, every [`tuohy_tick::Sample`]
//! ([`Trainer::on_sample`]) and every user [`Command`] ([`Trainer::on_command`]); each call
//! appends what happened to a caller's `Vec<TrainerEvent>`; [`Trainer::state`] is the HUD's view
//! and [`Trainer::finish`] the [`Summary`] to store. [`status()`] turns a history of summaries into
//! titles and badges. The same samples and commands always give the same events, score and
//! metrics.
//!
//! How it is put together:
//! - [`catalogue`]: the data file `assets/trainer/challenges.toml`: each challenge's id, step,
//!   name, description, table 15's points and its completion rule as data (a closed set of rule
//!   kinds), the modes (lists of steps, with a goal) and the score multiplier.
//! - [`rules`]: the engine that interprets the rule kinds, and when each completes or fails.
//! - [`anatomy`]: the spine in the patient frame (interspaces, spinous processes, markers, bone
//!   volumes) and the back's palpation surface.
//! - [`settings`]: difficulty (patient preset, flexion, aids, false losses of resistance, the
//!   vein's probability) and the multiplier.
//! - [`metrics`], [`summary`], [`status`]: what an attempt measured, its summary, the standing.
//! - [`cusum`]: the learning curve's CUSUM over a trainee's successes and failures.
//!
//! Choices where the thesis is silent or inconsistent (each also at its place):
//! - Table 15 has 23 challenges and the catheter step asks for more actions (rotate the
//!   bevel, thread 3-4 cm, remove the needle without pulling the catheter, fix it): the actions are
//!   folded into table 15's three catheter challenges (the bevel is a condition of "insert
//!   catheter"), so the points stay table 15's and there are exactly 23.
//! - Penalties (dural perforation -1000, bone -250) are challenges with negative points that
//!   "complete" when the fault happens, once each per attempt (the metrics count every bone
//!   contact). They are watched for the whole attempt when their step is in the mode. A dural
//!   puncture penalty zeroes the score (the issue); the tutorial's dura perforation is a goal, not
//!   a penalty. The score is `max(points, 0) * multiplier`: bone contacts cannot make it negative.
//! - Other challenges are watched only while their step is current, and a step ends when each of
//!   its challenges with positive points has completed or failed; rules read state (the layer the
//!   tip is in), not edges, so a state already reached when a step begins counts at once.
//! - A failure is final for the attempt (a pressure check skipped by advancing past the layer, a
//!   wrong mark, a needle before the skin was clean or anaesthetised, a catheter threaded with the
//!   bevel away from the head). What neither completed nor failed is "missed" in the summary.
//! - "Muscle" is the supraspinous ligament (as in tables 14 and 18 and the model's profile).
//! - Bone: the model knows only the vertebral body past the stack; the spinous processes and the
//!   laminae are volumes here ([`anatomy`]), tested at the tip's position. Until the model renders
//!   them the trainee will not feel them; the trainer still counts the contact.
//! - The bevel's opening is the stylus's local +X axis; the bevel angle is its signed angle from
//!   cephalad about the needle's axis. A stylus aimed with the simulated hand's `Aim` faces the
//!   patient's left (90 degrees), as a Tuohy is often inserted on the midline, so it must be
//!   turned to face the head before the catheter. `RotateBevel` adds to the stylus's roll.
//! - The catheter is moved by commands while the catheter tool is in hand (the Tuohy stays where
//!   it was). Removing the needle is either the command (careful) or withdrawing the stylus out of
//!   the skin with the Tuohy in hand; withdrawing faster than the rule's speed drags the catheter
//!   out by the distance withdrawn that fast.
//! - Blood in the catheter (section 2.1): whether this attempt's catheter meets a vein is drawn
//!   once from the seed with the difficulty's probability; it shows when the catheter is
//!   [`trainer::BLOOD_AT_MM`] past the tip; the catheter must be withdrawn into the needle and
//!   re-threaded with the bevel turned at least [`trainer::MIN_REROTATION_DEG`], within the bevel
//!   tolerance (a slight turn, as the thesis says). Re-threading without the turn meets the vein
//!   again.
//! - The multiplier's numbers are in the data file: 1 with every aid on, +0.25 depth off,
//!   +0.25 layers hidden, +0.15 angles off, +0.10 force readout off, +0.25 false losses on.

pub mod anatomy;
pub mod catalogue;
pub mod cusum;
pub mod error;
pub mod metrics;
pub mod rules;
pub mod settings;
pub mod status;
pub mod summary;
pub mod trainer;

pub use anatomy::{Anatomy, Bone, BonePiece, BoneShape};
pub use catalogue::{Catalogue, CatalogueError, Challenge, Mode, ProcedureStep, Rule};
pub use cusum::{Cusum, CusumError, CusumParams, cusum};
pub use error::TrainerError;
pub use metrics::{Metrics, PressureCheck, Probing};
pub use settings::{Approach, Difficulty, PatientPreset, Sex, TargetInterspace, VisualAids};
pub use status::{Badge, Status, status};
pub use summary::{ChallengeResult, Outcome, Summary};
pub use trainer::{
    CatheterView, ChallengeView, Command, Tool, Trainer, TrainerConfig, TrainerEvent, TrainerState,
    Warning,
};
