//! Acceleration-based motion control, thesis §2.2 and §2.3.6–2.3.7.
//!
//! Every controller here produces an *acceleration* reference. [`AccelerationControl`] turns it
//! into a current reference through the nominal model and adds the DOB's compensation, so that
//! the actuator behaves as the ideal double integrator of Eq. 2.12 whatever the disturbance
//! (Eq. 2.20–2.23). Position control is PD on that integrator (Eq. 2.14–2.15); force control is
//! proportional on the RFOB's reaction-force estimate (Eq. 2.16–2.17).
//!
//! Each `step` allocates nothing, takes the latest measurement and returns the current
//! reference for the next period.

use serde::{Deserialize, Serialize};

use crate::actuator::NominalPlant;
use crate::error::{DesignError, non_negative, positive};
use crate::observer::{DisturbanceObserver, ObserverEstimate};

/// Acceleration control (Eq. 2.11–2.13) with disturbance compensation:
/// `I_ref = (M_n q̈_ref + f̂_dis) / K_tn`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelerationControl {
    nominal: NominalPlant,
}

impl AccelerationControl {
    /// Acceleration control on the nominal plant.
    ///
    /// # Errors
    /// Non-positive nominal parameters.
    pub fn new(nominal: NominalPlant) -> Result<Self, DesignError> {
        nominal.validate()?;
        Ok(Self { nominal })
    }

    /// The nominal plant.
    #[must_use]
    pub fn nominal(&self) -> NominalPlant {
        self.nominal
    }

    /// The current reference for an acceleration reference and a disturbance compensation
    /// force (the DOB estimate, or 0 without a DOB).
    #[inline]
    #[must_use]
    pub fn current_reference_a(&self, acceleration_ref: f64, compensation_n: f64) -> f64 {
        (self.nominal.inertia_kg * acceleration_ref + compensation_n)
            / self.nominal.force_constant_n_per_a
    }
}

/// PD position-control gains (Eq. 2-14a).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdGains {
    /// Proportional gain `K_p` (1/s²).
    pub kp_per_s2: f64,
    /// Derivative gain `K_v` (1/s).
    pub kv_per_s: f64,
}

impl PdGains {
    /// Critically damped gains for `K_p`: `K_v = 2√K_p` (Eq. 2.15), so the error converges
    /// without overshoot, both closed-loop poles at `−√K_p`.
    ///
    /// # Errors
    /// A non-positive `K_p`.
    pub fn critically_damped(kp_per_s2: f64) -> Result<Self, DesignError> {
        positive("kp_per_s2", kp_per_s2)?;
        Ok(Self {
            kp_per_s2,
            kv_per_s: 2.0 * kp_per_s2.sqrt(),
        })
    }

    /// Validates the gains (non-negative, finite).
    ///
    /// # Errors
    /// The offending gain.
    pub fn validate(&self) -> Result<(), DesignError> {
        non_negative("kp_per_s2", self.kp_per_s2)?;
        non_negative("kv_per_s", self.kv_per_s)?;
        Ok(())
    }

    /// Eq. 2.14: `q̈_ref = q̈_cmd + K_p (q_cmd − q) + K_v (q̇_cmd − q̇)`.
    #[inline]
    #[must_use]
    pub fn acceleration_reference(
        &self,
        command: MotionCommand,
        position_m: f64,
        velocity_m_s: f64,
    ) -> f64 {
        command.acceleration_m_s2
            + self.kp_per_s2 * (command.position_m - position_m)
            + self.kv_per_s * (command.velocity_m_s - velocity_m_s)
    }
}

/// A motion command: position with its velocity and acceleration feed-forward.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionCommand {
    /// Commanded position `q_cmd`.
    pub position_m: f64,
    /// Commanded velocity `q̇_cmd`.
    pub velocity_m_s: f64,
    /// Commanded acceleration `q̈_cmd`.
    pub acceleration_m_s2: f64,
}

impl MotionCommand {
    /// Holding `position_m` still.
    #[must_use]
    pub fn hold(position_m: f64) -> Self {
        Self {
            position_m,
            ..Self::default()
        }
    }
}

/// Proportional force control (Eq. 2.16–2.17, `C_f = K_f`).
///
/// The force reference is `f_ref = K_f (f_cmd − f̂_res)` and the acceleration reference
/// `f_ref / M_n`. The thesis's Eq. 2.17 also feeds `f_cmd` forward; with a DOB the plant is a
/// pure double integrator, so a feed-forward force would have to be cancelled by a standing
/// error `f_cmd / K_f` at rest. Without it the loop has the integrator of Eq. 2.65 and no
/// steady-state error. (With `C_f = K_f / M_n` the loop is exactly Eq. 2.65; see
/// [`crate::analysis::loops::force_loop`].)
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceGain {
    /// Force gain `K_f` (dimensionless in this force-reference form).
    pub kf: f64,
}

impl ForceGain {
    /// The force reference `K_f (f_cmd − f_res)`.
    #[inline]
    #[must_use]
    pub fn force_reference_n(&self, force_cmd_n: f64, force_res_n: f64) -> f64 {
        self.kf * (force_cmd_n - force_res_n)
    }
}

/// Robust position control (Fig. 2-7): PD on the observer's velocity estimate, acceleration
/// control and DOB compensation. With a [`crate::observer::PseudoDifferentiator`] as observer it
/// is the same PD loop *without* a DOB.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustPositionControl<O> {
    observer: O,
    gains: PdGains,
    acceleration: AccelerationControl,
    current_ref_a: f64,
    last_estimate: ObserverEstimate,
}

impl<O: DisturbanceObserver> RobustPositionControl<O> {
    /// Position control with `observer` (DOB or pseudo-differentiator).
    ///
    /// # Errors
    /// Invalid gains or nominal parameters.
    pub fn new(observer: O, gains: PdGains, nominal: NominalPlant) -> Result<Self, DesignError> {
        gains.validate()?;
        Ok(Self {
            observer,
            gains,
            acceleration: AccelerationControl::new(nominal)?,
            current_ref_a: 0.0,
            last_estimate: ObserverEstimate::default(),
        })
    }

    /// One control period: measured position in, current reference out.
    #[inline]
    pub fn step(&mut self, measured_position_m: f64, command: MotionCommand) -> f64 {
        let est = self
            .observer
            .update(self.current_ref_a, measured_position_m);
        let acc_ref =
            self.gains
                .acceleration_reference(command, measured_position_m, est.velocity_m_s);
        self.current_ref_a = self
            .acceleration
            .current_reference_a(acc_ref, est.disturbance_n);
        self.last_estimate = est;
        self.current_ref_a
    }

    /// The observer's estimate from the last step.
    #[must_use]
    pub fn estimate(&self) -> ObserverEstimate {
        self.last_estimate
    }

    /// The observer.
    #[must_use]
    pub fn observer(&self) -> &O {
        &self.observer
    }
}

/// Robust force control (Fig. 2-12): a DOB for robust acceleration control and an RFOB for the
/// sensorless reaction-force estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustForceControl<D, R> {
    dob: D,
    rfob: R,
    gain: ForceGain,
    acceleration: AccelerationControl,
    current_ref_a: f64,
    reaction_force_n: f64,
}

impl<D: DisturbanceObserver, R: DisturbanceObserver> RobustForceControl<D, R> {
    /// Force control with a DOB and an RFOB.
    ///
    /// # Errors
    /// Invalid nominal parameters or a negative gain.
    pub fn new(
        dob: D,
        rfob: R,
        gain: ForceGain,
        nominal: NominalPlant,
    ) -> Result<Self, DesignError> {
        non_negative("kf", gain.kf)?;
        Ok(Self {
            dob,
            rfob,
            gain,
            acceleration: AccelerationControl::new(nominal)?,
            current_ref_a: 0.0,
            reaction_force_n: 0.0,
        })
    }

    /// One control period: measured position and force command in, current reference out.
    #[inline]
    pub fn step(&mut self, measured_position_m: f64, force_cmd_n: f64) -> f64 {
        let d = self.dob.update(self.current_ref_a, measured_position_m);
        let f = self.rfob.update(self.current_ref_a, measured_position_m);
        self.reaction_force_n = f.disturbance_n;
        let acc_ref = self.gain.force_reference_n(force_cmd_n, f.disturbance_n)
            / self.acceleration.nominal().inertia_kg;
        self.current_ref_a = self
            .acceleration
            .current_reference_a(acc_ref, d.disturbance_n);
        self.current_ref_a
    }

    /// The RFOB's reaction-force estimate from the last step.
    #[must_use]
    pub fn reaction_force_n(&self) -> f64 {
        self.reaction_force_n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn critical_damping_rule() {
        let g = PdGains::critically_damped(2500.0).unwrap();
        assert_eq!(g.kv_per_s, 100.0); // Table 4.3: K_p = 2500, K_v = 100
        assert!(PdGains::critically_damped(0.0).is_err());
    }

    #[test]
    fn acceleration_control_inverts_the_nominal_model() {
        let a = AccelerationControl::new(NominalPlant::TABLE_2_1).unwrap();
        // 1 m/s² on 0.5 kg needs 0.5 N = 0.5/33 A; a 3.3 N compensation adds 0.1 A.
        assert!((a.current_reference_a(1.0, 0.0) - 0.5 / 33.0).abs() < 1e-15);
        assert!((a.current_reference_a(0.0, 3.3) - 0.1).abs() < 1e-15);
    }
}
