//! `wave`: wave variables in place of the 4-channel law ([`control_core::wave`]): the master
//! renders the wave force by force control, the slave servos to the wave's velocity command; a
//! passive filter on each received wave and a slow drift correction.

use control_core::DesignError;
use control_core::bilateral::{Role, Scaling};
use control_core::wave::{WaveMaster, WaveParams, WaveSlave};
use protocol::{MethodPayload, Sample};
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, ChannelStage, DelayCompensation, LawChoice, LawStage, Outgoing, axes1, first,
};

/// The method's name.
pub const NAME: &str = "wave";

/// The wave channel's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Wave impedance `b` (N·s/m).
    #[serde(default = "default_impedance")]
    pub impedance_n_s_m: f64,
    /// Cut-off of the passive wave filter (rad/s).
    #[serde(default = "default_filter")]
    pub filter_rad_s: f64,
    /// Drift correction bandwidth (rad/s); 0 for the pure wave channel.
    #[serde(default = "default_drift")]
    pub drift_rad_s: f64,
}

/// 20 N·s/m: at 50 ms one way a wave channel feels like about `b/T` = 400 N/m, near the soft
/// object's 500 N/m, and free motion costs `b·v` = 26 mN at the forceps' peak speed.
fn default_impedance() -> f64 {
    20.0
}

/// 2000 rad/s (318 Hz): above the operator's and the task's bandwidth, below the jitter of
/// arrivals.
fn default_filter() -> f64 {
    2_000.0
}

fn default_drift() -> f64 {
    1.0
}

impl Default for Params {
    fn default() -> Self {
        Self {
            impedance_n_s_m: default_impedance(),
            filter_rad_s: default_filter(),
            drift_rad_s: default_drift(),
        }
    }
}

/// A station's end of the wave channel and the wave it sends this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    end: WaveEnd,
    wave_out: f64,
    /// The power this period's wave put into the channel (W).
    power_w: f64,
}

/// A station's end of a wave-variable channel.
#[derive(Debug, Clone, Copy, PartialEq)]
enum WaveEnd {
    /// The master's: velocity in, force out.
    Master(WaveMaster),
    /// The slave's: force in, velocity command out.
    Slave(WaveSlave),
}

/// This station's end of the channel.
///
/// # Errors
/// Refused wave parameters.
pub fn build(params: &Params, context: &BuildContext) -> Result<State, DesignError> {
    let p = WaveParams {
        impedance_n_s_m: params.impedance_n_s_m,
        filter_rad_s: params.filter_rad_s,
        drift_rad_s: params.drift_rad_s,
    };
    let dt = context.period.as_secs();
    let end = match context.role {
        Role::Master => WaveEnd::Master(WaveMaster::new(p, dt)?),
        Role::Slave => WaveEnd::Slave(WaveSlave::new(p, dt)?),
    };
    Ok(State {
        end,
        wave_out: 0.0,
        power_w: 0.0,
    })
}

impl State {
    fn reset(&mut self) {
        match &mut self.end {
            WaveEnd::Master(m) => m.reset(),
            WaveEnd::Slave(s) => s.reset(),
        }
    }
}

impl DelayCompensation for State {
    /// This station's acceleration reference from its end of the wave channel, with the
    /// received wave scaled by the alignment ramp; sets the wave to send.
    fn law(&mut self, stage: &LawStage<'_>) -> LawChoice {
        let Scaling { alpha, beta } = stage.law.scaling();
        let local = stage.local;
        let received = stage.remote.and_then(Sample::wave).map_or(0.0, first);
        let kf = stage.law.gains().kf_m_s2_per_n[0];
        let (kp, kv) = (stage.hold.kp_per_s2, stage.hold.kv_per_s);
        let master_position_m = stage
            .remote
            .map_or(local.position_m[0], |r| first(&r.position) / alpha);
        LawChoice::Replaced(match &mut self.end {
            WaveEnd::Master(m) => {
                let w = m.step(local.velocity_m_s[0] / alpha, received, stage.ramp);
                self.wave_out = w.forward;
                self.power_w = w.power_w;
                kf * (local.force_n[0] - beta * w.force_n)
            }
            WaveEnd::Slave(s) => {
                let w = s.step(
                    received,
                    stage.ramp,
                    -local.force_n[0],
                    local.position_m[0],
                    master_position_m,
                );
                self.wave_out = w.returning;
                self.power_w = w.power_w;
                kv * (w.velocity_m_s - local.velocity_m_s[0])
                    + kp * (w.position_m - local.position_m[0])
            }
        })
    }

    /// A held wave integrated into the slave's commanded position all through the hold: the
    /// channel restarts where the devices are.
    fn on_alignment(&mut self) {
        self.reset();
    }

    fn begin_session(&mut self) {
        self.reset();
    }

    fn outgoing(&mut self, _slave_reference_m_s2: Option<f64>, _seq: &mut u32) -> Outgoing {
        Outgoing {
            method: Some(MethodPayload::Wave(axes1(self.wave_out))),
            ..Outgoing::default()
        }
    }

    /// The wave channel's own power variables, `(u² − v²)/2` at each end.
    fn channel_power_w(&self, _stage: &ChannelStage<'_>) -> f64 {
        self.power_w
    }
}
