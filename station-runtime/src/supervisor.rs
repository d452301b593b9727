//! The safety supervisor: an explicit state machine evaluated inside the control loop, every
//! period, before anything reaches the actuator (`docs/safety.md` has the rules).
//!
//! ```text
//!          start            aligned       watchdog, stale data,
//!   Idle ────────► Aligning ───────► Engaged ─────────► SafeHold
//!    ▲                ▲              recording failed      │
//!    │                └────── fresh and young samples ─────┘
//!    │ acknowledge (the operator's)
//!  Faulted ◄──── any state: NaN/inf, force / position / velocity limit, e-stop,
//!                a remote value outside the envelope, the peer's fault (unless idle),
//!                an unstable channel (while moving)
//! ```
//!
//! - **Fresh data** is data that both *arrived* recently and is *young*:
//!   - the watchdog on the time since the newest remote sample arrived: default 20 ms, at most
//!     [`MAX_WATCHDOG_S`];
//!   - the data's age, an upper bound from sequence numbers alone (no clock sync): the peer
//!     sent the sample after it had received this station's sample `echo_seq`, and held it
//!     `echo_hold` before sending, so the sample is at most `(seq_now − echo_seq)·T − echo_hold`
//!     old ([`crate::core`] computes it). The bound it is held to is the round trip the trial is
//!     configured for ([`SafetyLimits::expected_round_trip_s`]) or, when none is, the largest age
//!     seen while first aligning in a session (capped at [`SafetyLimits::max_data_age_s`]), plus
//!     [`SafetyLimits::data_age_margin_s`]. A 2 s delay thus holds a pair that paired at 10 ms,
//!     while a 400 ms profile still runs.
//!
//!   Stale data while aligning or engaged → `SafeHold` (`watchdog_expired` or `stale_data`);
//!   fresh data again → `Aligning` (re-align, ramp forces from zero), never a jump.
//! - **Faults** latch with their [`FaultReason`] until acknowledged; acknowledging returns to
//!   `Idle`, and only a new [`Supervisor::start`] moves it again. A fault at the peer (its
//!   sample's `FAULT` flag or its `Fault` control message) latches here too, as `peer_e_stop` or
//!   `peer_fault`, unless this station is idle; a station does not start while its peer reports
//!   a fault.
//! - **A recorder failure** holds the station (`recording_failed`) for as long as it lasts, or
//!   latches a fault, as [`SafetyLimits::on_recording_failure`] says.
//! - **An unstable channel** latches `instability` while engaged: the energy the channel
//!   generated at this end recently, a leaky sum of the falls of the network two-port's
//!   observer ([`control_core::network_port`]) that forgets over `instability.window_s`,
//!   exceeds `instability.energy_j`. A delay-induced oscillation makes the channel generate
//!   energy fast and without end; a stable pair on a delayed channel may generate some too,
//!   slowly, which a stiff hand absorbs (the cumulative observer of such a trial falls by
//!   tens of mJ over seconds, so the check is on the rate, not the total;
//!   `docs/network-passivity.md` has the figures). It is a latched fault, not a `SafeHold`,
//!   because fresh data would resume a `SafeHold` into the same oscillation: the slave holds
//!   its pose, the peer latches `peer_fault`, and only the operator's acknowledge and start
//!   resume.
//! - **Aligning** lasts `align_s`: the station core ramps its force channel from zero and pulls
//!   the position offset it found at entry to zero over that time.
//!
//! Pure and allocation-free: the runtime turns changes of [`Supervisor::state`] into logs,
//! recording entries and status, outside the loop.

use serde::{Deserialize, Serialize};

/// The hard upper bound of the watchdog (s): no configuration may let a slave act on remote
/// data older than this.
pub const MAX_WATCHDOG_S: f64 = 0.1;

/// Where the station is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyState {
    /// Not started: holds still.
    Idle,
    /// Re-aligning to the peer: force ramping up, position offset ramping out.
    Aligning,
    /// Bilateral control running.
    Engaged,
    /// Remote data stale: the slave holds its pose, the master goes limp with damping.
    SafeHold,
    /// A latched fault: holds until acknowledged.
    Faulted,
}

impl SafetyState {
    /// A stable name for logs and status.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Aligning => "aligning",
            Self::Engaged => "engaged",
            Self::SafeHold => "safe_hold",
            Self::Faulted => "faulted",
        }
    }
}

/// Why the supervisor left normal operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultReason {
    /// No remote sample arrived within the watchdog (SafeHold, not a latched fault).
    WatchdogExpired,
    /// The slave's tip force exceeded the limit.
    ForceLimit,
    /// Position outside the stroke.
    PositionLimit,
    /// Velocity above the limit.
    VelocityLimit,
    /// A non-finite measurement, estimate or command.
    NonFinite,
    /// An e-stop from this station's operator.
    EStop,
    /// The remote data is older than the trial's bound (SafeHold, not a latched fault).
    StaleData,
    /// The peer reported an e-stop (its samples' `E_STOP` flag or its `Fault` message).
    PeerEStop,
    /// The peer reported a latched fault.
    PeerFault,
    /// A received position or velocity outside the stroke or the velocity limit.
    RemoteEnvelope,
    /// The recording could not be written.
    RecordingFailed,
    /// The channel generated energy beyond [`InstabilityCheck::energy_j`]: a sustained
    /// delay-induced oscillation.
    Instability,
}

impl FaultReason {
    /// A stable name for logs and status.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::WatchdogExpired => "watchdog_expired",
            Self::ForceLimit => "force_limit",
            Self::PositionLimit => "position_limit",
            Self::VelocityLimit => "velocity_limit",
            Self::NonFinite => "non_finite",
            Self::EStop => "e_stop",
            Self::StaleData => "stale_data",
            Self::PeerEStop => "peer_e_stop",
            Self::PeerFault => "peer_fault",
            Self::RemoteEnvelope => "remote_envelope",
            Self::RecordingFailed => "recording_failed",
            Self::Instability => "instability",
        }
    }

    /// The reason named `name` ([`FaultReason::as_str`]), for a persisted latch.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.as_str() == name)
    }

    /// Every reason.
    pub const ALL: [FaultReason; 12] = [
        Self::WatchdogExpired,
        Self::ForceLimit,
        Self::PositionLimit,
        Self::VelocityLimit,
        Self::NonFinite,
        Self::EStop,
        Self::StaleData,
        Self::PeerEStop,
        Self::PeerFault,
        Self::RemoteEnvelope,
        Self::RecordingFailed,
        Self::Instability,
    ];

    /// Whether this reason came from the peer (the runtime does not report it back to the
    /// peer by control message).
    #[must_use]
    pub fn from_peer(self) -> bool {
        matches!(self, Self::PeerEStop | Self::PeerFault)
    }
}

/// What a station does when its recording cannot be written (`[safety] on_recording_failure`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordingFailureAction {
    /// Hold (`safe_hold`, reason `recording_failed`) and end the trial (default).
    #[default]
    HoldAndEnd,
    /// Latch a `recording_failed` fault: the trial stays up, stopped, until acknowledged.
    Fault,
}

/// The limits the supervisor enforces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyLimits {
    /// Longest time without a remote sample arriving (s); at most [`MAX_WATCHDOG_S`].
    #[serde(default = "default_watchdog_s")]
    pub watchdog_s: f64,
    /// Largest tip force (N): the thesis's bleeding threshold, 1.5 N, by default.
    #[serde(default = "default_force_limit_n")]
    pub force_limit_n: f64,
    /// Stroke: lowest allowed position (m).
    #[serde(default = "default_position_min_m")]
    pub position_min_m: f64,
    /// Stroke: highest allowed position (m).
    #[serde(default = "default_position_max_m")]
    pub position_max_m: f64,
    /// Largest speed (m/s).
    #[serde(default = "default_velocity_limit_m_s")]
    pub velocity_limit_m_s: f64,
    /// How long re-alignment takes (s).
    #[serde(default = "default_align_s")]
    pub align_s: f64,
    /// The round trip the trial is configured for (s): remote data older than this plus
    /// `data_age_margin_s` holds the station. When absent, the bound is measured while first
    /// aligning in each session (module docs).
    #[serde(default)]
    pub expected_round_trip_s: Option<f64>,
    /// The most a round trip measured at pairing may be (s): a pair that pairs over a longer
    /// one does not engage unless `expected_round_trip_s` says so.
    #[serde(default = "default_max_data_age_s")]
    pub max_data_age_s: f64,
    /// Slack on the data-age bound (s): jitter on both paths, packetisation, a `cdob` slave's
    /// playout, and the host's stalls. The bound is a round trip, so a slow *return* path
    /// ages the data too: at 30 ms, a C10 pair through the relay over TLS held on a 57 ms
    /// round trip (fault drill c).
    #[serde(default = "default_data_age_margin_s")]
    pub data_age_margin_s: f64,
    /// How far ahead of the last accepted sample a sequence number may jump, beyond what the
    /// peer's rate and the time since can explain (s of periods); further is refused as
    /// forged, and a resync happens only through the handshake.
    #[serde(default = "default_seq_jump_margin_s")]
    pub seq_jump_margin_s: f64,
    /// Largest force the master renders to the operator (N); the master's device rating
    /// (rated current × thrust constant) when absent.
    #[serde(default)]
    pub master_force_limit_n: Option<f64>,
    /// What a failed recording does.
    #[serde(default)]
    pub on_recording_failure: RecordingFailureAction,
    /// The unstable-channel check (module docs).
    #[serde(default)]
    pub instability: InstabilityCheck,
}

/// The unstable-channel check (`[safety.instability]`): on by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstabilityCheck {
    /// Whether the check runs.
    #[serde(default = "default_instability_enabled")]
    pub enabled: bool,
    /// How much energy the channel may generate at one end within about `window_s` (J).
    #[serde(default = "default_instability_energy_j")]
    pub energy_j: f64,
    /// The time constant over which generated energy is forgotten (s).
    #[serde(default = "default_instability_window_s")]
    pub window_s: f64,
}

fn default_instability_enabled() -> bool {
    true
}
fn default_instability_energy_j() -> f64 {
    2e-3
}
fn default_instability_window_s() -> f64 {
    0.5
}

impl Default for InstabilityCheck {
    fn default() -> Self {
        Self {
            enabled: default_instability_enabled(),
            energy_j: default_instability_energy_j(),
            window_s: default_instability_window_s(),
        }
    }
}

fn default_watchdog_s() -> f64 {
    0.020
}
fn default_force_limit_n() -> f64 {
    1.5
}
fn default_position_min_m() -> f64 {
    -10e-3
}
fn default_position_max_m() -> f64 {
    10e-3
}
fn default_velocity_limit_m_s() -> f64 {
    0.1
}
fn default_align_s() -> f64 {
    0.2
}
fn default_max_data_age_s() -> f64 {
    1.0
}
fn default_data_age_margin_s() -> f64 {
    0.05
}
fn default_seq_jump_margin_s() -> f64 {
    0.1
}

impl Default for SafetyLimits {
    fn default() -> Self {
        Self {
            watchdog_s: default_watchdog_s(),
            force_limit_n: default_force_limit_n(),
            position_min_m: default_position_min_m(),
            position_max_m: default_position_max_m(),
            velocity_limit_m_s: default_velocity_limit_m_s(),
            align_s: default_align_s(),
            expected_round_trip_s: None,
            max_data_age_s: default_max_data_age_s(),
            data_age_margin_s: default_data_age_margin_s(),
            seq_jump_margin_s: default_seq_jump_margin_s(),
            master_force_limit_n: None,
            on_recording_failure: RecordingFailureAction::default(),
            instability: InstabilityCheck::default(),
        }
    }
}

/// A limit that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("safety limit `{field}`: {reason}")]
pub struct LimitError {
    /// The field.
    pub field: &'static str,
    /// Why.
    pub reason: String,
}

impl SafetyLimits {
    /// Checks that every limit is usable.
    ///
    /// # Errors
    /// The first unusable field, named.
    pub fn validate(&self) -> Result<(), LimitError> {
        let bad = |field, reason: String| Err(LimitError { field, reason });
        if !(self.watchdog_s > 0.0 && self.watchdog_s <= MAX_WATCHDOG_S) {
            return bad(
                "watchdog_s",
                format!("{} s is not in (0, {MAX_WATCHDOG_S}] s", self.watchdog_s),
            );
        }
        for (field, v) in [
            ("force_limit_n", self.force_limit_n),
            ("velocity_limit_m_s", self.velocity_limit_m_s),
            ("align_s", self.align_s),
            ("max_data_age_s", self.max_data_age_s),
            ("data_age_margin_s", self.data_age_margin_s),
            ("seq_jump_margin_s", self.seq_jump_margin_s),
            (
                "expected_round_trip_s",
                self.expected_round_trip_s.unwrap_or(1.0),
            ),
            (
                "master_force_limit_n",
                self.master_force_limit_n.unwrap_or(1.0),
            ),
            ("instability.energy_j", self.instability.energy_j),
            ("instability.window_s", self.instability.window_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be positive and finite"));
            }
        }
        if !(self.position_min_m.is_finite()
            && self.position_max_m.is_finite()
            && self.position_min_m < self.position_max_m)
        {
            return bad(
                "position_min_m",
                format!(
                    "[{}, {}] m is not a stroke",
                    self.position_min_m, self.position_max_m
                ),
            );
        }
        Ok(())
    }
}

/// What the supervisor looks at each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorInputs {
    /// Now (s, the station's monotonic clock).
    pub now_s: f64,
    /// When the newest remote sample arrived (s), if any ever did.
    pub last_arrival_s: Option<f64>,
    /// The newest remote sample's age bound (s, module docs), once the peer echoes this
    /// station's samples; `None` before.
    pub data_age_s: Option<f64>,
    /// A fault the peer reports: [`FaultReason::PeerEStop`] or [`FaultReason::PeerFault`].
    pub peer_fault: Option<FaultReason>,
    /// The newest remote sample is outside the stroke or the velocity limit.
    pub remote_out_of_envelope: bool,
    /// The recording cannot be written.
    pub recording_failed: bool,
    /// Measured position (m).
    pub position_m: f64,
    /// Estimated velocity (m/s).
    pub velocity_m_s: f64,
    /// The force to limit (N): the slave's tip force estimate; 0 on the master.
    pub limited_force_n: f64,
    /// The command about to be written (A).
    pub current_ref_a: f64,
    /// An e-stop was requested by this station's operator.
    pub e_stop: bool,
    /// The network two-port's observer at this end (J, [`control_core::network_port`]).
    pub channel_observer_j: f64,
}

impl SupervisorInputs {
    /// Nothing wrong at `now_s`, the newest sample arrived at `last_arrival_s` and is
    /// `data_age_s` old: the base a caller fills in.
    #[must_use]
    pub fn nominal(now_s: f64, last_arrival_s: Option<f64>, data_age_s: Option<f64>) -> Self {
        Self {
            now_s,
            last_arrival_s,
            data_age_s,
            peer_fault: None,
            remote_out_of_envelope: false,
            recording_failed: false,
            position_m: 0.0,
            velocity_m_s: 0.0,
            limited_force_n: 0.0,
            current_ref_a: 0.0,
            e_stop: false,
            channel_observer_j: 0.0,
        }
    }
}

/// The supervisor (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    limits: SafetyLimits,
    state: SafetyState,
    reason: Option<FaultReason>,
    entered_s: f64,
    transitions: u64,
    start_requested: bool,
    /// The largest data age seen while measuring the session's bound, and until when it is
    /// measured (`None`: not yet started this session).
    age_baseline_s: f64,
    measure_until_s: Option<f64>,
    /// The instability check's state: the channel observer and the time of the last engaged
    /// period, and the leaky sum of the energy generated since engaging (J, at most 0).
    channel_last: Option<(f64, f64)>,
    channel_generated_j: f64,
}

impl Supervisor {
    /// A supervisor in `Idle`.
    ///
    /// # Errors
    /// Unusable limits.
    pub fn new(limits: SafetyLimits) -> Result<Self, LimitError> {
        limits.validate()?;
        Ok(Self {
            limits,
            state: SafetyState::Idle,
            reason: None,
            entered_s: 0.0,
            transitions: 0,
            start_requested: false,
            age_baseline_s: 0.0,
            measure_until_s: None,
            channel_last: None,
            channel_generated_j: 0.0,
        })
    }

    /// The state.
    #[must_use]
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// The reason for the current `SafeHold` or `Faulted` state.
    #[must_use]
    pub fn reason(&self) -> Option<FaultReason> {
        self.reason
    }

    /// Transitions so far (the runtime logs each change it sees).
    #[must_use]
    pub fn transitions(&self) -> u64 {
        self.transitions
    }

    /// The limits.
    #[must_use]
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Asks to start: from `Idle`, the next update with fresh remote data from a peer that
    /// reports no fault begins aligning. Ignored in any other state.
    pub fn start(&mut self) {
        if self.state == SafetyState::Idle {
            self.start_requested = true;
        }
    }

    /// Acknowledges a latched fault: `Faulted` → `Idle`, with no start pending (engaging
    /// needs [`Supervisor::start`]). Returns whether it did.
    pub fn acknowledge(&mut self, now_s: f64) -> bool {
        if self.state == SafetyState::Faulted {
            self.start_requested = false;
            self.enter(SafetyState::Idle, None, now_s);
            true
        } else {
            false
        }
    }

    /// Latches `reason` as a fault now: a station restarted with a persisted latch comes up
    /// faulted.
    pub fn latch(&mut self, reason: FaultReason, now_s: f64) {
        self.start_requested = false;
        self.enter(SafetyState::Faulted, Some(reason), now_s);
    }

    /// A new session with a (possibly restarted) peer: its data-age bound is measured again.
    pub fn begin_session(&mut self) {
        self.measure_until_s = None;
        self.age_baseline_s = 0.0;
    }

    /// The leaky sum of the energy the channel generated at this end (J, at most 0), counted
    /// while engaged.
    #[must_use]
    pub fn channel_generated_j(&self) -> f64 {
        self.channel_generated_j
    }

    /// Counts this engaged period's fall of the channel observer into the leaky sum.
    fn count_channel(&mut self, i: &SupervisorInputs) {
        if self.state != SafetyState::Engaged || !i.channel_observer_j.is_finite() {
            self.channel_last = None;
            self.channel_generated_j = 0.0;
            return;
        }
        if let Some((w, t)) = self.channel_last {
            let decay = (-(i.now_s - t).max(0.0) / self.limits.instability.window_s).exp();
            self.channel_generated_j =
                (self.channel_generated_j * decay + (i.channel_observer_j - w)).min(0.0);
        }
        self.channel_last = Some((i.channel_observer_j, i.now_s));
    }

    /// The data-age bound in force (s): configured, measured, or while measuring the ceiling.
    #[must_use]
    pub fn data_age_limit_s(&self, now_s: f64) -> f64 {
        let l = &self.limits;
        let base = match (l.expected_round_trip_s, self.measure_until_s) {
            (Some(rt), _) => rt,
            (None, Some(until)) if now_s >= until => self.age_baseline_s,
            (None, _) => l.max_data_age_s,
        };
        base + l.data_age_margin_s
    }

    /// How far alignment has come, 0 → 1 (1 when engaged, 0 when not moving).
    #[must_use]
    pub fn ramp(&self, now_s: f64) -> f64 {
        match self.state {
            SafetyState::Engaged => 1.0,
            SafetyState::Aligning => {
                ((now_s - self.entered_s) / self.limits.align_s).clamp(0.0, 1.0)
            }
            _ => 0.0,
        }
    }

    fn enter(&mut self, state: SafetyState, reason: Option<FaultReason>, now_s: f64) {
        if state != self.state || reason != self.reason {
            self.state = state;
            self.reason = reason;
            self.entered_s = now_s;
            self.transitions += 1;
        }
    }

    /// The latched fault `i` calls for, if any, in order of precedence.
    fn fault(&self, i: &SupervisorInputs) -> Option<FaultReason> {
        let l = &self.limits;
        let moving = !matches!(self.state, SafetyState::Idle | SafetyState::Faulted);
        if !(i.position_m.is_finite()
            && i.velocity_m_s.is_finite()
            && i.limited_force_n.is_finite()
            && i.current_ref_a.is_finite())
        {
            Some(FaultReason::NonFinite)
        } else if i.e_stop {
            Some(FaultReason::EStop)
        } else if i.recording_failed && l.on_recording_failure == RecordingFailureAction::Fault {
            Some(FaultReason::RecordingFailed)
        } else if i.limited_force_n.abs() > l.force_limit_n {
            Some(FaultReason::ForceLimit)
        } else if i.position_m < l.position_min_m || i.position_m > l.position_max_m {
            Some(FaultReason::PositionLimit)
        } else if i.velocity_m_s.abs() > l.velocity_limit_m_s {
            Some(FaultReason::VelocityLimit)
        } else if moving && let Some(peer) = i.peer_fault {
            Some(peer)
        } else if moving && i.remote_out_of_envelope {
            Some(FaultReason::RemoteEnvelope)
        } else if moving
            && l.instability.enabled
            && self.channel_generated_j < -l.instability.energy_j
        {
            Some(FaultReason::Instability)
        } else {
            None
        }
    }

    /// Evaluates one period and returns the state to act on.
    pub fn update(&mut self, i: &SupervisorInputs) -> SafetyState {
        self.count_channel(i);
        if let Some(reason) = self.fault(i) {
            if self.state != SafetyState::Faulted {
                self.latch(reason, i.now_s);
            }
            return self.state;
        }
        if self.state == SafetyState::Faulted {
            return self.state;
        }
        if i.recording_failed {
            self.start_requested = false;
            self.enter(
                SafetyState::SafeHold,
                Some(FaultReason::RecordingFailed),
                i.now_s,
            );
            return self.state;
        }
        let arrived = i
            .last_arrival_s
            .is_some_and(|t| i.now_s - t <= self.limits.watchdog_s);
        let young = i
            .data_age_s
            .is_some_and(|a| a <= self.data_age_limit_s(i.now_s));
        let stale = match (arrived, young) {
            (true, true) => None,
            (false, _) => Some(FaultReason::WatchdogExpired),
            (true, false) if i.data_age_s.is_some() => Some(FaultReason::StaleData),
            // Arriving, but of unknown age: a new peer that has not echoed yet. A hold keeps
            // its reason (a rejoin is not a stale-data event).
            (true, false) => Some(self.reason.unwrap_or(FaultReason::WatchdogExpired)),
        };
        match (self.state, stale) {
            (SafetyState::Idle, None) if self.start_requested && i.peer_fault.is_none() => {
                self.start_requested = false;
                self.enter(SafetyState::Aligning, None, i.now_s);
            }
            (SafetyState::Aligning | SafetyState::Engaged | SafetyState::SafeHold, Some(r)) => {
                self.enter(SafetyState::SafeHold, Some(r), i.now_s);
            }
            (SafetyState::Aligning, None) if i.now_s - self.entered_s >= self.limits.align_s => {
                self.enter(SafetyState::Engaged, None, i.now_s);
            }
            (SafetyState::SafeHold, None) => {
                self.enter(SafetyState::Aligning, None, i.now_s);
            }
            _ => {}
        }
        // The session's data-age bound: the largest age seen while first aligning.
        if self.state == SafetyState::Aligning
            && let Some(age) = i.data_age_s
        {
            let until = *self
                .measure_until_s
                .get_or_insert(i.now_s + self.limits.align_s);
            if i.now_s < until {
                self.age_baseline_s = self.age_baseline_s.max(age);
            }
        }
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fresh, young (10 ms old) data that arrived at `last_arrival_s`.
    fn inputs(now_s: f64, last_arrival_s: Option<f64>) -> SupervisorInputs {
        SupervisorInputs::nominal(now_s, last_arrival_s, Some(0.01))
    }

    /// A supervisor engaged at 0.201 s, its data-age bound measured at 10 ms.
    fn engaged() -> Supervisor {
        let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
        s.start();
        let mut t = 0.0;
        while s.update(&inputs(t, Some(t))) != SafetyState::Engaged {
            t += 0.001;
            assert!(t < 1.0, "never engaged");
        }
        s
    }

    #[test]
    fn start_aligns_then_engages_and_the_watchdog_holds_then_resumes() {
        let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
        assert_eq!(s.update(&inputs(0.0, Some(0.0))), SafetyState::Idle);
        s.start();
        assert_eq!(s.update(&inputs(0.001, Some(0.001))), SafetyState::Aligning);
        assert!((s.ramp(0.101) - 0.5).abs() < 1e-9, "half way through 0.2 s");
        assert_eq!(s.update(&inputs(0.2, Some(0.2))), SafetyState::Aligning);
        assert_eq!(s.update(&inputs(0.201, Some(0.2))), SafetyState::Engaged);
        // Samples stop arriving at 0.3 s: 20 ms later (and not before) the slave holds.
        assert_eq!(s.update(&inputs(0.3199, Some(0.3))), SafetyState::Engaged);
        assert_eq!(s.update(&inputs(0.3201, Some(0.3))), SafetyState::SafeHold);
        assert_eq!(s.reason(), Some(FaultReason::WatchdogExpired));
        assert_eq!(s.ramp(0.33), 0.0);
        // They come back: re-align from zero force.
        assert_eq!(s.update(&inputs(0.5, Some(0.5))), SafetyState::Aligning);
        assert_eq!(s.ramp(0.5), 0.0);
        assert_eq!(s.reason(), None);
        assert_eq!(s.transitions(), 4);
    }

    #[test]
    fn faults_latch_until_acknowledged_and_start_is_needed_again() {
        let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
        s.start();
        s.update(&inputs(0.0, Some(0.0)));
        let over = SupervisorInputs {
            limited_force_n: 1.6,
            ..inputs(0.01, Some(0.01))
        };
        assert_eq!(s.update(&over), SafetyState::Faulted);
        assert_eq!(s.reason(), Some(FaultReason::ForceLimit));
        // The force is gone, the fault stays.
        assert_eq!(s.update(&inputs(0.02, Some(0.02))), SafetyState::Faulted);
        assert!(s.acknowledge(0.03));
        assert_eq!(s.update(&inputs(0.04, Some(0.04))), SafetyState::Idle);
        s.start();
        assert_eq!(s.update(&inputs(0.05, Some(0.05))), SafetyState::Aligning);
    }

    #[test]
    fn every_guard_names_its_reason() {
        let base = inputs(0.0, Some(0.0));
        for (bad, reason) in [
            (
                SupervisorInputs {
                    current_ref_a: f64::NAN,
                    ..base
                },
                FaultReason::NonFinite,
            ),
            (
                SupervisorInputs {
                    position_m: f64::INFINITY,
                    ..base
                },
                FaultReason::NonFinite,
            ),
            (
                SupervisorInputs {
                    e_stop: true,
                    ..base
                },
                FaultReason::EStop,
            ),
            (
                SupervisorInputs {
                    position_m: 0.011,
                    ..base
                },
                FaultReason::PositionLimit,
            ),
            (
                SupervisorInputs {
                    velocity_m_s: -0.2,
                    ..base
                },
                FaultReason::VelocityLimit,
            ),
        ] {
            let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
            assert_eq!(s.update(&bad), SafetyState::Faulted, "{reason:?}");
            assert_eq!(s.reason(), Some(reason));
        }
    }

    #[test]
    fn old_data_holds_and_stays_held_while_it_is_old_then_young_data_realigns() {
        let mut s = engaged();
        // Measured at pairing: 10 ms, plus the 50 ms margin.
        assert!((s.data_age_limit_s(1.0) - 0.06).abs() < 1e-12);
        let at = |t: f64, age: f64| SupervisorInputs::nominal(t, Some(t), Some(age));
        assert_eq!(s.update(&at(1.0, 0.059)), SafetyState::Engaged);
        // Samples keep arriving, but 2 s old: held, and held while they stay old.
        assert_eq!(s.update(&at(1.001, 2.0)), SafetyState::SafeHold);
        assert_eq!(s.reason(), Some(FaultReason::StaleData));
        for k in 0..100 {
            assert_eq!(
                s.update(&at(1.002 + 0.01 * f64::from(k), 2.0)),
                SafetyState::SafeHold
            );
        }
        // Unknown age (no echo yet) is not young either.
        assert_eq!(
            s.update(&SupervisorInputs::nominal(2.5, Some(2.5), None)),
            SafetyState::SafeHold
        );
        // Young again: re-align, then engage.
        assert_eq!(s.update(&at(3.0, 0.012)), SafetyState::Aligning);
        assert_eq!(s.update(&at(3.3, 0.012)), SafetyState::Engaged);
    }

    #[test]
    fn a_configured_round_trip_runs_a_long_delay_and_a_ceiling_bounds_a_measured_one() {
        let limits = SafetyLimits {
            expected_round_trip_s: Some(0.8),
            ..SafetyLimits::default()
        };
        let mut s = Supervisor::new(limits).unwrap();
        s.start();
        let at = |t: f64, age: f64| SupervisorInputs::nominal(t, Some(t), Some(age));
        assert_eq!(s.update(&at(0.0, 0.81)), SafetyState::Aligning);
        assert_eq!(s.update(&at(0.3, 0.82)), SafetyState::Engaged);
        // Unconfigured: a pair that pairs over a 3 s round trip never starts (1 s ceiling).
        let mut s = Supervisor::new(SafetyLimits::default()).unwrap();
        s.start();
        for k in 0..50 {
            let t = 0.01 * f64::from(k);
            assert_eq!(s.update(&at(t, 3.0)), SafetyState::Idle);
        }
    }

    #[test]
    fn a_peer_fault_latches_here_unless_idle_and_blocks_a_start() {
        let mut s = engaged();
        let peer = SupervisorInputs {
            peer_fault: Some(FaultReason::PeerEStop),
            ..inputs(0.5, Some(0.5))
        };
        assert_eq!(s.update(&peer), SafetyState::Faulted);
        assert_eq!(s.reason(), Some(FaultReason::PeerEStop));
        assert!(s.acknowledge(0.6));
        // Idle while the peer still reports its fault: not faulted again, and a start waits.
        s.start();
        for k in 0..10 {
            let t = 0.61 + 0.01 * f64::from(k);
            let still = SupervisorInputs {
                peer_fault: Some(FaultReason::PeerFault),
                ..inputs(t, Some(t))
            };
            assert_eq!(s.update(&still), SafetyState::Idle);
        }
        // The peer is acknowledged: the pending start goes ahead.
        assert_eq!(s.update(&inputs(0.8, Some(0.8))), SafetyState::Aligning);
    }

    #[test]
    fn an_acknowledge_alone_leaves_the_station_idle_until_start() {
        let mut s = engaged();
        let stop = SupervisorInputs {
            e_stop: true,
            ..inputs(0.5, Some(0.5))
        };
        assert_eq!(s.update(&stop), SafetyState::Faulted);
        assert!(s.acknowledge(0.6));
        for k in 0..100 {
            let t = 0.6 + 0.001 * f64::from(k);
            assert_eq!(s.update(&inputs(t, Some(t))), SafetyState::Idle);
        }
        s.start();
        assert_eq!(s.update(&inputs(0.71, Some(0.71))), SafetyState::Aligning);
        // A restored latch comes up faulted.
        let mut r = Supervisor::new(SafetyLimits::default()).unwrap();
        r.latch(FaultReason::EStop, 0.0);
        r.start();
        assert_eq!(r.update(&inputs(0.01, Some(0.01))), SafetyState::Faulted);
        assert_eq!(FaultReason::from_name("e_stop"), Some(FaultReason::EStop));
        assert!(
            FaultReason::ALL
                .iter()
                .all(|r| FaultReason::from_name(r.as_str()) == Some(*r))
        );
    }

    #[test]
    fn a_remote_outside_the_envelope_faults_a_moving_station_and_a_failed_recorder_holds() {
        let mut s = engaged();
        let bad = SupervisorInputs {
            remote_out_of_envelope: true,
            ..inputs(0.5, Some(0.5))
        };
        assert_eq!(s.update(&bad), SafetyState::Faulted);
        assert_eq!(s.reason(), Some(FaultReason::RemoteEnvelope));
        let mut s = engaged();
        let failed = SupervisorInputs {
            recording_failed: true,
            ..inputs(0.5, Some(0.5))
        };
        assert_eq!(s.update(&failed), SafetyState::SafeHold);
        assert_eq!(s.reason(), Some(FaultReason::RecordingFailed));
        assert_eq!(
            s.update(&failed),
            SafetyState::SafeHold,
            "held while it lasts"
        );
        let limits = SafetyLimits {
            on_recording_failure: RecordingFailureAction::Fault,
            ..SafetyLimits::default()
        };
        let mut s = Supervisor::new(limits).unwrap();
        assert_eq!(s.update(&failed), SafetyState::Faulted);
        assert_eq!(s.reason(), Some(FaultReason::RecordingFailed));
    }

    #[test]
    fn unusable_limits_are_refused_by_name() {
        for (limits, field) in [
            (
                SafetyLimits {
                    watchdog_s: 0.5,
                    ..SafetyLimits::default()
                },
                "watchdog_s",
            ),
            (
                SafetyLimits {
                    force_limit_n: 0.0,
                    ..SafetyLimits::default()
                },
                "force_limit_n",
            ),
            (
                SafetyLimits {
                    position_min_m: 1.0,
                    ..SafetyLimits::default()
                },
                "position_min_m",
            ),
        ] {
            assert_eq!(Supervisor::new(limits).unwrap_err().field, field);
        }
    }

    #[test]
    fn a_channel_that_generates_energy_fast_while_engaged_latches_instability() {
        let with_w = |t: f64, w: f64| SupervisorInputs {
            channel_observer_j: w,
            ..inputs(t, Some(t))
        };
        // Idle and aligning: an observer far below zero is not checked.
        let mut idle = Supervisor::new(SafetyLimits::default()).unwrap();
        assert_eq!(idle.update(&with_w(0.0, -1.0)), SafetyState::Idle);
        let mut s = engaged();
        let t0 = 0.3;
        // Slow generation, 1 mW for 5 s (5 mJ in all): the leaky sum settles near
        // −1 mW · 0.5 s = −0.5 mJ, within the 2 mJ bound.
        let mut w = 0.0;
        for k in 0..5_000 {
            w -= 1e-6;
            assert_eq!(
                s.update(&with_w(t0 + k as f64 * 1e-3, w)),
                SafetyState::Engaged,
                "slow generation tripped at {k} ms: {}",
                s.channel_generated_j()
            );
        }
        assert!(
            (s.channel_generated_j() + 0.5e-3).abs() < 0.02e-3,
            "{}",
            s.channel_generated_j()
        );
        // Energy coming back is not credited beyond zero.
        s.update(&with_w(t0 + 5.0, w + 1.0));
        assert_eq!(s.channel_generated_j(), 0.0);
        w += 1.0;
        // Fast generation, 20 mW: 2 mJ within about 0.1 s.
        let mut k = 0;
        while s.state() == SafetyState::Engaged {
            k += 1;
            w -= 20e-6;
            s.update(&with_w(t0 + 5.0 + k as f64 * 1e-3, w));
            assert!(k < 200, "never tripped");
        }
        assert_eq!(s.state(), SafetyState::Faulted);
        assert_eq!(s.reason(), Some(FaultReason::Instability));
        assert!((100..=120).contains(&k), "tripped after {k} ms");
        assert_eq!(
            FaultReason::from_name("instability"),
            Some(FaultReason::Instability)
        );
        // Switched off, nothing trips.
        let mut off = Supervisor::new(SafetyLimits {
            instability: InstabilityCheck {
                enabled: false,
                ..InstabilityCheck::default()
            },
            ..SafetyLimits::default()
        })
        .unwrap();
        off.start();
        let mut t = 0.001;
        while off.update(&with_w(t, 0.0)) != SafetyState::Engaged {
            t += 0.001;
        }
        assert_eq!(off.update(&with_w(t + 0.001, -1.0)), SafetyState::Engaged);
        // Bounds that cannot work are refused by name.
        for (check, field) in [
            (
                InstabilityCheck {
                    energy_j: 0.0,
                    ..InstabilityCheck::default()
                },
                "instability.energy_j",
            ),
            (
                InstabilityCheck {
                    window_s: f64::NAN,
                    ..InstabilityCheck::default()
                },
                "instability.window_s",
            ),
        ] {
            let limits = SafetyLimits {
                instability: check,
                ..SafetyLimits::default()
            };
            assert_eq!(Supervisor::new(limits).unwrap_err().field, field);
        }
    }
}
