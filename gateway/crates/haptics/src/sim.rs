//! The simulated stylus: a hand on a Touch, good enough to train with and to test against.
//!
//! The hand is a mass pushed by the hand's own spring and damper towards a target (or by a constant
//! force along the needle), against the force the device renders. A puncture drops the
//! resistance, so the tip jumps ahead and overshoots before the hand catches it, as a human hand
//! does. The target comes from a [`Script`] (tests and benchmarks) or from
//! [`DeviceCommand::HandTarget`] (the browser's keyboard, mouse or gamepad).
//!
//! The sim's device frame is the patient frame: the servo loop's transform for it is the identity.

use nalgebra::{UnitQuaternion, Vector3};
use tuohy_model::NeedleAngles;

use crate::device::{Device, DeviceCommand, DeviceError, DeviceFacts, DeviceState};

/// The hand holding the stylus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandParams {
    /// The moving mass (hand, stylus and linkage), kg.
    pub mass_kg: f64,
    /// The hand's stiffness towards its target, N/mm.
    pub stiffness_n_per_mm: f64,
    /// The hand's damping, N s/mm.
    pub damping_n_s_per_mm: f64,
}

impl Default for HandParams {
    /// A firm grip: 150 g, 1 N/mm, half of critical damping. Against the 2-3 N a Touch renders in
    /// the ligaments the tip lags its target by 2-3 mm, and a pop throws it ahead.
    fn default() -> Self {
        Self {
            mass_kg: 0.15,
            stiffness_n_per_mm: 1.0,
            damping_n_s_per_mm: 0.012,
        }
    }
}

/// One step of a script.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Points the stylus along these angles (instantly).
    Aim(NeedleAngles),
    /// Moves the hand's target in a straight line to `to_mm` at `speed_mm_s`.
    MoveTo {
        /// Where to, patient frame, mm.
        to_mm: Vector3<f64>,
        /// How fast, mm/s.
        speed_mm_s: f64,
    },
    /// Pushes with a constant force along the stylus until the tip is `depth_mm` past `entry_mm`
    /// along the stylus's direction, or `timeout_s` has passed; the hand keeps the tip on the
    /// line through `entry_mm`.
    Push {
        /// The force, N.
        force_n: f64,
        /// The line's point on the skin, mm.
        entry_mm: Vector3<f64>,
        /// How deep to push, mm.
        depth_mm: f64,
        /// The longest the push may last, s.
        timeout_s: f64,
    },
    /// Stays where the target is for `seconds`.
    Hold {
        /// How long, s.
        seconds: f64,
    },
    /// Holds these buttons from now on.
    Buttons(u8),
}

/// A scripted hand: steps in order, optionally repeated for ever.
#[derive(Debug, Clone, PartialEq)]
pub struct Script {
    /// The steps.
    pub steps: Vec<Step>,
    /// Whether to start again after the last step.
    pub repeat: bool,
}

impl Script {
    /// Aim at `angles`, come down to 5 mm above `entry_mm`, insert at `speed_mm_s` to
    /// `depth_mm` along the needle, hold `hold_s`, and withdraw to above the skin.
    pub fn insertion(
        entry_mm: Vector3<f64>,
        angles: NeedleAngles,
        depth_mm: f64,
        speed_mm_s: f64,
        hold_s: f64,
    ) -> Self {
        let axis = angles.direction();
        let above = entry_mm - axis * 5.0;
        Self {
            steps: vec![
                Step::Aim(angles),
                Step::MoveTo {
                    to_mm: above,
                    speed_mm_s: 50.0,
                },
                Step::MoveTo {
                    to_mm: entry_mm + axis * depth_mm,
                    speed_mm_s,
                },
                Step::Hold { seconds: hold_s },
                Step::MoveTo {
                    to_mm: above,
                    speed_mm_s,
                },
            ],
            repeat: false,
        }
    }

    /// The same, repeated for ever.
    pub fn repeated(mut self) -> Self {
        self.repeat = true;
        self
    }
}

/// Where the script is.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cursor {
    step: usize,
    started_ns: Option<u64>,
    from_mm: Vector3<f64>,
}

/// The simulated device.
#[derive(Debug, Clone)]
pub struct SimDevice {
    facts: DeviceFacts,
    hand: HandParams,
    position_mm: Vector3<f64>,
    velocity_mm_s: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
    force_n: Vector3<f64>,
    target_mm: Vector3<f64>,
    target_velocity_mm_s: Vector3<f64>,
    push: Option<(f64, Vector3<f64>)>,
    buttons: u8,
    script: Option<Script>,
    cursor: Cursor,
    finished: bool,
    last_ns: Option<u64>,
}

/// The longest step the hand's integration takes at once, s (a stalled loop must not fling it).
const MAX_DT_S: f64 = 0.005;

impl SimDevice {
    /// A Touch's published figures, for the simulated one.
    pub fn touch_like_facts() -> DeviceFacts {
        DeviceFacts {
            backend: "sim",
            model: "Simulated Touch".into(),
            serial: "SIM-0001".into(),
            nominal_max_force_n: 3.3,
            max_continuous_force_n: 0.88,
            max_stiffness_n_per_mm: 1.0,
            max_damping_n_s_per_mm: 0.005,
            workspace_min_mm: Vector3::new(-80.0, -60.0, -35.0),
            workspace_max_mm: Vector3::new(80.0, 60.0, 35.0),
            dof_in: 6,
            dof_out: 3,
            owns_clock: false,
        }
    }

    /// A stylus resting 20 mm above the skin at the origin, pointing straight in.
    pub fn new(hand: HandParams) -> Self {
        let start = Vector3::new(0.0, 0.0, 20.0);
        Self {
            facts: Self::touch_like_facts(),
            hand,
            position_mm: start,
            velocity_mm_s: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
            force_n: Vector3::zeros(),
            target_mm: start,
            target_velocity_mm_s: Vector3::zeros(),
            push: None,
            buttons: 0,
            script: None,
            cursor: Cursor {
                step: 0,
                started_ns: None,
                from_mm: start,
            },
            finished: false,
            last_ns: None,
        }
    }

    /// Driven by `script`.
    pub fn scripted(hand: HandParams, script: Script) -> Self {
        Self {
            script: Some(script),
            ..Self::new(hand)
        }
    }

    /// Whether a non-repeating script has run all its steps.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// Where the hand wants the tip, mm.
    pub fn target_mm(&self) -> Vector3<f64> {
        self.target_mm
    }

    /// The force last rendered on the stylus, N.
    pub fn last_force_n(&self) -> Vector3<f64> {
        self.force_n
    }

    fn rotation_for(angles: &NeedleAngles) -> UnitQuaternion<f64> {
        UnitQuaternion::rotation_between(&Vector3::new(0.0, 0.0, -1.0), &angles.direction())
            .unwrap_or_else(UnitQuaternion::identity)
    }

    /// Advances the script to `t_ns`, setting the hand's target. Bounded: at most one pass over
    /// the steps per frame.
    fn run_script(&mut self, t_ns: u64) {
        let Some(script) = &self.script else { return };
        if self.finished || script.steps.is_empty() {
            return;
        }
        for _ in 0..script.steps.len() {
            let step = script.steps[self.cursor.step];
            let started = *self.cursor.started_ns.get_or_insert(t_ns);
            if self.cursor.step == 0 && started == t_ns {
                self.cursor.from_mm = self.target_mm;
            }
            let elapsed_s = t_ns.saturating_sub(started) as f64 * 1e-9;
            let done = match step {
                Step::Aim(angles) => {
                    self.rotation = Self::rotation_for(&angles);
                    true
                }
                Step::Buttons(b) => {
                    self.buttons = b;
                    true
                }
                Step::Hold { seconds } => {
                    self.target_velocity_mm_s = Vector3::zeros();
                    elapsed_s >= seconds
                }
                Step::MoveTo { to_mm, speed_mm_s } => {
                    let path = to_mm - self.cursor.from_mm;
                    let length = path.norm();
                    let travelled = speed_mm_s * elapsed_s;
                    if length < 1e-9 || travelled >= length {
                        self.target_mm = to_mm;
                        self.target_velocity_mm_s = Vector3::zeros();
                        true
                    } else {
                        let unit = path / length;
                        self.target_mm = self.cursor.from_mm + unit * travelled;
                        self.target_velocity_mm_s = unit * speed_mm_s;
                        false
                    }
                }
                Step::Push {
                    force_n,
                    entry_mm,
                    depth_mm,
                    timeout_s,
                } => {
                    let axis = self.rotation * Vector3::new(0.0, 0.0, -1.0);
                    let depth = (self.position_mm - entry_mm).dot(&axis);
                    // The hand holds the tip on the line; along it, only the constant push.
                    self.target_mm = entry_mm + axis * depth;
                    self.target_velocity_mm_s = Vector3::zeros();
                    self.push = Some((force_n, axis));
                    let done = depth >= depth_mm || elapsed_s >= timeout_s;
                    if done {
                        self.push = None;
                        self.target_mm = self.position_mm;
                    }
                    done
                }
            };
            if !done {
                return;
            }
            self.cursor.from_mm = self.target_mm;
            self.cursor.started_ns = Some(t_ns);
            if self.cursor.step + 1 < script.steps.len() {
                self.cursor.step += 1;
            } else if script.repeat {
                self.cursor.step = 0;
            } else {
                self.finished = true;
                return;
            }
        }
    }

    /// Integrates the hand over `dt_s` (semi-implicit Euler).
    fn integrate(&mut self, dt_s: f64) {
        let h = &self.hand;
        let mut hand_n = (self.target_mm - self.position_mm) * h.stiffness_n_per_mm
            + (self.target_velocity_mm_s - self.velocity_mm_s) * h.damping_n_s_per_mm;
        if let Some((force_n, axis)) = self.push {
            // Along the axis the hand pushes with a constant force, not a spring.
            hand_n -= axis * hand_n.dot(&axis);
            hand_n += axis * (force_n - h.damping_n_s_per_mm * self.velocity_mm_s.dot(&axis));
        }
        let accel_mm_s2 = (hand_n + self.force_n) * (1000.0 / h.mass_kg);
        self.velocity_mm_s += accel_mm_s2 * dt_s;
        self.position_mm += self.velocity_mm_s * dt_s;
    }
}

impl Device for SimDevice {
    fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    fn read(&mut self, t_ns: u64) -> Result<DeviceState, DeviceError> {
        let dt_s = self.last_ns.map_or(0.001, |last| {
            (t_ns.saturating_sub(last) as f64 * 1e-9).min(MAX_DT_S)
        });
        self.last_ns = Some(t_ns);
        self.run_script(t_ns);
        self.integrate(dt_s);
        Ok(DeviceState {
            position_mm: self.position_mm,
            rotation: self.rotation,
            velocity_mm_s: self.velocity_mm_s,
            buttons: self.buttons,
            motor_temperature: None,
        })
    }

    fn write(&mut self, force_n: Vector3<f64>) -> Result<(), DeviceError> {
        self.force_n = if force_n.iter().all(|f| f.is_finite()) {
            force_n
        } else {
            Vector3::zeros()
        };
        Ok(())
    }

    fn command(&mut self, command: &DeviceCommand) {
        let DeviceCommand::HandTarget {
            position_mm,
            rotation,
            buttons,
        } = *command;
        if position_mm.iter().all(|v| v.is_finite()) {
            self.script = None;
            self.push = None;
            self.target_mm = position_mm;
            self.target_velocity_mm_s = Vector3::zeros();
            self.rotation = rotation;
            self.buttons = buttons;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(
        dev: &mut SimDevice,
        seconds: f64,
        force: impl Fn(&DeviceState) -> Vector3<f64>,
    ) -> Vec<DeviceState> {
        let mut out = Vec::new();
        for i in 0..(seconds * 1000.0) as u64 {
            let s = dev.read(i * 1_000_000).unwrap();
            dev.write(force(&s)).unwrap();
            out.push(s);
        }
        out
    }

    #[test]
    fn the_hand_follows_a_constant_speed_script() {
        let angles = NeedleAngles {
            vertical_deg: 12.0,
            horizontal_deg: 0.0,
        };
        let mut dev = SimDevice::scripted(
            HandParams::default(),
            Script::insertion(Vector3::zeros(), angles, 30.0, 10.0, 0.2),
        );
        let states = run(&mut dev, 8.0, |_| Vector3::zeros());
        assert!(dev.finished());
        let deepest = states
            .iter()
            .map(|s| -s.position_mm.z)
            .fold(f64::MIN, f64::max);
        assert!(
            (deepest - 30.0 * 12f64.to_radians().cos()).abs() < 0.5,
            "{deepest}"
        );
        let dir = states.last().unwrap().direction();
        assert!((NeedleAngles::of(&dir).vertical_deg - 12.0).abs() < 1e-9);
    }

    #[test]
    fn a_sudden_loss_of_resistance_overshoots() {
        // A wall of 2 N/mm at z = -10 that gives way (a "pop") once it pushes back with 2 N.
        let mut dev = SimDevice::scripted(
            HandParams::default(),
            Script::insertion(Vector3::zeros(), NeedleAngles::default(), 20.0, 5.0, 2.0),
        );
        let popped = std::cell::Cell::new(false);
        let states = run(&mut dev, 6.0, |s| {
            let depth = -s.position_mm.z - 10.0;
            if popped.get() || depth <= 0.0 {
                return Vector3::zeros();
            }
            if 2.0 * depth > 2.0 {
                popped.set(true);
            }
            Vector3::new(0.0, 0.0, 2.0 * depth)
        });
        assert!(popped.get());
        // The target passes 11 mm slowly; the tip leaps past it.
        let max_speed = states
            .iter()
            .map(|s| -s.velocity_mm_s.z)
            .fold(f64::MIN, f64::max);
        assert!(
            max_speed > 20.0,
            "the tip jumps ahead after the pop: {max_speed} mm/s"
        );
    }

    #[test]
    fn a_hand_target_command_takes_over_from_the_script() {
        let mut dev = SimDevice::scripted(
            HandParams::default(),
            Script::insertion(Vector3::zeros(), NeedleAngles::default(), 20.0, 5.0, 2.0).repeated(),
        );
        dev.command(&DeviceCommand::HandTarget {
            position_mm: Vector3::new(5.0, 0.0, 10.0),
            rotation: UnitQuaternion::identity(),
            buttons: 2,
        });
        let s = run(&mut dev, 2.0, |_| Vector3::zeros());
        let last = s.last().unwrap();
        assert!((last.position_mm - Vector3::new(5.0, 0.0, 10.0)).norm() < 0.1);
        assert_eq!(last.buttons, 2);
    }
}
