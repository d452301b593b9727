//! `telehaptic-sim`'s virtual-time trial: the master's and the slave's [`StationCore`]s — the
//! same code the live stations run — exchanging encoded samples, each frame handed to the
//! receiving side's [`Impaired`] as it is sent (the delay runs from the send, as a relay's does),
//! driven by one [`ManualClock`]. Deterministic for a seed, and far faster than real time (no
//! sleeping, no threads).
//!
//! Its tracking metrics are [`crate::metrics`]'s. A trial is `stable` when no station faulted,
//! every number stayed finite, the tracking error did not grow (the metrics' growth test) and
//! the master did not swing beyond [`OSCILLATION_FACTOR`] times the operator's commanded
//! travel (`oscillating`): a soft operator's hand lets a delayed force channel drive the master
//! into a sustained oscillation that the growth test, which sees a bounded error, passes
//! (forceps on the hard block, a 300 N/m hand, `none` at 10 ms one way: the master swung 2.1 mm
//! either side of its path for a commanded ±0.3 mm). Besides them a trial counts what the
//! channel carried and what the passivity observer saw:
//! - `packets_per_s`: samples sent per second, the mean of the two directions, and
//!   `packet_reduction`: the fraction of periods that sent nothing (0 without a deadband);
//! - `passivity_min_j`: the lowest TDPA observer `W` of either port (J), and
//!   `passivity_below_zero_s`: how long either port's `W` was negative (the observer runs and is
//!   counted whether or not its controller acts);
//! - `damping_energy_j`: the energy the passivity controllers dissipated, `Σ |f_pc v| T` over
//!   both ports, and `peak_damping_n_s_m`: the largest damping either applied;
//! - `channel_energy_min_j`: the lowest observer `W` of either end of the network two-port
//!   (J, [`control_core::network_port`]), with each method's own power variables: the same
//!   port for every method, where `passivity_min_j` watches the devices' ports.
//!
//! ## The perceptual deadband
//! With a [`SampleDeadband`], each station sends a period's sample only when its position,
//! velocity or force has left the band of Weber fraction `k` around the last one it sent (each
//! with an absolute floor in its own unit), or when `max_interval_s` has passed (a heartbeat
//! below the watchdog, so that a still station is not taken for a dead link). The receiver
//! holds the newest sample, the deadband's zero-order-hold reconstruction
//! ([`protocol::deadband`]). What a skipped period does to each method:
//! - the TDPA's energy counters are cumulative, so a skipped sample only delays the peer's
//!   energy credit: the observer stays conservative (it can only see less energy in than went
//!   in), never optimistic;
//! - a CDOB master's slave references ride in the samples: a skipped period's reference is not
//!   sent, and the slave's playout repeats the last one as it does for a lost one.

use std::time::Instant;

use control_core::SamplePeriod;
use plant::rig::RigConfig;
use protocol::clock::ManualClock;
use protocol::deadband::{DeadbandEncoder, DeadbandError, DeadbandParams, Reconstruction};
use protocol::impair::ImpairmentProfile;
use protocol::impaired::Impaired;
use protocol::memory::MemoryLink;
use protocol::{Expect, Frame, Heartbeat, Message, Sample, decode_into};
use serde::{Deserialize, Serialize};

use station_runtime::core::{PassivityConfig, StationCore};

use station_runtime::compensation::Compensation;

use crate::metrics::TrackingSeries;
use crate::simulated_cores;
use control_core::device::Device;
use station_runtime::supervisor::{FaultReason, SafetyLimits, SafetyState};

/// How far beyond the operator's commanded half-travel the master may swing before a trial
/// counts as oscillating (module docs). With Table 4.3's stiff hand no cell of the default
/// matrix reached it (the largest swing was below 2× the command).
pub const OSCILLATION_FACTOR: f64 = 2.0;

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
    /// The perceptual deadband on both stations' samples (module docs); none sends every
    /// period.
    pub deadband: Option<SampleDeadband>,
}

/// The perceptual deadband on a station's samples (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleDeadband {
    /// Weber fraction `k` (0.1 for 10 %).
    pub weber_fraction: f64,
    /// Absolute threshold on the position (m).
    #[serde(default = "default_position_floor_m")]
    pub position_floor_m: f64,
    /// Absolute threshold on the velocity (m/s).
    #[serde(default = "default_velocity_floor_m_s")]
    pub velocity_floor_m_s: f64,
    /// Absolute threshold on the force (N).
    #[serde(default = "default_force_floor_n")]
    pub force_floor_n: f64,
    /// Longest time without a sample (s): below the 20 ms watchdog.
    #[serde(default = "default_max_interval_s")]
    pub max_interval_s: f64,
}

fn default_position_floor_m() -> f64 {
    1e-6
}
fn default_velocity_floor_m_s() -> f64 {
    1e-4
}
fn default_force_floor_n() -> f64 {
    5e-3
}
fn default_max_interval_s() -> f64 {
    0.01
}

impl SampleDeadband {
    /// Weber fraction `k` with the default floors and heartbeat.
    #[must_use]
    pub fn with_weber_fraction(weber_fraction: f64) -> Self {
        Self {
            weber_fraction,
            position_floor_m: default_position_floor_m(),
            velocity_floor_m_s: default_velocity_floor_m_s(),
            force_floor_n: default_force_floor_n(),
            max_interval_s: default_max_interval_s(),
        }
    }

    fn gate(&self) -> Result<DeadbandGate, SimError> {
        let floors = [
            self.position_floor_m,
            self.velocity_floor_m_s,
            self.force_floor_n,
        ];
        let heartbeat_ok = self.max_interval_s.is_finite() && self.max_interval_s > 0.0;
        if !(heartbeat_ok && floors.iter().all(|f| f.is_finite() && *f > 0.0)) {
            return Err(SimError::Deadband(DeadbandError::Floor));
        }
        // Each channel in units of its floor: one Weber fraction, one floor of 1.
        let params = DeadbandParams {
            weber_fraction: self.weber_fraction,
            floor: 1.0,
            max_interval_ns: (self.max_interval_s * 1e9) as u64,
        };
        Ok(DeadbandGate {
            encoder: DeadbandEncoder::new(params, 3, Reconstruction::ZeroOrderHold)?,
            floors,
        })
    }
}

fn first(a: &protocol::Axes) -> f64 {
    a.as_slice().first().copied().unwrap_or(0.0)
}

/// A station's deadband encoder over its sample's position, velocity and force.
#[derive(Debug, Clone, Copy)]
struct DeadbandGate {
    encoder: DeadbandEncoder,
    floors: [f64; 3],
}

impl DeadbandGate {
    fn should_send(&mut self, s: &Sample) -> bool {
        let values = [
            first(&s.position) / self.floors[0],
            first(&s.velocity) / self.floors[1],
            first(&s.force) / self.floors[2],
        ];
        self.encoder.should_send(&values, s.sender_time_ns)
    }
}

/// What a trial measured (module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialMetrics {
    /// The compensation method.
    pub method: &'static str,
    /// See the module docs.
    pub stable: bool,
    /// The master swung beyond [`OSCILLATION_FACTOR`] times the commanded travel (module docs).
    pub oscillating: bool,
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
    /// Samples sent per second, mean of both directions.
    pub packets_per_s: f64,
    /// Fraction of periods that sent no sample (the deadband's saving).
    pub packet_reduction: f64,
    /// RMS of `f_m(t) + β f_s(t − τ_f)` at the best lag (N).
    pub force_rms_error_aligned_n: f64,
    /// That over the RMS of `β f_s`.
    pub force_rms_error_normalised: f64,
    /// Largest `|f_m|`: what the operator pushes (N).
    pub peak_operator_force_n: f64,
    /// Lowest passivity observer of either port (J).
    pub passivity_min_j: f64,
    /// Time either port's observer was below zero (s).
    pub passivity_below_zero_s: f64,
    /// Energy the passivity controllers dissipated (J).
    pub damping_energy_j: f64,
    /// Largest damping a passivity controller applied (N·s/m).
    pub peak_damping_n_s_m: f64,
    /// Lowest observer of either end of the network two-port (J).
    pub channel_energy_min_j: f64,
    /// Stiffness the operator felt in contact (N/m), if the task makes contact.
    pub transmitted_stiffness_n_per_m: Option<f64>,
    /// The environment's stiffness the slave met (N/m), likewise.
    pub environment_stiffness_n_per_m: Option<f64>,
    /// The transmitted stiffness over the transparent `β k_e / α`.
    pub stiffness_ratio: Option<f64>,
    /// With a hand that lets go (`operator.release_s`): the farthest the master went from
    /// where the hand left it, after it did (m). A passive pair comes to rest near there; an
    /// active one drives the unheld master away.
    pub release_excursion_m: Option<f64>,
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
    Build(#[from] station_runtime::core::BuildError),
    /// The impairment profile was refused.
    #[error("impairment: {0}")]
    Impairment(#[from] protocol::impair::ProfileError),
    /// The deadband was refused.
    #[error("deadband: {0}")]
    Deadband(#[from] DeadbandError),
    /// A replayed schedule without periods, or with times not finite, non-negative and
    /// ascending.
    #[error(
        "a replayed schedule needs finite, non-negative, ascending period starts for each station"
    )]
    Schedule,
    /// A duration that cannot be run.
    #[error("`{field}` must be positive and finite, got {value}")]
    Duration {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
}

/// One station with its side of the link and its receive and send buffers.
struct Station<D> {
    core: StationCore<D>,
    link: Impaired<MemoryLink, ManualClock>,
    received: Message,
    outgoing: Frame,
    delivered: u64,
    deadband: Option<DeadbandGate>,
    sent: u64,
}

impl<D: Device> Station<D> {
    /// Takes what is due, keeps the newest sample, runs one period and returns it with the
    /// frame to send, if the deadband lets one go.
    fn tick(&mut self, now_s: f64) -> (station_runtime::core::PeriodOutput, Option<&Frame>) {
        let mut newest: Option<Sample> = None;
        while let Some(frame) = self.link.take_due_sample() {
            if decode_into(frame.as_slice(), &Expect::ANY, &mut self.received).is_ok()
                && let Message::Sample(s) = &self.received
            {
                self.delivered += 1;
                newest = Some(*s);
            }
        }
        let out = self.core.step(now_s, newest.as_ref(), false);
        let send = self
            .deadband
            .as_mut()
            .is_none_or(|gate| gate.should_send(&out.sample));
        let sent = send
            && self
                .outgoing
                .encode_in_place(1, &Message::Sample(out.sample))
                .is_ok();
        self.sent += u64::from(sent);
        (out, sent.then_some(&self.outgoing))
    }
}

/// What the passivity observers and controllers did over the analysed window.
#[derive(Debug, Clone, Copy)]
struct PassivityStats {
    min_j: f64,
    channel_min_j: f64,
    below_zero_s: f64,
    damping_energy_j: f64,
    peak_damping_n_s_m: f64,
}

impl Default for PassivityStats {
    fn default() -> Self {
        Self {
            min_j: f64::INFINITY,
            channel_min_j: f64::INFINITY,
            below_zero_s: 0.0,
            damping_energy_j: 0.0,
            peak_damping_n_s_m: 0.0,
        }
    }
}

impl PassivityStats {
    /// One station's period of `dt` seconds.
    fn add(&mut self, out: &station_runtime::core::PeriodOutput, dt: f64) {
        let p = &out.passivity;
        self.min_j = self.min_j.min(p.observer_j);
        self.channel_min_j = self.channel_min_j.min(out.channel_observer_j);
        self.damping_energy_j += (p.force_n * out.local.velocity_m_s[0]).abs() * dt;
        self.peak_damping_n_s_m = self.peak_damping_n_s_m.max(p.damping_n_s_m);
    }
}

fn empty_message() -> Message {
    Message::Heartbeat(Heartbeat {
        seq: 0,
        sender_time_ns: 0,
    })
}

/// The tracking series' sample interval (ns): the grid `metrics::from_recordings` puts a live
/// trial on.
const TRACKING_STEP_NS: u64 = 1_000_000;

/// When each station's periods start in a trial.
#[derive(Debug, Clone, PartialEq)]
pub enum Schedule {
    /// Both stations every nominal period from 0 for `trial.seconds`: the virtual-time trial.
    Nominal,
    /// Each station's periods at the times a live run measured them (s, on one time line from
    /// 0; ascending): the live loops' late, long and missed periods replayed, so a live trial's
    /// twin runs on the periods the machine gave it, not on ideal ones. It ends with the
    /// station that stopped first.
    Replayed {
        /// The master's period start times.
        master_s: Vec<f64>,
        /// The slave's.
        slave_s: Vec<f64>,
    },
}

/// Which station's period starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ticks {
    Master,
    Slave,
}

impl Schedule {
    /// Every period start, in time order; at the same instant the master's first.
    fn events(&self, nominal_steps: usize, dt: f64) -> Box<dyn Iterator<Item = (f64, Ticks)> + '_> {
        match self {
            Schedule::Nominal => Box::new((0..nominal_steps).flat_map(move |k| {
                let t = k as f64 * dt;
                [(t, Ticks::Master), (t, Ticks::Slave)]
            })),
            Schedule::Replayed { master_s, slave_s } => {
                let (mut m, mut s) = (master_s.iter().peekable(), slave_s.iter().peekable());
                // The trial ends where the first station stopped: a live pair's recordings are
                // compared only while both ran, and a slave ticking on after its master has
                // stopped would hold on a master that is gone.
                Box::new(std::iter::from_fn(move || match (m.peek(), s.peek()) {
                    (Some(&&a), Some(&&b)) if a <= b => m.next().map(|&t| (t, Ticks::Master)),
                    (Some(_), Some(_)) => s.next().map(|&t| (t, Ticks::Slave)),
                    _ => None,
                }))
            }
        }
    }
}

/// Runs `trial` in virtual time.
///
/// # Errors
/// [`SimError`] for refused parameters.
pub fn run(trial: &VirtualTrial) -> Result<TrialMetrics, SimError> {
    run_on(trial, &Schedule::Nominal)
}

/// Runs `trial` on `schedule`'s period starts (its `seconds` only bound a nominal one).
///
/// # Errors
/// [`SimError`] for refused parameters, or a replayed schedule whose times are not finite and
/// ascending.
pub fn run_on(trial: &VirtualTrial, schedule: &Schedule) -> Result<TrialMetrics, SimError> {
    run_traced(trial, schedule, &mut |_| {})
}

/// One pair period as [`run_traced`] reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TracePoint {
    /// Virtual time (s).
    pub time_s: f64,
    /// The master's and the slave's true positions (m).
    pub master_position_m: f64,
    /// See `master_position_m`.
    pub slave_position_m: f64,
    /// The master's and the slave's external force estimates (N).
    pub master_force_n: f64,
    /// See `master_force_n`.
    pub slave_force_n: f64,
    /// The slave's true tip force (N).
    pub contact_force_n: f64,
    /// The network two-port's observer at the master's and the slave's ends (J).
    pub master_channel_j: f64,
    /// See `master_channel_j`.
    pub slave_channel_j: f64,
    /// The supervisors' states.
    pub master_state: SafetyState,
    /// See `master_state`.
    pub slave_state: SafetyState,
}

/// [`run_on`], handing `trace` every pair period.
///
/// # Errors
/// As [`run_on`].
pub fn run_traced(
    trial: &VirtualTrial,
    schedule: &Schedule,
    trace: &mut dyn FnMut(&TracePoint),
) -> Result<TrialMetrics, SimError> {
    if let Schedule::Replayed { master_s, slave_s } = schedule {
        for times in [master_s, slave_s] {
            if times.is_empty()
                || times.iter().any(|t| !(t.is_finite() && *t >= 0.0))
                || times.windows(2).any(|w| w[1] < w[0])
            {
                return Err(SimError::Schedule);
            }
        }
    }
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
        outgoing: Frame::default(),
        delivered: 0,
        deadband: trial.deadband.map(|d| d.gate()).transpose()?,
        sent: 0,
    };
    let mut slave = Station {
        core: slave_core,
        link: Impaired::new(b, clock.clone(), profile(trial.seed.wrapping_add(1)))?,
        received: empty_message(),
        outgoing: Frame::default(),
        delivered: 0,
        deadband: trial.deadband.map(|d| d.gate()).transpose()?,
        sent: 0,
    };
    master.core.supervisor().start();
    slave.core.supervisor().start();

    let nominal_steps = (trial.seconds / dt).round() as usize;
    let mut series = TrackingSeries::with_capacity(nominal_steps / 10 + 1);
    let mut first_fault_s = None;
    let mut slave_safe_hold_s = 0.0;
    let mut finite = true;
    let (mut master_state, mut slave_state) = (SafetyState::Idle, SafetyState::Idle);
    let mut passivity = PassivityStats::default();
    let mut last_master = None;
    let (mut steps, mut last_s) = (0_usize, 0.0_f64);
    let mut next_sample_ns =
        ((trial.settle_s * 1e9).round() as u64).div_ceil(TRACKING_STEP_NS) * TRACKING_STEP_NS;
    let mut held: Option<[f64; 5]> = None;
    let release_s = trial.rig.operator_hand.release_s;
    let mut released_at_m: Option<f64> = None;
    let mut release_excursion_m: Option<f64> = None;
    for (now_s, who) in schedule.events(nominal_steps, dt) {
        let now_ns = (now_s * 1e9).round() as u64;
        clock.set_ns(now_ns);
        // A sent frame enters its receiver's network model now: the delay runs from the send.
        if who == Ticks::Master {
            let (m, frame) = master.tick(now_s);
            if let Some(frame) = frame {
                slave.link.accept_sample(frame);
            }
            last_master = Some(m);
            continue;
        }
        let (s, frame) = slave.tick(now_s);
        if let Some(frame) = frame {
            master.link.accept_sample(frame);
        }
        // A period of the pair: the master's newest and this one of the slave.
        let Some(m) = last_master else { continue };
        steps += 1;
        last_s = now_s;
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
        trace(&TracePoint {
            time_s: now_s,
            master_position_m: q_m,
            slave_position_m: q_s,
            master_force_n: m.local.force_n[0],
            slave_force_n: s.local.force_n[0],
            contact_force_n: contact,
            master_channel_j: m.channel_observer_j,
            slave_channel_j: s.channel_observer_j,
            master_state: m.state,
            slave_state: s.state,
        });
        if release_s.is_some_and(|r| now_s >= r) {
            let from = *released_at_m.get_or_insert(q_m);
            let excursion = release_excursion_m.get_or_insert(0.0);
            *excursion = excursion.max((q_m - from).abs());
        }
        if now_s >= trial.settle_s {
            passivity.add(&m, dt);
            passivity.add(&s, dt);
            passivity.below_zero_s +=
                if m.passivity.observer_j < 0.0 || s.passivity.observer_j < 0.0 {
                    dt
                } else {
                    0.0
                };
        }
        // The tracking series on a 1 ms grid of the trial's time from `settle_s`, each instant
        // taking the newest pair period at or before it, as `metrics::from_recordings` resamples
        // a live trial. On nominal periods that is every tenth; on replayed ones a late or
        // missed period holds the last value, and the series keeps the time axis the lag
        // search assumes (counting periods compressed it wherever the live loop missed some).
        let values = [
            q_m,
            q_s,
            m.local.force_n[0],
            scaling.beta * s.local.force_n[0],
            contact,
        ];
        while next_sample_ns <= now_ns {
            let at = if next_sample_ns == now_ns {
                Some(values)
            } else {
                held
            };
            if let Some([q_m, q_s, f_m, beta_f_s, contact]) = at {
                series.push(q_m, q_s, f_m, beta_f_s, contact);
            }
            next_sample_ns += TRACKING_STEP_NS;
        }
        held = Some(values);
    }
    let simulated_s = match schedule {
        Schedule::Nominal => steps as f64 * dt,
        Schedule::Replayed { .. } => last_s + dt,
    };
    let sent = (master.sent + slave.sent) as f64 / 2.0;
    let metrics = series.metrics(
        scaling.alpha,
        TRACKING_STEP_NS as f64 * 1e-9,
        1.0 / trial.rig.frequency_hz,
    );
    let oscillating = metrics.amplitude_m > OSCILLATION_FACTOR * trial.rig.travel_m / 2.0;
    let stable = finite && first_fault_s.is_none() && metrics.growth_ok && !oscillating;
    Ok(TrialMetrics {
        method: trial.compensation.name(),
        stable,
        oscillating,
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
        packets_per_s: sent / simulated_s,
        packet_reduction: if steps == 0 {
            0.0
        } else {
            1.0 - sent / steps as f64
        },
        force_rms_error_aligned_n: metrics.force_rms_aligned_n,
        force_rms_error_normalised: metrics.force_rms_normalised,
        peak_operator_force_n: metrics.peak_operator_force_n,
        passivity_min_j: if passivity.min_j.is_finite() {
            passivity.min_j
        } else {
            0.0
        },
        passivity_below_zero_s: passivity.below_zero_s,
        damping_energy_j: passivity.damping_energy_j,
        peak_damping_n_s_m: passivity.peak_damping_n_s_m,
        channel_energy_min_j: if passivity.channel_min_j.is_finite() {
            passivity.channel_min_j
        } else {
            0.0
        },
        transmitted_stiffness_n_per_m: metrics.transmitted_stiffness_n_per_m,
        environment_stiffness_n_per_m: metrics.environment_stiffness_n_per_m,
        stiffness_ratio: metrics.stiffness_ratio(scaling.alpha, scaling.beta),
        release_excursion_m,
        simulated_s,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}
