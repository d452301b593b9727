//! `mmt`: model-mediated teleoperation (Mitra & Niemeyer, IJRR 27(2), 2008; Passenberg, Peer &
//! Buss's survey, Mechatronics 20(7), 2010). The 4-channel law is replaced at both stations:
//!
//! - the **slave** servos to the master's position as received (Table 4.3's PD through its
//!   DOB, from where the slave is at alignment, the offset ramped out) and identifies what it
//!   touches online ([`ImpedanceIdentifier`]: recursive least squares on the force its RFOB
//!   sees against its position and velocity). Every sample carries the identified model;
//! - the **master** renders that model at its own position, `q̈_ref = K_f (f_m − β f_model)`
//!   with `f_model = c + K q_m/α + D q̇_m/α`, and Table 4.3's limp damping (10 N·s/m). The loop
//!   the hand closes has no delay in it: the delay only makes the model late, so stability does
//!   not depend on the round trip as long as the model is a passive impedance, which the
//!   identifier's `K ≥ 0` and `D ≥ 0` ensure;
//! - a received model is **checked against an envelope** (stiffness and damping between 0 and
//!   the method's maxima, its force where the slave is within the force limit); one outside
//!   faults the master as any remote value outside its envelope does. The slave offers its fit
//!   made passive and clamped to those maxima about where it is
//!   ([`ImpedanceModel::passive_about`]).
//!
//! The price is transparency: the master feels a linear fit over the identifier's memory, late
//! by the delay, and extrapolated to where the master is, not the contact itself.
//!
//! **The network two-port carries no power here**, so this method's
//! [`channel_power_w`](DelayCompensation::channel_power_w) is zero at both ends and its channel
//! observer stays at 0: what crosses the network is a model, and the master exchanges energy
//! with that local model, the slave with its object. Measuring the master's rendered work
//! against the slave's coupling work as if they were the two ends of one channel counts the
//! delay's phase shift between them as generated energy, which trips the supervisor's
//! instability check in stable trials (`docs/model-mediated.md` has the measured case). The
//! energy a *changing* model can inject (Mitra & Niemeyer 2008, §4) is bounded at the master
//! instead: it renders the model through an energy tank ([`PassiveRendering`], Franken et al.
//! 2011), so that the model's spring returns no more than the master put into it.

use control_core::DesignError;
use control_core::bilateral::{Role, Scaling};
use control_core::error::positive;
use control_core::impedance_model::{
    IdentifierParams, ImpedanceIdentifier, ImpedanceModel, PassiveRendering,
};
use protocol::{EnvironmentModel, MethodPayload, Sample};
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, ChannelStage, DelayCompensation, LawChoice, LawStage, Outgoing, axes1, first,
};
use crate::supervisor::SafetyLimits;

/// The method's name.
pub const NAME: &str = "mmt";

/// The method's parameters: the identifier's and the envelope of a received model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The identifier's forgetting time constant (s).
    #[serde(default = "default_memory")]
    pub memory_s: f64,
    /// The largest stiffness a master renders (N/m); a model above it is out of envelope.
    #[serde(default = "default_max_stiffness")]
    pub max_stiffness_n_per_m: f64,
    /// The largest damping a master renders (N·s/m); a model above it is out of envelope.
    #[serde(default = "default_max_damping")]
    pub max_damping_n_s_per_m: f64,
}

fn default_memory() -> f64 {
    IdentifierParams::default().memory_s
}

/// 20 kN/m: four times the matrix's stiffest object, the hard block (5 kN/m).
fn default_max_stiffness() -> f64 {
    20_000.0
}

/// 200 N·s/m: ten times the hard block's, and room for the probe's fluid line, whose free-motion
/// damping the fit also sees (`docs/model-mediated.md`).
fn default_max_damping() -> f64 {
    200.0
}

impl Default for Params {
    fn default() -> Self {
        Self {
            memory_s: default_memory(),
            max_stiffness_n_per_m: default_max_stiffness(),
            max_damping_n_s_per_m: default_max_damping(),
        }
    }
}

/// One station's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    role: Role,
    params: Params,
    /// The slave's identifier.
    identifier: ImpedanceIdentifier,
    /// The slave's offset from the master at alignment (m, slave units), ramped out.
    align_offset_m: Option<f64>,
    /// Where the slave is and how fast it moves (m, m/s): the point the offered model is made
    /// passive about.
    operating_point: (f64, f64),
    /// The master's energy tank on the rendered model.
    rendering: PassiveRendering,
    /// The control period (s).
    period_s: f64,
}

/// This station's end.
///
/// # Errors
/// A non-positive parameter.
pub fn build(params: &Params, context: &BuildContext) -> Result<State, DesignError> {
    positive("max_stiffness_n_per_m", params.max_stiffness_n_per_m)?;
    positive("max_damping_n_s_per_m", params.max_damping_n_s_per_m)?;
    let identifier = ImpedanceIdentifier::new(
        &IdentifierParams {
            memory_s: params.memory_s,
        },
        context.period.as_secs(),
    )?;
    Ok(State {
        role: context.role,
        params: *params,
        identifier,
        align_offset_m: None,
        operating_point: (0.0, 0.0),
        rendering: PassiveRendering::default(),
        period_s: context.period.as_secs(),
    })
}

/// The model a sample carries, on its first axis.
fn received_model(sample: &Sample) -> Option<ImpedanceModel> {
    sample.environment().map(|e| ImpedanceModel {
        stiffness_n_per_m: first(&e.stiffness_n_per_m),
        damping_n_s_per_m: first(&e.damping_n_s_per_m),
        force_at_origin_n: first(&e.force_at_origin_n),
    })
}

impl State {
    /// The master's end: the received model, ramped in, rendered at the master's position
    /// through the energy tank.
    fn master(&mut self, stage: &LawStage<'_>, scaling: Scaling) -> f64 {
        let q_m = stage.local.position_m[0] / scaling.alpha;
        let v_m = stage.local.velocity_m_s[0] / scaling.alpha;
        let model = stage
            .remote
            .and_then(received_model)
            .unwrap_or(ImpedanceModel::NONE);
        let ramped = ImpedanceModel {
            stiffness_n_per_m: model.stiffness_n_per_m * stage.ramp,
            damping_n_s_per_m: model.damping_n_s_per_m * stage.ramp,
            force_at_origin_n: model.force_at_origin_n * stage.ramp,
        };
        let force_n = self.rendering.force_n(&ramped, q_m, v_m, self.period_s);
        let kf = stage.law.gains().kf_m_s2_per_n[0];
        kf * (stage.local.force_n[0] - scaling.beta * force_n)
            - stage.hold.master_damping_per_s * stage.local.velocity_m_s[0]
    }

    /// The slave's end: identify, and servo to the master's position.
    fn slave(&mut self, stage: &LawStage<'_>, scaling: Scaling) -> f64 {
        let local = stage.local;
        let (x, v) = (local.position_m[0], local.velocity_m_s[0]);
        self.identifier.update(x, v, -local.force_n[0]);
        self.operating_point = (x, v);
        let (master_x, master_v) = stage.remote.map_or((x, 0.0), |r| {
            (
                first(&r.position) / scaling.alpha,
                first(&r.velocity) / scaling.alpha,
            )
        });
        let offset = *self.align_offset_m.get_or_insert(master_x - x);
        let target = master_x - offset * (1.0 - stage.ramp);
        stage.hold.kp_per_s2 * (target - x) + stage.hold.kv_per_s * (master_v - v)
    }
}

impl DelayCompensation for State {
    fn law(&mut self, stage: &LawStage<'_>) -> LawChoice {
        let scaling = stage.law.scaling();
        LawChoice::Replaced(match self.role {
            Role::Master => self.master(stage, scaling),
            Role::Slave => self.slave(stage, scaling),
        })
    }

    /// A received model must be a passive impedance within the method's maxima whose force
    /// where the slave is (the sample's own position and velocity) is within the force limit: a
    /// slave past it faults itself, so a model that says otherwise is not the slave's.
    fn remote_in_envelope(&self, remote: &Sample, limits: &SafetyLimits) -> bool {
        received_model(remote).is_none_or(|m| {
            (0.0..=self.params.max_stiffness_n_per_m).contains(&m.stiffness_n_per_m)
                && (0.0..=self.params.max_damping_n_s_per_m).contains(&m.damping_n_s_per_m)
                && m.force_n(first(&remote.position), first(&remote.velocity))
                    .abs()
                    <= limits.force_limit_n
        })
    }

    /// The slave's servo restarts from where it is, the master's tank empty; the object stays
    /// identified.
    fn on_alignment(&mut self) {
        self.align_offset_m = None;
        self.rendering.reset();
    }

    /// A new peer may hold another object.
    fn begin_session(&mut self) {
        self.align_offset_m = None;
        self.identifier.reset();
        self.rendering.reset();
    }

    fn outgoing(&mut self, _slave_reference_m_s2: Option<f64>, _seq: &mut u32) -> Outgoing {
        if self.role == Role::Master {
            return Outgoing::default();
        }
        let (q, v) = self.operating_point;
        let m = self.identifier.model().passive_about(
            q,
            v,
            self.params.max_stiffness_n_per_m,
            self.params.max_damping_n_s_per_m,
        );
        Outgoing {
            method: Some(MethodPayload::Environment(EnvironmentModel {
                stiffness_n_per_m: axes1(m.stiffness_n_per_m),
                damping_n_s_per_m: axes1(m.damping_n_s_per_m),
                force_at_origin_n: axes1(m.force_at_origin_n),
            })),
            ..Outgoing::default()
        }
    }

    /// No power crosses the network (module docs).
    fn channel_power_w(&self, _stage: &ChannelStage<'_>) -> f64 {
        0.0
    }
}
