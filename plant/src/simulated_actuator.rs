//! Simulated actuators, thesis §2.1: the linear actuator (Eq. 2.1–2.8) and the geared rotary
//! actuator (Eq. 2.9–2.10) of [`control_core::actuator::ActuatorParams`], with the current minor
//! loop's lag (Eq. 2.2–2.3), friction, gravity, an environment, and parameter variation against
//! the nominal model (Eq. 2.18–2.21). The encoder quantises and a seeded noise source adds
//! sensor noise, so every run with the same seed is bit-identical.
//!
//! The plant integrates with fixed sub-steps (RK4) inside each control period, holding the
//! current reference constant over the period as a digital current amplifier does. Coulomb
//! friction is handled exactly at velocity reversals: the mass sticks when friction can hold it
//! and breaks away only when the net force exceeds the static friction in that direction.

use control_core::SamplePeriod;
use control_core::actuator::ActuatorParams;
use control_core::error::{DesignError, finite, non_negative};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::environment::Environment;

/// RK4 sub-steps per 0.1 ms control period for the bilateral rig's plants ([`crate::rig`]): the
/// master motor with the operator's hand, and the slave VCM with the EHTS line (the chapter-4
/// experiments of [`crate::experiment`] use the same slave).
///
/// Two. Stiffness does not ask for more: the fastest mode of either plant is the line's tube
/// flow, whose rate is about `R/I`, the laminar resistance over the oil column's inertance,
/// 1 000 s⁻¹ (a test in [`crate::ehts_line`] computes it from the linearised line and guards
/// it). At 50 µs `|λ h|` is about 0.05, where RK4's local error, of order `|λh|⁵/120`, is
/// nothing. What sub-steps buy is the resolution of stick–slip and contact events. One sub-step
/// was tried and refused: with the relaxed hand at 19–25 ms one way, `wave` tripped the
/// instability check at one sub-step and at none of 2, 5, 10 or 20. `docs/performance.md`
/// (2026-12-18, late) has that study and the full matrix against 20 sub-steps.
pub const PLANT_SUBSTEPS: u32 = 2;

/// Additive sensor noise on the encoder reading.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SensorNoise {
    /// A perfect reading (apart from quantisation).
    #[default]
    None,
    /// White noise uniform in `[−amplitude, amplitude]` (the thesis's "white noise with an
    /// amplitude of 1.0·10⁻⁶ m", §2.3.6).
    Uniform {
        /// Half-width of the distribution.
        amplitude: f64,
    },
    /// White Gaussian noise.
    Gaussian {
        /// Standard deviation.
        std_dev: f64,
    },
}

/// The position sensor: encoder resolution and noise, with the noise generator's seed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Encoder resolution (m or rad per count); 0 for an unquantised reading.
    pub resolution: f64,
    /// Additive noise.
    pub noise: SensorNoise,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// The true state of a simulated actuator, for tests and recordings (a controller only sees
/// [`SimulatedActuator::measure_position`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ActuatorState {
    /// Position (m, or rad for a rotary joint).
    pub position: f64,
    /// Velocity.
    pub velocity: f64,
    /// Armature current actually flowing (A), lagging the reference (Eq. 2.2).
    pub current_a: f64,
    /// The environment's reaction force at the end of the last period.
    pub reaction_force: f64,
}

/// The longest gap [`SimulatedActuator::advance_over`] simulates, in control periods.
pub const MAX_ADVANCE_PERIODS: f64 = control_core::observer::MAX_GAP_PERIODS;
/// A period within this fraction of the nominal one is the nominal one.
const NOMINAL_TOLERANCE: f64 = 1e-9;
/// The most RK4 sub-steps [`SimulatedActuator::advance_over`] takes.
pub const MAX_ADVANCE_SUBSTEPS: u32 = 200;

/// A 1-DoF actuator simulated from its physical model.
#[derive(Debug, Clone)]
pub struct SimulatedActuator {
    params: ActuatorParams,
    sensor: SensorParams,
    inertia: f64,
    force_constant: f64,
    substep_s: f64,
    substeps: u32,
    current_decay: f64,
    state: ActuatorState,
    rng: Pcg64Mcg,
}

impl SimulatedActuator {
    /// A simulated actuator at rest at `position`, integrated with `substeps` RK4 steps per
    /// control `period`.
    ///
    /// # Errors
    /// Invalid parameters (naming the field) or zero sub-steps.
    pub fn new(
        params: ActuatorParams,
        sensor: SensorParams,
        period: SamplePeriod,
        substeps: u32,
        position: f64,
    ) -> Result<Self, DesignError> {
        params.validate()?;
        non_negative("sensor.resolution", sensor.resolution)?;
        match sensor.noise {
            SensorNoise::None => {}
            SensorNoise::Uniform { amplitude } => {
                non_negative("sensor.noise.amplitude", amplitude)?;
            }
            SensorNoise::Gaussian { std_dev } => {
                non_negative("sensor.noise.std_dev", std_dev)?;
            }
        }
        finite("position", position)?;
        if substeps == 0 {
            return Err(DesignError::NoSubsteps);
        }
        let substep_s = period.as_secs() / f64::from(substeps);
        let current_decay = if params.current_time_constant_s > 0.0 {
            (-substep_s / params.current_time_constant_s).exp()
        } else {
            0.0
        };
        Ok(Self {
            inertia: params.actual_inertia(),
            force_constant: params.actual_force_constant(),
            params,
            sensor,
            substep_s,
            substeps,
            current_decay,
            state: ActuatorState {
                position,
                ..ActuatorState::default()
            },
            rng: Pcg64Mcg::seed_from_u64(sensor.seed),
        })
    }

    /// Drops `kg` from the moving mass (a hand letting go of the master, its mass leaving with
    /// its own momentum): the velocity is unchanged. The mass never falls below a tenth of
    /// the nominal inertia. [`Self::params`] still reports the parameters it was built with.
    pub fn drop_inertia_kg(&mut self, kg: f64) {
        if kg.is_finite() && kg > 0.0 {
            self.inertia = (self.inertia - kg).max(0.1 * self.params.nominal().inertia_kg);
        }
    }

    /// The mass moving now (kg, or kg·m² for a rotary axis).
    #[must_use]
    pub fn moving_inertia(&self) -> f64 {
        self.inertia
    }

    /// The parameters the actuator was built with.
    #[must_use]
    pub fn params(&self) -> &ActuatorParams {
        &self.params
    }

    /// The true state.
    #[must_use]
    pub fn state(&self) -> ActuatorState {
        self.state
    }

    /// Reads the encoder: the true position quantised to the resolution, plus noise.
    pub fn measure_position(&mut self) -> f64 {
        let q = self.state.position;
        let quantised = if self.sensor.resolution > 0.0 {
            (q / self.sensor.resolution).round() * self.sensor.resolution
        } else {
            q
        };
        let noise = match self.sensor.noise {
            SensorNoise::None => 0.0,
            SensorNoise::Uniform { amplitude } => {
                let u: f64 = StandardUniform.sample(&mut self.rng);
                amplitude * (2.0 * u - 1.0)
            }
            SensorNoise::Gaussian { std_dev } => {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                std_dev * n
            }
        };
        quantised + noise
    }

    /// Advances one control period with the current reference `current_ref_a` held, in contact
    /// with `env`.
    pub fn advance<E: Environment + ?Sized>(&mut self, current_ref_a: f64, env: &mut E) {
        self.integrate(
            current_ref_a,
            env,
            self.substeps,
            self.substep_s,
            self.current_decay,
        );
    }

    /// Advances `elapsed_s` instead of one control period, with the current reference
    /// `current_ref_a` held: what a real plant does over a live loop's measured period (a late
    /// period is longer). Sub-steps are no longer than the nominal ones, up to
    /// [`MAX_ADVANCE_SUBSTEPS`]; a gap longer than [`MAX_ADVANCE_PERIODS`] periods is
    /// simulated as that many (the supervisor's watchdog has long acted by then). A
    /// non-finite or non-positive `elapsed_s` advances nothing.
    pub fn advance_over<E: Environment + ?Sized>(
        &mut self,
        current_ref_a: f64,
        env: &mut E,
        elapsed_s: f64,
    ) {
        let period_s = self.substep_s * f64::from(self.substeps);
        if !(elapsed_s.is_finite() && elapsed_s > 0.0) {
            return;
        }
        // A virtual clock's period differs from the nominal one by rounding only.
        if (elapsed_s - period_s).abs() <= NOMINAL_TOLERANCE * period_s {
            return self.advance(current_ref_a, env);
        }
        let elapsed_s = elapsed_s.min(MAX_ADVANCE_PERIODS * period_s);
        let n = ((elapsed_s / self.substep_s - NOMINAL_TOLERANCE).ceil() as u32)
            .clamp(1, MAX_ADVANCE_SUBSTEPS);
        let h = elapsed_s / f64::from(n);
        let decay = if self.params.current_time_constant_s > 0.0 {
            (-h / self.params.current_time_constant_s).exp()
        } else {
            0.0
        };
        self.integrate(current_ref_a, env, n, h, decay);
    }

    fn integrate<E: Environment + ?Sized>(
        &mut self,
        current_ref_a: f64,
        env: &mut E,
        substeps: u32,
        h: f64,
        current_decay: f64,
    ) {
        for _ in 0..substeps {
            // Current minor loop (Eq. 2.2), exact for a held reference.
            self.state.current_a =
                current_ref_a + (self.state.current_a - current_ref_a) * current_decay;
            self.substep(env, h);
            env.advance(self.state.position, self.state.velocity, h);
        }
        self.state.reaction_force = env.reaction_force(self.state.position, self.state.velocity);
    }

    /// Everything but friction, against positive motion: `f_ext + f_g` (Eq. 2.8).
    #[inline]
    fn load<E: Environment + ?Sized>(&self, env: &mut E, q: f64, v: f64) -> f64 {
        env.reaction_force(q, v) + self.params.gravity.load(q)
    }

    /// One RK4 sub-step of `M q̈ = K_t I_a − f_load` with stick–slip Coulomb friction.
    fn substep<E: Environment + ?Sized>(&mut self, env: &mut E, h: f64) {
        let drive = self.force_constant * self.state.current_a;
        let (q, v) = (self.state.position, self.state.velocity);
        let direction = if v != 0.0 {
            v.signum()
        } else {
            let net = drive - self.load(env, q, 0.0);
            if net.abs() <= self.params.friction.static_limit_n(net.signum()) {
                return; // static friction holds the actuator
            }
            net.signum()
        };
        let friction = self.params.friction;
        let inertia = self.inertia;
        let mut accel = |q: f64, v: f64| {
            (drive - self.load(env, q, v) - friction.sliding_force_n(v, direction)) / inertia
        };
        let (k1q, k1v) = (v, accel(q, v));
        let (k2q, k2v) = (
            v + 0.5 * h * k1v,
            accel(q + 0.5 * h * k1q, v + 0.5 * h * k1v),
        );
        let (k3q, k3v) = (
            v + 0.5 * h * k2v,
            accel(q + 0.5 * h * k2q, v + 0.5 * h * k2v),
        );
        let (k4q, k4v) = (v + h * k3v, accel(q + h * k3q, v + h * k3v));
        let q_next = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
        let v_next = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        // A velocity reversal within the sub-step: if static friction can hold the actuator
        // where it turned, it sticks there; otherwise it moves on in the new direction (and the
        // next sub-step evaluates friction for that direction).
        let sticks = v_next * direction < 0.0 && {
            let net = drive - self.load(env, q_next, 0.0);
            net.abs() <= friction.static_limit_n(net.signum())
        };
        self.state.position = q_next;
        self.state.velocity = if sticks { 0.0 } else { v_next };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::environment::{ConstantForce, FreeSpace, KelvinVoigt};
    use control_core::actuator::{ActuatorKind, FrictionModel, ParameterVariation};

    fn actuator(params: ActuatorParams) -> SimulatedActuator {
        SimulatedActuator::new(
            params,
            SensorParams::default(),
            SamplePeriod::THESIS,
            10,
            0.0,
        )
        .unwrap()
    }

    #[test]
    fn advancing_over_measured_periods_follows_the_closed_form() {
        // A frictionless 0.5 kg, 33 N/A motor at 0.2 A accelerates at 13.2 m/s²: after
        // irregular periods summing to t it is at a t²/2 (RK4 is exact for it), the same as
        // after nominal ones; a non-finite or non-positive period advances nothing, and a
        // stall is simulated as at most 100 periods.
        let accel = 33.0 * 0.2 / 0.5;
        let t = SamplePeriod::THESIS.as_secs();
        let mut a = actuator(ActuatorParams::linear(0.5, 33.0));
        let periods = [1.0, 1.37, 0.6, 3.1, 1.0 + 1e-12, 0.25];
        for p in periods {
            a.advance_over(0.2, &mut FreeSpace, p * t);
        }
        a.advance_over(0.2, &mut FreeSpace, f64::NAN);
        a.advance_over(0.2, &mut FreeSpace, -t);
        let elapsed: f64 = periods.iter().sum::<f64>() * t;
        let s = a.state();
        assert!(
            (s.position - 0.5 * accel * elapsed * elapsed).abs() < 1e-15,
            "{s:?}"
        );
        assert!((s.velocity - accel * elapsed).abs() < 1e-12, "{s:?}");
        let mut stalled = actuator(ActuatorParams::linear(0.5, 33.0));
        stalled.advance_over(0.2, &mut FreeSpace, 1.0);
        let capped = MAX_ADVANCE_PERIODS * t;
        assert!((stalled.state().velocity - accel * capped).abs() < 1e-12);
    }

    #[test]
    fn constant_force_gives_parabola() {
        // M q̈ = K_t I: q = ½ (K_t I / M) t² exactly for RK4 on a constant acceleration.
        let mut a = actuator(ActuatorParams::linear(0.5, 33.0));
        let i = 0.01;
        for _ in 0..10_000 {
            a.advance(i, &mut FreeSpace);
        }
        let acc = 33.0 * i / 0.5;
        let s = a.state();
        assert!((s.position - 0.5 * acc).abs() < 1e-9, "{s:?}");
        assert!((s.velocity - acc).abs() < 1e-9);
    }

    #[test]
    fn geared_rotary_uses_reflected_inertia_and_torque() {
        // Eq. 2.10: G_r J G_r θ̈ = G_r K_t I → θ̈ = K_t I / (G_r J).
        let params = ActuatorParams {
            kind: ActuatorKind::GearedRotary {
                rotor_inertia_kg_m2: 1e-5,
                torque_constant_nm_per_a: 0.05,
                gear_ratio: 10.0,
            },
            ..ActuatorParams::linear(1.0, 1.0)
        };
        assert!((params.nominal().inertia_kg - 1e-3).abs() < 1e-15);
        let mut a = actuator(params);
        for _ in 0..100 {
            a.advance(0.1, &mut FreeSpace);
        }
        let expected_acc = 0.05 * 0.1 / (10.0 * 1e-5);
        assert!((a.state().velocity - expected_acc * 0.01).abs() < 1e-9);
    }

    #[test]
    fn current_loop_lag_is_first_order() {
        // Eq. 2.2: I_a = I_ref (1 − e^{−t/T_e'}).
        let params = ActuatorParams {
            current_time_constant_s: 1e-3,
            ..ActuatorParams::linear(0.5, 33.0)
        };
        let mut a = actuator(params);
        for _ in 0..10 {
            a.advance(1.0, &mut FreeSpace);
        }
        let expected = 1.0 - (-1.0_f64).exp();
        assert!((a.state().current_a - expected).abs() < 1e-12);
    }

    #[test]
    fn static_friction_holds_then_breaks_away() {
        let params = ActuatorParams {
            friction: FrictionModel::coulomb_viscous(1.0, 0.0),
            ..ActuatorParams::linear(0.5, 1.0)
        };
        let mut a = actuator(params);
        for _ in 0..1000 {
            a.advance(0.99, &mut FreeSpace); // 0.99 N < 1 N static friction
        }
        assert_eq!(a.state().position, 0.0);
        for _ in 0..1000 {
            a.advance(1.5, &mut FreeSpace); // net 0.5 N → 1 m/s² for 0.1 s
        }
        assert!((a.state().velocity - 0.1).abs() < 1e-6, "{:?}", a.state());
        // Release: the actuator decelerates at 2 m/s² and stops, it does not reverse.
        for _ in 0..2000 {
            a.advance(0.0, &mut FreeSpace);
        }
        assert_eq!(a.state().velocity, 0.0);
        let stop = 0.005 + 0.1 * 0.1 / (2.0 * 2.0); // ½·1·0.1² + v²/(2a)
        assert!((a.state().position - stop).abs() < 1e-5, "{:?}", a.state());
    }

    #[test]
    fn spring_environment_oscillates_at_its_natural_frequency() {
        // Free vibration on a two-sided spring: q(t) = q0 cos(√(K/M) t).
        let mut a = SimulatedActuator::new(
            ActuatorParams::linear(0.5, 33.0),
            SensorParams::default(),
            SamplePeriod::THESIS,
            10,
            1e-3,
        )
        .unwrap();
        let mut env = KelvinVoigt {
            unilateral: false,
            ..KelvinVoigt::new(2000.0, 0.0, 0.0).unwrap()
        };
        for _ in 0..5000 {
            a.advance(0.0, &mut env);
        }
        let expected = 1e-3 * ((2000.0_f64 / 0.5).sqrt() * 0.5).cos();
        assert!(
            (a.state().position - expected).abs() < 1e-9,
            "{} vs {expected}",
            a.state().position
        );
    }

    #[test]
    fn parameter_variation_changes_the_true_plant() {
        let params = ActuatorParams {
            variation: ParameterVariation {
                inertia_delta: 0.5,
                force_constant_delta: -3.0,
            },
            ..ActuatorParams::linear(0.5, 33.0)
        };
        let mut a = actuator(params);
        for _ in 0..1000 {
            a.advance(0.1, &mut ConstantForce { force_n: 1.0 });
        }
        // M = 1.0, K_t = 30: q̈ = (3 − 1)/1.
        assert!((a.state().velocity - 0.2).abs() < 1e-9);
        let bad = ActuatorParams {
            variation: ParameterVariation {
                inertia_delta: -0.6,
                force_constant_delta: 0.0,
            },
            ..ActuatorParams::linear(0.5, 33.0)
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn sensor_quantises_and_noise_is_seeded() {
        let sensor = SensorParams {
            resolution: 1e-6,
            noise: SensorNoise::Uniform { amplitude: 1e-6 },
            seed: 7,
        };
        let make = || {
            SimulatedActuator::new(
                ActuatorParams::linear(0.5, 33.0),
                sensor,
                SamplePeriod::THESIS,
                1,
                1.23456e-3,
            )
            .unwrap()
        };
        let (mut a, mut b) = (make(), make());
        let xa: Vec<f64> = (0..100).map(|_| a.measure_position()).collect();
        let xb: Vec<f64> = (0..100).map(|_| b.measure_position()).collect();
        assert_eq!(xa, xb);
        assert!(xa.iter().all(|x| (x - 1.235e-3).abs() <= 1e-6 + 1e-15));
        assert!(xa.iter().any(|x| (x - 1.235e-3).abs() > 1e-7));
    }
}
