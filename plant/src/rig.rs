//! A bilateral test rig in virtual time (§4.3.2, Fig. 4-14): a virtual operator drives the
//! master linear motor; the slave VCM pushes an EHTS instrument (forceps or palpation probe)
//! whose tip meets an environment; the 4-channel law couples them at 0.1 ms with no network.
//!
//! Parameters are Table 4.3's bilateral set: master 0.5 kg / 33 N/A, slave 0.03 kg / 0.57 N/A,
//! virtual operator 0.5 kg, full-order DOB and RFOB at 600 rad/s with l₁ = 2473.9,
//! l₂ = 3.24·10⁶, K_p = 10000, K_v = 200. Loss compensation is the thesis's Eq. 4.21: the slave
//! RFOB subtracts the identified transmission loss (Table 4.2) from its estimate.
//!
//! Positions are in the slave actuator's (input syringe's) coordinate; the tip environment
//! sees the tip displacement `γ q_s`. Deterministic for a given seed.

use control_core::SamplePeriod;
use control_core::actuator::{ActuatorParams, ParameterVariation};
use control_core::bilateral::{BilateralGains, ModalBilateral, ModalRealization, Role, Scaling};
use control_core::error::{DesignError, positive};
use control_core::pipeline::{
    BilateralPipeline, Instrument, MASTER, RIG_FORCE_GAIN_M_S2_PER_N, StationSide,
};
use serde::{Deserialize, Serialize};

use crate::ehts_line::EhtsModel;
use crate::ehts_load::InstrumentLoad;
use crate::environment::{
    Environment, FreeSpace, KelvinVoigt, OperatorHand, OperatorMotion, VirtualOperator,
};
use crate::simulated_actuator::{PLANT_SUBSTEPS, SensorNoise, SensorParams, SimulatedActuator};

/// What the instrument's tip meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigEnvironment {
    /// Nothing.
    Free,
    /// [`KelvinVoigt::soft_gel`].
    Soft,
    /// [`KelvinVoigt::hard_block`].
    Hard,
}

/// A rig run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigConfig {
    /// The instrument.
    pub instrument: Instrument,
    /// The environment.
    pub environment: RigEnvironment,
    /// Duration (s).
    pub seconds: f64,
    /// Whether the slave RFOB removes the identified transmission loss (Eq. 4.21): all of it
    /// on the rigid EHTS, the collocated part on the fluid line
    /// ([`EhtsModel::compensable_losses`]).
    pub loss_compensation: bool,
    /// The bilateral law's gains.
    pub gains: BilateralGains<1>,
    /// Scaling.
    pub scaling: Scaling,
    /// How modal references reach the sides.
    pub realization: ModalRealization,
    /// Operator motion frequency (Hz).
    pub frequency_hz: f64,
    /// Operator peak-to-peak travel (m).
    pub travel_m: f64,
    /// The operator's hand on the master.
    pub operator_hand: OperatorHand,
    /// Encoder resolution on both sides (m).
    pub encoder_resolution_m: f64,
    /// Uniform encoder noise amplitude on both sides (m).
    pub encoder_noise_m: f64,
    /// Sensor noise seed.
    pub seed: u64,
    /// The slave's EHTS: the rigid transmission (Eq. 4.7–4.10) or the fluid line of
    /// [`crate::ehts_line`].
    pub ehts: EhtsModel,
}

impl RigConfig {
    /// The thesis's experiment for `instrument` against `environment`: Table 4.3's K_p and
    /// K_v with `K_f` = [`RIG_FORCE_GAIN_M_S2_PER_N`], unity scaling, oblique coordinates, loss
    /// compensation on, 3 s, Renishaw RGH24 encoders (§4.3.2) at 0.1 µm resolution.
    #[must_use]
    pub fn thesis(instrument: Instrument, environment: RigEnvironment) -> Self {
        Self {
            instrument,
            environment,
            seconds: 3.0,
            loss_compensation: true,
            gains: BilateralGains::uniform(10_000.0, 200.0, RIG_FORCE_GAIN_M_S2_PER_N),
            scaling: Scaling::UNITY,
            realization: ModalRealization::Oblique,
            frequency_hz: instrument.experiment_frequency_hz(),
            travel_m: instrument.travel_m(),
            operator_hand: OperatorHand::TABLE_4_3,
            encoder_resolution_m: 0.1e-6,
            encoder_noise_m: 0.0,
            seed: 1,
            ehts: EhtsModel::default(),
        }
    }
}

/// One recorded instant (every millisecond).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RigSample {
    /// Time (s).
    pub t_s: f64,
    /// Master position (m).
    pub master_position_m: f64,
    /// Slave position (m, actuator side).
    pub slave_position_m: f64,
    /// Master external force estimate `f_m` (N).
    pub master_force_n: f64,
    /// Slave external force estimate `f_s` (N).
    pub slave_force_n: f64,
    /// True contact force at the tip (N).
    pub contact_force_n: f64,
    /// True force the operator's hand puts on the master (N).
    pub operator_force_n: f64,
}

/// What a rig run measured.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RigMetrics {
    /// RMS of `q_m − α q_s` after the first 0.1 s.
    pub position_rms_error_m: f64,
    /// Master travel, max − min (m).
    pub stroke_m: f64,
    /// RMS of `f_m + β f_s` (estimates) over the periods in contact.
    pub force_sum_rms_n: f64,
    /// RMS of the true contact force over the periods in contact (0 in free motion).
    pub contact_force_rms_n: f64,
    /// Largest absolute operator force (N).
    pub peak_operator_force_n: f64,
    /// RMS operator force over the periods out of contact (N): the force lost to the
    /// mechanism that the operator has to supply in free motion.
    pub free_motion_operator_force_rms_n: f64,
    /// Fraction of periods in contact.
    pub contact_fraction: f64,
    /// RMS of the master actuation caused by the position (differential-mode) controller,
    /// `M_m R₀₀ Q̈_diff` (N): the interference the operator feels (§3.1.3).
    pub master_interference_force_rms_n: f64,
}

/// A contact is counted when the tip force exceeds this (N).
const CONTACT_THRESHOLD_N: f64 = 1.0e-3;

/// The rig's devices, observers and law, built from a [`RigConfig`]: what [`run_rig`] steps in
/// one process, and what a station runtime's simulated devices are made of, so both run the
/// same models.
#[derive(Debug, Clone)]
pub struct RigParts {
    /// The master linear motor (with the operator's mass moving with it).
    pub master_plant: SimulatedActuator,
    /// The virtual operator's hand on the master.
    pub operator: VirtualOperator,
    /// The slave VCM pushing the instrument's input syringe.
    pub slave_plant: SimulatedActuator,
    /// The instrument with the environment at its tip, seen from the slave VCM.
    pub slave_load: InstrumentLoad<TipEnvironment>,
    /// The master's observers and current reference.
    pub master: StationSide,
    /// The slave's observers and current reference, with loss compensation if configured.
    pub slave: StationSide,
    /// The bilateral law.
    pub law: ModalBilateral<1>,
}

impl RigParts {
    /// Builds every part for `config`.
    ///
    /// # Errors
    /// Invalid configuration values.
    pub fn build(config: &RigConfig) -> Result<Self, DesignError> {
        positive("frequency_hz", config.frequency_hz)?;
        positive("travel_m", config.travel_m)?;
        let period = SamplePeriod::THESIS;
        let transmission = config.instrument.transmission();
        let gamma = transmission.geometry.gamma();
        let sensor = |seed| SensorParams {
            resolution: config.encoder_resolution_m,
            noise: SensorNoise::Uniform {
                amplitude: config.encoder_noise_m,
            },
            seed,
        };
        let operator = VirtualOperator::with_hand(
            OperatorMotion::Sine {
                amplitude_m: config.travel_m,
                frequency_hz: config.frequency_hz,
                offset_m: 0.0,
            },
            config.operator_hand,
        )?;
        let master_params = ActuatorParams {
            variation: ParameterVariation {
                inertia_delta: operator.mass_kg, // the operator moves with the master
                force_constant_delta: 0.0,
            },
            ..ActuatorParams::linear(MASTER.inertia_kg, MASTER.force_constant_n_per_a)
        };
        let master_plant = SimulatedActuator::new(
            master_params,
            sensor(config.seed),
            period,
            PLANT_SUBSTEPS,
            0.0,
        )?;
        let slave_plant = crate::experiment::slave_vcm_driving(
            &transmission,
            &config.ehts,
            sensor(config.seed.wrapping_add(1)),
            0.0,
        )?;
        // The surface: a third of the way along the tip's travel.
        let surface_tip_m = gamma * config.travel_m / 3.0;
        let tip = match config.environment {
            RigEnvironment::Free => None,
            RigEnvironment::Soft => Some(KelvinVoigt::soft_gel(surface_tip_m)),
            RigEnvironment::Hard => Some(KelvinVoigt::hard_block(surface_tip_m)),
        };
        let slave_load = InstrumentLoad::new(transmission, config.ehts, TipEnvironment(tip), 0.0)?;
        let compensated = if config.loss_compensation {
            config.ehts.compensable_losses(&transmission)
        } else {
            control_core::actuator::FrictionModel::NONE
        };
        let BilateralPipeline { master, slave, law } = BilateralPipeline::build(
            compensated,
            config.gains,
            config.scaling,
            config.realization,
        )?;
        Ok(Self {
            master_plant,
            operator,
            slave_plant,
            slave_load,
            master,
            slave,
            law,
        })
    }
}

/// Runs the rig; returns metrics and a 1 kHz time series.
///
/// # Errors
/// Invalid configuration values.
pub fn run_rig(config: &RigConfig) -> Result<(RigMetrics, Vec<RigSample>), DesignError> {
    positive("seconds", config.seconds)?;
    let period = SamplePeriod::THESIS;
    let RigParts {
        mut master_plant,
        mut operator,
        mut slave_plant,
        mut slave_load,
        mut master,
        mut slave,
        law,
    } = RigParts::build(config)?;
    let Scaling { alpha, beta } = config.scaling;

    let dt = period.as_secs();
    let steps = (config.seconds / dt).round() as usize;
    let settle = (0.1 / dt) as usize;
    let mut samples = Vec::with_capacity(steps / 10 + 1);
    let mut acc = Accumulators::default();
    let mut last_master_velocity = 0.0;
    for k in 0..steps {
        let t = k as f64 * dt;
        let m = master.sense(master_plant.measure_position(), f64::NAN);
        let s = slave.sense(slave_plant.measure_position(), f64::NAN);
        let interference =
            law.interference_force_n(MASTER.inertia_kg) * law.modal_references(&m, &s).0[0];
        let i_m = master.actuate(law.acceleration_reference(Role::Master, &m, &s)[0]);
        let i_s = slave.actuate(law.acceleration_reference(Role::Slave, &s, &m)[0]);
        if let Some(hand_kg) = operator.set_time(t) {
            master_plant.drop_inertia_kg(hand_kg);
        }
        master_plant.advance(i_m, &mut operator);
        slave_plant.advance(i_s, &mut slave_load);

        let (ms, ss) = (master_plant.state(), slave_plant.state());
        let master_accel = (ms.velocity - last_master_velocity) / dt;
        last_master_velocity = ms.velocity;
        // The hand force: the operator's actuation less what accelerates its own mass.
        let operator_force = operator.hand_force_n(ms.position, ms.velocity, master_accel);
        let contact = slave_load.contact_force_n(ss.position, ss.velocity);
        if k >= settle {
            let in_contact = contact > CONTACT_THRESHOLD_N;
            acc.interference_sq += interference * interference;
            acc.add(
                ms.position - alpha * ss.position,
                ms.position,
                m.force_n[0] + beta * s.force_n[0],
                contact,
                operator_force,
                in_contact,
            );
        }
        if k % 10 == 0 {
            samples.push(RigSample {
                t_s: t + dt,
                master_position_m: ms.position,
                slave_position_m: ss.position,
                master_force_n: m.force_n[0],
                slave_force_n: s.force_n[0],
                contact_force_n: contact,
                operator_force_n: operator_force,
            });
        }
    }
    Ok((acc.metrics(), samples))
}

/// The optional environment at the tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipEnvironment(Option<KelvinVoigt>);

impl Environment for TipEnvironment {
    fn reaction_force(&mut self, position: f64, velocity: f64) -> f64 {
        match &mut self.0 {
            Some(env) => env.reaction_force(position, velocity),
            None => FreeSpace.reaction_force(position, velocity),
        }
    }
}

#[derive(Default)]
struct Accumulators {
    n: usize,
    position_sq: f64,
    min_q: f64,
    max_q: f64,
    contact_n: usize,
    force_sum_sq: f64,
    contact_sq: f64,
    free_n: usize,
    free_operator_sq: f64,
    peak_operator: f64,
    interference_sq: f64,
}

impl Accumulators {
    fn add(
        &mut self,
        e: f64,
        q_m: f64,
        force_sum: f64,
        contact: f64,
        operator: f64,
        in_contact: bool,
    ) {
        if self.n == 0 {
            self.min_q = q_m;
            self.max_q = q_m;
        }
        self.n += 1;
        self.position_sq += e * e;
        self.min_q = self.min_q.min(q_m);
        self.max_q = self.max_q.max(q_m);
        self.peak_operator = self.peak_operator.max(operator.abs());
        if in_contact {
            self.contact_n += 1;
            self.force_sum_sq += force_sum * force_sum;
            self.contact_sq += contact * contact;
        } else {
            self.free_n += 1;
            self.free_operator_sq += operator * operator;
        }
    }

    fn metrics(&self) -> RigMetrics {
        let rms = |sq: f64, n: usize| if n == 0 { 0.0 } else { (sq / n as f64).sqrt() };
        RigMetrics {
            position_rms_error_m: rms(self.position_sq, self.n),
            stroke_m: self.max_q - self.min_q,
            force_sum_rms_n: rms(self.force_sum_sq, self.contact_n),
            contact_force_rms_n: rms(self.contact_sq, self.contact_n),
            peak_operator_force_n: self.peak_operator,
            free_motion_operator_force_rms_n: rms(self.free_operator_sq, self.free_n),
            contact_fraction: if self.n == 0 {
                0.0
            } else {
                self.contact_n as f64 / self.n as f64
            },
            master_interference_force_rms_n: rms(self.interference_sq, self.n),
        }
    }
}
