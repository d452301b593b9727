//! `telehaptic-sim`'s virtual-time trial: the master's and the slave's [`StationCore`]s — the
//! same code the live stations run — exchanging encoded samples over an in-memory link with
//! [`Impaired`] on each receiving side, driven by one [`ManualClock`]. Deterministic for a seed,
//! and far faster than real time (no sleeping, no threads).
//!
//! Its metrics are [`crate::metrics`]'s.

use std::time::Instant;

use control_core::SamplePeriod;
use control_core::rig::RigConfig;
use protocol::clock::ManualClock;
use protocol::impair::{Impaired, ImpairmentProfile};
use protocol::memory::MemoryLink;
use protocol::{Expect, Frame, Heartbeat, Link, Message, Sample, decode_into};
use serde::Serialize;

use crate::core::{Compensation, PassivityConfig, StationCore, simulated_cores};
use crate::device::Device;
use crate::metrics::TrackingSeries;
use crate::supervisor::{FaultReason, SafetyLimits, SafetyState};

/// A virtual-time trial.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualTrial {
    /// Instrument, environment, gains, operator motion, sensors.
    pub rig: RigConfig,
    /// Delay compensation.
    pub compensation: Compensation,
    /// The passivity observer and controller.
    pub passivity: PassivityConfig,
    /// The network, each direction (the seed is varied per direction).
    pub impairment: ImpairmentProfile,
    /// Safety limits of both stations.
    pub limits: SafetyLimits,
    /// Simulated duration (s).
    pub seconds: f64,
    /// Metrics ignore the first this many seconds.
    pub settle_s: f64,
    /// Seed of the network's random decisions.
    pub seed: u64,
}

/// What a trial measured (module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialMetrics {
    /// The compensation method.
    pub method: &'static str,
    /// See the module docs.
    pub stable: bool,
    /// RMS of `q_m − α q_s` (m).
    pub position_rms_error_m: f64,
    /// RMS of `q_m(t − τ) − α q_s(t)` at the best `τ` (m).
    pub position_rms_error_aligned_m: f64,
    /// That `τ` (s).
    pub alignment_delay_s: f64,
    /// Half the master's peak-to-peak travel (m).
    pub motion_amplitude_m: f64,
    /// RMS of `f_m + β f_s` (N).
    pub force_rms_error_n: f64,
    /// Largest true contact force (N).
    pub peak_tip_force_n: f64,
    /// The master's final supervisor state.
    pub master_state: SafetyState,
    /// The slave's final supervisor state.
    pub slave_state: SafetyState,
    /// Why the master left normal operation, if it did and has not recovered.
    pub master_reason: Option<FaultReason>,
    /// Why the slave left normal operation, likewise.
    pub slave_reason: Option<FaultReason>,
    /// When either station first faulted (s).
    pub first_fault_s: Option<f64>,
    /// Time the slave spent in `SafeHold` (s).
    pub slave_safe_hold_s: f64,
    /// Samples each side received (after impairment).
    pub samples_delivered: u64,
    /// Simulated time (s).
    pub simulated_s: f64,
    /// Wall-clock time the simulation took (s).
    pub wall_s: f64,
}

/// A trial could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A station could not be built.
    #[error(transparent)]
    Build(#[from] crate::core::BuildError),
    /// The impairment profile was refused.
    #[error("impairment: {0}")]
    Impairment(#[from] protocol::impair::ProfileError),
    /// A duration that cannot be run.
    #[error("`{field}` must be positive and finite, got {value}")]
    Duration {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
}

/// One station with its side of the link and its receive buffer.
struct Station<D, L> {
    core: StationCore<D>,
    link: L,
    received: Message,
    delivered: u64,
}

impl<D: Device, L: Link> Station<D, L> {
    /// Drains what arrived, keeps the newest sample, runs one period and sends its sample.
    fn tick(&mut self, now_s: f64) -> crate::core::PeriodOutput {
        let mut newest: Option<Sample> = None;
        while let Ok(Some(frame)) = self.link.try_recv_sample() {
            if decode_into(frame.as_slice(), &Expect::ANY, &mut self.received).is_ok()
                && let Message::Sample(s) = &self.received
            {
                self.delivered += 1;
                newest = Some(*s);
            }
        }
        let out = self.core.step(now_s, newest.as_ref(), false);
        if let Ok(frame) = Frame::encode(1, &Message::Sample(out.sample)) {
            let _ = self.link.send_sample(&frame);
        }
        out
    }
}

fn empty_message() -> Message {
    Message::Heartbeat(Heartbeat {
        seq: 0,
        sender_time_ns: 0,
    })
}

/// Runs `trial`.
///
/// # Errors
/// [`SimError`] for refused parameters.
pub fn run(trial: &VirtualTrial) -> Result<TrialMetrics, SimError> {
    for (field, value) in [("seconds", trial.seconds), ("settle_s", trial.settle_s)] {
        if !(value.is_finite() && value >= 0.0) || (field == "seconds" && value == 0.0) {
            return Err(SimError::Duration { field, value });
        }
    }
    let wall = Instant::now();
    let dt = SamplePeriod::THESIS.as_secs();
    let (master_core, slave_core) = simulated_cores(
        &trial.rig,
        trial.compensation,
        trial.passivity,
        trial.limits,
    )?;
    let scaling = master_core.scaling();
    let clock = ManualClock::starting_at(0);
    let (a, b) = MemoryLink::pair(64);
    let profile = |seed| ImpairmentProfile {
        seed,
        ..trial.impairment.clone()
    };
    let mut master = Station {
        core: master_core,
        link: Impaired::new(a, clock.clone(), profile(trial.seed))?,
        received: empty_message(),
        delivered: 0,
    };
    let mut slave = Station {
        core: slave_core,
        link: Impaired::new(b, clock.clone(), profile(trial.seed.wrapping_add(1)))?,
        received: empty_message(),
        delivered: 0,
    };
    master.core.supervisor().start();
    slave.core.supervisor().start();

    let steps = (trial.seconds / dt).round() as usize;
    let mut series = TrackingSeries::with_capacity(steps / 10 + 1);
    let mut first_fault_s = None;
    let mut slave_safe_hold_s = 0.0;
    let mut finite = true;
    let (mut master_state, mut slave_state) = (SafetyState::Idle, SafetyState::Idle);
    for k in 0..steps {
        let now_s = k as f64 * dt;
        clock.set_ns((now_s * 1e9).round() as u64);
        let m = master.tick(now_s);
        let s = slave.tick(now_s);
        (master_state, slave_state) = (m.state, s.state);
        if s.state == SafetyState::SafeHold {
            slave_safe_hold_s += dt;
        }
        if (m.state == SafetyState::Faulted || s.state == SafetyState::Faulted)
            && first_fault_s.is_none()
        {
            first_fault_s = Some(now_s);
        }
        let q_m = master.core.device().true_position_m();
        let q_s = slave.core.device().true_position_m();
        let contact = slave.core.device().contact_force_n();
        finite &= q_m.is_finite() && q_s.is_finite() && contact.is_finite();
        if k % 10 == 0 && now_s >= trial.settle_s {
            series.push(
                q_m,
                q_s,
                m.local.force_n[0] + scaling.beta * s.local.force_n[0],
                contact,
            );
        }
    }
    let metrics = series.metrics(scaling.alpha, 1e-3);
    let stable = finite && first_fault_s.is_none() && metrics.growth_ok;
    Ok(TrialMetrics {
        method: trial.compensation.name(),
        stable,
        position_rms_error_m: metrics.raw_rms_m,
        position_rms_error_aligned_m: metrics.aligned_rms_m,
        alignment_delay_s: metrics.lag_s,
        motion_amplitude_m: metrics.amplitude_m,
        force_rms_error_n: metrics.force_rms_n,
        peak_tip_force_n: metrics.peak_contact_n,
        master_state,
        slave_state,
        master_reason: master.core.supervisor().reason(),
        slave_reason: slave.core.supervisor().reason(),
        first_fault_s,
        slave_safe_hold_s,
        samples_delivered: master.delivered.min(slave.delivered),
        simulated_s: steps as f64 * dt,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}
