//! One station's control period, pure: what the live real-time thread and `telehaptic-sim`
//! both run. No I/O, no allocation, no locks: the caller hands in the samples that arrived and
//! gets back the sample to send.
//!
//! ## Stages
//! [`StationCore::step`] runs, in order: **sense** (the device and the observers over the
//! measured period), **remote** (the samples that arrived; the compensation method's own
//! stage), **compensate** (the remote state the law uses), **law** (the 4-channel law, Eq.
//! 3.10, or the method's replacement), **supervise** (the passivity observer, the receiver's
//! envelope, the safety supervisor, the hold), **actuate** (a finite, rated current) and
//! **emit** (the outgoing sample with the method's wire fields). The methods are
//! [`crate::compensation`]'s: with `none` each station evaluates the law with its own state and
//! the newest *delayed* remote state, and nothing compensates the delay; `cdob`, `tdpa` and
//! `wave` are described in their modules.
//!
//! Both stations send `echo_seq` and `echo_hold_ns` (how long the echoed sample was held), from
//! which the peer gets RTT without clock sync ([`protocol::link_timing`]).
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
use control_core::device::Device;
use control_core::network_port::NetworkPort;
use control_core::passivity::{TdpaOutput, TdpaPort};
use control_core::pipeline::{BilateralPipeline, HoldGains, StationSide};
use nalgebra::SVector;
use protocol::{SafetyFlags, Sample};
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, ChannelStage, DelayCompensation, LawChoice, LawStage, Outgoing, RemoteStage,
    axes1, first,
};
use crate::compensation::{Compensation, MethodState};
use crate::supervisor::{FaultReason, SafetyState, Supervisor, SupervisorInputs};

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
    /// The network two-port's observer `W` at this end after this period (J,
    /// [`control_core::network_port`]).
    pub channel_observer_j: f64,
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

/// Send times kept to turn echoes into round trips: 3.28 s at 10 kHz, as the CDOB's history.
const SENT_HISTORY: usize = crate::compensation::cdob::CDOB_HISTORY_TICKS;

/// What the sense stage measured.
#[derive(Debug, Clone, Copy)]
struct Sensed {
    measured_period_s: f64,
    position_m: f64,
    local: SideState<1>,
}

/// The remote state as received and as the law uses it.
#[derive(Debug, Clone, Copy)]
struct RemoteState {
    /// The newest remote state as taken (a master's force clamped), if any arrived.
    peer: Option<SideState<1>>,
    /// That, or this station's own state before anything arrived.
    received: SideState<1>,
    used: SideState<1>,
    round_trip_ticks: Option<u32>,
}

/// What the law stage commands: this station's acceleration reference and, at a `cdob`
/// master, the slave's.
#[derive(Debug, Clone, Copy)]
struct LawOut {
    local_m_s2: f64,
    slave_m_s2: Option<f64>,
}

/// What the supervise stage decided.
#[derive(Debug, Clone, Copy)]
struct Supervised {
    state: SafetyState,
    applies_law: bool,
    acceleration_m_s2: f64,
    current_a: f64,
    passivity: TdpaOutput,
    data_age_s: Option<f64>,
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
    /// The delay compensation method's state at this station.
    method: MethodState,
    /// The passivity observer (and controller) on this station's device port.
    tdpa: TdpaPort,
    /// This station's end of the network two-port.
    channel: NetworkPort,
    seq: u32,
    remote: Option<Remote>,
    hold_position_m: f64,
    align_offset_m: f64,
    last_state: SafetyState,
    /// `(seq, send time)` of the last [`SENT_HISTORY`] samples sent, by `seq % SENT_HISTORY`.
    sent_at_s: Box<[(u32, f64)]>,
    rtt_s: Option<f64>,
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

/// Whether the bilateral command (not a hold) is what the device gets in `state`.
fn state_applies_remote(state: SafetyState) -> bool {
    matches!(state, SafetyState::Aligning | SafetyState::Engaged)
}

/// Whether `seq` is newer than `than` in wrapping sequence arithmetic.
fn newer(seq: u32, than: u32) -> bool {
    seq != than && seq.wrapping_sub(than) < u32::MAX / 2
}

impl<D: Device> StationCore<D> {
    /// A station of `role` on `device`, with its delay compensation `method` and the
    /// passivity port `tdpa`.
    #[must_use]
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        role: Role,
        device: D,
        side: StationSide,
        law: ModalBilateral<1>,
        supervisor: Supervisor,
        hold: HoldGains,
        method: MethodState,
        mut tdpa: TdpaPort,
    ) -> Self {
        tdpa.bound_damping_for_inertia(side.nominal().inertia_kg);
        Self {
            role,
            device,
            side,
            law,
            supervisor,
            hold,
            method,
            tdpa,
            channel: NetworkPort::new(),
            seq: 0,
            remote: None,
            hold_position_m: 0.0,
            align_offset_m: 0.0,
            last_state: SafetyState::Idle,
            sent_at_s: vec![(u32::MAX, f64::NAN); SENT_HISTORY].into_boxed_slice(),
            rtt_s: None,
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
    /// velocity limit (the peer's own limits, which the trial's both stations share), the
    /// method's own field inside its envelope, and the position the method servos to inside the
    /// stroke.
    fn remote_in_envelope(&self) -> bool {
        let Some(r) = self.remote else { return true };
        let l = self.supervisor.limits();
        let stroke = |x: f64| (l.position_min_m..=l.position_max_m).contains(&x);
        stroke(first(&r.sample.position))
            && first(&r.sample.velocity).abs() <= l.velocity_limit_m_s
            && self.method.remote_in_envelope(&r.sample, l)
            && self.method.envelope_position_m().is_none_or(stroke)
    }

    /// Starts a new session with a (possibly restarted) peer: forgets the previous peer's
    /// samples, whose sequence numbers the new one does not continue. The supervisor keeps its
    /// state: a station holding safe re-aligns when the new peer's samples arrive.
    pub fn begin_session(&mut self) {
        self.remote = None;
        self.rtt_s = None;
        self.method.begin_session();
        self.peer_reported = None;
        self.supervisor.begin_session();
        self.tdpa.reset();
        self.channel.reset();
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
        self.method.receive(s);
        self.channel
            .observe_peer(s.channel_energy_j.as_ref().map(first));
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
        let sensed = self.sense(now_s);
        self.remote_stage(now_s, arrived, &sensed.local);
        let remote = self.compensate(&sensed.local);
        let law = self.law_stage(now_s, &sensed, &remote);
        let supervised = self.supervise(now_s, e_stop, &sensed, &remote, law.local_m_s2);
        let current_a = self.actuate(supervised.current_a);
        self.emit(now_s, &sensed, remote, law, supervised, current_a)
    }

    /// Stage 1, sense, over the period measured since the last one (a late period is longer; a
    /// simulated device integrates its plant over it, the observers too).
    fn sense(&mut self, now_s: f64) -> Sensed {
        let measured_period_s = self.last_now_s.map_or(f64::NAN, |t| now_s - t);
        self.last_now_s = Some(now_s);
        self.device.elapse(measured_period_s);
        let position_m = self.device.read_position_m();
        let local = self.side.sense(position_m, measured_period_s);
        Sensed {
            measured_period_s,
            position_m,
            local,
        }
    }

    /// Stage 2, remote: the newest sample (stale and duplicate sequence numbers are ignored), then
    /// the method's own stage on this period's state (a `cdob` slave plays a reference out of
    /// its jitter buffer).
    fn remote_stage(&mut self, now_s: f64, arrived: Option<&Sample>, local: &SideState<1>) {
        if let Some(s) = arrived {
            self.receive(now_s, s);
        }
        self.method.remote(&RemoteStage {
            local,
            state: self.supervisor.state(),
            hold: &self.hold,
        });
    }

    /// Stage 3, compensate: the remote state the law uses (this station's own when nothing arrived
    /// yet).
    fn compensate(&mut self, local: &SideState<1>) -> RemoteState {
        let peer = self.received();
        let received = peer.unwrap_or(*local);
        let mut remote = RemoteState {
            peer,
            received,
            used: received,
            round_trip_ticks: None,
        };
        if let Some(r) = self.remote
            && let Some(c) = self.method.compensate(&received, &r.sample)
        {
            remote.used = c.remote;
            remote.round_trip_ticks = c.round_trip_ticks;
        }
        remote
    }

    /// Stage 4, the law, with the alignment ramp (0 → 1 while aligning), or the method's.
    fn law_stage(&mut self, now_s: f64, sensed: &Sensed, remote: &RemoteState) -> LawOut {
        let local = &sensed.local;
        let ramp = self.supervisor.ramp(now_s);
        let choice = self.method.law(&LawStage {
            role: self.role,
            local,
            remote: self.remote.as_ref().map(|r| &r.sample),
            received: remote.peer.as_ref(),
            ramp,
            law: &self.law,
            hold: &self.hold,
            inertia_kg: self.side.nominal().inertia_kg,
            period_s: self.period_s(sensed),
            channel_observer_j: self.channel.observer_j(),
        });
        let (local_m_s2, slave_m_s2) = match choice {
            LawChoice::Replaced(a) => (a, None),
            LawChoice::FourChannel { slave_reference } => {
                self.bilateral(local, &remote.used, ramp, slave_reference)
            }
        };
        LawOut {
            local_m_s2,
            slave_m_s2,
        }
    }

    /// Stage 5, supervise: the passivity observer on this port, the receiver's envelope, and the
    /// supervisor on the prospective command; outside `Aligning`/`Engaged` the hold replaces
    /// the law.
    fn supervise(
        &mut self,
        now_s: f64,
        e_stop: bool,
        sensed: &Sensed,
        remote: &RemoteState,
        law_m_s2: f64,
    ) -> Supervised {
        let (q, local) = (sensed.position_m, &sensed.local);
        let limited_force_n = match self.role {
            Role::Slave => local.force_n[0],
            Role::Master => 0.0,
        };
        // The passivity observer integrates over the measured period (a late period carries
        // more energy); its controller damps while the law runs.
        let passivity = self.tdpa.step(
            local.force_n[0],
            local.velocity_m_s[0],
            self.remote
                .and_then(|r| r.sample.energy_j)
                .map(|e| first(&e)),
            sensed.measured_period_s,
        );
        let a_local = law_m_s2 + passivity.force_n / self.side.nominal().inertia_kg;
        let mut a_applied = a_local;
        let mut current = self.side.actuate(a_local);
        let remote_out_of_envelope = !self.remote_in_envelope();
        if remote_out_of_envelope
            || (self.role == Role::Master
                && remote.received.force_n[0] != self.received_force_raw())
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
            channel_observer_j: self.channel.observer_j(),
        });
        // Entering `Aligning` (the supervisor decides it in `update`, so after this period's
        // law was computed): capture the offset the ramp pulls out from the next period on,
        // restart the method's channel where the devices are (a held wave integrated into the
        // slave's commanded position all through the hold), and hold for this one period, whose
        // law had neither.
        let entering_alignment =
            state == SafetyState::Aligning && self.last_state != SafetyState::Aligning;
        if entering_alignment {
            self.align_offset_m = self.differential_m(local, &remote.used);
            self.method.on_alignment();
        }
        let applies_law = state_applies_remote(state) && !entering_alignment;
        if applies_law {
            let power_w = self.method.channel_power_w(&ChannelStage {
                local,
                received: remote.peer.as_ref(),
            });
            self.channel.add(power_w * self.period_s(sensed));
        } else {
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
        Supervised {
            state,
            applies_law,
            acceleration_m_s2: a_applied,
            current_a: current,
            passivity,
            data_age_s,
        }
    }

    /// Stage 6, actuate: never a non-finite or out-of-rating current; at a master, never more than
    /// its force limit. Returns the current written.
    fn actuate(&mut self, current_a: f64) -> f64 {
        let mut max = self.device.max_current_a();
        if self.role == Role::Master
            && let Some(limit_n) = self.supervisor.limits().master_force_limit_n
        {
            max = max.min(limit_n / self.side.nominal().force_constant_n_per_a.abs());
        }
        let current = if current_a.is_finite() {
            current_a.clamp(-max, max)
        } else {
            0.0
        };
        self.side.applied_current_a(current);
        self.device.write_current_a(current);
        current
    }

    /// Stage 7, emit: the sample for the peer, with the method's fields, and the period's output.
    fn emit(
        &mut self,
        now_s: f64,
        sensed: &Sensed,
        remote: RemoteState,
        law: LawOut,
        supervised: Supervised,
        current_a: f64,
    ) -> PeriodOutput {
        let fields = self.method.outgoing(law.slave_m_s2, &mut self.seq);
        let sample = self.outgoing(now_s, &sensed.local, fields, supervised.state);
        self.sent_at_s[sample.seq as usize % SENT_HISTORY] = (sample.seq, now_s);
        self.last_sent_seq = Some(sample.seq);
        if !self.method.owns_sequence() {
            self.seq = self.seq.wrapping_add(1);
        }
        self.method.period_end(supervised.applies_law);
        PeriodOutput {
            sample,
            current_a,
            state: supervised.state,
            local: sensed.local,
            remote_used: remote.used,
            acceleration_ref_m_s2: supervised.acceleration_m_s2,
            remote: self.remote.map(|r| RemoteSeen {
                seq: r.sample.seq,
                position_m: first(&r.sample.position),
                age_s: now_s - r.arrival_s,
            }),
            rtt_s: self.rtt_s,
            data_age_s: supervised.data_age_s,
            cdob_round_trip_ticks: remote.round_trip_ticks,
            passivity: supervised.passivity,
            channel_observer_j: self.channel.observer_j(),
        }
    }

    /// The period the law acts over: the measured one, or the nominal one when it cannot be
    /// measured (the first period, a clock fault).
    fn period_s(&self, sensed: &Sensed) -> f64 {
        let t = sensed.measured_period_s;
        if t.is_finite() && t > 0.0 {
            t
        } else {
            self.tdpa.period_s()
        }
    }

    /// This station's acceleration reference and, at a CDOB master, the slave's. Per axis, with `R` the law's modal-to-joint map,
    /// `q̈_ref = R_row,0 Q̈_diff + R_row,1 Q̈_com` (Eq. 3.10 or its oblique form).
    fn bilateral(
        &self,
        local: &SideState<1>,
        remote: &SideState<1>,
        ramp: f64,
        slave_reference: bool,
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
        let a = r[(row, 0)] * diff[0] + r[(row, 1)] * com[0];
        let a_slave = slave_reference.then(|| r[(1, 0)] * diff[0] + r[(1, 1)] * com[0]);
        (a, a_slave)
    }

    fn outgoing(
        &self,
        now_s: f64,
        local: &SideState<1>,
        fields: Outgoing,
        state: SafetyState,
    ) -> Sample {
        let (echo_seq, echo_hold_ns) = self.remote.map_or((0, 0), |r| {
            (
                self.method.echo_seq().unwrap_or(r.sample.seq),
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
            force: axes1(fields.force_n.unwrap_or(local.force_n[0])),
            method: fields.method,
            energy_j: Some(axes1(self.tdpa.energy_in_j())),
            channel_energy_j: Some(axes1(self.channel.energy_in_j())),
            flags: SafetyFlags(flags),
        }
    }
}

/// Both stations' cores on `master_device` and `slave_device`, with the observers and law of
/// `pipeline`, `compensation`, `passivity` and `limits`: what `telehaptic-sim` runs in one
/// process and each station process runs half of.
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
    let method = |role| compensation.build(&BuildContext { role, period });
    let (master_method, slave_method) = (method(Role::Master)?, method(Role::Slave)?);
    let tdpa = TdpaPort::new(
        period.as_secs(),
        passivity.controller,
        passivity.max_damping_n_s_m,
    )?;
    let master = StationCore::new(
        Role::Master,
        master_device,
        pipeline.master,
        pipeline.law,
        Supervisor::new(limits)?,
        HoldGains::TABLE_4_3,
        master_method,
        tdpa,
    );
    let slave = StationCore::new(
        Role::Slave,
        slave_device,
        pipeline.slave,
        pipeline.law,
        Supervisor::new(limits)?,
        HoldGains::TABLE_4_3,
        slave_method,
        tdpa,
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
