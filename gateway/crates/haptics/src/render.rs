//! From the model's force to the device's: the mapping into the device's range, and the safety
//! layer that decides how much of it reaches the hand.
//!
//! The mapping. The model reaches 12.1 N at the flavum; a Touch renders about 3.3 N peak and under
//! 1 N continuously. The axial force is scaled linearly, `rendered = gain * f` with `gain` set so
//! that the training profile's largest force short of bone (the flavum's puncture, 12.133 N, table
//! 12's MSf) renders at 90 % of the device's nominal maximum: 0.245 on a Touch, near the 0.32 of
//! Davidor et al. 2023. A linear map keeps every relative change of the model's force exactly:
//! each pop, the rise from the interspinous ligament to the flavum (+62 %), the loss of resistance,
//! the dura's click (a force JND is 7-10 %, and a saturating curve had squeezed the flavum's rise
//! to +22 %). Bone is not a force of this curve: the model's bone proxy pulls the needle back with
//! a spring at the device's own stable stiffness, passed through as it is with the lateral forces
//! (the restriction spring, skin friction), so bone reaches the device's maximum however hard the
//! hand pushes. The total is then limited to the device's nominal maximum, derated towards its
//! continuous maximum as its motors warm.
//!
//! The safety layer. The force ramps in over `ramp_ns` at start and after every fault; a fault
//! (a non-finite force, a device force error, a streak of late ticks, a panic, disarming) gives
//! zero at once, and the force re-engages only after the model's force has stayed below
//! `rearm_force_n` for `rearm_hold_ns` (the user has let it fall), then ramps in again.

use nalgebra::Vector3;

use crate::device::DeviceFacts;

/// The model-to-device force mapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceMap {
    /// Rendered newtons per model newton along the needle.
    pub gain: f64,
    /// The device's nominal maximum: never exceeded, N.
    pub max_n: f64,
    /// The device's continuous maximum, the limit once its motors are hot, N.
    pub continuous_n: f64,
}

/// The model force the gain is set by: the training profile's largest short of bone (the
/// flavum's puncture, table 12's MSf), N.
pub const REFERENCE_FORCE_N: f64 = 12.133;
/// The fraction of the device's nominal maximum [`REFERENCE_FORCE_N`] renders at.
pub const PEAK_FRACTION: f64 = 0.9;
/// Motor temperature (0..1) at which derating begins, and at which it reaches the continuous limit.
pub const DERATE_FROM: f64 = 0.5;
/// See [`DERATE_FROM`].
pub const DERATE_TO: f64 = 0.9;

impl ForceMap {
    /// The mapping for a device.
    pub fn for_device(facts: &DeviceFacts) -> Self {
        // A device that reports nonsense gets no force at all rather than an unlimited one.
        let sane = |v: f64| if v.is_finite() { v.max(0.0) } else { 0.0 };
        let max_n = sane(facts.nominal_max_force_n);
        Self {
            gain: PEAK_FRACTION * max_n / REFERENCE_FORCE_N,
            max_n,
            continuous_n: sane(facts.max_continuous_force_n).min(max_n),
        }
    }

    /// The rendered axial force for a model axial force (same sign).
    pub fn axial_n(&self, model_n: f64) -> f64 {
        self.gain * model_n
    }

    /// The force limit at this motor temperature.
    pub fn limit_n(&self, motor_temperature: Option<f64>) -> f64 {
        let t = motor_temperature.filter(|t| t.is_finite()).unwrap_or(0.0);
        let hot = ((t - DERATE_FROM) / (DERATE_TO - DERATE_FROM)).clamp(0.0, 1.0);
        self.continuous_n + (self.max_n - self.continuous_n) * (1.0 - hot)
    }

    /// The rendered force (patient frame) for the model's axial force along `axis` (the insertion
    /// axis, pointing into the body) and its lateral forces, limited to `limit_n`. Returns the
    /// force and whether the limit cut it.
    pub fn render(
        &self,
        axial_n: f64,
        axis: &Vector3<f64>,
        lateral_n: &Vector3<f64>,
        limit_n: f64,
    ) -> (Vector3<f64>, bool) {
        self.limit(-axis * self.axial_n(axial_n) + lateral_n, limit_n)
    }

    /// `f` (N) cut to `limit_n`, and never past the device's nominal maximum. Returns the force
    /// and whether the limit cut it.
    pub fn limit(&self, f: Vector3<f64>, limit_n: f64) -> (Vector3<f64>, bool) {
        // A NaN or oversized limit never lifts the cap; a non-finite force renders as nothing.
        let limit_n = if limit_n.is_finite() {
            limit_n.clamp(0.0, self.max_n)
        } else {
            0.0
        };
        let norm = f.norm();
        if norm <= limit_n {
            (f, false)
        } else if norm.is_finite() {
            (f * (limit_n / norm), true)
        } else {
            (Vector3::zeros(), true)
        }
    }
}

/// Why the force was cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultCause {
    /// A force came out non-finite.
    NonFinite,
    /// The device reported a force error.
    DeviceForce,
    /// Too many late ticks in a row.
    LateStreak,
    /// The tick panicked.
    Panic,
    /// The controlling client asked for no force (or left).
    Disarmed,
}

/// Where the safety layer is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SafetyState {
    /// The force is ramping in since `since_ns`.
    Ramping {
        /// When the ramp began.
        since_ns: u64,
    },
    /// Full force.
    Engaged,
    /// Zero force since a fault; `quiet_since_ns` is when the model's force last fell below the
    /// re-arming threshold.
    Faulted {
        /// Why.
        cause: FaultCause,
        /// When the force became small, if it is.
        quiet_since_ns: Option<u64>,
    },
    /// Disarmed: zero until armed again.
    Disarmed,
}

/// The safety layer's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// How long the force takes to ramp in, ns.
    pub ramp_ns: u64,
    /// Below this model force the user is taken to have let go, N.
    pub rearm_force_n: f64,
    /// For this long, ns.
    pub rearm_hold_ns: u64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            ramp_ns: 500_000_000,
            rearm_force_n: 0.5,
            rearm_hold_ns: 200_000_000,
        }
    }
}

/// A ramp that starts at the first tick that asks for a gain (however long the device took to
/// open after the loop was built).
const RAMP_FROM_FIRST_TICK: u64 = u64::MAX;

/// The safety layer: a gain from 0 to 1 on the rendered force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// Its settings.
    pub config: SafetyConfig,
    /// Its state.
    pub state: SafetyState,
}

impl Safety {
    /// Armed (ramping in from the first tick's time) or disarmed.
    pub fn new(config: SafetyConfig, armed: bool) -> Self {
        let state = if armed {
            SafetyState::Ramping {
                since_ns: RAMP_FROM_FIRST_TICK,
            }
        } else {
            SafetyState::Disarmed
        };
        Self { config, state }
    }

    /// Cuts the force at once. Returns true if this is a new fault (not one already in force).
    pub fn fault(&mut self, cause: FaultCause) -> bool {
        let new = !matches!(
            self.state,
            SafetyState::Faulted { .. } | SafetyState::Disarmed
        );
        if cause == FaultCause::Disarmed {
            self.state = SafetyState::Disarmed;
        } else if new || matches!(self.state, SafetyState::Faulted { .. }) {
            self.state = SafetyState::Faulted {
                cause,
                quiet_since_ns: None,
            };
        }
        new
    }

    /// Arms a disarmed layer (it ramps in once the force is small, like after a fault).
    pub fn arm(&mut self) {
        if self.state == SafetyState::Disarmed {
            self.state = SafetyState::Faulted {
                cause: FaultCause::Disarmed,
                quiet_since_ns: None,
            };
        }
    }

    /// The gain for this tick, given the model's force magnitude.
    pub fn gain(&mut self, t_ns: u64, model_force_n: f64) -> f64 {
        match self.state {
            SafetyState::Engaged => 1.0,
            SafetyState::Disarmed => 0.0,
            SafetyState::Ramping {
                since_ns: RAMP_FROM_FIRST_TICK,
            } => {
                self.state = SafetyState::Ramping { since_ns: t_ns };
                0.0
            }
            SafetyState::Ramping { since_ns } => {
                let g = t_ns.saturating_sub(since_ns) as f64 / self.config.ramp_ns.max(1) as f64;
                if g >= 1.0 {
                    self.state = SafetyState::Engaged;
                    1.0
                } else {
                    g
                }
            }
            SafetyState::Faulted {
                cause,
                quiet_since_ns,
            } => {
                let quiet = model_force_n.is_finite() && model_force_n < self.config.rearm_force_n;
                let since = match (quiet, quiet_since_ns) {
                    (false, _) => None,
                    (true, None) => Some(t_ns),
                    (true, s) => s,
                };
                match since {
                    Some(s) if t_ns.saturating_sub(s) >= self.config.rearm_hold_ns => {
                        self.state = SafetyState::Ramping { since_ns: t_ns }
                    }
                    _ => {
                        self.state = SafetyState::Faulted {
                            cause,
                            quiet_since_ns: since,
                        }
                    }
                }
                0.0
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch() -> DeviceFacts {
        crate::sim::SimDevice::touch_like_facts()
    }

    #[test]
    fn the_mapping_keeps_every_relative_change_and_the_flavum_under_the_maximum() {
        let m = ForceMap::for_device(&touch());
        let flavum = m.axial_n(12.133);
        let epidural = m.axial_n(2.437);
        assert!((flavum - 0.9 * m.max_n).abs() < 1e-9, "{flavum}");
        // The loss of resistance: the model's 80 % fall, kept exactly.
        assert!((1.0 - epidural / flavum - (1.0 - 2.437 / 12.133)).abs() < 1e-12);
        // The rise from the interspinous ligament's end to the flavum's puncture: +62 %.
        assert!((m.axial_n(12.133) / m.axial_n(7.467) - 1.0 - 0.6249).abs() < 1e-3);
        // Monotone and odd: every fall of the model force is a fall of the rendered one.
        let mut last = 0.0;
        for i in 1..=600 {
            let r = m.axial_n(i as f64 * 0.1);
            assert!(r > last);
            last = r;
        }
        assert_eq!(m.axial_n(-3.0), -m.axial_n(3.0));
        // A device reporting nonsense gets no gain at all.
        let mut bad = touch();
        bad.nominal_max_force_n = f64::NAN;
        assert_eq!(ForceMap::for_device(&bad).axial_n(10.0), 0.0);
    }

    #[test]
    fn the_limit_derates_towards_the_continuous_force() {
        let m = ForceMap::for_device(&touch());
        assert_eq!(m.limit_n(None), m.max_n);
        assert_eq!(m.limit_n(Some(0.3)), m.max_n);
        assert_eq!(m.limit_n(Some(0.95)), m.continuous_n);
        let mid = m.limit_n(Some(0.7));
        assert!(mid < m.max_n && mid > m.continuous_n);
        let (f, clamped) = m.render(
            50.0,
            &Vector3::new(0.0, 0.0, -1.0),
            &Vector3::new(3.0, 0.0, 0.0),
            m.max_n,
        );
        assert!(clamped && (f.norm() - m.max_n).abs() < 1e-12);
        // A NaN or oversized limit never lifts the cap; NaN facts give no force at all.
        let axis = Vector3::new(0.0, 0.0, -1.0);
        assert_eq!(
            m.render(50.0, &axis, &Vector3::zeros(), f64::NAN).0,
            Vector3::zeros()
        );
        let (capped, _) = m.render(50.0, &axis, &Vector3::new(9.0, 0.0, 0.0), 99.0);
        assert!((capped.norm() - m.max_n).abs() < 1e-12);
        let mut bad = touch();
        bad.max_continuous_force_n = f64::NAN;
        bad.nominal_max_force_n = f64::INFINITY;
        let m = ForceMap::for_device(&bad);
        let (f, _) = m.render(12.0, &axis, &Vector3::zeros(), m.limit_n(Some(0.99)));
        assert_eq!(f, Vector3::zeros());
    }

    #[test]
    fn faults_cut_at_once_and_rearm_after_the_force_falls() {
        let cfg = SafetyConfig {
            ramp_ns: 100,
            rearm_force_n: 0.5,
            rearm_hold_ns: 50,
        };
        let mut s = Safety::new(cfg, true);
        assert_eq!(s.gain(0, 5.0), 0.0);
        assert_eq!(s.gain(50, 5.0), 0.5);
        assert_eq!(s.gain(100, 5.0), 1.0);
        assert_eq!(s.state, SafetyState::Engaged);
        assert!(s.fault(FaultCause::DeviceForce));
        assert!(!s.fault(FaultCause::DeviceForce));
        assert_eq!(s.gain(101, 5.0), 0.0);
        // The user keeps pushing: no re-arm however long.
        assert_eq!(s.gain(10_000, 5.0), 0.0);
        // Lets go: after the hold, it ramps in again.
        assert_eq!(s.gain(10_001, 0.1), 0.0);
        assert_eq!(s.gain(10_040, 0.1), 0.0);
        assert_eq!(s.gain(10_051, 0.1), 0.0);
        assert!(matches!(s.state, SafetyState::Ramping { .. }));
        assert!(s.gain(10_101, 3.0) > 0.4);
        s.fault(FaultCause::Disarmed);
        assert_eq!(s.gain(20_000, 0.0), 0.0);
        s.arm();
        assert_eq!(s.gain(20_001, 0.0), 0.0);
        assert_eq!(s.gain(20_060, 0.0), 0.0);
        assert!(s.gain(20_160, 0.0) > 0.99);
    }
}
