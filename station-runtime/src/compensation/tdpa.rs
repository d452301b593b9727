//! `tdpa`: the time-domain passivity approach on the network two-port, in the position–force
//! architecture it was built for (Ryu, Artigas, Preusche & Hirzinger 2010, IEEE T-RO 26(2);
//! Artigas et al. 2011; Panzirsch et al. 2019 ran it at 700 ms round trip in hardware). The
//! 4-channel law is replaced at both stations:
//!
//! - the **master** sends its velocity and position (in slave units, `/α`) and renders the
//!   force the channel returns by force control, `q̈_ref = K_f (f_m − β f_d)`, as the wave
//!   master does. Its end of the channel is an impedance port: velocity `v_m/α` in, force
//!   `f_d` out, power `f_d · v_m/α` into the channel;
//! - the **slave** servos to a commanded position `x_d` by Table 4.3's PD through its DOB and
//!   returns the coupling's force. `x_d` integrates the commanded velocity `v_c`, the received
//!   master velocity plus a drift correction towards the received master position,
//!   `v_c = v_m/α + λ (x_m/α − x_d)` (Artigas et al. 2010's position drift compensation: the
//!   correction is spent only out of energy the observer holds). Its end is an admittance port:
//!   velocity `v_c` out, the coupling's force `f_c` in, power `−f_c · v_c` into the channel.
//!   The coupling's force is what the slave's actuator pushes with net of what the
//!   environment pushes back, `f_c = M_n q̈_ref − f̂_s` (its nominal mass times the PD's
//!   acceleration, less the RFOB's external force): on an object at rest it is the object's
//!   force, in free motion the slave's inertia. The sample carries `−f_c` as its force, in the
//!   external-force convention of every other sample;
//! - at **each end**, the passivity controller makes the channel deliver no more energy than
//!   the observer `W = E_in,peer − E_out` holds ([`control_core::network_port`]): the
//!   master's force is scaled towards 0, the slave's commanded velocity is.
//!
//! Passivity is by construction: `W ≥ 0` at both ends after every period (to rounding) for
//! any delay, jitter or loss, with the period's energy counted as the effort at its start times
//! the flow (the slave's effort is its coupling force of the period before, the one the
//! commanded velocity meets). The price is position drift, which the correction takes back as
//! energy arrives, and a master with no position coupling of its own: after the hand lets go
//! it moves where the rendered force pushes it.

use control_core::DesignError;
use control_core::bilateral::{Role, Scaling};
use control_core::network_port::passive_output;
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, ChannelStage, DelayCompensation, LawChoice, LawStage, Outgoing, first,
};

/// The method's name.
pub const NAME: &str = "tdpa";

/// The channel's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Drift correction bandwidth `λ` (rad/s); 0 for none.
    #[serde(default = "default_drift")]
    pub drift_rad_s: f64,
}

/// 20 rad/s: a 50 ms time constant, five times slower than the slave's PD (Table 4.3's
/// `K_p` = 10⁴ s⁻², 100 rad/s), so the correction never competes with the servo.
fn default_drift() -> f64 {
    20.0
}

impl Default for Params {
    fn default() -> Self {
        Self {
            drift_rad_s: default_drift(),
        }
    }
}

/// One station's end of the channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    role: Role,
    drift_rad_s: f64,
    /// The slave's commanded position `x_d` (m), from where the slave is when the channel
    /// (re)starts.
    desired_position_m: Option<f64>,
    /// The slave's coupling force `f_c` of the last period (N).
    coupling_force_n: f64,
    /// The power this period's law put into the channel (W).
    power_w: f64,
}

/// This station's end.
///
/// # Errors
/// A negative or non-finite drift bandwidth.
pub fn build(params: &Params, context: &BuildContext) -> Result<State, DesignError> {
    if !(params.drift_rad_s.is_finite() && params.drift_rad_s >= 0.0) {
        return Err(DesignError::NotPositive {
            field: "drift_rad_s",
            value: params.drift_rad_s,
        });
    }
    Ok(State {
        role: context.role,
        drift_rad_s: params.drift_rad_s,
        desired_position_m: None,
        coupling_force_n: 0.0,
        power_w: 0.0,
    })
}

impl State {
    fn reset(&mut self) {
        self.desired_position_m = None;
        self.coupling_force_n = 0.0;
        self.power_w = 0.0;
    }

    /// The master's end: the force the channel returns, limited by the observer, rendered.
    fn master(&mut self, stage: &LawStage<'_>, scaling: Scaling) -> f64 {
        let flow_m_s = stage.local.velocity_m_s[0] / scaling.alpha;
        let returned_n = stage.received.map_or(0.0, |r| -r.force_n[0]) * stage.ramp;
        let force_n = passive_output(
            stage.channel_observer_j,
            flow_m_s,
            returned_n,
            stage.period_s,
        );
        self.power_w = force_n * flow_m_s;
        let kf = stage.law.gains().kf_m_s2_per_n[0];
        kf * (stage.local.force_n[0] - scaling.beta * force_n)
            - stage.hold.master_damping_per_s * stage.local.velocity_m_s[0]
    }

    /// The slave's end: the commanded velocity, limited by the observer, integrated and servoed
    /// to.
    fn slave(&mut self, stage: &LawStage<'_>, scaling: Scaling) -> f64 {
        let local = stage.local;
        let x = local.position_m[0];
        let (master_x, master_v) = stage.remote.map_or((x, 0.0), |r| {
            (
                first(&r.position) / scaling.alpha,
                first(&r.velocity) / scaling.alpha,
            )
        });
        let desired = *self.desired_position_m.get_or_insert(x);
        let wanted_m_s = master_v + self.drift_rad_s * (master_x - desired);
        let effort_n = -self.coupling_force_n;
        let velocity_m_s = passive_output(
            stage.channel_observer_j,
            effort_n,
            wanted_m_s,
            stage.period_s,
        );
        self.power_w = effort_n * velocity_m_s;
        let desired = desired + velocity_m_s * stage.period_s;
        self.desired_position_m = Some(desired);
        let a = stage.hold.kp_per_s2 * (desired - x)
            + stage.hold.kv_per_s * (velocity_m_s - local.velocity_m_s[0]);
        self.coupling_force_n = stage.inertia_kg * a - local.force_n[0];
        a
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

    fn envelope_position_m(&self) -> Option<f64> {
        self.desired_position_m
    }

    /// The channel restarts where the slave is.
    fn on_alignment(&mut self) {
        self.reset();
    }

    fn begin_session(&mut self) {
        self.reset();
    }

    fn outgoing(&mut self, _slave_reference_m_s2: Option<f64>, _seq: &mut u32) -> Outgoing {
        Outgoing {
            force_n: (self.role == Role::Slave).then_some(-self.coupling_force_n),
            ..Outgoing::default()
        }
    }

    fn channel_power_w(&self, _stage: &ChannelStage<'_>) -> f64 {
        self.power_w
    }

    /// A held period leaves the coupling: the next law period meets no coupling force.
    fn period_end(&mut self, law_applied: bool) {
        if !law_applied {
            self.coupling_force_n = 0.0;
        }
    }
}
