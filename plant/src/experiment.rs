//! Ready-made experiments from the thesis, run in virtual time on the simulated actuator so a
//! design can be judged in the time domain as well as in the frequency domain.
//!
//! [`SineTracking`] is the position-control experiment of §2.3.6 (Fig. 2-10): the oil-pressure
//! actuator with the disturbance of Eq. 2.58 follows the sine of Eq. 2.59 under 1 µm sensor
//! noise. Deterministic for a given seed.

use std::f64::consts::PI;

use serde::Serialize;

use crate::environment::FreeSpace;
use crate::simulated_actuator::{SensorNoise, SensorParams, SimulatedActuator};
use control_core::actuator::ActuatorParams;
use control_core::control::{MotionCommand, PdGains, RobustPositionControl};
use control_core::ehts::TABLE_4_2_FORCEPS;
use control_core::error::DesignError;
use control_core::observer::DisturbanceObserver;
use control_core::period::SamplePeriod;

/// A sine-tracking position-control experiment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SineTracking {
    /// The simulated actuator.
    pub actuator: ActuatorParams,
    /// PD gains.
    pub gains: PdGains,
    /// Sine amplitude (m).
    pub amplitude_m: f64,
    /// Sine frequency (Hz).
    pub frequency_hz: f64,
    /// When the sine starts (s); the actuator holds zero before.
    pub start_s: f64,
    /// When the experiment ends (s).
    pub end_s: f64,
    /// Sensor model.
    pub sensor: SensorParams,
    /// Plant integration sub-steps per control period.
    pub substeps: u32,
}

impl SineTracking {
    /// §2.3.6: Table 2.1's actuator (0.5 kg, 33 N/A) with Table 4.2's losses, Eq. 2.59's sine
    /// (0.5 mm, 1 Hz, 1 < t ≤ 6 s), 1 µm uniform white noise, and Table 4.3's gains
    /// (K_p = 2500, K_v = 100).
    #[must_use]
    pub fn thesis_fig_2_10(seed: u64) -> Self {
        Self {
            actuator: ActuatorParams {
                friction: TABLE_4_2_FORCEPS,
                ..ActuatorParams::linear(0.5, 33.0)
            },
            gains: PdGains {
                kp_per_s2: 2500.0,
                kv_per_s: 100.0,
            },
            amplitude_m: 0.5e-3,
            frequency_hz: 1.0,
            start_s: 1.0,
            end_s: 6.0,
            sensor: SensorParams {
                resolution: 0.0,
                noise: SensorNoise::Uniform { amplitude: 1.0e-6 },
                seed,
            },
            substeps: 10,
        }
    }

    /// The command at time `t` (Eq. 2.59) with its velocity and acceleration feed-forward.
    #[must_use]
    pub fn command(&self, t: f64) -> MotionCommand {
        if t <= self.start_s {
            return MotionCommand::default();
        }
        let (a, w) = (self.amplitude_m, 2.0 * PI * self.frequency_hz);
        let phase = w * (t - self.start_s);
        MotionCommand {
            position_m: a * phase.sin(),
            velocity_m_s: a * w * phase.cos(),
            acceleration_m_s2: -a * w * w * phase.sin(),
        }
    }

    /// Runs the experiment with `observer` at `period`. Statistics cover the sine phase.
    ///
    /// # Errors
    /// Invalid actuator, sensor or gain parameters.
    pub fn run<O: DisturbanceObserver>(
        &self,
        observer: O,
        period: SamplePeriod,
    ) -> Result<TrackingResult, DesignError> {
        let nominal = self.actuator.nominal();
        let mut ctrl = RobustPositionControl::new(observer, self.gains, nominal)?;
        let mut plant =
            SimulatedActuator::new(self.actuator, self.sensor, period, self.substeps, 0.0)?;
        let dt = period.as_secs();
        let steps = (self.end_s / dt).round() as usize;
        let mut stats = TrackingResult::default();
        let mut estimates = Vec::with_capacity(steps);
        let (mut err_sq, mut est_err_sq) = (0.0, 0.0);
        for k in 0..steps {
            let t = k as f64 * dt;
            let q = plant.measure_position();
            let current = ctrl.step(q, self.command(t));
            plant.advance(current, &mut FreeSpace);
            let t_next = t + dt;
            if t_next > self.start_s {
                let state = plant.state();
                let e = self.command(t_next).position_m - state.position;
                err_sq += e * e;
                stats.max_error_m = stats.max_error_m.max(e.abs());
                let estimate = ctrl.estimate().disturbance_n;
                let truth = self.actuator.friction.force_n(state.velocity);
                est_err_sq += (estimate - truth).powi(2);
                estimates.push(estimate);
            }
        }
        let n = estimates.len().max(1) as f64;
        stats.samples = estimates.len();
        stats.rms_error_m = (err_sq / n).sqrt();
        stats.disturbance_estimate_rms_error_n = (est_err_sq / n).sqrt();
        stats.disturbance_estimate_roughness_n = roughness(&estimates);
        Ok(stats)
    }
}

/// What a tracking run measured over its sine phase.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TrackingResult {
    /// RMS of command minus true position.
    pub rms_error_m: f64,
    /// Largest absolute tracking error.
    pub max_error_m: f64,
    /// RMS of estimated minus true disturbance (the friction and head losses).
    pub disturbance_estimate_rms_error_n: f64,
    /// RMS of the estimate's sample-to-sample change: its high-frequency (noise) content.
    pub disturbance_estimate_roughness_n: f64,
    /// Control periods in the statistics.
    pub samples: usize,
}

/// RMS of the first difference of `x`: dominated by white noise, barely touched by a smooth
/// signal sampled fast.
fn roughness(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let s: f64 = x.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum();
    (s / (x.len() - 1) as f64).sqrt()
}

/// The grasping-force experiment of §4.3.2 (Eq. 4.29, Fig. 4-8, Fig. 4-20): the slave VCM
/// drives the EHTS forceps; the jaws close on an object at θ_tip = 40°, rendered as Table 4.3's
/// impedance (1500 N/m, 20 N·s/m) on the slider; force control holds a 0.2 N grasp through
/// the Jacobian. With loss compensation the RFOB removes the identified transmission loss
/// (Eq. 4.21) from its estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspForceExperiment {
    /// Commanded grasping force at the jaw (N).
    pub grasp_force_n: f64,
    /// Tip angle at which the jaws meet the object (rad).
    pub contact_tip_angle_rad: f64,
    /// Duration (s).
    pub seconds: f64,
    /// Encoder resolution (m).
    pub encoder_resolution_m: f64,
}

impl GraspForceExperiment {
    /// Eq. 4.29: 0.2 N at θ_tip = 40°, 4 s, 0.1 µm encoder.
    #[must_use]
    pub fn thesis() -> Self {
        Self {
            grasp_force_n: 0.2,
            contact_tip_angle_rad: 40.0_f64.to_radians(),
            seconds: 4.0,
            encoder_resolution_m: 0.1e-6,
        }
    }

    /// Runs the experiment; returns the true grasping force averaged over the last second.
    ///
    /// # Errors
    /// Invalid parameters, or a contact angle the forceps cannot reach.
    pub fn run(&self, loss_compensation: bool) -> Result<GraspResult, control_core::DesignError> {
        use crate::environment::{Environment, KelvinVoigt};
        use control_core::control::{ForceGain, RobustForceControl};
        use control_core::ehts::EhtsTransmission;
        use control_core::forceps::SliderCrank;
        use control_core::observer::{FullOrderDob, FullOrderGains, ReactionForceObserver};

        let period = SamplePeriod::THESIS;
        let forceps = SliderCrank::TABLE_4_1;
        let transmission = EhtsTransmission::FORCEPS;
        let contact_slider_m = forceps
            .slider_position_m(self.contact_tip_angle_rad)
            .map_err(|_| control_core::DesignError::NotPositive {
                field: "contact_tip_angle_rad (reachable)",
                value: self.contact_tip_angle_rad,
            })?;
        let slider_force_cmd_n = forceps
            .slider_force_n(self.contact_tip_angle_rad, self.grasp_force_n)
            .map_err(|_| control_core::DesignError::NotPositive {
                field: "contact_tip_angle_rad (regular)",
                value: self.contact_tip_angle_rad,
            })?;
        // Table 4.3, force-control experiments: 0.03 kg, 0.57 N/A, g = 100, l₁ = 383.1, and
        // K_f = 2 read as a plain 2 m/s² per N, i.e. a force-reference gain 2·M_n (see
        // `ForceGain`; read through M_n instead, 66 m/s² per N, the loop is unstable once the
        // transmission's viscous loss is compensated away).
        let nominal = control_core::pipeline::SLAVE;
        let gains = FullOrderGains::from_crossovers(100.0, None, 280.0)?;
        let identified = if loss_compensation {
            transmission.losses
        } else {
            control_core::actuator::FrictionModel::NONE
        };
        let mut ctrl = RobustForceControl::new(
            FullOrderDob::new(nominal, gains, period)?,
            ReactionForceObserver::full_order(nominal, gains, identified, period)?,
            ForceGain {
                kf: 2.0 * nominal.inertia_kg,
            },
            nominal,
        )?;
        let sensor = SensorParams {
            resolution: self.encoder_resolution_m,
            noise: SensorNoise::None,
            seed: 0,
        };
        // Start just open of the contact so the jaws close onto the object.
        let start = (contact_slider_m - 0.05e-3).max(0.0);
        let mut plant = slave_vcm_driving(
            &transmission,
            &crate::ehts_line::EhtsModel::Ideal,
            sensor,
            start,
        )?;
        let object = KelvinVoigt::new(1500.0, 20.0, contact_slider_m)?;
        let mut load = crate::ehts_load::EhtsLoad::new(transmission, object);
        let steps = (self.seconds / period.as_secs()).round() as usize;
        let tail = (1.0 / period.as_secs()) as usize;
        let mut sum = 0.0;
        for k in 0..steps {
            let q = plant.measure_position();
            let i = ctrl.step(q, slider_force_cmd_n);
            plant.advance(i, &mut load);
            if k + tail >= steps {
                let s = plant.state();
                let slider_force = load.tip().reaction_force(s.position, s.velocity);
                sum += forceps
                    .grasp_force_n(self.contact_tip_angle_rad, slider_force)
                    .unwrap_or(0.0);
            }
        }
        let grasp = sum / tail as f64;
        Ok(GraspResult {
            grasp_force_n: grasp,
            steady_state_error_n: (grasp - self.grasp_force_n).abs(),
        })
    }
}

/// The outcome of a grasping-force run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GraspResult {
    /// True grasping force over the last second (N).
    pub grasp_force_n: f64,
    /// Its distance from the command (N).
    pub steady_state_error_n: f64,
}

/// The constant-velocity tests of §4.2.4: the slave VCM drives an EHTS (no tip load) at a set
/// of constant velocities under robust position control, and a full-order RFOB measures the
/// transmission loss, averaged over each test's constant-velocity stretch. The tests'
/// `(velocity, loss)` pairs feed [`control_core::ehts::identify_losses`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantVelocityTests {
    /// The transmission under test (its losses are the simulated truth).
    pub transmission: control_core::ehts::EhtsTransmission,
    /// Slowest test speed (m/s).
    pub min_speed_m_s: f64,
    /// Fastest test speed (m/s).
    pub max_speed_m_s: f64,
    /// Speeds per direction (the thesis uses 11).
    pub speeds: usize,
    /// Travel of each test (m); a test lasts at least [`Self::MIN_TEST_S`].
    pub travel_m: f64,
    /// Encoder resolution (m).
    pub encoder_resolution_m: f64,
    /// Uniform encoder noise (m).
    pub encoder_noise_m: f64,
    /// Noise seed.
    pub seed: u64,
}

impl ConstantVelocityTests {
    /// The shortest test: the start-up transient (≈ 0.1 s) must be over well before the
    /// measurement window opens at [`Self::SETTLE_S`].
    pub const MIN_TEST_S: f64 = 0.6;
    /// When the measurement window of each test opens.
    pub const SETTLE_S: f64 = 0.2;

    /// 11 speeds per direction from 5 to 100 mm/s, each held for at least 0.6 s (the
    /// simulated syringes have no end stops), Table 4.3's slave VCM with 600 rad/s observers,
    /// a 0.1 µm encoder with 0.05 µm of noise.
    #[must_use]
    pub fn thesis(transmission: control_core::ehts::EhtsTransmission) -> Self {
        Self {
            transmission,
            min_speed_m_s: 5.0e-3,
            max_speed_m_s: 0.1,
            speeds: 11,
            travel_m: 20.0e-3,
            encoder_resolution_m: 0.1e-6,
            encoder_noise_m: 0.05e-6,
            seed: 3,
        }
    }

    /// Runs every test; returns `(velocity, measured loss force)` pairs, the velocity measured
    /// from the encoder over the window and the loss averaged over it.
    ///
    /// # Errors
    /// Invalid parameters.
    pub fn run(&self) -> Result<Vec<(f64, f64)>, control_core::DesignError> {
        use control_core::observer::{FullOrderDob, FullOrderGains, ReactionForceObserver};
        control_core::error::positive("min_speed_m_s", self.min_speed_m_s)?;
        control_core::error::positive("max_speed_m_s", self.max_speed_m_s)?;
        control_core::error::positive("travel_m", self.travel_m)?;
        let period = SamplePeriod::THESIS;
        let dt = period.as_secs();
        let nominal = control_core::pipeline::SLAVE;
        let gains = FullOrderGains::from_crossovers(600.0, None, 1800.0)?;
        let mut results = Vec::with_capacity(2 * self.speeds);
        let n = self.speeds.max(2);
        for k in 0..n {
            let speed = self.min_speed_m_s
                * (self.max_speed_m_s / self.min_speed_m_s).powf(k as f64 / (n - 1) as f64);
            for direction in [1.0, -1.0] {
                let v = direction * speed;
                let mut ctrl = RobustPositionControl::new(
                    FullOrderDob::new(nominal, gains, period)?,
                    PdGains::critically_damped(10_000.0)?,
                    nominal,
                )?;
                let mut rfob = ReactionForceObserver::full_order(
                    nominal,
                    gains,
                    control_core::actuator::FrictionModel::NONE,
                    period,
                )?;
                let sensor = SensorParams {
                    resolution: self.encoder_resolution_m,
                    noise: SensorNoise::Uniform {
                        amplitude: self.encoder_noise_m,
                    },
                    seed: self
                        .seed
                        .wrapping_add(k as u64 * 2 + u64::from(direction < 0.0)),
                };
                let mut plant = slave_vcm_driving(
                    &self.transmission,
                    &crate::ehts_line::EhtsModel::Ideal,
                    sensor,
                    0.0,
                )?;
                let mut load = crate::ehts_load::EhtsLoad::new(self.transmission, FreeSpace);
                let duration = (self.travel_m / speed).max(Self::MIN_TEST_S);
                let steps = (duration / dt).round() as usize;
                let from = (Self::SETTLE_S / dt) as usize;
                let (mut sum, mut count) = (0.0, 0);
                let (mut q_from, mut q_to) = (0.0, 0.0);
                let mut current = 0.0;
                for step in 0..steps {
                    let t = step as f64 * dt;
                    let q = plant.measure_position();
                    let loss = rfob.update(current, q).disturbance_n;
                    let cmd = MotionCommand {
                        position_m: v * t,
                        velocity_m_s: v,
                        acceleration_m_s2: 0.0,
                    };
                    current = ctrl.step(q, cmd);
                    plant.advance(current, &mut load);
                    if step == from {
                        q_from = q;
                    }
                    if step >= from {
                        sum += loss;
                        count += 1;
                        q_to = q;
                    }
                }
                let measured_v = (q_to - q_from) / ((count.max(2) - 1) as f64 * dt);
                results.push((measured_v, sum / count.max(1) as f64));
            }
        }
        Ok(results)
    }
}

/// The tip-angle control experiment of §4.3.2 (Eq. 4.26–4.27, Fig. 4-6): the slave VCM drives
/// the EHTS forceps along a tip-angle ramp of 7.5°/s for 4 s (0° → 30°), the trajectory mapped
/// to the slider through the kinematics and Jacobian, under robust position control with
/// Table 4.3's tip-control parameters (g = 100 rad/s, l₁ = 383.1, K_p = 10000, K_v = 200).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipAngleRamp {
    /// Ramp rate (rad/s).
    pub rate_rad_s: f64,
    /// Ramp duration (s).
    pub seconds: f64,
    /// Encoder resolution (m).
    pub encoder_resolution_m: f64,
}

impl TipAngleRamp {
    /// When steady sliding has set in (s).
    pub const SETTLE_S: f64 = 2.5;

    /// Eq. 4.27 as a closing-to-opening ramp: 7.5°/s for 4 s, 0.1 µm encoder.
    #[must_use]
    pub fn thesis() -> Self {
        Self {
            rate_rad_s: 7.5_f64.to_radians(),
            seconds: 4.0,
            encoder_resolution_m: 0.1e-6,
        }
    }

    /// Runs the ramp; returns the RMS and largest tip-angle error over the whole ramp and after
    /// [`Self::SETTLE_S`], the true tip angle from the true slider position. At this slow slider speed
    /// (≈ 0.13 mm/s) the slider sticks at first: the 100 rad/s DOB integrates the 0.17 N static
    /// friction only as fast as the position error grows, so the start is stick–slip until
    /// about [`Self::SETTLE_S`], then the slider slides steadily.
    ///
    /// # Errors
    /// Invalid parameters, or a ramp that leaves the forceps' working range.
    pub fn run(&self) -> Result<TipAngleErrors, control_core::DesignError> {
        use control_core::ehts::EhtsTransmission;
        use control_core::forceps::{SliderCrank, TipAngleTrajectory};
        use control_core::observer::{FullOrderDob, FullOrderGains};
        let out_of_range = |value| control_core::DesignError::NotPositive {
            field: "tip angle within the working range",
            value,
        };
        let period = SamplePeriod::THESIS;
        let dt = period.as_secs();
        let nominal = control_core::pipeline::SLAVE;
        let gains = FullOrderGains::from_crossovers(100.0, None, 280.0)?;
        let mut ctrl = RobustPositionControl::new(
            FullOrderDob::new(nominal, gains, period)?,
            PdGains {
                kp_per_s2: 10_000.0,
                kv_per_s: 200.0,
            },
            nominal,
        )?;
        let transmission = EhtsTransmission::FORCEPS;
        let sensor = SensorParams {
            resolution: self.encoder_resolution_m,
            noise: SensorNoise::None,
            seed: 0,
        };
        let mut plant = slave_vcm_driving(
            &transmission,
            &crate::ehts_line::EhtsModel::Ideal,
            sensor,
            0.0,
        )?;
        let mut load = crate::ehts_load::EhtsLoad::new(transmission, FreeSpace);
        let trajectory = TipAngleTrajectory::new(SliderCrank::TABLE_4_1);
        let steps = (self.seconds / dt).round() as usize;
        let (mut sq, mut worst, mut counted) = (0.0, 0.0_f64, 0_usize);
        let (mut sq_all, mut worst_all) = (0.0, 0.0_f64);
        for k in 0..steps {
            let t = k as f64 * dt;
            let theta = self.rate_rad_s * t;
            let cmd = trajectory
                .slider_motion(theta, self.rate_rad_s, 0.0)
                .map_err(|_| out_of_range(theta))?;
            let i = ctrl.step(plant.measure_position(), cmd);
            plant.advance(i, &mut load);
            let theta_next = self.rate_rad_s * (t + dt);
            let actual = trajectory
                .tip_angle_rad(
                    plant
                        .state()
                        .position
                        .clamp(0.0, SliderCrank::TABLE_4_1.stroke_m),
                )
                .map_err(|_| out_of_range(theta_next))?;
            let e = actual - theta_next;
            sq_all += e * e;
            worst_all = worst_all.max(e.abs());
            if t >= Self::SETTLE_S {
                sq += e * e;
                worst = worst.max(e.abs());
                counted += 1;
            }
        }
        Ok(TipAngleErrors {
            rms_rad: (sq_all / steps.max(1) as f64).sqrt(),
            max_rad: worst_all,
            sliding_rms_rad: (sq / counted.max(1) as f64).sqrt(),
            sliding_max_rad: worst,
        })
    }
}

/// Tip-angle tracking errors of a [`TipAngleRamp`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TipAngleErrors {
    /// RMS error over the whole ramp (rad).
    pub rms_rad: f64,
    /// Largest error over the whole ramp (rad).
    pub max_rad: f64,
    /// RMS error once sliding (rad).
    pub sliding_rms_rad: f64,
    /// Largest error once sliding (rad).
    pub sliding_max_rad: f64,
}

/// Table 4.3's slave VCM pushing `transmission`'s input syringe as `model`, with the friction
/// the model puts on the input (so static friction sticks exactly), at the thesis's 0.1 ms
/// with [`crate::simulated_actuator::PLANT_SUBSTEPS`] sub-steps.
pub(crate) fn slave_vcm_driving(
    transmission: &control_core::ehts::EhtsTransmission,
    model: &crate::ehts_line::EhtsModel,
    sensor: SensorParams,
    start_m: f64,
) -> Result<SimulatedActuator, control_core::DesignError> {
    let slave = control_core::pipeline::SLAVE;
    let params = ActuatorParams {
        friction: model.input_friction(transmission),
        ..ActuatorParams::linear(slave.inertia_kg, slave.force_constant_n_per_a)
    };
    SimulatedActuator::new(
        params,
        sensor,
        SamplePeriod::THESIS,
        crate::simulated_actuator::PLANT_SUBSTEPS,
        start_m,
    )
}
