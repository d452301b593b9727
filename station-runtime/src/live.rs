//! A live station: the [`StationCore`] on the real-time thread, the link on an I/O thread, a
//! monitor thread for recording, status and logs, and lock-free rings between them.
//!
//! ```text
//!   link thread                   RT thread (run_periodic)            monitor thread
//!   ┌─────────────────────┐ in   ┌─────────────────────────┐ records ┌──────────────────────┐
//!   │ decode samples      │ ───► │ newest ← incoming ring  │ ──────► │ MCAP recording       │
//!   │ handshake, e-stop → │ atom │ core.step(now, newest)  │  ring   │ transitions → log    │
//!   │   atomics           │ ───► │ sample → outgoing ring  │         │ status every 100 ms  │
//!   │ encode, send        │ ◄─── │ record → records ring   │         └──────────┬───────────┘
//!   │ publish status      │ out  └─────────────────────────┘                    │ channel
//!   └─────────────────────┘ ◄───────────────────────────────────────────────────┘
//! ```
//!
//! The control thread never touches the network, a file, a lock, a log or the allocator: it
//! pops decoded samples, reads atomics (session, e-stop, acknowledge) and pushes its sample and
//! its [`PeriodRecord`] (full rings drop and count, they never block). The link thread owns the
//! transport (and an [`Impaired`] wrapper when the trial injects a network profile), runs the
//! [`Handshake`] and polls every half packet interval. The monitor thread writes every period to
//! the recording, flushing at least every [`FLUSH_INTERVAL`], logs each safety transition and
//! hands the link thread a status document every [`STATUS_INTERVAL`].
//!
//! ## Safety authority
//! (`docs/safety.md` has the rules and their tests.) Stop is open: an e-stop from this site's
//! operator (signed or not) or from the peer, and a fault the peer reports (its samples'
//! `FAULT` flag, its `Fault` control message), latch here. Resume is the operator's: the link
//! thread takes an acknowledge or a start only from the station's `…/command` key, signed
//! with the site's operator key ([`protocol::operator`]); anything else is refused, logged,
//! counted (`commands_refused`) and recorded on the `/commands` channel with its origin. An
//! acknowledge leaves the station idle; only the operator's start, or the first pairing of a
//! process that did not come up latched, starts it. Every change of the latch is persisted by
//! the link thread ([`crate::latch`]), and one of this station's own goes to the peer as a
//! reliable `Fault` message. Sequence numbers pass a [`SequenceTracker`] first: loss as RTP
//! counts it, forged jumps refused. A recording that fails is a safety event
//! ([`RecordingFailureAction`]), not the end of the monitor thread.
//!
//! ## Samples go in packets
//! The control thread produces a sample every period; the link thread sends them grouped,
//! [`LiveOptions::samples_per_packet`] to a transport message (`[link] packet_interval_ms`,
//! default 1 ms: ten 10 kHz samples per Zenoh put, as one [`protocol::encode_batch`]). The
//! receiving control thread plays a packet out one sample a period (`samples_to_play`, from
//! its own `[link]` setting, which both stations of a trial share), so the 4-channel law sees
//! the remote state move every period behind a steady lag rather than jump ten periods once a
//! millisecond; it skips none, so a `cdob` slave's playout gets every reference. Why: Zenoh
//! pays per message (routing, a queue hand-off between threads, a syscall), and one sample per
//! put cost the link and Zenoh threads most of a core each on two cores (`docs/performance.md`,
//! "Samples per packet", has the measurements). The cost is latency: a sample waits up to one
//! interval to be sent and half of one to be taken (0.45 + 0.25 ms on average at 10 kHz),
//! against the 10–400 ms the trials inject.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use control_core::bilateral::Role;
use protocol::clock::MonotonicClock;
use protocol::impair::ImpairmentProfile;
use protocol::impaired::Impaired;
use protocol::operator::{CommandError, CommandVerifier, ReceivedCommand};
use protocol::sequence::{JumpBound, SeqVerdict, SequenceTracker};
use protocol::status::{
    LinkStatus, LoopStatus, MAX_TRACE_POINTS, RecorderStatus, StationStatus, TRACE_RATE_HZ,
    TracePoint, TrackingStatus,
};
use protocol::supervision::Supervision;
use protocol::{
    ControlCommand, ControlMessage, Expect, Frame, Heartbeat, Hello, Link, Message, RejectReason,
    Sample, decode_into,
};
use recording::record::RecordingMetadata;
use recording::record::{CommandEvent, PeriodRecord, TransitionEvent};
use recording::writer::{FLUSH_INTERVAL, RecordingWriter};
use serde::Serialize;

use crate::core::{PeriodOutput, StationCore};
use crate::handshake::{Handshake, HandshakeEvent, reason_name};
use crate::histogram::DurationHistogram;
use crate::periodic::{
    self, Flow, FlushPolicy, PeriodicTask, RecordRing, RecordSink, RunSpec, StopRequest,
};
use crate::rt::{LoopTiming, PeriodClock, RealtimeConfig};
use crate::supervisor::{FaultReason, RecordingFailureAction, SafetyState};
use control_core::device::Device;

/// The link thread's shortest poll of its transport (µs): it polls every half packet
/// interval (`SamplePacker::poll_interval`, 500 µs by default), never faster than this.
/// Polling every 50 µs, its 20 000 wake-ups a second were most of its cost on the VM.
pub const LINK_POLL_US: u64 = 100;
/// How long a station whose recording failed holds before it ends the trial (s), under
/// [`RecordingFailureAction::HoldAndEnd`]: long enough for several status documents and the
/// peer's watchdog to see the hold.
pub const RECORDING_FAILURE_HOLD_S: f64 = 1.0;
/// How often the station publishes its status.
pub const STATUS_INTERVAL: Duration = Duration::from_millis(100);
/// Samples buffered in each direction between the link and control threads.
const RING_CAPACITY: usize = 1024;
/// Command events buffered between the link and monitor threads (a flood beyond is not
/// logged, but still counted).
const COMMAND_LOG_CAPACITY: usize = 256;
/// Periods buffered between the control and monitor threads: 13 s at 10 kHz,
/// so an ordinary-priority monitor thread starved by a busy desktop does not lose periods (a
/// browser starting on the same two cores overflowed 3.3 s).
const RECORD_RING_CAPACITY: usize = 131_072;

/// Where a live run records.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingTarget {
    /// The MCAP file to create.
    pub path: PathBuf,
    /// Resolved scenario and config, impairment, versions, clocks.
    pub metadata: RecordingMetadata,
}

/// A live run.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// The control thread.
    pub realtime: RealtimeConfig,
    /// How long to run (s).
    pub seconds: f64,
    /// Injected on this station's receiving side (none when default).
    pub impairment: ImpairmentProfile,
    /// What this station announces in the handshake.
    pub hello: Hello,
    /// The trial's name (for status).
    pub trial: String,
    /// The compensation's name (for status).
    pub compensation: &'static str,
    /// Where to record, if anywhere.
    pub recording: Option<RecordingTarget>,
    /// Set from outside (a signal handler) to end the run early, cleanly.
    pub stop: StopRequest,
    /// Samples per transport message (module docs, "Samples go in packets"), 1 to
    /// [`protocol::MAX_BATCH_FRAMES`].
    pub samples_per_packet: usize,
    /// Where this station's latched fault persists across restarts (module docs, "Safety
    /// authority"); nowhere when `None`.
    pub safety_state: Option<PathBuf>,
    /// This site's operator key file ([`protocol::operator`]), created if missing; without
    /// one, every operator command is unsigned to this station and only e-stops are taken.
    pub operator_key: Option<PathBuf>,
}

/// Lateness and step-time figures (µs) of the control loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingSummary {
    /// Periods run.
    pub periods: u64,
    /// Median start lateness.
    pub lateness_p50_us: f64,
    /// 99th percentile lateness.
    pub lateness_p99_us: f64,
    /// 99.9th percentile lateness.
    pub lateness_p999_us: f64,
    /// Largest lateness.
    pub lateness_max_us: f64,
    /// 99th percentile of the body's duration.
    pub step_p99_us: f64,
    /// Bodies that ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped.
    pub missed: u64,
    /// Fraction of deadlines missed or overrun.
    pub missed_fraction: f64,
}

impl From<&LoopTiming> for TimingSummary {
    fn from(t: &LoopTiming) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        let periods = t.step.count();
        Self {
            periods,
            lateness_p50_us: us(t.lateness.quantile_ns(0.5)),
            lateness_p99_us: us(t.lateness.quantile_ns(0.99)),
            lateness_p999_us: us(t.lateness.quantile_ns(0.999)),
            lateness_max_us: us(t.lateness.max_ns()),
            step_p99_us: us(t.step.quantile_ns(0.99)),
            overruns: t.overruns,
            missed: t.missed,
            missed_fraction: (t.overruns + t.missed) as f64 / (periods + t.missed).max(1) as f64,
        }
    }
}

/// What a live run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveSummary {
    /// `master` or `slave`.
    pub role: &'static str,
    /// Control-loop timing.
    pub timing: TimingSummary,
    /// Final supervisor state.
    pub state: SafetyState,
    /// Its reason, if not running normally.
    pub reason: Option<FaultReason>,
    /// Handshake sessions (1 for a trial without restarts).
    pub sessions: u32,
    /// Safety transitions seen.
    pub transitions: u64,
    /// Periods spent engaged.
    pub engaged_periods: u64,
    /// RMS of `q_m − α q_s` as this station saw it while engaged (m): local position against the
    /// remote state the law used.
    pub position_rms_error_seen_m: f64,
    /// Largest |force estimate| while engaged (N).
    pub peak_force_n: f64,
    /// Largest true tip force of a simulated slave over the whole run (N).
    pub peak_contact_force_n: Option<f64>,
    /// The network two-port observer's lowest value at this end over the run (J, at most 0).
    pub channel_energy_min_j: f64,
    /// Median round trip measured on the echoes (µs).
    pub rtt_p50_us: Option<f64>,
    /// Samples sent to the link.
    pub samples_sent: u64,
    /// Samples received (after impairment) and decoded.
    pub samples_received: u64,
    /// Frames refused: sample, control or command frames that did not decode (or were not what
    /// their key carries), and oversized ones the transport dropped on arrival.
    pub frames_rejected: u64,
    /// Samples dropped because a ring between the threads was full.
    pub ring_drops: u64,
    /// The recording written, if any.
    pub recording: Option<PathBuf>,
    /// Periods written to it.
    pub periods_recorded: u64,
    /// Periods lost because the recorder's ring was full (0 in a healthy run).
    pub recorder_overflows: u64,
    /// Why the recording failed, if it did (the station then held: `recording_failed`).
    pub recording_error: Option<String>,
    /// Commands refused: a peer's acknowledge or start, or an unauthenticated operator one.
    pub commands_refused: u64,
    /// Remote samples lost, as RTP counts them (expected − received).
    pub samples_lost: u64,
    /// Whether the run was stopped early (a signal) rather than running its `seconds`.
    pub interrupted: bool,
    /// The path this station's samples went out on at the end ([`Link::sample_path`]:
    /// `shm`, `datagram`, `zenoh`, or `link` for a one-path transport).
    pub sample_path: &'static str,
}

/// The names [`Link::sample_path`] gives, by the code the link thread stores.
const SAMPLE_PATHS: [&str; 5] = ["link", "zenoh", "datagram", "shm", "other"];

fn sample_path_code(name: &str) -> u8 {
    SAMPLE_PATHS
        .iter()
        .position(|p| *p == name)
        .unwrap_or(SAMPLE_PATHS.len() - 1) as u8
}

/// A live run failed.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The link could not be opened.
    #[error("opening the link: {0}")]
    Link(String),
    /// The impairment profile was refused.
    #[error("impairment: {0}")]
    Impairment(#[from] protocol::impair::ProfileError),
    /// The recording could not be created or written.
    #[error("recording: {0}")]
    Recording(#[from] recording::RecordingError),
    /// The peer refused the handshake.
    #[error("the slave refused this master: {}", reason_name(*.0))]
    Refused(RejectReason),
    /// A thread could not be started or died.
    #[error("{0}")]
    Thread(String),
    /// The operator key could not be read or created.
    #[error("{0}")]
    OperatorKey(String),
}

/// What the threads share: counters and the commands the link thread passes to the loop.
#[derive(Default)]
struct Shared {
    sent: AtomicU64,
    received: AtomicU64,
    /// Samples lost, as RTP counts them (expected − received, [`protocol::sequence`]), over
    /// every session; counted by the link thread as frames arrive.
    lost: AtomicU64,
    rejected: AtomicU64,
    /// Commands refused: a peer's acknowledge or start, or an operator command without valid
    /// proof of the operator's identity.
    commands_refused: AtomicU64,
    /// The peer reported a fault by control message: 0 none, 1 a fault, 2 an e-stop (the
    /// control thread takes it).
    peer_fault: AtomicU8,
    /// This station's latched fault as the control thread last saw it: 0 none, else 1 + its
    /// index in [`FaultReason::ALL`]. The link thread persists each change and tells the peer
    /// of one of this station's own.
    latched: AtomicU8,
    /// The operator asked to start.
    start: AtomicBool,
    /// The recording could not be written (the monitor thread says so).
    recorder_failed: AtomicBool,
    ring_drops: AtomicU64,
    record_overflows: AtomicU64,
    /// Sessions begun (the link thread increments it on each successful handshake).
    session: AtomicU32,
    /// 0, or 1 + the `RejectReason` the peer refused us with.
    refused: AtomicU8,
    e_stop: AtomicBool,
    acknowledge: AtomicBool,
    stop_link: AtomicBool,
    /// The link's sample path ([`SAMPLE_PATHS`] index), as the link thread last saw it.
    sample_path: AtomicU8,
}

fn reject_code(r: RejectReason) -> u8 {
    match r {
        RejectReason::None => 1,
        RejectReason::VersionMismatch => 2,
        RejectReason::DofMismatch => 3,
        RejectReason::RoleConflict => 4,
        RejectReason::ParamsMismatch => 5,
    }
}

fn reject_from_code(c: u8) -> Option<RejectReason> {
    Some(match c {
        1 => RejectReason::None,
        2 => RejectReason::VersionMismatch,
        3 => RejectReason::DofMismatch,
        4 => RejectReason::RoleConflict,
        5 => RejectReason::ParamsMismatch,
        _ => return None,
    })
}

/// How many of the `waiting` samples the control thread hands to the core this period when the
/// peer packs `per_packet` to a message (module docs, "Samples go in packets"): one, plus any
/// beyond the `per_packet − 1` a packet leaves behind, so a packet plays out one sample a
/// period behind the smallest lag that never runs dry, instead of arriving as a 1 kHz
/// staircase; a backlog (after a stall) is handed over at once. With one sample per packet it
/// is every sample waiting.
fn samples_to_play(waiting: usize, per_packet: usize) -> usize {
    if waiting == 0 {
        return 0;
    }
    waiting.saturating_sub(per_packet.max(1) - 1).max(1)
}

/// Groups a station's outgoing sample frames into packets (module docs, "Samples go in
/// packets"): a packet goes when it holds `per_packet` frames, or when its first has waited
/// `max_hold` (a stalled control thread does not hold the others back).
#[derive(Debug)]
struct SamplePacker {
    frames: Vec<Frame>,
    per_packet: usize,
    max_hold: Duration,
    first_at: Option<Instant>,
}

impl SamplePacker {
    fn new(per_packet: usize, period: Duration) -> Self {
        let per_packet = per_packet.clamp(1, protocol::MAX_BATCH_FRAMES);
        Self {
            frames: Vec::with_capacity(per_packet),
            per_packet,
            max_hold: period * per_packet as u32,
            first_at: None,
        }
    }

    /// Adds a frame, sending the packet when it is full; returns the frames sent.
    fn push<L: Link>(&mut self, frame: Frame, now: Instant, link: &mut L) -> usize {
        self.first_at.get_or_insert(now);
        self.frames.push(frame);
        if self.frames.len() >= self.per_packet {
            self.send(link)
        } else {
            0
        }
    }

    /// How long the link thread sleeps between polls: half the packet interval, so that a
    /// packet waits at most half an interval more to be sent or taken.
    fn poll_interval(&self) -> Duration {
        (self.max_hold / 2).max(Duration::from_micros(LINK_POLL_US))
    }

    /// Sends what waited `max_hold`; returns the frames sent.
    fn send_due<L: Link>(&mut self, now: Instant, link: &mut L) -> usize {
        match self.first_at {
            Some(t) if now.duration_since(t) >= self.max_hold => self.send(link),
            _ => 0,
        }
    }

    fn send<L: Link>(&mut self, link: &mut L) -> usize {
        let n = self.frames.len();
        let sent = link.send_samples(&self.frames).is_ok();
        self.frames.clear();
        self.first_at = None;
        if sent { n } else { 0 }
    }
}

/// Who the link thread pairs as, and the bound on the peer's sequence numbers.
struct Peering {
    role: Role,
    hello: Hello,
    jump_bound: JumpBound,
    /// Checks operator commands against this site's key.
    verifier: CommandVerifier,
    /// Every command taken or refused, to the monitor thread's recording.
    commands: mpsc::SyncSender<CommandEvent>,
    /// Where the latch persists ([`crate::latch`]), and the latch the station started with.
    latch_path: Option<PathBuf>,
    initial_latch: Option<FaultReason>,
}

fn latch_code(latched: Option<FaultReason>) -> u8 {
    latched
        .and_then(|r| FaultReason::ALL.iter().position(|a| *a == r))
        .map_or(0, |i| i as u8 + 1)
}

fn latch_from_code(code: u8) -> Option<FaultReason> {
    code.checked_sub(1)
        .and_then(|i| FaultReason::ALL.get(usize::from(i)).copied())
}

/// The link thread's ends of the rings to and from the control thread.
struct LinkRings {
    outgoing: rtrb::Consumer<Sample>,
    incoming: rtrb::Producer<Sample>,
}

/// The link thread's loop: until `stop_link`, forward samples both ways (incoming only while
/// paired), run the handshake, take commands and publish status.
fn pump<L: Link, S: Supervision>(
    mut link: L,
    mut supervision: S,
    Peering {
        role,
        hello,
        jump_bound,
        mut verifier,
        commands,
        latch_path,
        initial_latch,
    }: Peering,
    rings: LinkRings,
    status: &mpsc::Receiver<StationStatus>,
    shared: &Shared,
    mut packer: SamplePacker,
) {
    let LinkRings {
        mut outgoing,
        mut incoming,
    } = rings;
    let name = role.as_str();
    let start = Instant::now();
    let mut handshake = Handshake::new(hello);
    let mut tracker = SequenceTracker::new(jump_bound);
    let mut lost_before = 0;
    let mut last_sent_seq: Option<u32> = None;
    let mut latch_seen = latch_code(initial_latch);
    let mut oversized_seen = 0;
    let mut unopened_seen = 0;
    let mut control_seq = 0u32;
    let mut received = Message::Heartbeat(Heartbeat {
        seq: 0,
        sender_time_ns: 0,
    });
    let send_control = |link: &mut L, m: &Message| {
        if let Err(e) = Frame::encode(1, m).map(|f| link.send_control(&f)) {
            tracing::warn!(station = name, error = %e, "control frame not encoded");
        }
    };
    while !shared.stop_link.load(Ordering::Relaxed) {
        let now = Instant::now();
        let now_s = now.duration_since(start).as_secs_f64();
        let mut sent = 0;
        while let Ok(sample) = outgoing.pop() {
            last_sent_seq = Some(sample.seq);
            // No samples before pairing (module docs of `handshake`).
            if handshake.paired()
                && let Ok(frame) = Frame::encode(1, &Message::Sample(sample))
            {
                sent += packer.push(frame, now, &mut link);
            }
        }
        sent += packer.send_due(now, &mut link);
        shared.sent.fetch_add(sent as u64, Ordering::Relaxed);
        shared
            .sample_path
            .store(sample_path_code(link.sample_path()), Ordering::Relaxed);
        while let Ok(Some(frame)) = link.try_recv_sample() {
            match decode_into(frame.as_slice(), &Expect::ANY, &mut received) {
                Ok(_) => {
                    if let Message::Sample(s) = &received {
                        let age_s = arrival_age_s(s, last_sent_seq, jump_bound.rate_hz);
                        if tracker.accept(s.seq, now_s, age_s) == SeqVerdict::Refused {
                            refuse(shared, name, "sample", &"sequence number out of any window");
                            continue;
                        }
                        shared.received.fetch_add(1, Ordering::Relaxed);
                        shared
                            .lost
                            .store(lost_before + tracker.lost(), Ordering::Relaxed);
                        handshake.on_sample();
                        if handshake.paired() && incoming.push(*s).is_err() {
                            shared.ring_drops.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
                Err(_) => {
                    shared.rejected.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        // Sealed samples this link cannot open: a peer still paired with this station's
        // previous incarnation sends them (module docs of `handshake`).
        let unopened = link.samples_unopened();
        if unopened > unopened_seen {
            unopened_seen = unopened;
            handshake.on_sample();
        }
        while let Ok(Some(frame)) = link.try_recv_control() {
            let message = match protocol::decode(frame.as_slice(), &Expect::ANY) {
                Ok((_, m)) => m,
                Err(e) => {
                    refuse(shared, name, "control", &e);
                    continue;
                }
            };
            if let Message::Control(ControlMessage { command, .. }) = message {
                let _ = commands.try_send(take_peer_command(command, name, shared));
                continue;
            }
            let (reply, event) = handshake.on_message(&message, now_s);
            if let Some(reply) = reply {
                send_control(&mut link, &reply);
            }
            match event {
                Some(HandshakeEvent::Paired { session }) => {
                    tracing::info!(station = name, session, "paired with the peer");
                    // The sample path (shared memory, sealed datagrams) is agreed per pairing.
                    link.on_paired();
                    // A new session's sequence numbers start afresh: the only resync.
                    lost_before += tracker.lost();
                    tracker.reset();
                    shared.session.store(session, Ordering::Release);
                }
                Some(HandshakeEvent::RefusedPeer(r)) => {
                    tracing::error!(
                        station = name,
                        reason = reason_name(r),
                        "refused the peer's hello"
                    );
                }
                Some(HandshakeEvent::RefusedByPeer(r)) => {
                    tracing::error!(
                        station = name,
                        reason = reason_name(r),
                        "the peer refused us"
                    );
                    shared.refused.store(reject_code(r), Ordering::Release);
                }
                None => {}
            }
        }
        // Operator commands: a signed envelope from this site's operator, or a bare `Control`
        // frame (only its e-stop is taken); anything else is refused.
        while let Ok(Some(frame)) = supervision.try_recv_command() {
            let event = match verifier.check(frame.as_slice(), protocol::operator::unix_now_ns()) {
                Ok(ReceivedCommand::Verified { command, origin }) => {
                    take_operator_command(command.command, Some(origin), name, shared)
                }
                Ok(ReceivedCommand::Unsigned(c)) => {
                    take_operator_command(c.command, None, name, shared)
                }
                Err(CommandError::Malformed(why)) => {
                    refuse(shared, name, "command", &why);
                    continue;
                }
                Err(e) => {
                    let n = shared.commands_refused.fetch_add(1, Ordering::Relaxed) + 1;
                    tracing::warn!(station = name, from = "operator", error = %e, refused = n,
                        "command refused");
                    command_event(
                        "operator",
                        "unverified".into(),
                        "unknown",
                        Some(e.to_string()),
                    )
                }
            };
            let _ = commands.try_send(event);
        }
        // Oversized frames the transport refused before queueing them.
        let oversized = link.frames_refused();
        shared
            .rejected
            .fetch_add(oversized.saturating_sub(oversized_seen), Ordering::Relaxed);
        oversized_seen = oversized;
        if let Some(hello) = handshake.poll(now_s) {
            send_control(&mut link, &hello);
        }
        // The latch changed: persist it; a fault of this station's own also goes to the peer,
        // reliably, as well as in every sample's flags. (Re-pairing needs no resend: the
        // flags carry it.)
        let latch = shared.latched.load(Ordering::Acquire);
        if latch != latch_seen {
            latch_seen = latch;
            let reason = latch_from_code(latch);
            if let Some(path) = &latch_path
                && let Err(e) = crate::latch::store(path, reason)
            {
                tracing::error!(station = name, error = %e, "safety latch not persisted");
            }
            if let Some(r) = reason
                && !r.from_peer()
                && handshake.paired()
            {
                let seq = control_seq;
                control_seq = control_seq.wrapping_add(1);
                let e_stop = r == FaultReason::EStop;
                send_control(
                    &mut link,
                    &Message::Control(ControlMessage {
                        seq,
                        command: ControlCommand::Fault { e_stop },
                    }),
                );
                tracing::warn!(
                    station = name,
                    reason = r.as_str(),
                    "fault sent to the peer"
                );
            }
        }
        while let Ok(s) = status.try_recv() {
            if let Err(e) = supervision.publish_status(&s) {
                tracing::warn!(station = name, error = %e, "status not published");
            }
        }
        std::thread::sleep(packer.poll_interval());
    }
}

/// Counts a refused control or command frame, logging the 1st, 2nd, 4th, 8th… so that a
/// sender flooding garbage cannot flood the log too.
fn refuse(shared: &Shared, station: &str, key: &str, why: &dyn std::fmt::Display) {
    let n = shared.rejected.fetch_add(1, Ordering::Relaxed) + 1;
    if n.is_power_of_two() {
        tracing::warn!(station, key, error = %why, refused = n, "frame refused");
    }
}

/// The age bound of a sample at its arrival (s, [`crate::supervisor`] module docs), from the
/// newest of this station's sequence numbers sent and the sample's echo; `None` before the
/// peer echoes.
fn arrival_age_s(s: &Sample, last_sent_seq: Option<u32>, rate_hz: f64) -> Option<f64> {
    if !s.flags.contains(protocol::SafetyFlags::ECHO) {
        return None;
    }
    let periods = last_sent_seq?.wrapping_sub(s.echo_seq);
    (periods < u32::MAX / 2)
        .then(|| (f64::from(periods) / rate_hz - f64::from(s.echo_hold_ns) * 1e-9).max(0.0))
}

/// A command's name in the command log.
fn command_name(command: &ControlCommand) -> &'static str {
    match command {
        ControlCommand::Start => "start",
        ControlCommand::Stop => "stop",
        ControlCommand::EStop => "e_stop",
        ControlCommand::AcknowledgeFault => "acknowledge",
        ControlCommand::SetParameter { .. } => "set_parameter",
        ControlCommand::Fault { e_stop: true } => "peer_e_stop",
        ControlCommand::Fault { e_stop: false } => "fault",
    }
}

/// The log entry of a command taken (`refused_because: None`) or refused.
fn command_event(
    channel: &'static str,
    origin: String,
    command: &'static str,
    refused_because: Option<String>,
) -> CommandEvent {
    CommandEvent {
        time_ns: crate::rt::monotonic_ns(),
        channel,
        origin,
        command,
        accepted: refused_because.is_none(),
        refused_because,
    }
}

/// Applies a command from the peer station's control channel. Stop is open to the peer: an
/// e-stop or a fault it reports latches here ([`FaultReason::PeerEStop`],
/// [`FaultReason::PeerFault`]). Resume is not: a peer's acknowledge, start or anything else
/// is refused, logged and counted.
fn take_peer_command(command: ControlCommand, name: &'static str, shared: &Shared) -> CommandEvent {
    let what = command_name(&command);
    let refused = match command {
        ControlCommand::EStop | ControlCommand::Fault { e_stop: true } => {
            tracing::warn!(
                station = name,
                from = "peer",
                "e-stop received from the peer"
            );
            shared.peer_fault.store(2, Ordering::Release);
            None
        }
        ControlCommand::Fault { e_stop: false } => {
            tracing::warn!(
                station = name,
                from = "peer",
                "fault received from the peer"
            );
            shared.peer_fault.fetch_max(1, Ordering::AcqRel);
            None
        }
        _ => {
            let n = shared.commands_refused.fetch_add(1, Ordering::Relaxed) + 1;
            tracing::warn!(
                station = name,
                from = "peer",
                command = what,
                refused = n,
                "command refused: only this site's operator may resume or start"
            );
            Some("only this site's operator may resume or start a station".to_owned())
        }
    };
    command_event("peer", "peer".into(), what, refused)
}

/// Applies a command from this site's operator (`origin`, from a verified signature; `None`
/// for an unsigned one): e-stop latches through the supervisor, from anyone; acknowledge
/// clears the e-stop and the latched fault (the station stays idle) and start engages an idle
/// station, from the operator only. A `Fault` is the peer's word, not an operator's.
fn take_operator_command(
    command: ControlCommand,
    origin: Option<String>,
    name: &'static str,
    shared: &Shared,
) -> CommandEvent {
    let what = command_name(&command);
    let signed = origin.is_some();
    let refused = match command {
        ControlCommand::EStop => {
            tracing::warn!(station = name, from = "operator", signed, "e-stop received");
            shared.e_stop.store(true, Ordering::Release);
            None
        }
        ControlCommand::AcknowledgeFault | ControlCommand::Start if !signed => {
            Some("no proof of this site's operator: only an e-stop is taken unsigned".to_owned())
        }
        ControlCommand::AcknowledgeFault => {
            tracing::info!(
                station = name,
                from = "operator",
                "fault acknowledgement received"
            );
            shared.e_stop.store(false, Ordering::Release);
            shared.acknowledge.store(true, Ordering::Release);
            None
        }
        ControlCommand::Start => {
            tracing::info!(station = name, from = "operator", "start received");
            shared.start.store(true, Ordering::Release);
            None
        }
        _ => Some("not an operator command".to_owned()),
    };
    if let Some(why) = &refused {
        let n = shared.commands_refused.fetch_add(1, Ordering::Relaxed) + 1;
        tracing::warn!(
            station = name,
            from = "operator",
            command = what,
            refused = n,
            why = why.as_str(),
            "command refused"
        );
    }
    command_event(
        "operator",
        origin.unwrap_or_else(|| "unsigned".into()),
        what,
        refused,
    )
}

/// The per-period record the control thread hands the monitor.
fn period_record(
    clock: &crate::rt::PeriodClock,
    out: &PeriodOutput,
    reason: Option<FaultReason>,
    truth: control_core::device::SimulatedTruth,
) -> PeriodRecord {
    PeriodRecord {
        time_ns: clock.monotonic_ns,
        period: clock.index,
        lateness_ns: clock.lateness_ns,
        state: out.state.as_str(),
        reason: reason.map(FaultReason::as_str),
        position_m: out.local.position_m[0],
        velocity_m_s: out.local.velocity_m_s[0],
        force_n: out.local.force_n[0],
        remote_seq: out.remote.map(|r| r.seq),
        remote_age_s: out.remote.map(|r| r.age_s),
        data_age_s: out.data_age_s,
        received_position_m: out.remote.map(|r| r.position_m),
        remote_position_m: out.remote_used.position_m[0],
        remote_velocity_m_s: out.remote_used.velocity_m_s[0],
        remote_force_n: out.remote_used.force_n[0],
        acceleration_ref_m_s2: out.acceleration_ref_m_s2,
        current_a: out.current_a,
        rtt_s: out.rtt_s,
        cdob_round_trip_ticks: out.cdob_round_trip_ticks,
        passivity_observer_j: out.passivity.observer_j,
        passivity_damping_n_s_m: out.passivity.damping_n_s_m,
        channel_observer_j: out.channel_observer_j,
        true_position_m: truth.position_m,
        contact_force_n: truth.contact_force_n,
    }
}

/// What the monitor thread accumulates from the records.
struct Monitor {
    role: Role,
    alpha: f64,
    trial: String,
    compensation: &'static str,
    impairment: Option<ImpairmentProfile>,
    writer: Option<RecordingWriter>,
    last: Option<PeriodRecord>,
    transitions: u64,
    engaged: u64,
    err_sq: f64,
    peak_force_n: f64,
    peak_contact_n: Option<f64>,
    /// The lowest network-port observer since the start (J).
    channel_min_j: f64,
    rtt: DurationHistogram,
    // The status interval's figures.
    window_lateness: DurationHistogram,
    window_err_sq: f64,
    window_n: u64,
    window_peak_n: f64,
    window_start: Option<(u64, u64)>,
    late_periods: u64,
    period_ns: u64,
    /// Every how many periods a trace point is taken, and the points of this interval.
    trace_every: u64,
    trace: Vec<TracePoint>,
    /// The recording that failed, why, and the periods written before.
    failed: Option<(PathBuf, String, u64)>,
}

impl Monitor {
    /// The recording failed: a safety event ([`FaultReason::RecordingFailed`]), not a silent
    /// end of this thread. The writer is dropped (what it flushed stays readable); status and
    /// transition logs go on.
    fn recording_failed(&mut self, e: &recording::RecordingError) {
        if let Some(w) = self.writer.take() {
            tracing::error!(station = self.role.as_str(), file = %w.path().display(),
                error = %e, "recording failed: holding the station");
            self.failed = Some((w.path().to_owned(), e.to_string(), w.counts().periods));
        }
    }

    /// Writes the link counters to the recording (the `/link` channel).
    fn record_link(&mut self, shared: &Shared) {
        let (Some(w), Some(last)) = (self.writer.as_mut(), self.last) else {
            return;
        };
        let link = recording::record::LinkRecord {
            time_ns: last.time_ns,
            samples_sent: shared.sent.load(Ordering::Relaxed),
            samples_received: shared.received.load(Ordering::Relaxed),
            samples_lost: shared.lost.load(Ordering::Relaxed),
            frames_rejected: shared.rejected.load(Ordering::Relaxed),
            commands_refused: shared.commands_refused.load(Ordering::Relaxed),
        };
        if let Err(e) = w.write_link(&link) {
            self.recording_failed(&e);
        }
    }

    fn record(&mut self, r: &PeriodRecord) {
        if let Some(w) = self.writer.as_mut()
            && let Err(e) = w.write_period(r)
        {
            self.recording_failed(&e);
        }
        if let Some(prev) = self.last
            && (prev.state != r.state || prev.reason != r.reason)
        {
            self.transitions += 1;
            let event = TransitionEvent {
                time_ns: r.time_ns,
                period: r.period,
                from: prev.state,
                to: r.state,
                reason: r.reason,
            };
            let station = self.role.as_str();
            if r.reason.is_some() {
                tracing::warn!(
                    station,
                    from = prev.state,
                    to = r.state,
                    reason = r.reason.unwrap_or("none"),
                    period = r.period,
                    "safety transition"
                );
            } else {
                tracing::info!(
                    station,
                    from = prev.state,
                    to = r.state,
                    period = r.period,
                    "safety transition"
                );
            }
            if let Some(w) = self.writer.as_mut()
                && let Err(e) = w.write_event(&event)
            {
                self.recording_failed(&e);
            }
        }
        let err = match self.role {
            Role::Master => r.position_m - self.alpha * r.remote_position_m,
            Role::Slave => r.remote_position_m - self.alpha * r.position_m,
        };
        if r.state == SafetyState::Engaged.as_str() {
            self.engaged += 1;
            self.err_sq += err * err;
            self.peak_force_n = self.peak_force_n.max(r.force_n.abs());
        }
        if let Some(f) = r.contact_force_n {
            self.peak_contact_n = Some(self.peak_contact_n.unwrap_or(0.0).max(f.abs()));
        }
        if let Some(rtt) = r.rtt_s
            && self.last.and_then(|p| p.rtt_s) != Some(rtt)
        {
            self.rtt.record((rtt * 1e9) as u64);
        }
        self.window_lateness.record(r.lateness_ns);
        if r.lateness_ns >= self.period_ns {
            self.late_periods += 1;
        }
        if r.period.is_multiple_of(self.trace_every) && self.trace.len() < MAX_TRACE_POINTS {
            self.trace.push(TracePoint {
                time_ns: r.time_ns,
                position_m: r.position_m,
                remote_position_m: r.remote_position_m,
                force_n: r.force_n,
                remote_force_n: r.remote_force_n,
            });
        }
        self.window_err_sq += err * err;
        self.window_n += 1;
        self.window_peak_n = self.window_peak_n.max(r.force_n.abs());
        self.channel_min_j = self.channel_min_j.min(r.channel_observer_j);
        if self.window_start.is_none() {
            self.window_start = Some((r.time_ns, r.period));
        }
        self.last = Some(*r);
    }

    fn status(&mut self, shared: &Shared, sessions: u32, lag: u64) -> Option<StationStatus> {
        let last = self.last?;
        let us = |ns: u64| ns as f64 / 1e3;
        let rate_hz = match self.window_start {
            Some((t0, p0)) if last.time_ns > t0 => {
                (last.period - p0) as f64 / ((last.time_ns - t0) as f64 * 1e-9)
            }
            _ => 0.0,
        };
        let status = StationStatus {
            schema: protocol::status::STATUS_SCHEMA,
            trial: self.trial.clone(),
            role: self.role,
            state: last.state.into(),
            fault: last.reason.map(str::to_owned),
            time_ns: last.time_ns,
            compensation: self.compensation.into(),
            sessions,
            timing: LoopStatus {
                rate_hz,
                periods: last.period + 1,
                lateness_p50_us: us(self.window_lateness.quantile_ns(0.5)),
                lateness_p99_us: us(self.window_lateness.quantile_ns(0.99)),
                lateness_max_us: us(self.window_lateness.max_ns()),
                late_periods: self.late_periods,
            },
            link: LinkStatus {
                rtt_us: last.rtt_s.map(|s| s * 1e6),
                one_way_delay_us: last.rtt_s.map(|s| s * 0.5e6),
                remote_age_us: last.remote_age_s.map(|s| s * 1e6),
                samples_sent: shared.sent.load(Ordering::Relaxed),
                samples_received: shared.received.load(Ordering::Relaxed),
                samples_lost: shared.lost.load(Ordering::Relaxed),
                frames_rejected: shared.rejected.load(Ordering::Relaxed),
                commands_refused: shared.commands_refused.load(Ordering::Relaxed),
            },
            tracking: TrackingStatus {
                position_rms_error_m: (self.window_err_sq / self.window_n.max(1) as f64).sqrt(),
                force_n: last.force_n,
                remote_force_n: last.remote_force_n,
                peak_force_n: self.window_peak_n,
                passivity_observer_j: last.passivity_observer_j,
                channel_observer_j: last.channel_observer_j,
                channel_energy_min_j: self.channel_min_j,
            },
            recorder: match (&self.writer, &self.failed) {
                (Some(w), _) => Some(RecorderStatus {
                    file: w.path().display().to_string(),
                    periods_written: w.counts().periods,
                    overflows: shared.record_overflows.load(Ordering::Relaxed),
                    lag_periods: lag,
                    error: None,
                }),
                (None, Some((path, error, periods))) => Some(RecorderStatus {
                    file: path.display().to_string(),
                    periods_written: *periods,
                    overflows: shared.record_overflows.load(Ordering::Relaxed),
                    lag_periods: lag,
                    error: Some(error.clone()),
                }),
                (None, None) => None,
            },
            impairment: self.impairment.clone(),
            trace: std::mem::replace(&mut self.trace, Vec::with_capacity(MAX_TRACE_POINTS)),
        };
        self.window_lateness.reset();
        self.window_err_sq = 0.0;
        self.window_n = 0;
        self.window_peak_n = 0.0;
        self.window_start = None;
        Some(status)
    }
}

/// The station's period as the periodic runner's task: commands and session changes from the
/// link and monitor threads (atomics), the newest samples from the link's ring, the core, the
/// outgoing sample to the link's ring and the period's record to the monitor.
struct TeleopTask<D> {
    core: StationCore<D>,
    out_tx: rtrb::Producer<Sample>,
    in_rx: rtrb::Consumer<Sample>,
    shared: Arc<Shared>,
    per_packet: usize,
    session: u32,
    last: (SafetyState, Option<FaultReason>),
    auto_start: bool,
    recording_failed_at: Option<f64>,
    end_on_recording_failure: bool,
}

impl<D: Device + Send + 'static> PeriodicTask for TeleopTask<D> {
    type Record = PeriodRecord;

    fn period(&mut self, c: &PeriodClock, records: &mut RecordRing<PeriodRecord>) -> Flow {
        let mut flow = Flow::Continue;
        if self.shared.refused.load(Ordering::Acquire) != 0 {
            flow = Flow::Stop;
        }
        let now_session = self.shared.session.load(Ordering::Acquire);
        if now_session != self.session {
            self.session = now_session;
            while self.in_rx.pop().is_ok() {}
            self.core.begin_session();
            if std::mem::take(&mut self.auto_start) {
                self.core.supervisor().start();
            }
        }
        // A packet's samples one a period (`samples_to_play`); none is skipped: a
        // `cdob` slave's playout needs each reference.
        for _ in 0..samples_to_play(self.in_rx.slots(), self.per_packet) {
            if let Ok(s) = self.in_rx.pop() {
                self.core.receive(c.now_s, &s);
            }
        }
        if self.shared.acknowledge.swap(false, Ordering::AcqRel) {
            self.core.supervisor().acknowledge(c.now_s);
            self.auto_start = false;
        }
        if self.shared.start.swap(false, Ordering::AcqRel) {
            self.core.supervisor().start();
        }
        match self.shared.peer_fault.swap(0, Ordering::AcqRel) {
            0 => {}
            code => self.core.peer_reported_fault(code == 2),
        }
        if self.shared.recorder_failed.load(Ordering::Acquire) {
            self.core.set_recording_failed(true);
            let since = *self.recording_failed_at.get_or_insert(c.now_s);
            // Hold long enough for the status and the peer to show it, then end.
            if self.end_on_recording_failure && c.now_s - since >= RECORDING_FAILURE_HOLD_S {
                flow = Flow::Stop;
            }
        }
        let e_stop = self.shared.e_stop.load(Ordering::Acquire);
        let out = self.core.step(c.now_s, None, e_stop);
        if self.out_tx.push(out.sample).is_err() {
            self.shared.ring_drops.fetch_add(1, Ordering::Relaxed);
        }
        let reason = self.core.supervisor().reason();
        let latched = (out.state == SafetyState::Faulted)
            .then_some(reason)
            .flatten();
        self.shared
            .latched
            .store(latch_code(latched), Ordering::Release);
        self.last = (out.state, reason);
        let truth = self.core.device().simulated_truth();
        if !records.push(period_record(c, &out, reason, truth)) {
            self.shared.record_overflows.fetch_add(1, Ordering::Relaxed);
        }
        flow
    }
}

/// The monitor as the periodic runner's sink: every period's record written, the commands
/// logged, the status published every [`STATUS_INTERVAL`]; a recording that fails raises
/// `recorder_failed` for the control thread and the monitor goes on.
struct MonitorSink {
    monitor: Monitor,
    commands: mpsc::Receiver<CommandEvent>,
    status_tx: mpsc::SyncSender<StationStatus>,
    shared: Arc<Shared>,
    last_status: Instant,
}

impl RecordSink<PeriodRecord> for MonitorSink {
    fn write(&mut self, r: PeriodRecord) {
        self.monitor.record(&r);
    }

    fn flush(&mut self) {
        if let Some(w) = self.monitor.writer.as_mut()
            && let Err(e) = w.flush()
        {
            self.monitor.recording_failed(&e);
        }
    }

    fn idle(&mut self, backlog: usize) {
        while let Ok(c) = self.commands.try_recv() {
            if let Some(w) = self.monitor.writer.as_mut()
                && let Err(e) = w.write_command(&c)
            {
                self.monitor.recording_failed(&e);
            }
        }
        if self.monitor.failed.is_some() {
            self.shared.recorder_failed.store(true, Ordering::Release);
        }
        if self.last_status.elapsed() >= STATUS_INTERVAL {
            let sessions = self.shared.session.load(Ordering::Relaxed);
            self.monitor.record_link(&self.shared);
            if let Some(s) = self.monitor.status(&self.shared, sessions, backlog as u64) {
                // A full channel means the link thread is behind: skip, the next one follows.
                let _ = self.status_tx.try_send(s);
            }
            self.last_status = Instant::now();
        }
    }
}

/// Runs `core` live for `options.seconds` over the peer link and the status and command
/// channel that `open_link` creates (on the link thread, so the transport need not be `Send`).
///
/// # Errors
/// [`LiveError`] when the link or recording cannot be opened, the peer refuses the handshake,
/// or a thread fails.
pub fn run_live<D, L, S, F>(
    role: Role,
    mut core: StationCore<D>,
    open_link: F,
    options: &LiveOptions,
) -> Result<LiveSummary, LiveError>
where
    D: Device + Send + 'static,
    L: Link,
    S: Supervision,
    F: FnOnce() -> Result<(L, S), String> + Send + 'static,
{
    let (out_tx, out_rx) = rtrb::RingBuffer::<Sample>::new(RING_CAPACITY);
    let (in_tx, in_rx) = rtrb::RingBuffer::<Sample>::new(RING_CAPACITY);
    let (status_tx, status_rx) = mpsc::sync_channel::<StationStatus>(4);
    let shared = Arc::new(Shared::default());
    let impairment = options.impairment.clone();
    impairment.validate()?;
    let writer = match &options.recording {
        Some(target) => Some(RecordingWriter::create(&target.path, &target.metadata)?),
        None => None,
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let limits = *core.supervisor().limits();
    let operator_key = match &options.operator_key {
        Some(path) => Some(
            protocol::operator::OperatorKey::read_or_create(path)
                .map_err(|e| LiveError::OperatorKey(e.to_string()))?,
        ),
        None => None,
    };
    let command_key = protocol::keyexpr::TrialName::new(&options.trial)
        .map(|t| {
            protocol::keyexpr::StationKey::new(t, role, protocol::keyexpr::Stream::Command)
                .to_string()
        })
        .map_err(|e| LiveError::Link(format!("trial name: {e}")))?;
    let (commands_tx, commands_rx) = mpsc::sync_channel::<CommandEvent>(COMMAND_LOG_CAPACITY);
    let initial_latch = (core.supervisor().state() == SafetyState::Faulted)
        .then(|| core.supervisor().reason())
        .flatten();
    let peering = Peering {
        role,
        hello: options.hello,
        jump_bound: JumpBound {
            rate_hz: options.realtime.rate_hz,
            max_age_s: limits
                .expected_round_trip_s
                .unwrap_or(0.0)
                .max(limits.max_data_age_s),
            margin_s: limits.seq_jump_margin_s,
        },
        verifier: CommandVerifier::new(
            operator_key,
            command_key,
            protocol::operator::unix_now_ns(),
        ),
        commands: commands_tx,
        latch_path: options.safety_state.clone(),
        initial_latch,
    };
    shared
        .latched
        .store(latch_code(initial_latch), Ordering::Release);
    let io_fifo = options.realtime.io_fifo_priority;
    let packer = SamplePacker::new(
        options.samples_per_packet,
        Duration::from_secs_f64(1.0 / options.realtime.rate_hz),
    );
    let rings = LinkRings {
        outgoing: out_rx,
        incoming: in_tx,
    };
    let link_thread = {
        let shared = shared.clone();
        std::thread::Builder::new()
            .name(format!("{}-link", role.as_str()))
            .spawn(move || {
                if io_fifo > 0
                    && let Err(why) = crate::rt::set_current_thread_fifo(io_fifo)
                {
                    tracing::warn!(station = role.as_str(), why = %why, "link thread: real-time setting not applied");
                }
                match open_link() {
                Ok((link, supervision)) => {
                    let _ = ready_tx.send(Ok(()));
                    if impairment == ImpairmentProfile::default() {
                        pump(link, supervision, peering, rings, &status_rx, &shared, packer);
                    } else {
                        match Impaired::new(link, MonotonicClock::new(), impairment) {
                            Ok(l) => pump(l, supervision, peering, rings, &status_rx, &shared, packer),
                            Err(e) => {
                                let _ = ready_tx.send(Err(e.to_string()));
                            }
                        }
                    }
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }})
            .map_err(|e| LiveError::Thread(format!("starting the link thread: {e}")))?
    };
    ready_rx
        .recv()
        .map_err(|_| LiveError::Thread("the link thread died while opening".into()))?
        .map_err(LiveError::Link)?;

    let monitor = Monitor {
        role,
        alpha: core.scaling().alpha,
        trial: options.trial.clone(),
        compensation: options.compensation,
        impairment: (options.impairment != ImpairmentProfile::default())
            .then(|| options.impairment.clone()),
        writer,
        last: None,
        transitions: 0,
        engaged: 0,
        err_sq: 0.0,
        peak_force_n: 0.0,
        peak_contact_n: None,
        channel_min_j: 0.0,
        rtt: DurationHistogram::new(),
        window_lateness: DurationHistogram::new(),
        window_err_sq: 0.0,
        window_n: 0,
        window_peak_n: 0.0,
        window_start: None,
        late_periods: 0,
        period_ns: (1e9 / options.realtime.rate_hz) as u64,
        trace_every: ((options.realtime.rate_hz / TRACE_RATE_HZ).round() as u64).max(1),
        trace: Vec::with_capacity(MAX_TRACE_POINTS),
        failed: None,
    };
    let sink = MonitorSink {
        monitor,
        commands: commands_rx,
        status_tx,
        shared: shared.clone(),
        last_status: Instant::now(),
    };
    let task = TeleopTask {
        end_on_recording_failure: core.supervisor().limits().on_recording_failure
            == RecordingFailureAction::HoldAndEnd,
        // The first pairing engages by itself, unless the station came up with a latch;
        // after that only the operator's start does (module docs, "Safety authority").
        auto_start: core.supervisor().state() != SafetyState::Faulted,
        core,
        out_tx,
        in_rx,
        shared: shared.clone(),
        per_packet: options.samples_per_packet,
        session: 0,
        last: (SafetyState::Idle, None),
        recording_failed_at: None,
    };
    let spec = RunSpec {
        name: role.as_str().into(),
        realtime: options.realtime.clone(),
        max_periods: Some((options.seconds * options.realtime.rate_hz).round() as u64),
        ring_capacity: RECORD_RING_CAPACITY,
        flush: FlushPolicy {
            every: FLUSH_INTERVAL / 2,
        },
        poll: Duration::from_millis(2),
        recorder_fifo_priority: options.realtime.monitor_fifo_priority,
        stop: options.stop.clone(),
    };
    let run = periodic::run(spec, task, sink);
    shared.stop_link.store(true, Ordering::Relaxed);
    let link = link_thread.join();
    let run = run.map_err(|e| LiveError::Thread(e.to_string()))?;
    let (outcomes, timing, last) = (run.outcomes, run.timing, run.task.last);
    let monitor = run.sink.monitor;
    link.map_err(|_| LiveError::Thread("the link thread panicked".into()))?;
    for o in &outcomes {
        if let Err(why) = &o.result {
            tracing::warn!(
                station = role.as_str(),
                setting = o.setting,
                why = %why,
                "real-time setting not applied"
            );
        }
    }
    if let Some(r) = reject_from_code(shared.refused.load(Ordering::Acquire)) {
        return Err(LiveError::Refused(r));
    }
    let (recording, periods_recorded) = match (monitor.writer, &monitor.failed) {
        (Some(w), _) => {
            let path = w.path().to_owned();
            let counts = w.finish()?;
            (Some(path), counts.periods)
        }
        (None, Some((path, _, periods))) => (Some(path.clone()), *periods),
        (None, None) => (None, 0),
    };
    Ok(LiveSummary {
        role: role.as_str(),
        timing: TimingSummary::from(&timing),
        state: last.0,
        reason: last.1,
        sessions: shared.session.load(Ordering::Acquire),
        transitions: monitor.transitions,
        engaged_periods: monitor.engaged,
        position_rms_error_seen_m: if monitor.engaged == 0 {
            0.0
        } else {
            (monitor.err_sq / monitor.engaged as f64).sqrt()
        },
        peak_force_n: monitor.peak_force_n,
        peak_contact_force_n: monitor.peak_contact_n,
        channel_energy_min_j: monitor.channel_min_j,
        rtt_p50_us: (monitor.rtt.count() > 0).then(|| monitor.rtt.quantile_ns(0.5) as f64 / 1e3),
        samples_sent: shared.sent.load(Ordering::Relaxed),
        samples_received: shared.received.load(Ordering::Relaxed),
        frames_rejected: shared.rejected.load(Ordering::Relaxed),
        ring_drops: shared.ring_drops.load(Ordering::Relaxed),
        recording,
        periods_recorded,
        recorder_overflows: shared.record_overflows.load(Ordering::Relaxed),
        recording_error: monitor.failed.as_ref().map(|f| f.1.clone()),
        commands_refused: shared.commands_refused.load(Ordering::Relaxed),
        samples_lost: shared.lost.load(Ordering::Relaxed),
        interrupted: options.stop.requested(),
        sample_path: SAMPLE_PATHS[usize::from(shared.sample_path.load(Ordering::Relaxed))],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::core::{PassivityConfig, station_pair};

    use crate::compensation::Compensation;
    use crate::handshake::PROTOCOL_VERSION;
    use crate::supervisor::SafetyLimits;
    use control_core::pipeline::Instrument;
    use plant::rig::{RigConfig, RigEnvironment};
    use plant::simulated_device::{SimulatedMaster, SimulatedSlave, simulated_devices};
    use protocol::LinkError;
    use protocol::memory::MemoryLink;
    use protocol::supervision::Unwatched;

    fn hello(role: Role, digest: u64) -> Hello {
        Hello {
            role,
            dof: 1,
            rate_hz: 10_000,
            alpha: 1.0,
            beta: 1.0,
            params_digest: digest,
            protocol_version: PROTOCOL_VERSION,
        }
    }

    fn options(role: Role, digest: u64, seconds: f64, recording: Option<PathBuf>) -> LiveOptions {
        LiveOptions {
            realtime: RealtimeConfig::default(),
            seconds,
            impairment: "delay=5ms".parse().unwrap(),
            hello: hello(role, digest),
            trial: "memory".into(),
            compensation: "none",
            recording: recording.map(|path| RecordingTarget {
                path,
                metadata: RecordingMetadata::new(),
            }),
            stop: StopRequest::default(),
            // The in-memory link carries one frame per message whatever the packing, so
            // packets would only add their wait to the round trip checked below (in CI, with
            // the other tests on both cores, it read 14.7 ms at 10 per packet). Packing is
            // `SamplePacker`'s test's, and the drills' over Zenoh.
            samples_per_packet: 1,
            safety_state: None,
            operator_key: None,
        }
    }

    /// Counts what each `send_samples` call carried.
    #[derive(Default)]
    struct PacketCounter(Vec<usize>);

    impl Link for PacketCounter {
        fn send_sample(&mut self, _: &Frame) -> Result<(), LinkError> {
            self.0.push(1);
            Ok(())
        }
        fn send_samples(&mut self, frames: &[Frame]) -> Result<(), LinkError> {
            self.0.push(frames.len());
            Ok(())
        }
        fn try_recv_sample(&mut self) -> Result<Option<Frame>, LinkError> {
            Ok(None)
        }
        fn send_control(&mut self, _: &Frame) -> Result<(), LinkError> {
            Ok(())
        }
        fn try_recv_control(&mut self) -> Result<Option<Frame>, LinkError> {
            Ok(None)
        }
    }

    #[test]
    fn samples_go_in_full_packets_or_when_the_first_has_waited_its_interval() {
        let frame = Frame::encode(
            1,
            &Message::Heartbeat(Heartbeat {
                seq: 1,
                sender_time_ns: 2,
            }),
        )
        .unwrap();
        let mut link = PacketCounter::default();
        let mut packer = SamplePacker::new(10, Duration::from_micros(100));
        let t0 = Instant::now();
        let sent: usize = (0..25).map(|_| packer.push(frame, t0, &mut link)).sum();
        assert_eq!((sent, &link.0[..]), (20, &[10, 10][..]));
        // The last five wait for the interval (ten periods) from the first of them.
        assert_eq!(
            packer.send_due(t0 + Duration::from_micros(999), &mut link),
            0
        );
        assert_eq!(
            packer.send_due(t0 + Duration::from_micros(1000), &mut link),
            5
        );
        assert_eq!(packer.send_due(t0 + Duration::from_secs(1), &mut link), 0);
        assert_eq!(link.0, [10, 10, 5]);
        assert_eq!(packer.poll_interval(), Duration::from_micros(500));
        // One per packet, and never more than a batch carries.
        assert_eq!(SamplePacker::new(0, Duration::ZERO).per_packet, 1);
        assert_eq!(
            SamplePacker::new(99, Duration::ZERO).per_packet,
            protocol::MAX_BATCH_FRAMES
        );
    }

    #[test]
    fn a_packet_plays_out_one_sample_a_period_and_a_backlog_all_at_once() {
        // Packets of ten arrive every ten periods, at a phase that drifts: the receiver plays
        // one sample every period (no gap, no repeat once it has started) and the queue
        // settles at most one packet deep.
        let (mut waiting, mut played, mut depth_max) = (0usize, Vec::new(), 0usize);
        for period in 0..200 {
            if period % 10 == 3 {
                waiting += 10;
            }
            let n = samples_to_play(waiting, 10);
            waiting -= n;
            played.push(n);
            depth_max = depth_max.max(waiting);
        }
        assert!(played[3..].iter().all(|&n| n == 1), "{played:?}");
        assert!(depth_max <= 9);
        // A stall left 250 waiting: all but nine go at once, then one a period again.
        assert_eq!(samples_to_play(250, 10), 241);
        assert_eq!(samples_to_play(9, 10), 1);
        // One sample per packet: everything waiting, as a link without packets delivers.
        assert_eq!(samples_to_play(3, 1), 3);
        assert_eq!(samples_to_play(0, 10), 0);
        assert_eq!(samples_to_play(4, 0), 4);
    }

    fn cores() -> (StationCore<SimulatedMaster>, StationCore<SimulatedSlave>) {
        let (pipeline, master, slave) = simulated_devices(&RigConfig::thesis(
            Instrument::Forceps,
            RigEnvironment::Soft,
        ))
        .unwrap();
        station_pair(
            pipeline,
            master,
            slave,
            Compensation::None(Default::default()),
            PassivityConfig::default(),
            SafetyLimits::default(),
        )
        .unwrap()
    }

    /// Runs a slave (on its own thread) and a master live over the two links; the master's
    /// result and the slave's summary.
    fn run_pair<LM, SM, LS, SS>(
        master_link: (LM, SM),
        slave_link: (LS, SS),
        master_options: LiveOptions,
        slave_options: LiveOptions,
    ) -> (Result<LiveSummary, LiveError>, LiveSummary)
    where
        LM: Link + Send + 'static,
        SM: Supervision + Send + 'static,
        LS: Link + Send + 'static,
        SS: Supervision + Send + 'static,
    {
        let (master, slave) = cores();
        let slave_run = std::thread::spawn(move || {
            run_live(Role::Slave, slave, move || Ok(slave_link), &slave_options)
        });
        let m = run_live(
            Role::Master,
            master,
            move || Ok(master_link),
            &master_options,
        );
        (m, slave_run.join().unwrap().unwrap())
    }

    #[test]
    fn two_live_stations_pair_engage_and_record_every_period() {
        let (a, b) = MemoryLink::pair(4096);
        let dir = tempfile::tempdir().unwrap();
        let (m, s) = run_pair(
            (a, Unwatched),
            (b, Unwatched),
            options(Role::Master, 7, 0.5, Some(dir.path().join("m.mcap"))),
            options(Role::Slave, 7, 0.5, Some(dir.path().join("s.mcap"))),
        );
        let m = m.unwrap();
        let read = |s: &LiveSummary| {
            recording::read::read_recording(s.recording.as_ref().unwrap()).unwrap()
        };
        let (rm, r) = (read(&m), read(&s));
        // Each sends one sample a period from its pairing on, numbered by its period: the
        // first it sent is the first the other recorded. (A fixed share of the 5 000 periods
        // failed whenever the machine stalled before the pairing: one CI run paired after 689
        // periods behind a 25 ms stall.)
        let first_seen = |by: &recording::read::Recording| {
            by.periods
                .iter()
                .find_map(|p| p["remote_seq"].as_u64())
                .expect("samples from the peer")
        };
        let last_ns =
            |r: &recording::read::Recording| r.periods.last().unwrap()["time_ns"].as_u64().unwrap();
        // The stations start (and so end) a little apart; what one sent after the other
        // stopped is not received.
        let apart = last_ns(&rm).abs_diff(last_ns(&r)) / 100_000 + 1;
        for (who, sender, seen_by, receiver) in [("master", &m, &r, &s), ("slave", &s, &rm, &m)] {
            let first = first_seen(seen_by);
            // One packet (10 samples) may still be waiting in the packer at the end.
            assert!(
                sender.samples_sent + 10 >= 5_000 - first,
                "the {who} sent a sample every period from {first}: {sender:?}"
            );
            // All of it arrives, but what was in flight (5 ms: 50 samples, and a packet) and
            // what came after the receiver stopped.
            assert!(
                receiver.samples_received + 60 + apart >= sender.samples_sent
                    && receiver.samples_lost == 0,
                "{} of the {who}'s {} samples arrived ({apart} periods apart): {receiver:?}",
                receiver.samples_received,
                sender.samples_sent
            );
        }
        for summary in [&m, &s] {
            assert_eq!(summary.timing.periods, 5_000);
            assert_eq!(summary.sessions, 1, "{summary:?}");
            assert!(summary.samples_sent > 0, "{summary:?}");
            assert!(summary.engaged_periods > 0, "{summary:?}");
            assert!(
                summary.transitions >= 2,
                "idle → aligning → engaged: {summary:?}"
            );
            assert_eq!(summary.frames_rejected, 0);
            assert!(
                summary
                    .rtt_p50_us
                    .is_some_and(|r| (10_000.0..12_000.0).contains(&r)),
                "5 ms each way: {summary:?}"
            );
        }
        assert_eq!(s.reason, None, "{s:?}");
        assert_eq!((s.periods_recorded, s.recorder_overflows), (5_000, 0));
        assert!(s.peak_contact_force_n.is_some());
        assert!(r.finished);
        assert_eq!(r.periods.len(), 5_000);
        let to: Vec<&str> = r.events.iter().map(|e| e["to"].as_str().unwrap()).collect();
        assert_eq!(to, ["aligning", "engaged"]);
        for (i, p) in r.periods.iter().enumerate() {
            assert_eq!(p["period"], i as u64);
        }
    }

    #[test]
    fn a_slave_refuses_a_master_with_other_parameters_and_both_say_why() {
        let (a, b) = MemoryLink::pair(4096);
        let (m, s) = run_pair(
            (a, Unwatched),
            (b, Unwatched),
            options(Role::Master, 2, 0.4, None),
            options(Role::Slave, 1, 0.4, None),
        );
        match m {
            Err(LiveError::Refused(RejectReason::ParamsMismatch)) => {}
            other => panic!("expected a refusal, got {other:?}"),
        }
        assert_eq!((s.sessions, s.engaged_periods), (0, 0), "{s:?}");
        assert_eq!(s.state, SafetyState::Idle);
    }

    /// A link that delivers `commands` on the control channel after the given numbers of
    /// polls, as an operator's console or the status service would send them.
    /// When a command is injected, by the link thread's poll count, and how.
    #[derive(Clone, Copy)]
    enum Inject {
        /// On the peer's control channel, as a peer station would send it.
        Peer(ControlCommand),
        /// On the operator channel, bare (no proof of identity).
        Unsigned(ControlCommand),
        /// On the operator channel, signed with the site's key as `test-console`.
        Signed(ControlCommand),
        /// A copy of the next sample that arrives, its sequence number a million ahead, before
        /// it.
        ForgedJump,
    }

    /// A link that injects commands after some polls of the control channel (about one per
    /// 100 µs link-thread poll).
    struct CommandsAfter<L> {
        inner: L,
        polls: u32,
        commands: Vec<(u32, Inject)>,
        key: protocol::operator::OperatorKey,
        station_key: String,
        operator_queue: Arc<std::sync::Mutex<Vec<Frame>>>,
        forge_next: bool,
        held_sample: Option<Frame>,
    }

    impl<L> CommandsAfter<L> {
        fn new(
            inner: L,
            role: Role,
            key_file: &std::path::Path,
            commands: Vec<(u32, Inject)>,
        ) -> (Self, TestOperator) {
            let queue = Arc::new(std::sync::Mutex::new(Vec::new()));
            let link = Self {
                inner,
                polls: 0,
                commands,
                key: protocol::operator::OperatorKey::read_or_create(key_file).unwrap(),
                station_key: format!("telehaptic/memory/{}/command", role.as_str()),
                operator_queue: queue.clone(),
                forge_next: false,
                held_sample: None,
            };
            (link, TestOperator(queue))
        }
    }

    impl<L: Link> Link for CommandsAfter<L> {
        fn send_sample(&mut self, frame: &Frame) -> Result<(), protocol::LinkError> {
            self.inner.send_sample(frame)
        }
        fn try_recv_sample(&mut self) -> Result<Option<Frame>, protocol::LinkError> {
            if let Some(real) = self.held_sample.take() {
                return Ok(Some(real));
            }
            let frame = self.inner.try_recv_sample()?;
            if let Some(real) = &frame
                && self.forge_next
                && let Ok((_, Message::Sample(mut forged))) =
                    protocol::decode(real.as_slice(), &Expect::ANY)
            {
                self.forge_next = false;
                forged.seq = forged.seq.wrapping_add(1_000_000);
                self.held_sample = frame;
                return Ok(Some(Frame::encode(1, &Message::Sample(forged)).unwrap()));
            }
            Ok(frame)
        }
        fn send_control(&mut self, frame: &Frame) -> Result<(), protocol::LinkError> {
            self.inner.send_control(frame)
        }
        fn try_recv_control(&mut self) -> Result<Option<Frame>, protocol::LinkError> {
            self.polls += 1;
            if let Some(i) = self.commands.iter().position(|(at, _)| self.polls >= *at) {
                let (_, inject) = self.commands.remove(i);
                let m = |command| ControlMessage { seq: 0, command };
                match inject {
                    Inject::ForgedJump => self.forge_next = true,
                    Inject::Peer(c) => {
                        return Ok(Some(Frame::encode(1, &Message::Control(m(c))).unwrap()));
                    }
                    Inject::Unsigned(c) => self
                        .operator_queue
                        .lock()
                        .unwrap()
                        .push(Frame::encode(1, &Message::Control(m(c))).unwrap()),
                    Inject::Signed(c) => {
                        let env = self
                            .key
                            .sign(
                                &self.station_key,
                                &m(c),
                                "test-console",
                                protocol::operator::unix_now_ns(),
                            )
                            .unwrap();
                        self.operator_queue
                            .lock()
                            .unwrap()
                            .push(Frame::from_slice(&env).unwrap());
                    }
                }
            }
            self.inner.try_recv_control()
        }
    }

    /// The operator channel [`CommandsAfter`] fills.
    struct TestOperator(Arc<std::sync::Mutex<Vec<Frame>>>);

    impl Supervision for TestOperator {
        fn publish_status(&mut self, _status: &StationStatus) -> Result<(), protocol::LinkError> {
            Ok(())
        }
        fn try_recv_command(&mut self) -> Result<Option<Frame>, protocol::LinkError> {
            let mut q = self.0.lock().unwrap();
            Ok((!q.is_empty()).then(|| q.remove(0)))
        }
    }

    /// `(to, reason)` of every transition in a recording.
    fn transitions_of(r: &recording::read::Recording) -> Vec<(String, Option<String>)> {
        r.events
            .iter()
            .map(|e| {
                (
                    e["to"].as_str().unwrap().to_owned(),
                    e["reason"].as_str().map(str::to_owned),
                )
            })
            .collect()
    }

    #[test]
    fn a_forged_sequence_jump_is_refused_and_the_trial_goes_on_with_the_real_peer() {
        let (a, b) = MemoryLink::pair(4096);
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("operator.key");
        let slave_link =
            CommandsAfter::new(b, Role::Slave, &key, vec![(8_000, Inject::ForgedJump)]);
        let (m, s) = run_pair(
            (a, Unwatched),
            slave_link,
            options(Role::Master, 7, 2.0, None),
            options(Role::Slave, 7, 2.0, Some(dir.path().join("s.mcap"))),
        );
        m.unwrap();
        assert_eq!(s.frames_rejected, 1, "the forged sample refused: {s:?}");
        assert_eq!(
            s.samples_lost, 0,
            "and not counted as a million lost: {s:?}"
        );
        // Accepted, it would have held the slave from ~0.8 s to the end (1.2 s): no real
        // sample is newer than a million ahead. No hold (a loaded test machine's stall may
        // cause some, and the master ending first one at the end) lasted 0.1 s.
        let r = recording::read::read_recording(s.recording.as_ref().unwrap()).unwrap();
        let longest_hold = r
            .periods
            .split(|p| p["state"] != "safe_hold")
            .map(<[_]>::len)
            .max()
            .unwrap_or(0);
        assert!(
            longest_hold < 1_000,
            "held {longest_hold} periods at a stretch"
        );
    }

    #[test]
    fn a_peer_may_stop_a_station_but_only_its_operator_resumes_and_starts_it() {
        let (a, b) = MemoryLink::pair(4096);
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("operator.key");
        use ControlCommand::{AcknowledgeFault as Ack, EStop, Start};
        // At ~0.8 s a peer e-stop reaches the slave; then the peer, and an operator without
        // the key, try to acknowledge it; the operators acknowledge both stations (~1.1 s),
        // and start them ~1 s later.
        let slave_link = CommandsAfter::new(
            b,
            Role::Slave,
            &key,
            vec![
                (8_000, Inject::Peer(EStop)),
                (9_000, Inject::Peer(Ack)),
                (10_000, Inject::Unsigned(Ack)),
                (11_000, Inject::Signed(Ack)),
                (20_000, Inject::Signed(Start)),
            ],
        );
        let master_link = CommandsAfter::new(
            a,
            Role::Master,
            &key,
            vec![
                (11_000, Inject::Signed(Ack)),
                (20_000, Inject::Signed(Start)),
            ],
        );
        let with_key = |mut o: LiveOptions| {
            o.operator_key = Some(key.clone());
            o
        };
        let (m, s) = run_pair(
            master_link,
            slave_link,
            with_key(options(
                Role::Master,
                7,
                4.0,
                Some(dir.path().join("m.mcap")),
            )),
            with_key(options(
                Role::Slave,
                7,
                4.0,
                Some(dir.path().join("s.mcap")),
            )),
        );
        let m = m.unwrap();
        assert_eq!((s.commands_refused, m.commands_refused), (2, 0), "{s:?}");
        let rs = recording::read::read_recording(s.recording.as_ref().unwrap()).unwrap();
        let rm = recording::read::read_recording(m.recording.as_ref().unwrap()).unwrap();
        let (ts, tm) = (transitions_of(&rs), transitions_of(&rm));
        let named = |to: &str, reason: Option<&str>| (to.to_owned(), reason.map(str::to_owned));
        // Each station: stopped (the slave by its peer's e-stop, the master by the slave's
        // fault flag), held through the refused acknowledges, idle after its operator's, and
        // moving again only after the start. Watchdog holds the loaded test machine causes
        // (other tests share the cores) may come before the stop or after the start.
        let start_ns = rs
            .commands
            .iter()
            .find(|c| c["command"] == "start")
            .and_then(|c| c["time_ns"].as_u64())
            .expect("the start in the command log");
        for (who, r, t, reason) in [
            ("slave", &rs, &ts, "peer_e_stop"),
            ("master", &rm, &tm, "peer_fault"),
        ] {
            let f = t
                .iter()
                .position(|e| e == &named("faulted", Some(reason)))
                .unwrap_or_else(|| panic!("{who}: no {reason}: {t:?}"));
            assert!(t[..f].contains(&named("engaged", None)), "{who}: {t:?}");
            assert_eq!(t[f + 1], named("idle", None), "{who}: {t:?}");
            assert_eq!(t[f + 2], named("aligning", None), "{who}: {t:?}");
            assert!(t[f + 2..].contains(&named("engaged", None)), "{who}: {t:?}");
            let aligned_ns = r.events[f + 2]["time_ns"].as_u64().unwrap();
            assert!(
                aligned_ns + 50_000_000 > start_ns,
                "{who}: aligned {} ms before the start",
                (start_ns - aligned_ns) / 1_000_000
            );
        }
        // Idle (acknowledged, not started) until the start, 9 000 polls later: longer than an
        // alignment (0.2 s), so it did not start by itself (0.4 s measured).
        let idle = rs.periods.iter().filter(|p| p["state"] == "idle").count();
        assert!(idle > 3_000, "{idle} idle periods");
        // The slave's command log: every command with its origin, taken or refused.
        let log: Vec<(String, String, bool)> = rs
            .commands
            .iter()
            .map(|c| {
                (
                    c["origin"].as_str().unwrap().to_owned(),
                    c["command"].as_str().unwrap().to_owned(),
                    c["accepted"].as_bool().unwrap(),
                )
            })
            .collect();
        let entry = |o: &str, c: &str, ok| (o.to_owned(), c.to_owned(), ok);
        assert_eq!(
            log,
            [
                entry("peer", "e_stop", true),
                entry("peer", "acknowledge", false),
                entry("unsigned", "acknowledge", false),
                entry("test-console", "acknowledge", true),
                entry("test-console", "start", true),
            ]
        );
    }
}
