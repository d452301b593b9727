//! The safety supervisor: an explicit state machine evaluated inside the control loop, every
//! period, before anything reaches the actuator (`../shared/DESIGN.md` §8).
//!
//! ```text
//!          start            aligned           watchdog
//!   Idle ────────► Aligning ───────► Engaged ─────────► SafeHold
//!    ▲                ▲                                    │
//!    │                └──────── fresh remote samples ──────┘
//!    │ acknowledge
//!  Faulted ◄──── any state: NaN/inf, force / position / velocity limit, e-stop
//! ```
//!
//! - **Watchdog** on the time since the newest remote sample *arrived* (not its send time, which
//!   an injected or real delay makes old by design): default 20 ms, at most
//!   [`MAX_WATCHDOG_S`]. Expiry while aligning or engaged → `SafeHold`; fresh samples again →
//!   `Aligning` (re-align, ramp forces from zero), never a jump.
//! - **Faults** latch with their [`FaultReason`] until acknowledged; acknowledging returns to
//!   `Idle`, and a new `start` is needed to move again.
//! - **Aligning** lasts `align_s`: the station core ramps its force channel from zero and pulls
//!   the position offset it found at entry to zero over that time.
//!
//! Pure and allocation-free: the runtime turns changes of [`Supervisor::state`] into logs,
//! recording entries and status, outside the loop.

use serde::{Deserialize, Serialize};

/// The hard upper bound of the watchdog (s): no configuration may let a slave act on remote
/// data older than this.
pub const MAX_WATCHDOG_S: f64 = 0.1;

/// Where the station is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyState {
    /// Not started: holds still.
    Idle,
    /// Re-aligning to the peer: force ramping up, position offset ramping out.
    Aligning,
    /// Bilateral control running.
    Engaged,
    /// Remote data stale: the slave holds its pose, the master goes limp with damping.
    SafeHold,
    /// A latched fault: holds until acknowledged.
    Faulted,
}

impl SafetyState {
    /// A stable name for logs and status.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Aligning => "aligning",
            Self::Engaged => "engaged",
            Self::SafeHold => "safe_hold",
            Self::Faulted => "faulted",
        }
    }
}

/// Why the supervisor left normal operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultReason {
    /// No remote sample arrived within the watchdog (SafeHold, not a latched fault).
    WatchdogExpired,
    /// The slave's tip force exceeded the limit.
    ForceLimit,
    /// Position outside the stroke.
    PositionLimit,
    /// Velocity above the limit.
    VelocityLimit,
    /// A non-finite measurement, estimate or command.
    NonFinite,
    /// An e-stop from the control channel or the operator.
    EStop,
}

impl FaultReason {
    /// A stable name for logs and status.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::WatchdogExpired => "watchdog_expired",
            Self::ForceLimit => "force_limit",
            Self::PositionLimit => "position_limit",
            Self::VelocityLimit => "velocity_limit",
            Self::NonFinite => "non_finite",
            Self::EStop => "e_stop",
        }
    }
}

/// The limits the supervisor enforces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyLimits {
    /// Longest time without a remote sample arriving (s); at most [`MAX_WATCHDOG_S`].
    #[serde(default = "default_watchdog_s")]
    pub watchdog_s: f64,
    /// Largest tip force (N): the thesis's bleeding threshold, 1.5 N, by default.
    #[serde(default = "default_force_limit_n")]
    pub force_limit_n: f64,
    /// Stroke: lowest allowed position (m).
    #[serde(default = "default_position_min_m")]
    pub position_min_m: f64,
    /// Stroke: highest allowed position (m).
    #[serde(default = "default_position_max_m")]
    pub position_max_m: f64,
    /// Largest speed (m/s).
    #[serde(default = "default_velocity_limit_m_s")]
    pub velocity_limit_m_s: f64,
    /// How long re-alignment takes (s).
    #[serde(default = "default_align_s")]
    pub align_s: f64,
}

fn default_watchdog_s() -> f64 {
    0.020
}
fn default_force_limit_n() -> f64 {
    1.5
}
fn default_position_min_m() -> f64 {
    -10e-3
}
fn default_position_max_m() -> f64 {
    10e-3
}
fn default_velocity_limit_m_s() -> f64 {
    0.1
}
fn default_align_s() -> f64 {
    0.2
}

impl Default for SafetyLimits {
    fn default() -> Self {
        Self {
            watchdog_s: default_watchdog_s(),
            force_limit_n: default_force_limit_n(),
            position_min_m: default_position_min_m(),
            position_max_m: default_position_max_m(),
            velocity_limit_m_s: default_velocity_limit_m_s(),
            align_s: default_align_s(),
        }
    }
}

/// A limit that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("safety limit `{field}`: {reason}")]
pub struct LimitError {
    /// The field.
    pub field: &'static str,
    /// Why.
    pub reason: String,
}

impl SafetyLimits {
    /// Checks that every limit is usable.
    ///
    /// # Errors
    /// The first unusable field, named.
    pub fn validate(&self) -> Result<(), LimitError> {
        let bad = |field, reason: String| Err(LimitError { field, reason });
        if !(self.watchdog_s > 0.0 && self.watchdog_s <= MAX_WATCHDOG_S) {
            return bad(
                "watchdog_s",
                format!("{} s is not in (0, {MAX_WATCHDOG_S}] s", self.watchdog_s),
            );
        }
        for (field, v) in [
            ("force_limit_n", self.force_limit_n),
            ("velocity_limit_m_s", self.velocity_limit_m_s),
            ("align_s", self.align_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be positive and finite"));
            }
        }
        if !(self.position_min_m.is_finite()
            && self.position_max_m.is_finite()
            && self.position_min_m < self.position_max_m)
        {
            return bad(
                "position_min_m",
                format!(
                    "[{}, {}] m is not a stroke",
                    self.position_min_m, self.position_max_m
                ),
            );
        }
        Ok(())
    }
}

/// What the supervisor looks at each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorInputs {
    /// Now (s, the station's monotonic clock).
    pub now_s: f64,
    /// When the newest remote sample arrived (s), if any ever did.
    pub last_arrival_s: Option<f64>,
    /// Measured position (m).
    pub position_m: f64,
    /// Estimated velocity (m/s).
    pub velocity_m_s: f64,
    /// The force to limit (N): the slave's tip force estimate; 0 on the master.
    pub limited_force_n: f64,
    /// The command about to be written (A).
    pub current_ref_a: f64,
    /// An e-stop was requested.
    pub e_stop: bool,
}

/// The supervisor (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    limits: SafetyLimits,
    state: SafetyState,
    reason: Option<FaultReason>,
    entered_s: f64,
    transitions: u64,
    start_requested: bool,
}

impl Supervisor {
    /// A supervisor in `Idle`.
    ///
    /// # Errors
    /// Unusable limits.
    pub fn new(limits: SafetyLimits) -> Result<Self, LimitError> {
        limits.validate()?;
        Ok(Self {
            limits,
            state: SafetyState::Idle,
            reason: None,
            entered_s: 0.0,
            transitions: 0,
            start_requested: false,
        })
    }

    /// The state.
    #[must_use]
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// The reason for the current `SafeHold` or `Faulted` state.
    #[must_use]
    pub fn reason(&self) -> Option<FaultReason> {
        self.reason
    }

    /// Transitions so far (the runtime logs each change it sees).
    #[must_use]
    pub fn transitions(&self) -> u64 {
        self.transitions
    }

    /// The limits.
    #[must_use]
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Asks to start: from `Idle`, the next update with fresh remote data begins aligning.
    pub fn start(&mut self) {
        if self.state == SafetyState::Idle {
            self.start_requested = true;
        }
    }

    /// Acknowledges a latched fault: `Faulted` → `Idle`. Returns whether it did.
    pub fn acknowledge(&mut self, now_s: f64) -> bool {
        if self.state == SafetyState::Faulted {
            self.start_requested = false;
            self.enter(SafetyState::Idle, None, now_s);
            true
        } else {
            false
        }
    }

    /// How far alignment has come, 0 → 1 (1 when engaged, 0 when not moving).
    #[must_use]
    pub fn ramp(&self, now_s: f64) -> f64 {
        match self.state {
            SafetyState::Engaged => 1.0,
            SafetyState::Aligning => {
                ((now_s - self.entered_s) / self.limits.align_s).clamp(0.0, 1.0)
            }
            _ => 0.0,
        }
    }

    fn enter(&mut self, state: SafetyState, reason: Option<FaultReason>, now_s: f64) {
        if state != self.state || reason != self.reason {
            self.state = state;
            self.reason = reason;
            self.entered_s = now_s;
            self.transitions += 1;
        }
    }

    /// Evaluates one period and returns the state to act on.
    pub fn update(&mut self, i: &SupervisorInputs) -> SafetyState {
        let fault = if !(i.position_m.is_finite()
            && i.velocity_m_s.is_finite()
            && i.limited_force_n.is_finite()
            && i.current_ref_a.is_finite())
        {
            Some(FaultReason::NonFinite)
        } else if i.e_stop {
            Some(FaultReason::EStop)
        } else if i.limited_force_n.abs() > self.limits.force_limit_n {
            Some(FaultReason::ForceLimit)
        } else if i.position_m < self.limits.position_min_m
            || i.position_m > self.limits.position_max_m
        {
            Some(FaultReason::PositionLimit)
        } else if i.velocity_m_s.abs() > self.limits.velocity_limit_m_s {
            Some(FaultReason::VelocityLimit)
        } else {
            None
        };
        if let Some(reason) = fault {
            if self.state != SafetyState::Faulted {
                self.enter(SafetyState::Faulted, Some(reason), i.now_s);
            }
            return self.state;
        }
        let fresh = i
            .last_arrival_s
            .is_some_and(|t| i.now_s - t <= self.limits.watchdog_s);
        match self.state {
            SafetyState::Idle if self.start_requested && fresh => {
                self.start_requested = false;
                self.enter(SafetyState::Aligning, None, i.now_s);
            }
            SafetyState::Aligning | SafetyState::Engaged if !fresh => {
                self.enter(
                    SafetyState::SafeHold,
                    Some(FaultReason::WatchdogExpired),
                    i.now_s,
                );
            }
            SafetyState::Aligning if i.now_s - self.entered_s >= self.limits.align_s => {
                self.enter(SafetyState::Engaged, None, i.now_s);
            }
            SafetyState::SafeHold if fresh => {
                self.enter(SafetyState::Aligning, None, i.now_s);
            }
            _ => {}
        }
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(now_s: f64, last_arrival_s: Option<f64>) -> SupervisorInputs {
        SupervisorInputs {
            now_s,
            last_arrival_s,
            position_m: 0.0,
            velocity_m_s: 0.0,
            limited_force_n: 0.0,
            current_ref_a: 0.0,
            e_stop: false,
        }
    }

    #[test]
    fn start_aligns_then_engages_and_the_watchdog_holds_then_resumes() {
        let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
        assert_eq!(s.update(&inputs(0.0, Some(0.0))), SafetyState::Idle);
        s.start();
        assert_eq!(s.update(&inputs(0.001, Some(0.001))), SafetyState::Aligning);
        assert!((s.ramp(0.101) - 0.5).abs() < 1e-9, "half way through 0.2 s");
        assert_eq!(s.update(&inputs(0.2, Some(0.2))), SafetyState::Aligning);
        assert_eq!(s.update(&inputs(0.201, Some(0.2))), SafetyState::Engaged);
        // Samples stop arriving at 0.3 s: 20 ms later (and not before) the slave holds.
        assert_eq!(s.update(&inputs(0.3199, Some(0.3))), SafetyState::Engaged);
        assert_eq!(s.update(&inputs(0.3201, Some(0.3))), SafetyState::SafeHold);
        assert_eq!(s.reason(), Some(FaultReason::WatchdogExpired));
        assert_eq!(s.ramp(0.33), 0.0);
        // They come back: re-align from zero force.
        assert_eq!(s.update(&inputs(0.5, Some(0.5))), SafetyState::Aligning);
        assert_eq!(s.ramp(0.5), 0.0);
        assert_eq!(s.reason(), None);
        assert_eq!(s.transitions(), 4);
    }

    #[test]
    fn faults_latch_until_acknowledged_and_start_is_needed_again() {
        let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
        s.start();
        s.update(&inputs(0.0, Some(0.0)));
        let over = SupervisorInputs {
            limited_force_n: 1.6,
            ..inputs(0.01, Some(0.01))
        };
        assert_eq!(s.update(&over), SafetyState::Faulted);
        assert_eq!(s.reason(), Some(FaultReason::ForceLimit));
        // The force is gone, the fault stays.
        assert_eq!(s.update(&inputs(0.02, Some(0.02))), SafetyState::Faulted);
        assert!(s.acknowledge(0.03));
        assert_eq!(s.update(&inputs(0.04, Some(0.04))), SafetyState::Idle);
        s.start();
        assert_eq!(s.update(&inputs(0.05, Some(0.05))), SafetyState::Aligning);
    }

    #[test]
    fn every_guard_names_its_reason() {
        let base = inputs(0.0, Some(0.0));
        for (bad, reason) in [
            (
                SupervisorInputs {
                    current_ref_a: f64::NAN,
                    ..base
                },
                FaultReason::NonFinite,
            ),
            (
                SupervisorInputs {
                    position_m: f64::INFINITY,
                    ..base
                },
                FaultReason::NonFinite,
            ),
            (
                SupervisorInputs {
                    e_stop: true,
                    ..base
                },
                FaultReason::EStop,
            ),
            (
                SupervisorInputs {
                    position_m: 0.011,
                    ..base
                },
                FaultReason::PositionLimit,
            ),
            (
                SupervisorInputs {
                    velocity_m_s: -0.2,
                    ..base
                },
                FaultReason::VelocityLimit,
            ),
        ] {
            let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
            assert_eq!(s.update(&bad), SafetyState::Faulted, "{reason:?}");
            assert_eq!(s.reason(), Some(reason));
        }
    }

    #[test]
    fn unusable_limits_are_refused_by_name() {
        for (limits, field) in [
            (
                SafetyLimits {
                    watchdog_s: 0.5,
                    ..SafetyLimits::default()
                },
                "watchdog_s",
            ),
            (
                SafetyLimits {
                    force_limit_n: 0.0,
                    ..SafetyLimits::default()
                },
                "force_limit_n",
            ),
            (
                SafetyLimits {
                    position_min_m: 1.0,
                    ..SafetyLimits::default()
                },
                "position_min_m",
            ),
        ] {
            assert_eq!(Supervisor::new(limits).unwrap_err().field, field);
        }
    }
}
