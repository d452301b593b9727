//! One station's control period, pure: what the live real-time thread and `telehaptic-sim`
//! both run. No I/O, no allocation, no locks: the caller hands in
//! the newest remote sample that arrived and gets back the sample to send.
//!
//! ## What each station computes and sends
//! With compensation **`none`** (the symmetric 4-channel law, thesis ch. 3, over a network):
//! each station senses its device (DOB velocity, RFOB force), evaluates the modal law with its
//! own state and the newest *delayed* remote state, and sends its position, velocity and force
//! estimate. Nothing compensates the delay.
//!
//! With **`cdob`** (research note §1.4, Option A, plus a slave-side servo): the **master**
//! runs the [`Cdob`] on the slave references it sends,
//! evaluates the law with the *compensated* slave position and velocity (the force stays
//! delayed), computes both sides' acceleration references, and sends its own state plus a
//! [`SlaveReference`]: the slave's acceleration reference and the state of the master's
//! nominal slave model it is applied from, with the sequence number. The **slave** plays the
//! references out of a jitter buffer and applies each through its DOB *plus a PD servo
//! (Table 4.3's K_p, K_v) from its measured state to that model state* (less the offset found
//! when it started applying references), and echoes the sequence number of the reference its
//! measurement reflects (`echo_seq`). It sends its position, velocity and force estimate.
//!
//! The servo is what makes the slave the nominal `1/s²` plant the CDOB predicts. Without it
//! (the reference alone, as the note's minimal model has it) the EHTS slave tracked free
//! motion at 39.7 µm aligned RMS and the soft object at 153.5 µm, worse than `none`: its static
//! friction held it until its DOB wound up, then it lurched, and its contact force and model
//! mismatch reached its acceleration only through a round trip and the slow re-basing. A slave
//! integrating the references into its own model instead (no model state on the wire) tracked
//! 1.2 µm with no jitter or loss, but every lost or late reference left it a velocity step
//! apart from the master's model: 80 µm with them. Sending the model state removes that drift.
//!
//! On the hard block the servo (0.03 kg × 10⁴ s⁻² = 300 N/m) is soft against the 5 kN/m
//! block, so the slave lags the model while the contact force comes back one trip late; a
//! re-basing gain `g_r` above ~30 rad/s feeds that mismatch back through the delay
//! (`docs/performance.md`, "CDOB tracking", has the figures).
//!
//! The slave plays the references out of a jitter buffer, one per period, a constant
//! [`PLAYOUT_LAG_TICKS`] behind the newest: the master's model assumes each is applied exactly
//! once, in order. A lost one repeats the last acceleration from the model state it leads to.
//!
//! Both send `echo_seq` and `echo_hold_ns` (how long the echoed sample was held), from which
//! the peer gets RTT without clock sync ([`protocol::timing`]).
//!
//! ## Time
//! Each period runs over the period *measured* since the last one (`now_s` differences): the
//! loop wakes on absolute deadlines, so periods average the nominal 0.1 ms, but a late wake-up
//! makes one longer and the next shorter. A simulated device integrates its plant over the
//! measured period ([`Device::elapse`]; hardware moves on its own), the DOB and RFOB
//! integrate over it (their exact discretisation, interpolated from a table,
//! [`control_core::observer::DiscreteObserver::update_over`]), and so does the TDPA. The law's
//! gains are continuous-time and need no period; the CDOB's nominal model counts references,
//! one per period, as the slave applies them. In virtual time every period is nominal.
//!
//! ## Safety, in the loop
//! The [`Supervisor`] sees every period's measurement, force estimate and prospective command
//! before anything is written. Outside `Aligning`/`Engaged` the bilateral command is replaced:
//! the slave holds the pose it had when it left (PD through its DOB), the master goes limp
//! with light damping. The current written is always finite and clamped to the device's rating.
//! While aligning, the position offset found on entry is pulled out linearly and the force
//! channel ramps from zero, so a rejoin never jumps.

use control_core::bilateral::{ModalBilateral, Role, SideState};
use control_core::compensation::{Cdob, EchoedState};
use control_core::device::Device;
use control_core::passivity::{TdpaOutput, TdpaPort};
use control_core::pipeline::{BilateralPipeline, StationSide};
use control_core::wave::{WaveMaster, WaveParams, WaveSlave};
use nalgebra::SVector;
use protocol::{Axes, SafetyFlags, Sample, SlaveReference};
use serde::{Deserialize, Serialize};

use crate::supervisor::{FaultReason, SafetyState, Supervisor, SupervisorInputs};

/// Which delay compensation a trial uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "method", deny_unknown_fields)]
pub enum Compensation {
    /// The uncompensated law: the baseline.
    None,
    /// Communication disturbance observer at the master, with echo re-basing.
    Cdob {
        /// Correction filter cut-off `g_c` (rad/s); well above the position loop's crossover
        /// (√K_p = 100 rad/s with Table 4.3's gains), below the slave DOB's bandwidth.
        #[serde(default = "default_cdob_cutoff")]
        cutoff_rad_s: f64,
        /// Re-basing bandwidth `g_r` (rad/s): how fast model offsets seen in the echoes are
        /// removed; well below the position loop's crossover, so the slave's mismatch with the
        /// nominal model is not fed back through the delay (measured in the module docs).
        #[serde(default = "default_cdob_rebase")]
        rebase_rad_s: f64,
    },
    /// The uncompensated law with the TDPA passivity controller acting at both ports
    /// ([`control_core::passivity`]): the law is left as it is, and each port dissipates the
    /// energy its observer sees the channel generate. The same as `none` with
    /// `[passivity] controller = true`; its damping bound is `[passivity] max_damping_n_s_m`.
    Tdpa,
    /// Wave variables in place of the 4-channel law ([`control_core::wave`]): the master
    /// renders the wave force by force control, the slave servos to the wave's velocity
    /// command; a passive filter on each received wave and a slow drift correction.
    Wave {
        /// Wave impedance `b` (N·s/m).
        #[serde(default = "default_wave_impedance")]
        impedance_n_s_m: f64,
        /// Cut-off of the passive wave filter (rad/s).
        #[serde(default = "default_wave_filter")]
        filter_rad_s: f64,
        /// Drift correction bandwidth (rad/s); 0 for the pure wave channel.
        #[serde(default = "default_wave_drift")]
        drift_rad_s: f64,
    },
}

/// 20 N·s/m: at 50 ms one way a wave channel feels like about `b/T` = 400 N/m, near the soft
/// object's 500 N/m (note §2.3), and free motion costs `b·v` = 26 mN at the forceps' peak
/// speed.
fn default_wave_impedance() -> f64 {
    20.0
}

/// 300 Hz: above the operator's and the task's bandwidth, below the jitter of arrivals.
fn default_wave_filter() -> f64 {
    2_000.0
}

fn default_wave_drift() -> f64 {
    1.0
}

fn default_cdob_cutoff() -> f64 {
    1_000.0
}

fn default_cdob_rebase() -> f64 {
    10.0
}

impl Compensation {
    /// Parses `none`, `cdob` (with the default cut-off), `tdpa` or `wave` (with the default
    /// impedance, filter and drift correction).
    ///
    /// # Errors
    /// Any other name.
    pub fn from_name(name: &str) -> Result<Self, String> {
        match name {
            "none" => Ok(Self::None),
            "cdob" => Ok(Self::Cdob {
                cutoff_rad_s: default_cdob_cutoff(),
                rebase_rad_s: default_cdob_rebase(),
            }),
            "tdpa" => Ok(Self::Tdpa),
            "wave" => Ok(Self::Wave {
                impedance_n_s_m: default_wave_impedance(),
                filter_rad_s: default_wave_filter(),
                drift_rad_s: default_wave_drift(),
            }),
            other => Err(format!(
                "unknown compensation {other:?} (none | cdob | tdpa | wave)"
            )),
        }
    }

    /// The method's name.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Cdob { .. } => "cdob",
            Self::Tdpa => "tdpa",
            Self::Wave { .. } => "wave",
        }
    }
}

/// The TDPA passivity observer and controller of a trial ([`control_core::passivity`]). The
/// observer always runs and is recorded; the controller acts only when switched on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PassivityConfig {
    /// Switches the passivity controller on (a safety net; off by default).
    #[serde(default)]
    pub controller: bool,
    /// Largest damping the controller may add (N·s/m).
    #[serde(default = "default_max_damping")]
    pub max_damping_n_s_m: f64,
}

fn default_max_damping() -> f64 {
    50.0
}

impl Default for PassivityConfig {
    fn default() -> Self {
        Self {
            controller: false,
            max_damping_n_s_m: default_max_damping(),
        }
    }
}

/// Gains of the hold behaviours outside `Engaged`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldGains {
    /// Slave pose hold, position gain (1/s²).
    pub kp_per_s2: f64,
    /// Slave pose hold, velocity gain (1/s).
    pub kv_per_s: f64,
    /// Master damping when limp (1/s).
    pub master_damping_per_s: f64,
}

impl HoldGains {
    /// Table 4.3's K_p and K_v for the hold; light damping on the master.
    pub const TABLE_4_3: HoldGains = HoldGains {
        kp_per_s2: 10_000.0,
        kv_per_s: 200.0,
        master_damping_per_s: 20.0,
    };
}

/// The newest remote sample and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Remote {
    sample: Sample,
    arrival_s: f64,
}

/// What one period produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodOutput {
    /// The sample to send to the peer.
    pub sample: Sample,
    /// The current written to the device (A).
    pub current_a: f64,
    /// The supervisor's state this period.
    pub state: SafetyState,
    /// This station's state as sensed.
    pub local: SideState<1>,
    /// The remote state the law used (compensated when the CDOB runs).
    pub remote_used: SideState<1>,
    /// The acceleration reference the device was driven with this period (m/s²): the
    /// bilateral command, or the hold's outside `Aligning`/`Engaged`.
    pub acceleration_ref_m_s2: f64,
    /// The newest remote sample used: its sequence number, position as received (before any
    /// compensation) and age since arrival (s).
    pub remote: Option<RemoteSeen>,
    /// Round trip to the peer (s), measured on the newest echo of one of this station's samples.
    pub rtt_s: Option<f64>,
    /// The newest remote sample's age bound (s, [`crate::supervisor`] module docs).
    pub data_age_s: Option<f64>,
    /// The CDOB's round trip in periods, at a master running it.
    pub cdob_round_trip_ticks: Option<u32>,
    /// The TDPA observer and what its controller did this period.
    pub passivity: TdpaOutput,
}

/// The newest remote sample as this period used it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RemoteSeen {
    /// Its sequence number.
    pub seq: u32,
    /// Its position as received (m).
    pub position_m: f64,
    /// Time since it arrived (s).
    pub age_s: f64,
}

/// One reference from a `cdob` master as the slave applies it: the acceleration and the
/// nominal model state it is applied from (what the slave's servo holds it to).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Played {
    acceleration_m_s2: f64,
    model_position_m: f64,
    model_velocity_m_s: f64,
}

impl Played {
    /// The reference repeated one period later, its model state advanced as the master's
    /// model advances (`v += T a; x += T v`): what replaces a lost one.
    fn repeated(self, period_s: f64) -> Played {
        let v = self.model_velocity_m_s + self.acceleration_m_s2 * period_s;
        Played {
            acceleration_m_s2: self.acceleration_m_s2,
            model_position_m: self.model_position_m + v * period_s,
            model_velocity_m_s: v,
        }
    }
}

/// The references a `cdob` slave has received, played out one per period at a constant lag
/// behind the newest (a jitter buffer). The master's nominal model assumes every reference is
/// applied exactly once, in order; applying "the newest one" instead repeats a reference
/// whenever jitter leaves a period without a new arrival and skips some after a burst, and
/// each repeat or skip integrates twice into a position error the CDOB cannot see (measured:
/// free motion at 50 ms ± 5 ms went from 8.7 µm aligned RMS without jitter to 1.5 mm with it).
#[derive(Debug, Clone)]
struct Playout {
    /// `(seq, reference)` by `seq % len`.
    buffer: Box<[(u32, Played)]>,
    /// The sequence number applied last.
    cursor: Option<u32>,
    /// The newest sequence number received.
    newest: Option<u32>,
    /// The reference applied last (repeated when one is lost); `None` until one arrived in
    /// time to be played.
    last: Option<Played>,
    /// The cursor was (re)placed since the last reference played: the servo re-captures.
    resumed: bool,
    /// How far the cursor trails the newest reference (periods).
    lag: u32,
    period_s: f64,
}

/// Playout lag at a `cdob` slave (periods): 10 ms at 10 kHz, twice the ±5 ms jitter the
/// standard scenarios inject.
pub const PLAYOUT_LAG_TICKS: u32 = 100;

impl Playout {
    fn new(lag: u32, period_s: f64) -> Self {
        Self {
            buffer: vec![(u32::MAX, Played::default()); (4 * lag as usize).max(64)]
                .into_boxed_slice(),
            cursor: None,
            newest: None,
            last: None,
            resumed: false,
            lag,
            period_s,
        }
    }

    fn reset(&mut self) {
        self.cursor = None;
        self.newest = None;
        self.last = None;
        self.resumed = false;
    }

    fn receive(&mut self, seq: u32, reference: Played) {
        let len = self.buffer.len();
        self.buffer[seq as usize % len] = (seq, reference);
        if self.newest.is_none_or(|n| newer(seq, n)) {
            self.newest = Some(seq);
        }
    }

    /// This period's reference, if one arrived in time to be played. A lost one repeats the
    /// last acceleration, from the model state that one leads to.
    fn next(&mut self) -> Option<PlayoutStep> {
        let newest = self.newest?;
        let behind = |c: u32| newest.wrapping_sub(c);
        let (cursor, placed) = match self.cursor {
            None => (newest.wrapping_sub(self.lag), true),
            Some(c) if behind(c) > 2 * self.lag && behind(c) < u32::MAX / 2 => {
                (newest.wrapping_sub(self.lag), true)
            }
            Some(c) if c == newest => (c, false),
            Some(c) => (c.wrapping_add(1), false),
        };
        self.cursor = Some(cursor);
        self.resumed |= placed;
        let (seq, reference) = self.buffer[cursor as usize % self.buffer.len()];
        self.last = if seq == cursor {
            Some(reference)
        } else {
            self.last.map(|l| l.repeated(self.period_s))
        };
        let reference = self.last?;
        Some(PlayoutStep {
            seq: cursor,
            reference,
            resumed: std::mem::take(&mut self.resumed),
        })
    }
}

/// What the playout gives one period.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PlayoutStep {
    seq: u32,
    reference: Played,
    /// The playout started or jumped since the previous reference: the target is not
    /// continuous with the last one.
    resumed: bool,
}

/// Send times kept to turn echoes into round trips: 0.82 s at 10 kHz.
const SENT_HISTORY: usize = 8192;

/// What a station runs on the channel besides the law.
#[derive(Debug, Clone)]
pub struct ChannelCompensators {
    /// The master's CDOB in a `cdob` trial (built for its period); `None` at a slave, which
    /// applies the references it receives.
    pub cdob: Option<Cdob<1>>,
    /// The passivity observer (and controller) on this station's port.
    pub tdpa: TdpaPort,
    /// This station's end of a wave-variable channel in a `wave` trial.
    pub wave: Option<WaveEnd>,
}

/// A station's end of a wave-variable channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WaveEnd {
    /// The master's: velocity in, force out.
    Master(WaveMaster),
    /// The slave's: force in, velocity command out.
    Slave(WaveSlave),
}

impl WaveEnd {
    fn reset(&mut self) {
        match self {
            Self::Master(m) => m.reset(),
            Self::Slave(s) => s.reset(),
        }
    }
}

/// One station: its device, observers, law, compensator and supervisor.
#[derive(Debug)]
pub struct StationCore<D> {
    role: Role,
    device: D,
    side: StationSide,
    law: ModalBilateral<1>,
    supervisor: Supervisor,
    hold: HoldGains,
    cdob: Option<Cdob<1>>,
    tdpa: TdpaPort,
    wave: Option<WaveEnd>,
    /// The wave this period sends, in a `wave` trial.
    wave_out: f64,
    seq: u32,
    remote: Option<Remote>,
    hold_position_m: f64,
    align_offset_m: f64,
    last_state: SafetyState,
    /// At a slave in a `cdob` trial: the sequence number of the reference applied in the
    /// previous period, i.e. the last one reflected in this period's measurement.
    applied_seq: Option<u32>,
    /// `(seq, send time)` of the last [`SENT_HISTORY`] samples sent, by `seq % SENT_HISTORY`.
    sent_at_s: Box<[(u32, f64)]>,
    rtt_s: Option<f64>,
    /// At a slave: whether the peer sends references (a `cdob` master), and their playout.
    cdob_peer: bool,
    playout: Playout,
    /// At a `cdob` slave: the acceleration this period applies, the played reference plus
    /// the servo towards the master's nominal model.
    played_m_s2: Option<f64>,
    /// At a `cdob` slave: the constant offset between the master's nominal model and this
    /// slave, captured when it starts applying references (m).
    servo_offset_m: Option<f64>,
    /// At a `cdob` slave: the position this period's reference servos it to (m).
    servo_target_m: Option<f64>,
    /// The previous period's `now_s`, to measure the period.
    last_now_s: Option<f64>,
    /// The sequence number of the last sample sent, for the data's age.
    last_sent_seq: Option<u32>,
    /// A fault the peer's control message reported, taken by the next period.
    peer_reported: Option<FaultReason>,
    /// The recording cannot be written (the runtime says so).
    recording_failed: bool,
    /// Received values outside the envelope so far: positions or velocities (a fault) and
    /// forces clamped at a master.
    envelope_violations: u64,
}

fn axes1(v: f64) -> Axes {
    let mut a = Axes::zeros(1);
    a.as_mut_slice()[0] = v;
    a
}

fn first(a: &Axes) -> f64 {
    a.as_slice().first().copied().unwrap_or(0.0)
}

/// Whether the bilateral command (not a hold) is what the device gets in `state`.
fn state_applies_remote(state: SafetyState) -> bool {
    matches!(state, SafetyState::Aligning | SafetyState::Engaged)
}

/// Whether `seq` is newer than `than` in wrapping sequence arithmetic.
fn newer(seq: u32, than: u32) -> bool {
    seq != than && seq.wrapping_sub(than) < u32::MAX / 2
}

impl<D: Device> StationCore<D> {
    /// A station of `role` on `device`, with its channel compensators.
    #[must_use]
    pub fn new(
        role: Role,
        device: D,
        side: StationSide,
        law: ModalBilateral<1>,
        supervisor: Supervisor,
        hold: HoldGains,
        mut channel: ChannelCompensators,
    ) -> Self {
        channel
            .tdpa
            .bound_damping_for_inertia(side.nominal().inertia_kg);
        Self {
            role,
            device,
            side,
            law,
            supervisor,
            hold,
            cdob: channel.cdob,
            tdpa: channel.tdpa,
            wave: channel.wave,
            wave_out: 0.0,
            seq: 0,
            remote: None,
            hold_position_m: 0.0,
            align_offset_m: 0.0,
            last_state: SafetyState::Idle,
            applied_seq: None,
            sent_at_s: vec![(u32::MAX, f64::NAN); SENT_HISTORY].into_boxed_slice(),
            rtt_s: None,
            cdob_peer: false,
            playout: Playout::new(PLAYOUT_LAG_TICKS, channel.tdpa.period_s()),
            played_m_s2: None,
            servo_offset_m: None,
            servo_target_m: None,
            last_now_s: None,
            last_sent_seq: None,
            peer_reported: None,
            recording_failed: false,
            envelope_violations: 0,
        }
    }

    /// The peer's control channel reported a fault (`e_stop`: an e-stop): the next period
    /// latches it as [`FaultReason::PeerEStop`] or [`FaultReason::PeerFault`] unless idle.
    pub fn peer_reported_fault(&mut self, e_stop: bool) {
        self.peer_reported = Some(if e_stop {
            FaultReason::PeerEStop
        } else {
            FaultReason::PeerFault
        });
    }

    /// Whether the recording can be written: a failure holds or faults the station
    /// ([`crate::supervisor::SafetyLimits::on_recording_failure`]).
    pub fn set_recording_failed(&mut self, failed: bool) {
        self.recording_failed = failed;
    }

    /// Received values found outside the envelope so far.
    #[must_use]
    pub fn envelope_violations(&self) -> u64 {
        self.envelope_violations
    }

    /// The newest remote sample's age bound (s, [`crate::supervisor`] module docs): it was sent
    /// after the peer received this station's sample `echo_seq` and held it `echo_hold_ns`, so
    /// it is at most `(last_sent − echo_seq + 1)·T − hold` old now. `None` until the peer
    /// echoes this session's samples, or when its echo names a sample not yet sent.
    fn data_age_s(&self) -> Option<f64> {
        let r = self.remote?;
        if !r.sample.flags.contains(SafetyFlags::ECHO) {
            return None;
        }
        let periods = self
            .last_sent_seq?
            .wrapping_sub(r.sample.echo_seq)
            .checked_add(1)?;
        if periods > u32::MAX / 2 {
            return None;
        }
        let hold_s = f64::from(r.sample.echo_hold_ns) * 1e-9;
        Some((f64::from(periods) * self.tdpa.period_s() - hold_s).max(0.0))
    }

    /// The fault the peer reports: its newest sample's flags, or its control message.
    fn peer_fault(&mut self) -> Option<FaultReason> {
        let flags = self.remote.map(|r| r.sample.flags).unwrap_or_default();
        let by_flag = if flags.contains(SafetyFlags::E_STOP) {
            Some(FaultReason::PeerEStop)
        } else if flags.contains(SafetyFlags::FAULT) {
            Some(FaultReason::PeerFault)
        } else {
            None
        };
        self.peer_reported.take().or(by_flag)
    }

    /// Whether the newest remote sample's position and velocity are inside the stroke and the
    /// velocity limit (the peer's own limits, which the trial's both stations share), and, at a
    /// `cdob` slave, the reference's model velocity and the position it servos to.
    fn remote_in_envelope(&self) -> bool {
        let Some(r) = self.remote else { return true };
        let l = self.supervisor.limits();
        let stroke = |x: f64| (l.position_min_m..=l.position_max_m).contains(&x);
        let speed = |v: f64| v.abs() <= l.velocity_limit_m_s;
        let mut ok = stroke(first(&r.sample.position)) && speed(first(&r.sample.velocity));
        if let Some(reference) = &r.sample.reference {
            ok &= speed(first(&reference.velocity));
        }
        // A `cdob` reference's model position is the master's nominal model, offset from the
        // slave by the offset captured when it started applying references: what the slave
        // servos to, and what must lie in the stroke, is the model less that offset.
        ok && self.servo_target_m.is_none_or(stroke)
    }

    /// Starts a new session with a (possibly restarted) peer: forgets the previous peer's
    /// samples, whose sequence numbers the new one does not continue. The supervisor keeps its
    /// state: a station holding safe re-aligns when the new peer's samples arrive.
    pub fn begin_session(&mut self) {
        self.remote = None;
        self.applied_seq = None;
        self.rtt_s = None;
        self.playout.reset();
        self.servo_offset_m = None;
        self.cdob_peer = false;
        self.peer_reported = None;
        self.supervisor.begin_session();
        self.tdpa.reset();
        if let Some(w) = self.wave.as_mut() {
            w.reset();
        }
    }

    /// The device.
    pub fn device(&mut self) -> &mut D {
        &mut self.device
    }

    /// The supervisor (to start, acknowledge, read state and reason).
    pub fn supervisor(&mut self) -> &mut Supervisor {
        &mut self.supervisor
    }

    /// The remote state as received, in task terms.
    /// At a master the slave's force is clamped to the slave's force limit: a slave past it
    /// faults itself, so a larger one is not a force to render.
    fn received(&self) -> Option<SideState<1>> {
        let limit = self.supervisor.limits().force_limit_n;
        self.remote.map(|r| {
            let f = first(&r.sample.force);
            SideState {
                position_m: SVector::<f64, 1>::new(first(&r.sample.position)),
                velocity_m_s: SVector::<f64, 1>::new(first(&r.sample.velocity)),
                force_n: SVector::<f64, 1>::new(match self.role {
                    Role::Master => f.clamp(-limit, limit),
                    Role::Slave => f,
                }),
            }
        })
    }

    /// The newest remote sample's force as it arrived.
    fn received_force_raw(&self) -> f64 {
        self.remote.map_or(0.0, |r| first(&r.sample.force))
    }

    /// `q_m − α q_s` from this station's view.
    fn differential_m(&self, local: &SideState<1>, remote: &SideState<1>) -> f64 {
        let alpha = self.law.scaling().alpha;
        match self.role {
            Role::Master => local.position_m[0] - alpha * remote.position_m[0],
            Role::Slave => remote.position_m[0] - alpha * local.position_m[0],
        }
    }

    /// Takes a sample that arrived at `now_s`: the newest becomes the remote state (stale and
    /// duplicate sequence numbers are ignored); at a slave, a reference it carries goes to the
    /// playout buffer. Call it for every sample that arrived, then [`StationCore::step`].
    pub fn receive(&mut self, now_s: f64, s: &Sample) {
        if self.role == Role::Slave
            && let Some(r) = &s.reference
        {
            self.cdob_peer = true;
            self.playout.receive(
                s.seq,
                Played {
                    acceleration_m_s2: first(&r.acceleration),
                    model_position_m: first(&r.position),
                    model_velocity_m_s: first(&r.velocity),
                },
            );
        }
        if self.remote.is_none_or(|r| newer(s.seq, r.sample.seq)) {
            self.remote = Some(Remote {
                sample: *s,
                arrival_s: now_s,
            });
            let (seq, sent_s) = self.sent_at_s[s.echo_seq as usize % SENT_HISTORY];
            if seq == s.echo_seq {
                let rtt = now_s - sent_s - f64::from(s.echo_hold_ns) * 1e-9;
                if rtt.is_finite() && rtt >= 0.0 {
                    self.rtt_s = Some(rtt);
                }
            }
        }
    }

    /// One control period at `now_s`, with the newest remote sample that arrived since the
    /// last period (if any; or `None` after handing every arrival to [`StationCore::receive`])
    /// and the e-stop flag.
    pub fn step(&mut self, now_s: f64, arrived: Option<&Sample>, e_stop: bool) -> PeriodOutput {
        // 1. Sense, over the period measured since the last one (a late period is longer; a
        // simulated device integrates its plant over it, the observers too).
        let measured_period_s = self.last_now_s.map_or(f64::NAN, |t| now_s - t);
        self.last_now_s = Some(now_s);
        self.device.elapse(measured_period_s);
        let q = self.device.read_position_m();
        let local = self.side.sense(q, measured_period_s);
        // 2. Newest remote sample (stale and duplicate sequence numbers are ignored).
        if let Some(s) = arrived {
            self.receive(now_s, s);
        }
        // 2a. At a `cdob` slave, this period's reference from the playout buffer.
        let played = if self.role == Role::Slave && self.cdob_peer {
            self.playout.next()
        } else {
            None
        };
        self.servo_target_m = None;
        self.played_m_s2 = played.map(|p| self.servo_to_model(&local, &p));
        // 3. The remote state the law uses.
        let received = self.received().unwrap_or(local);
        let mut remote_used = received;
        let mut cdob_round_trip_ticks = None;
        if let (Some(cdob), Some(r)) = (self.cdob.as_mut(), self.remote) {
            let est = cdob.estimate(&EchoedState {
                position_m: received.position_m,
                velocity_m_s: received.velocity_m_s,
                echo_seq: r.sample.echo_seq,
            });
            remote_used.position_m = est.position_m;
            remote_used.velocity_m_s = est.velocity_m_s;
            cdob_round_trip_ticks = est.round_trip_ticks;
        }
        // 4. The law, with the alignment ramp (0 → 1 while aligning).
        let ramp = self.supervisor.ramp(now_s);
        let (a_local, a_slave) = if self.wave.is_some() {
            (self.wave_reference(&local, ramp), None)
        } else {
            self.bilateral(&local, &remote_used, ramp)
        };
        // 5. The prospective command, checked by the supervisor.
        let limited_force_n = match self.role {
            Role::Slave => local.force_n[0],
            Role::Master => 0.0,
        };
        // 5a. The passivity observer on this port, integrating over the measured period (a late
        // period carries more energy); its controller damps while the law runs.
        let passivity = self.tdpa.step(
            local.force_n[0],
            local.velocity_m_s[0],
            self.remote
                .and_then(|r| r.sample.energy_j)
                .map(|e| first(&e)),
            measured_period_s,
        );
        let a_local = a_local + passivity.force_n / self.side.nominal().inertia_kg;
        let mut a_applied = a_local;
        let mut current = self.side.actuate(a_local);
        let remote_out_of_envelope = !self.remote_in_envelope();
        if remote_out_of_envelope
            || (self.role == Role::Master && received.force_n[0] != self.received_force_raw())
        {
            self.envelope_violations += 1;
        }
        let peer_fault = self.peer_fault();
        let data_age_s = self.data_age_s();
        let state = self.supervisor.update(&SupervisorInputs {
            now_s,
            last_arrival_s: self.remote.map(|r| r.arrival_s),
            data_age_s,
            peer_fault,
            remote_out_of_envelope,
            recording_failed: self.recording_failed,
            position_m: q,
            velocity_m_s: local.velocity_m_s[0],
            limited_force_n,
            current_ref_a: current,
            e_stop,
        });
        // 5b. Entering `Aligning` (the supervisor decides it in `update`, so after this
        // period's law was computed): capture the offset the ramp pulls out from the next period
        // on, restart the wave channel where the devices are (a held wave integrated into the
        // slave's commanded position all through the hold), and hold for this one period, whose
        // law had neither.
        let entering_alignment =
            state == SafetyState::Aligning && self.last_state != SafetyState::Aligning;
        if entering_alignment {
            self.align_offset_m = self.differential_m(&local, &remote_used);
            if let Some(w) = self.wave.as_mut() {
                w.reset();
            }
        }
        let applies_law = state_applies_remote(state) && !entering_alignment;
        if !applies_law {
            if state != self.last_state {
                self.hold_position_m = q;
            }
            let a_hold = match self.role {
                Role::Slave => {
                    -self.hold.kp_per_s2 * (q - self.hold_position_m)
                        - self.hold.kv_per_s * local.velocity_m_s[0]
                }
                Role::Master => -self.hold.master_damping_per_s * local.velocity_m_s[0],
            };
            a_applied = a_hold;
            current = self.side.actuate(a_hold);
        }
        self.last_state = state;
        // 6. Never a non-finite or out-of-rating current; at a master, never more than its
        // force limit.
        let mut max = self.device.max_current_a();
        if self.role == Role::Master
            && let Some(limit_n) = self.supervisor.limits().master_force_limit_n
        {
            max = max.min(limit_n / self.side.nominal().force_constant_n_per_a.abs());
        }
        let current = if current.is_finite() {
            current.clamp(-max, max)
        } else {
            0.0
        };
        self.side.applied_current_a(current);
        self.device.write_current_a(current);
        // 7. The sample for the peer.
        let reference = match (&mut self.cdob, a_slave) {
            (Some(cdob), Some(a)) => {
                let (x, v) = cdob.nominal();
                self.seq = cdob.push_reference(&SVector::<f64, 1>::new(a));
                Some(SlaveReference {
                    acceleration: axes1(a),
                    position: axes1(x[0]),
                    velocity: axes1(v[0]),
                })
            }
            _ => None,
        };
        let sample = self.outgoing(now_s, &local, reference, state);
        self.sent_at_s[sample.seq as usize % SENT_HISTORY] = (sample.seq, now_s);
        self.last_sent_seq = Some(sample.seq);
        if self.cdob.is_none() {
            self.seq = self.seq.wrapping_add(1);
        }
        // The reference this period applied is what the next measurement reflects.
        if applies_law && let Some(p) = played {
            self.applied_seq = Some(p.seq);
        }
        PeriodOutput {
            sample,
            current_a: current,
            state,
            local,
            remote_used,
            acceleration_ref_m_s2: a_applied,
            remote: self.remote.map(|r| RemoteSeen {
                seq: r.sample.seq,
                position_m: first(&r.sample.position),
                age_s: now_s - r.arrival_s,
            }),
            rtt_s: self.rtt_s,
            data_age_s,
            cdob_round_trip_ticks,
            passivity,
        }
    }

    /// At a `cdob` slave: the played reference plus a PD servo (the hold's gains, Table 4.3)
    /// from the slave's state to the master's nominal model at that reference, less the
    /// offset captured when the slave started applying references. The servo is what makes
    /// the slave the nominal plant the master's CDOB predicts: the EHTS's static friction and
    /// the contact force no longer wait a round trip to be corrected (module docs).
    fn servo_to_model(&mut self, local: &SideState<1>, played: &PlayoutStep) -> f64 {
        let model = played.reference;
        if played.resumed || !state_applies_remote(self.supervisor.state()) {
            self.servo_offset_m = None;
        }
        let offset = *self
            .servo_offset_m
            .get_or_insert(model.model_position_m - local.position_m[0]);
        self.servo_target_m = Some(model.model_position_m - offset);
        model.acceleration_m_s2
            + self.hold.kp_per_s2 * (model.model_position_m - offset - local.position_m[0])
            + self.hold.kv_per_s * (model.model_velocity_m_s - local.velocity_m_s[0])
    }

    /// In a `wave` trial, this station's acceleration reference from its end of the wave
    /// channel (module docs of [`control_core::wave`]), with the received wave scaled by the
    /// alignment ramp; sets the wave to send.
    fn wave_reference(&mut self, local: &SideState<1>, ramp: f64) -> f64 {
        let control_core::bilateral::Scaling { alpha, beta } = self.law.scaling();
        let received = self
            .remote
            .and_then(|r| r.sample.wave)
            .map_or(0.0, |w| first(&w));
        let kf = self.law.gains().kf_m_s2_per_n[0];
        let (kp, kv) = (self.hold.kp_per_s2, self.hold.kv_per_s);
        let master_position_m = self
            .remote
            .map_or(local.position_m[0], |r| first(&r.sample.position) / alpha);
        match self.wave.as_mut() {
            Some(WaveEnd::Master(m)) => {
                let w = m.step(local.velocity_m_s[0] / alpha, received, ramp);
                self.wave_out = w.forward;
                kf * (local.force_n[0] - beta * w.force_n)
            }
            Some(WaveEnd::Slave(s)) => {
                let w = s.step(
                    received,
                    ramp,
                    -local.force_n[0],
                    local.position_m[0],
                    master_position_m,
                );
                self.wave_out = w.returning;
                kv * (w.velocity_m_s - local.velocity_m_s[0])
                    + kp * (w.position_m - local.position_m[0])
            }
            None => 0.0,
        }
    }

    /// This station's acceleration reference and, at a CDOB master, the slave's. Per axis, with `R` the law's modal-to-joint map,
    /// `q̈_ref = R_row,0 Q̈_diff + R_row,1 Q̈_com` (Eq. 3.10 or its oblique form).
    fn bilateral(
        &self,
        local: &SideState<1>,
        remote: &SideState<1>,
        ramp: f64,
    ) -> (f64, Option<f64>) {
        let alpha = self.law.scaling().alpha;
        let offset = self.align_offset_m * (1.0 - ramp);
        let (mut local, mut remote) = (*local, *remote);
        local.force_n *= ramp;
        remote.force_n *= ramp;
        // Shift the remote position so that q_m − α q_s loses `offset`.
        match self.role {
            Role::Master => remote.position_m[0] += offset / alpha,
            Role::Slave => remote.position_m[0] -= offset,
        }
        let (master, slave, row) = match self.role {
            Role::Master => (&local, &remote, 0),
            Role::Slave => (&remote, &local, 1),
        };
        let (diff, com) = self.law.modal_references(master, slave);
        let r = self.law.modal_to_joint();
        // A cdob slave applies the reference the master computed for it, in playout order.
        if let Some(a) = self.played_m_s2 {
            return (a, None);
        }
        let a = r[(row, 0)] * diff[0] + r[(row, 1)] * com[0];
        let a_slave = (self.role == Role::Master && self.cdob.is_some())
            .then(|| r[(1, 0)] * diff[0] + r[(1, 1)] * com[0]);
        (a, a_slave)
    }

    fn outgoing(
        &self,
        now_s: f64,
        local: &SideState<1>,
        reference: Option<SlaveReference>,
        state: SafetyState,
    ) -> Sample {
        let (echo_seq, echo_hold_ns) = self.remote.map_or((0, 0), |r| {
            (
                // A cdob slave echoes the reference its measurement reflects.
                self.applied_seq.unwrap_or(r.sample.seq),
                ((now_s - r.arrival_s).max(0.0) * 1e9).min(f64::from(u32::MAX)) as u32,
            )
        });
        let mut flags = if self.remote.is_some() {
            SafetyFlags::ECHO
        } else {
            0
        };
        match state {
            SafetyState::Engaged | SafetyState::Aligning => flags |= SafetyFlags::ENGAGED,
            SafetyState::SafeHold => flags |= SafetyFlags::SAFE_HOLD,
            // Every latched fault says so (an idle peer does not latch it, but does not start
            // while it lasts); `E_STOP` only for this station's own e-stop, its origin.
            SafetyState::Faulted => {
                flags |= SafetyFlags::FAULT;
                if self.supervisor.reason() == Some(FaultReason::EStop) {
                    flags |= SafetyFlags::E_STOP;
                }
            }
            SafetyState::Idle => {}
        }
        Sample {
            seq: self.seq,
            sender_time_ns: (now_s * 1e9) as u64,
            echo_seq,
            echo_hold_ns,
            position: axes1(local.position_m[0]),
            velocity: axes1(local.velocity_m_s[0]),
            force: axes1(local.force_n[0]),
            reference,
            energy_j: Some(axes1(self.tdpa.energy_in_j())),
            wave: self.wave.is_some().then(|| axes1(self.wave_out)),
            flags: SafetyFlags(flags),
        }
    }
}

/// The CDOB's reference history: 0.82 s of round trip at 10 kHz.
pub const CDOB_HISTORY_TICKS: usize = 8192;

/// Both stations' cores on `master` and `slave`, with the observers and law of `pipeline`,
/// `compensation` and `limits`: what `telehaptic-sim` runs in one process and each station
/// process runs half of.
///
/// # Errors
/// Refused compensator or limit parameters.
pub fn station_pair<M: Device, S: Device>(
    pipeline: BilateralPipeline,
    master_device: M,
    slave_device: S,
    compensation: Compensation,
    passivity: PassivityConfig,
    limits: crate::supervisor::SafetyLimits,
) -> Result<(StationCore<M>, StationCore<S>), BuildError> {
    let period = control_core::SamplePeriod::THESIS;
    let dt = period.as_secs();
    let wave = |master: bool| -> Result<Option<WaveEnd>, control_core::DesignError> {
        let Compensation::Wave {
            impedance_n_s_m,
            filter_rad_s,
            drift_rad_s,
        } = compensation
        else {
            return Ok(None);
        };
        let params = WaveParams {
            impedance_n_s_m,
            filter_rad_s,
            drift_rad_s,
        };
        Ok(Some(if master {
            WaveEnd::Master(WaveMaster::new(params, dt)?)
        } else {
            WaveEnd::Slave(WaveSlave::new(params, dt)?)
        }))
    };
    let cdob = match compensation {
        Compensation::None | Compensation::Tdpa | Compensation::Wave { .. } => None,
        Compensation::Cdob {
            cutoff_rad_s,
            rebase_rad_s,
        } => Some(Cdob::new(
            cutoff_rad_s,
            rebase_rad_s,
            period,
            CDOB_HISTORY_TICKS,
            SVector::zeros(),
        )?),
    };
    let controller = passivity.controller || compensation == Compensation::Tdpa;
    let tdpa = TdpaPort::new(dt, controller, passivity.max_damping_n_s_m)?;
    let master = StationCore::new(
        Role::Master,
        master_device,
        pipeline.master,
        pipeline.law,
        Supervisor::new(limits)?,
        HoldGains::TABLE_4_3,
        ChannelCompensators {
            cdob,
            tdpa,
            wave: wave(true)?,
        },
    );
    let slave = StationCore::new(
        Role::Slave,
        slave_device,
        pipeline.slave,
        pipeline.law,
        Supervisor::new(limits)?,
        HoldGains::TABLE_4_3,
        ChannelCompensators {
            cdob: None,
            tdpa,
            wave: wave(false)?,
        },
    );
    Ok((master, slave))
}

/// A station core could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// A model, law or compensator parameter was refused.
    #[error("station parameters: {0}")]
    Design(#[from] control_core::DesignError),
    /// A safety limit was refused.
    #[error(transparent)]
    Limits(#[from] crate::supervisor::LimitError),
}

impl<D> StationCore<D> {
    /// The law's scaling.
    #[must_use]
    pub fn scaling(&self) -> control_core::bilateral::Scaling {
        self.law.scaling()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reference whose model state encodes its sequence number, to see what was played.
    fn reference(seq: u32) -> Played {
        Played {
            acceleration_m_s2: f64::from(seq),
            model_position_m: 1e-3 * f64::from(seq),
            model_velocity_m_s: 1e-2 * f64::from(seq),
        }
    }

    #[test]
    fn the_playout_applies_each_reference_once_in_order_at_a_constant_lag() {
        let period_s = 1e-4;
        let mut p = Playout::new(3, period_s);
        assert_eq!(p.next(), None, "nothing received yet");
        // A burst of five references in reverse order, then one period at a time.
        for seq in (10..15).rev() {
            p.receive(seq, reference(seq));
        }
        // The cursor starts 3 behind the newest (14) and advances one per period; the first
        // one played says the playout (re)started.
        let played: Vec<_> = (0..5).map(|_| p.next().unwrap()).collect();
        let seqs: Vec<_> = played.iter().map(|s| (s.seq, s.reference)).collect();
        assert_eq!(
            seqs,
            [11, 12, 13, 14, 14].map(|s| (s, reference(s))),
            "dry at the newest: holds it"
        );
        assert_eq!(
            played.iter().map(|s| s.resumed).collect::<Vec<_>>(),
            [true, false, false, false, false]
        );
        // A lost reference (16) repeats the last acceleration from the model state it leads
        // to (v += T a; x += T v); the cursor keeps its pace.
        p.receive(15, reference(15));
        p.receive(17, reference(17));
        assert_eq!(p.next().unwrap().reference, reference(15));
        let lost = p.next().unwrap();
        assert_eq!(lost.seq, 16);
        let v = 0.15 + 15.0 * period_s;
        assert_eq!(
            lost.reference,
            Played {
                acceleration_m_s2: 15.0,
                model_position_m: 0.015 + v * period_s,
                model_velocity_m_s: v,
            }
        );
        assert_eq!(p.next().unwrap().reference, reference(17));
        // Far behind (a stall): it jumps back to the lag instead of replaying the backlog, and
        // says so.
        p.receive(100, reference(100));
        let jumped = p.next().unwrap();
        assert_eq!((jumped.seq, jumped.resumed), (97, true));
        p.reset();
        assert_eq!(p.next(), None);
    }

    #[test]
    fn a_playout_that_starts_before_its_first_reference_plays_nothing() {
        // The first arrival is the newest; the cursor starts `lag` behind it, where nothing
        // was received: no reference (and no servo target) until the cursor reaches one.
        let mut p = Playout::new(2, 1e-4);
        p.receive(50, reference(50));
        assert_eq!(p.next(), None);
        assert_eq!(p.next(), None);
        let first = p.next().unwrap();
        assert_eq!(
            (first.seq, first.reference, first.resumed),
            (50, reference(50), true)
        );
    }
}
