//! The messages stations exchange, and their one codec.
//!
//! A frame is an 8-byte header — magic `"TH"`, protocol version, message kind, pair id (little
//! endian u32) — followed by the message body in postcard. [`decode`] takes untrusted bytes: it
//! checks size, magic, version and kind before touching the body, decodes the body for exactly
//! that kind, rejects trailing bytes, unexpected kinds, other pairs, DoF mismatches and
//! non-finite numbers, and returns a typed [`DecodeError`] for each; it never panics and never
//! allocates (N-DoF vectors are fixed arrays of at most [`MAX_DOF`]).

use std::fmt;

use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

/// The frame magic: `"TH"`.
pub const MAGIC: [u8; 2] = *b"TH";
/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: u8 = 5;
/// Most degrees of freedom a sample carries.
pub const MAX_DOF: usize = 6;
/// Largest frame accepted or produced (bytes).
pub const MAX_FRAME_BYTES: usize = 512;
/// Header size (bytes).
pub const HEADER_BYTES: usize = 8;

/// What a frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum MessageKind {
    /// A control-period state sample.
    Sample = 1,
    /// Handshake opening.
    Hello = 2,
    /// Handshake answer.
    Welcome = 3,
    /// Liveness when no samples flow.
    Heartbeat = 4,
    /// Start, stop, e-stop, acknowledge, parameter change.
    Control = 5,
}

impl MessageKind {
    fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            1 => Self::Sample,
            2 => Self::Hello,
            3 => Self::Welcome,
            4 => Self::Heartbeat,
            5 => Self::Control,
            _ => return None,
        })
    }
}

pub use control_core::bilateral::Role;

/// Up to [`MAX_DOF`] values, one per axis, stored inline (no allocation).
#[derive(Clone, Copy, PartialEq)]
pub struct Axes {
    len: u8,
    values: [f64; MAX_DOF],
}

impl Axes {
    /// Values for `values.len()` axes.
    ///
    /// # Errors
    /// More than [`MAX_DOF`] values.
    pub fn new(values: &[f64]) -> Result<Self, EncodeError> {
        if values.len() > MAX_DOF {
            return Err(EncodeError::TooManyDof { dof: values.len() });
        }
        let mut a = Self::zeros(values.len());
        a.values[..values.len()].copy_from_slice(values);
        Ok(a)
    }

    /// `dof` zeros (clamped to [`MAX_DOF`]).
    #[must_use]
    pub fn zeros(dof: usize) -> Self {
        Self {
            len: dof.min(MAX_DOF) as u8,
            values: [0.0; MAX_DOF],
        }
    }

    /// The values.
    #[must_use]
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..usize::from(self.len)]
    }

    /// The values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values[..usize::from(self.len)]
    }

    /// Number of axes.
    #[must_use]
    pub fn dof(&self) -> usize {
        usize::from(self.len)
    }

    fn all_finite(&self) -> bool {
        self.as_slice().iter().all(|v| v.is_finite())
    }
}

impl fmt::Debug for Axes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

impl Serialize for Axes {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.as_slice())
    }
}

impl<'de> Deserialize<'de> for Axes {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct AxesVisitor;
        impl<'de> Visitor<'de> for AxesVisitor {
            type Value = Axes;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "at most {MAX_DOF} numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Axes, A::Error> {
                let mut axes = Axes::zeros(0);
                while let Some(v) = seq.next_element::<f64>()? {
                    if axes.dof() == MAX_DOF {
                        return Err(de::Error::invalid_length(MAX_DOF + 1, &self));
                    }
                    axes.values[axes.dof()] = v;
                    axes.len += 1;
                }
                Ok(axes)
            }
        }
        d.deserialize_seq(AxesVisitor)
    }
}

/// Safety state bits carried by every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SafetyFlags(pub u8);

impl SafetyFlags {
    /// The loop is engaged (bilateral control running).
    pub const ENGAGED: u8 = 1 << 0;
    /// A fault is latched.
    pub const FAULT: u8 = 1 << 1;
    /// An e-stop is active.
    pub const E_STOP: u8 = 1 << 2;
    /// The station holds safely (watchdog or limit).
    pub const SAFE_HOLD: u8 = 1 << 3;
    /// `echo_seq` names a sample the sender received from this peer in this session (before
    /// it does, `echo_seq` is 0 and means nothing).
    pub const ECHO: u8 = 1 << 4;

    /// Whether `bit` is set.
    #[must_use]
    pub fn contains(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
}

/// What a master running the CDOB commands its slave for one period (research note §1.4,
/// Option A): the acceleration reference and the nominal slave state it is applied from, which
/// the slave's local servo holds it to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlaveReference {
    /// Acceleration reference (m/s² or rad/s²).
    pub acceleration: Axes,
    /// The nominal slave model's position before this reference (m or rad).
    pub position: Axes,
    /// The nominal slave model's velocity before this reference.
    pub velocity: Axes,
}

impl SlaveReference {
    fn zeros(dof: usize) -> Self {
        Self {
            acceleration: Axes::zeros(dof),
            position: Axes::zeros(dof),
            velocity: Axes::zeros(dof),
        }
    }

    fn dof(&self) -> Option<usize> {
        let n = self.acceleration.dof();
        (self.position.dof() == n && self.velocity.dof() == n).then_some(n)
    }
}

/// The environment a model-mediated slave has identified, per axis, for its master to render
/// locally (`mmt`): a linear impedance whose force against positive motion is
/// `c + K q + D q̇` (`control_core::impedance_model`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvironmentModel {
    /// Stiffness `K` (N/m or N·m/rad).
    pub stiffness_n_per_m: Axes,
    /// Damping `D` (N·s/m or N·m·s/rad).
    pub damping_n_s_per_m: Axes,
    /// The force at position 0 and rest, `c` (N or N·m).
    pub force_at_origin_n: Axes,
}

impl EnvironmentModel {
    fn zeros(dof: usize) -> Self {
        Self {
            stiffness_n_per_m: Axes::zeros(dof),
            damping_n_s_per_m: Axes::zeros(dof),
            force_at_origin_n: Axes::zeros(dof),
        }
    }

    fn dof(&self) -> Option<usize> {
        let n = self.stiffness_n_per_m.dof();
        (self.damping_n_s_per_m.dof() == n && self.force_at_origin_n.dof() == n).then_some(n)
    }
}

/// What a delay compensation method adds to a sample: at most one, since a channel runs one
/// method (version 5 on; before, the reference and the wave had a field each).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MethodPayload {
    /// A `cdob` master's reference for its slave.
    Reference(SlaveReference),
    /// The outgoing wave variable per axis (√(N·s/m)·m/s, i.e. √W): the forward wave `u` from a
    /// master, the returning wave `v` from a slave (`control_core::wave`).
    Wave(Axes),
    /// An `mmt` slave's identified environment.
    Environment(EnvironmentModel),
}

impl MethodPayload {
    fn dof(&self) -> Option<usize> {
        match self {
            Self::Reference(r) => r.dof(),
            Self::Wave(w) => Some(w.dof()),
            Self::Environment(e) => e.dof(),
        }
    }
}

/// One control period's state, sent to the peer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Sender's sequence number (wraps).
    pub seq: u32,
    /// Sender's monotonic clock when sent (ns).
    pub sender_time_ns: u64,
    /// The latest peer sequence number the sender had received.
    pub echo_seq: u32,
    /// How long the sender held that peer sample before this send (ns): with the timestamps it
    /// gives RTT and NTP-style offset without a separate exchange.
    pub echo_hold_ns: u32,
    /// Positions (m or rad).
    pub position: Axes,
    /// Velocities.
    pub velocity: Axes,
    /// External force estimates (N or N·m).
    pub force: Axes,
    /// The delay compensation method's own field, if it has one.
    pub method: Option<MethodPayload>,
    /// Cumulative energy per axis (J) that entered the sender's device port, for the peer's
    /// device-port passivity observer (`control_core::passivity`).
    pub energy_j: Option<Axes>,
    /// Cumulative energy per axis (J) that entered the network two-port at the sender's end,
    /// for the peer's channel observer (`control_core::network_port`; version 4 on).
    pub channel_energy_j: Option<Axes>,
    /// Safety state.
    pub flags: SafetyFlags,
}

impl Sample {
    /// A zero sample for `dof` axes.
    #[must_use]
    pub fn zeros(dof: usize) -> Self {
        Self {
            seq: 0,
            sender_time_ns: 0,
            echo_seq: 0,
            echo_hold_ns: 0,
            position: Axes::zeros(dof),
            velocity: Axes::zeros(dof),
            force: Axes::zeros(dof),
            method: None,
            energy_j: None,
            channel_energy_j: None,
            flags: SafetyFlags::default(),
        }
    }

    /// The sample's DoF, or `None` if its vectors disagree.
    #[must_use]
    pub fn dof(&self) -> Option<usize> {
        let n = self.position.dof();
        let optional_ok = self.energy_j.is_none_or(|a| a.dof() == n)
            && self.channel_energy_j.is_none_or(|a| a.dof() == n)
            && self.method.is_none_or(|m| m.dof() == Some(n));
        (self.velocity.dof() == n && self.force.dof() == n && optional_ok).then_some(n)
    }

    /// A `cdob` master's reference, if the sample carries one.
    #[must_use]
    pub fn reference(&self) -> Option<&SlaveReference> {
        match &self.method {
            Some(MethodPayload::Reference(r)) => Some(r),
            _ => None,
        }
    }

    /// The wave variable, if the sample carries one.
    #[must_use]
    pub fn wave(&self) -> Option<&Axes> {
        match &self.method {
            Some(MethodPayload::Wave(w)) => Some(w),
            _ => None,
        }
    }

    /// An `mmt` slave's environment model, if the sample carries one.
    #[must_use]
    pub fn environment(&self) -> Option<&EnvironmentModel> {
        match &self.method {
            Some(MethodPayload::Environment(e)) => Some(e),
            _ => None,
        }
    }

    fn first_non_finite(&self) -> Option<&'static str> {
        let r = self.reference();
        let e = self.environment();
        let fields: [(&'static str, Option<&Axes>); 12] = [
            ("position", Some(&self.position)),
            ("velocity", Some(&self.velocity)),
            ("force", Some(&self.force)),
            ("reference.acceleration", r.map(|r| &r.acceleration)),
            ("reference.position", r.map(|r| &r.position)),
            ("reference.velocity", r.map(|r| &r.velocity)),
            ("wave", self.wave()),
            (
                "environment.stiffness_n_per_m",
                e.map(|e| &e.stiffness_n_per_m),
            ),
            (
                "environment.damping_n_s_per_m",
                e.map(|e| &e.damping_n_s_per_m),
            ),
            (
                "environment.force_at_origin_n",
                e.map(|e| &e.force_at_origin_n),
            ),
            ("energy_j", self.energy_j.as_ref()),
            ("channel_energy_j", self.channel_energy_j.as_ref()),
        ];
        fields
            .iter()
            .find(|(_, a)| a.is_some_and(|a| !a.all_finite()))
            .map(|(name, _)| *name)
    }
}

/// Handshake opening: who I am and how I run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// My role.
    pub role: Role,
    /// My degrees of freedom.
    pub dof: u8,
    /// My control rate (Hz).
    pub rate_hz: u32,
    /// Position scaling α.
    pub alpha: f64,
    /// Force scaling β.
    pub beta: f64,
    /// A digest of my control parameters, so both sides can tell they run the same law.
    pub params_digest: u64,
    /// The protocol version I speak.
    pub protocol_version: u8,
}

/// Why a handshake was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RejectReason {
    /// Accepted.
    None,
    /// Different protocol versions.
    VersionMismatch,
    /// Different DoF.
    DofMismatch,
    /// Both claim the same role.
    RoleConflict,
    /// Scaling or control parameters differ.
    ParamsMismatch,
}

/// Handshake answer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Welcome {
    /// Whether the pairing is accepted.
    pub accepted: bool,
    /// If not, why.
    pub reason: RejectReason,
    /// The responder's own parameters.
    pub responder: Hello,
}

/// Liveness.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Heartbeat {
    /// Sequence number.
    pub seq: u32,
    /// Sender's monotonic clock (ns).
    pub sender_time_ns: u64,
}

/// A control command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ControlCommand {
    /// Engage.
    Start,
    /// Disengage.
    Stop,
    /// Emergency stop.
    EStop,
    /// Acknowledge a latched fault.
    AcknowledgeFault,
    /// Change parameter `id` to `value`.
    SetParameter {
        /// Parameter id.
        id: u16,
        /// New value.
        value: f64,
    },
    /// From the peer station: it has latched a fault (its own e-stop if `e_stop`). The
    /// receiver latches a `peer_fault` or `peer_e_stop` unless idle.
    Fault {
        /// The fault is the sender's operator's e-stop.
        e_stop: bool,
    },
}

/// A control message, sequenced so a reliable channel's duplicates can be dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlMessage {
    /// Sequence number.
    pub seq: u32,
    /// The command.
    pub command: ControlCommand,
}

/// Any message. (Kept unboxed on purpose: a sample is the common case and the sample path must
/// not allocate.)
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Message {
    /// See [`Sample`].
    Sample(Sample),
    /// See [`Hello`].
    Hello(Hello),
    /// See [`Welcome`].
    Welcome(Welcome),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
    /// See [`ControlMessage`].
    Control(ControlMessage),
}

impl Message {
    /// Its kind.
    #[must_use]
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Sample(_) => MessageKind::Sample,
            Message::Hello(_) => MessageKind::Hello,
            Message::Welcome(_) => MessageKind::Welcome,
            Message::Heartbeat(_) => MessageKind::Heartbeat,
            Message::Control(_) => MessageKind::Control,
        }
    }
}

/// A decoded header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// The kind.
    pub kind: MessageKind,
    /// The trial/pair id.
    pub pair_id: u32,
}

/// Encoding failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The buffer (or [`MAX_FRAME_BYTES`]) is too small for the message.
    #[error("frame does not fit in {capacity} bytes")]
    BufferTooSmall {
        /// The space available.
        capacity: usize,
    },
    /// More axes than [`MAX_DOF`].
    #[error("{dof} axes, at most {MAX_DOF} are supported")]
    TooManyDof {
        /// The requested DoF.
        dof: usize,
    },
    /// A sample's vectors have different lengths.
    #[error("a sample's position, velocity and force vectors differ in length")]
    InconsistentDof,
    /// A number was NaN or infinite.
    #[error("`{field}` is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
}

/// Decoding failed: what was wrong with the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Shorter than a header.
    #[error("frame of {len} bytes is shorter than the {HEADER_BYTES}-byte header")]
    TooShort {
        /// Its length.
        len: usize,
    },
    /// Longer than [`MAX_FRAME_BYTES`].
    #[error("frame of {len} bytes exceeds the {MAX_FRAME_BYTES}-byte limit")]
    Oversize {
        /// Its length.
        len: usize,
    },
    /// Not a Telehaptic frame.
    #[error("bad magic {got:?}")]
    BadMagic {
        /// What was there.
        got: [u8; 2],
    },
    /// A protocol version this build does not speak.
    #[error("unsupported protocol version {got} (this build speaks {PROTOCOL_VERSION})")]
    UnsupportedVersion {
        /// The frame's version.
        got: u8,
    },
    /// A kind byte that names no message.
    #[error("unknown message kind {got}")]
    UnknownKind {
        /// The byte.
        got: u8,
    },
    /// A valid kind not accepted here.
    #[error("unexpected message kind {got:?}")]
    UnexpectedKind {
        /// The kind.
        got: MessageKind,
    },
    /// A frame for another pair.
    #[error("frame for pair {got}, expected {expected}")]
    WrongPair {
        /// The frame's pair id.
        got: u32,
        /// The expected one.
        expected: u32,
    },
    /// A sample with a different number of axes than agreed, or inconsistent vectors.
    #[error("sample has {got:?} axes, expected {expected}")]
    DofMismatch {
        /// The sample's DoF (`None` if its vectors disagree).
        got: Option<usize>,
        /// The agreed DoF.
        expected: usize,
    },
    /// A NaN or infinite number.
    #[error("`{field}` is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// The body does not parse as the header's kind.
    #[error("malformed {kind:?} body")]
    Malformed {
        /// The kind it claimed to be.
        kind: MessageKind,
    },
    /// Bytes left after the body.
    #[error("{count} trailing bytes after the body")]
    TrailingBytes {
        /// How many.
        count: usize,
    },
}

/// What a receiver accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expect<'a> {
    /// Kinds accepted.
    pub kinds: &'a [MessageKind],
    /// The pair id, if fixed already.
    pub pair_id: Option<u32>,
    /// The agreed DoF for samples, if known.
    pub dof: Option<usize>,
}

impl Expect<'static> {
    /// Any kind, any pair, any DoF.
    pub const ANY: Expect<'static> = Expect {
        kinds: &[
            MessageKind::Sample,
            MessageKind::Hello,
            MessageKind::Welcome,
            MessageKind::Heartbeat,
            MessageKind::Control,
        ],
        pair_id: None,
        dof: None,
    };
}

fn check_numbers(message: &Message) -> Result<(), &'static str> {
    let finite = |field, v: f64| if v.is_finite() { Ok(()) } else { Err(field) };
    match message {
        Message::Sample(s) => s.first_non_finite().map_or(Ok(()), Err),
        Message::Hello(h) | Message::Welcome(Welcome { responder: h, .. }) => {
            finite("alpha", h.alpha)?;
            finite("beta", h.beta)
        }
        Message::Control(ControlMessage {
            command: ControlCommand::SetParameter { value, .. },
            ..
        }) => finite("value", *value),
        Message::Heartbeat(_) | Message::Control(_) => Ok(()),
    }
}

/// Encodes `message` for pair `pair_id` into `buf`; returns the frame length. No allocation.
///
/// # Errors
/// Too small a buffer, more than [`MAX_DOF`] axes, inconsistent sample vectors, non-finite
/// numbers (the sender refuses to put them on the wire, too).
#[inline]
pub fn encode(pair_id: u32, message: &Message, buf: &mut [u8]) -> Result<usize, EncodeError> {
    if let Message::Sample(s) = message {
        s.dof().ok_or(EncodeError::InconsistentDof)?;
    }
    check_numbers(message).map_err(|field| EncodeError::NonFinite { field })?;
    let capacity = buf.len().min(MAX_FRAME_BYTES);
    if capacity < HEADER_BYTES {
        return Err(EncodeError::BufferTooSmall { capacity });
    }
    let (header, body) = buf[..capacity].split_at_mut(HEADER_BYTES);
    header[..2].copy_from_slice(&MAGIC);
    header[2] = PROTOCOL_VERSION;
    header[3] = message.kind() as u8;
    header[4..8].copy_from_slice(&pair_id.to_le_bytes());
    let written = match message {
        Message::Sample(m) => postcard::to_slice(m, body).map(|b| b.len()),
        Message::Hello(m) => postcard::to_slice(m, body).map(|b| b.len()),
        Message::Welcome(m) => postcard::to_slice(m, body).map(|b| b.len()),
        Message::Heartbeat(m) => postcard::to_slice(m, body).map(|b| b.len()),
        Message::Control(m) => postcard::to_slice(m, body).map(|b| b.len()),
    }
    .map_err(|_| EncodeError::BufferTooSmall { capacity })?;
    Ok(HEADER_BYTES + written)
}

#[inline]
fn body<'a, T: Deserialize<'a>>(kind: MessageKind, bytes: &'a [u8]) -> Result<T, DecodeError> {
    let (value, rest) =
        postcard::take_from_bytes::<T>(bytes).map_err(|_| DecodeError::Malformed { kind })?;
    if rest.is_empty() {
        Ok(value)
    } else {
        Err(DecodeError::TrailingBytes { count: rest.len() })
    }
}

/// A cursor over a sample body. Samples are the hot path (one per control period per
/// direction), so their body is read here directly rather than through serde's visitors: the
/// bytes are exactly what serde + postcard write for [`Sample`] (varints with postcard's
/// overflow rules, 0/1 option tags, length-prefixed sequences, little-endian `f64`), and a
/// differential test checks this reader against postcard's on mutated frames. The generic path
/// took 180 ns per 1-DoF decode in the `codec` bench, most of it moving the ~330-byte value
/// through visitor layers.
struct SampleReader<'a> {
    bytes: &'a [u8],
}

impl SampleReader<'_> {
    #[inline]
    fn byte(&mut self) -> Option<u8> {
        let (&b, rest) = self.bytes.split_first()?;
        self.bytes = rest;
        Some(b)
    }

    /// Postcard's varint: at most `max_bytes`, the last one at most `last_max`.
    #[inline]
    fn varint(&mut self, max_bytes: u32, last_max: u8) -> Option<u64> {
        let mut out = 0_u64;
        for i in 0..max_bytes {
            let b = self.byte()?;
            out |= u64::from(b & 0x7f) << (7 * i);
            if b & 0x80 == 0 {
                return (i + 1 < max_bytes || b <= last_max).then_some(out);
            }
        }
        None
    }

    #[inline]
    fn u32(&mut self) -> Option<u32> {
        self.varint(5, 0x0f).map(|v| v as u32)
    }

    #[inline]
    fn u64(&mut self) -> Option<u64> {
        self.varint(10, 0x01)
    }

    /// A length-prefixed sequence of `f64` into `out` in place.
    #[inline]
    fn axes_into(&mut self, out: &mut Axes) -> Option<()> {
        let n = usize::try_from(self.u64()?).ok()?;
        if n > MAX_DOF {
            return None;
        }
        let (data, rest) = self.bytes.split_at_checked(8 * n)?;
        self.bytes = rest;
        out.len = n as u8;
        let (used, unused) = out.values.split_at_mut(n);
        for (v, chunk) in used.iter_mut().zip(data.chunks_exact(8)) {
            *v = f64::from_le_bytes(chunk.try_into().ok()?);
        }
        unused.fill(0.0); // the invariant `Axes`'s derived `==` relies on
        Some(())
    }

    #[inline]
    fn option_axes_into(&mut self, out: &mut Option<Axes>) -> Option<()> {
        match self.byte()? {
            0 => *out = None,
            1 => self.axes_into(out.get_or_insert(Axes::zeros(0)))?,
            _ => return None,
        }
        Some(())
    }

    /// An optional [`MethodPayload`]: the option tag, postcard's varint variant index, the
    /// variant's fields. Storage already holding the same variant is written in place.
    #[inline]
    fn option_method_into(&mut self, out: &mut Option<MethodPayload>) -> Option<()> {
        match self.byte()? {
            0 => *out = None,
            1 => match self.u32()? {
                0 => {
                    if !matches!(out, Some(MethodPayload::Reference(_))) {
                        *out = Some(MethodPayload::Reference(SlaveReference::zeros(0)));
                    }
                    let Some(MethodPayload::Reference(r)) = out else {
                        return None;
                    };
                    self.axes_into(&mut r.acceleration)?;
                    self.axes_into(&mut r.position)?;
                    self.axes_into(&mut r.velocity)?;
                }
                1 => {
                    if !matches!(out, Some(MethodPayload::Wave(_))) {
                        *out = Some(MethodPayload::Wave(Axes::zeros(0)));
                    }
                    let Some(MethodPayload::Wave(w)) = out else {
                        return None;
                    };
                    self.axes_into(w)?;
                }
                2 => {
                    if !matches!(out, Some(MethodPayload::Environment(_))) {
                        *out = Some(MethodPayload::Environment(EnvironmentModel::zeros(0)));
                    }
                    let Some(MethodPayload::Environment(e)) = out else {
                        return None;
                    };
                    self.axes_into(&mut e.stiffness_n_per_m)?;
                    self.axes_into(&mut e.damping_n_s_per_m)?;
                    self.axes_into(&mut e.force_at_origin_n)?;
                }
                _ => return None,
            },
            _ => return None,
        }
        Some(())
    }

    /// Every field of `out`, in declaration order (postcard's order).
    #[inline]
    fn sample_into(&mut self, out: &mut Sample) -> Option<()> {
        out.seq = self.u32()?;
        out.sender_time_ns = self.u64()?;
        out.echo_seq = self.u32()?;
        out.echo_hold_ns = self.u32()?;
        self.axes_into(&mut out.position)?;
        self.axes_into(&mut out.velocity)?;
        self.axes_into(&mut out.force)?;
        self.option_method_into(&mut out.method)?;
        self.option_axes_into(&mut out.energy_j)?;
        self.option_axes_into(&mut out.channel_energy_j)?;
        out.flags = SafetyFlags(self.byte()?);
        Some(())
    }
}

/// A sample body into `out`, as [`body`] would read it.
#[inline]
fn sample_body_into(bytes: &[u8], out: &mut Sample) -> Result<(), DecodeError> {
    let mut reader = SampleReader { bytes };
    reader.sample_into(out).ok_or(DecodeError::Malformed {
        kind: MessageKind::Sample,
    })?;
    if reader.bytes.is_empty() {
        Ok(())
    } else {
        Err(DecodeError::TrailingBytes {
            count: reader.bytes.len(),
        })
    }
}

/// Decodes one frame of untrusted bytes (see the module docs). No allocation, no panic.
///
/// # Errors
/// A [`DecodeError`] naming what is wrong.
#[inline]
pub fn decode(bytes: &[u8], expect: &Expect<'_>) -> Result<(Header, Message), DecodeError> {
    let mut message = Message::Heartbeat(Heartbeat {
        seq: 0,
        sender_time_ns: 0,
    });
    let header = decode_into(bytes, expect, &mut message)?;
    Ok((header, message))
}

/// [`decode`] into caller storage, for a receive loop that reuses one [`Message`]: a sample
/// is written field by field into `out` (if `out` already holds a sample, nothing else is
/// written), which spares moving the ~330-byte value through return slots. On error `out`
/// holds unspecified but valid contents and must not be used.
///
/// # Errors
/// As [`decode`].
#[inline]
pub fn decode_into(
    bytes: &[u8],
    expect: &Expect<'_>,
    out: &mut Message,
) -> Result<Header, DecodeError> {
    if bytes.len() > MAX_FRAME_BYTES {
        return Err(DecodeError::Oversize { len: bytes.len() });
    }
    let Some((header, rest)) = bytes.split_first_chunk::<HEADER_BYTES>() else {
        return Err(DecodeError::TooShort { len: bytes.len() });
    };
    if header[..2] != MAGIC {
        return Err(DecodeError::BadMagic {
            got: [header[0], header[1]],
        });
    }
    if header[2] != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion { got: header[2] });
    }
    let kind =
        MessageKind::from_byte(header[3]).ok_or(DecodeError::UnknownKind { got: header[3] })?;
    if !expect.kinds.contains(&kind) {
        return Err(DecodeError::UnexpectedKind { got: kind });
    }
    let pair_id = u32::from_le_bytes([header[4], header[5], header[6], header[7]]);
    if let Some(expected) = expect.pair_id
        && expected != pair_id
    {
        return Err(DecodeError::WrongPair {
            got: pair_id,
            expected,
        });
    }
    match kind {
        MessageKind::Sample => {
            if !matches!(out, Message::Sample(_)) {
                *out = Message::Sample(Sample::zeros(0));
            }
            if let Message::Sample(s) = out {
                sample_body_into(rest, s)?;
            }
        }
        MessageKind::Hello => *out = Message::Hello(body(kind, rest)?),
        MessageKind::Welcome => *out = Message::Welcome(body(kind, rest)?),
        MessageKind::Heartbeat => *out = Message::Heartbeat(body(kind, rest)?),
        MessageKind::Control => *out = Message::Control(body(kind, rest)?),
    }
    if let Message::Sample(s) = &*out {
        let got = s.dof();
        match (got, expect.dof) {
            (None, Some(expected)) => return Err(DecodeError::DofMismatch { got, expected }),
            (None, None) => {
                return Err(DecodeError::DofMismatch {
                    got,
                    expected: s.position.dof(),
                });
            }
            (Some(n), Some(expected)) if n != expected => {
                return Err(DecodeError::DofMismatch { got, expected });
            }
            _ => {}
        }
    }
    check_numbers(out).map_err(|field| DecodeError::NonFinite { field })?;
    Ok(Header { kind, pair_id })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample_3dof() -> Sample {
        Sample {
            seq: 7,
            sender_time_ns: 1_000_000_123,
            echo_seq: 5,
            echo_hold_ns: 42_000,
            position: Axes::new(&[0.001, -0.002, 0.0]).unwrap(),
            velocity: Axes::new(&[0.5, 0.0, -0.25]).unwrap(),
            force: Axes::new(&[1.5, 0.0, 0.0]).unwrap(),
            method: Some(MethodPayload::Wave(Axes::new(&[0.25, 0.0, -0.5]).unwrap())),
            energy_j: Some(Axes::new(&[0.0, 0.125, 0.0]).unwrap()),
            channel_energy_j: Some(Axes::new(&[0.5, 0.0, 0.0]).unwrap()),
            flags: SafetyFlags(SafetyFlags::ENGAGED),
        }
    }

    fn roundtrip(m: &Message) -> Message {
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let n = encode(9, m, &mut buf).unwrap();
        decode(&buf[..n], &Expect::ANY).unwrap().1
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    /// The wire format is a contract: these bytes must not change without a version bump.
    #[test]
    fn golden_bytes() {
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let n = encode(0x0102_0304, &Message::Sample(sample_3dof()), &mut buf).unwrap();
        assert_eq!(
            hex(&buf[..n]),
            "5448050104030201\
             07\
             fb94ebdc03\
             05\
             90c802\
             03fca9f1d24d62503ffca9f1d24d6260bf0000000000000000\
             03000000000000e03f0000000000000000000000000000d0bf\
             03000000000000f83f00000000000000000000000000000000\
             0101\
             03000000000000d03f0000000000000000000000000000e0bf\
             01030000000000000000000000000000c03f0000000000000000\
             0103000000000000e03f00000000000000000000000000000000\
             01"
        );
        // An `mmt` slave's model on one axis: option 1, variant 2, then K, D, c.
        let mut mmt = sample_3dof();
        let one = |v: f64| Axes::new(&[v]).unwrap();
        mmt.position = one(0.001);
        mmt.velocity = one(0.0);
        mmt.force = one(-0.5);
        mmt.energy_j = None;
        mmt.channel_energy_j = None;
        mmt.method = Some(MethodPayload::Environment(EnvironmentModel {
            stiffness_n_per_m: one(500.0),
            damping_n_s_per_m: one(5.0),
            force_at_origin_n: one(-0.25),
        }));
        let n = encode(1, &Message::Sample(mmt), &mut buf).unwrap();
        assert_eq!(
            hex(&buf[..n]),
            "5448050101000000\
             07fb94ebdc030590c802\
             01fca9f1d24d62503f\
             010000000000000000\
             01000000000000e0bf\
             0102\
             010000000000407f40\
             010000000000001440\
             01000000000000d0bf\
             00\
             00\
             01"
        );
        let n = encode(
            1,
            &Message::Heartbeat(Heartbeat {
                seq: 300,
                sender_time_ns: 5,
            }),
            &mut buf,
        )
        .unwrap();
        assert_eq!(hex(&buf[..n]), "5448050401000000ac0205");
        let control = ControlMessage {
            seq: 2,
            command: ControlCommand::EStop,
        };
        let n = encode(1, &Message::Control(control), &mut buf).unwrap();
        assert_eq!(hex(&buf[..n]), "54480505010000000202");
    }

    #[test]
    fn every_kind_round_trips() {
        let hello = Hello {
            role: Role::Slave,
            dof: 3,
            rate_hz: 10_000,
            alpha: 1.0,
            beta: 0.5,
            params_digest: 0xdead_beef,
            protocol_version: PROTOCOL_VERSION,
        };
        let messages = [
            Message::Sample(sample_3dof()),
            Message::Hello(hello),
            Message::Welcome(Welcome {
                accepted: false,
                reason: RejectReason::DofMismatch,
                responder: hello,
            }),
            Message::Heartbeat(Heartbeat {
                seq: 1,
                sender_time_ns: 2,
            }),
            Message::Control(ControlMessage {
                seq: 3,
                command: ControlCommand::SetParameter { id: 4, value: 2.5 },
            }),
        ];
        for m in messages {
            assert_eq!(roundtrip(&m), m);
        }
    }

    #[test]
    fn decode_rejects_bad_frames_with_typed_errors() {
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let n = encode(9, &Message::Sample(sample_3dof()), &mut buf).unwrap();
        let frame = buf[..n].to_vec();
        let any = Expect::ANY;
        assert_eq!(
            decode(&frame[..5], &any),
            Err(DecodeError::TooShort { len: 5 })
        );
        assert!(matches!(
            decode(&[0u8; MAX_FRAME_BYTES + 1], &any),
            Err(DecodeError::Oversize { .. })
        ));
        let mut bad = frame.clone();
        bad[0] = b'X';
        assert!(matches!(
            decode(&bad, &any),
            Err(DecodeError::BadMagic { .. })
        ));
        let mut bad = frame.clone();
        bad[2] = 9;
        assert_eq!(
            decode(&bad, &any),
            Err(DecodeError::UnsupportedVersion { got: 9 })
        );
        let mut bad = frame.clone();
        bad[3] = 77;
        assert_eq!(
            decode(&bad, &any),
            Err(DecodeError::UnknownKind { got: 77 })
        );
        let only_control = Expect {
            kinds: &[MessageKind::Control],
            ..any
        };
        assert_eq!(
            decode(&frame, &only_control),
            Err(DecodeError::UnexpectedKind {
                got: MessageKind::Sample
            })
        );
        let pair = Expect {
            pair_id: Some(8),
            ..any
        };
        assert_eq!(
            decode(&frame, &pair),
            Err(DecodeError::WrongPair {
                got: 9,
                expected: 8
            })
        );
        let dof1 = Expect {
            dof: Some(1),
            ..any
        };
        assert_eq!(
            decode(&frame, &dof1),
            Err(DecodeError::DofMismatch {
                got: Some(3),
                expected: 1
            })
        );
        let mut trailing = frame.clone();
        trailing.push(0);
        assert_eq!(
            decode(&trailing, &any),
            Err(DecodeError::TrailingBytes { count: 1 })
        );
        assert!(matches!(
            decode(&frame[..n - 3], &any),
            Err(DecodeError::Malformed {
                kind: MessageKind::Sample
            })
        ));
        // A NaN smuggled onto the wire (the encoder refuses to write one).
        let mut nan = sample_3dof();
        nan.force.as_mut_slice()[0] = f64::NAN;
        assert_eq!(
            encode(9, &Message::Sample(nan), &mut buf),
            Err(EncodeError::NonFinite { field: "force" })
        );
        let mut poisoned = frame.clone();
        let force_at = 8 + 1 + 5 + 1 + 3 + 25 + 25 + 1; // header, seq, time, echo, hold, pos, vel, len
        poisoned[force_at..force_at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            decode(&poisoned, &any),
            Err(DecodeError::NonFinite { field: "force" })
        );
        // Seven axes do not fit.
        let mut seven = frame.clone();
        seven[8 + 1 + 5 + 1 + 3] = 7;
        assert!(matches!(
            decode(&seven, &any),
            Err(DecodeError::Malformed { .. })
        ));
        assert!(matches!(
            Axes::new(&[0.0; 7]),
            Err(EncodeError::TooManyDof { dof: 7 })
        ));
    }

    #[test]
    fn inconsistent_sample_vectors_are_refused_both_ways() {
        let mut s = sample_3dof();
        s.velocity = Axes::zeros(2);
        let mut buf = [0u8; MAX_FRAME_BYTES];
        assert_eq!(
            encode(1, &Message::Sample(s), &mut buf),
            Err(EncodeError::InconsistentDof)
        );
    }

    fn axes_strategy(dof: usize) -> impl Strategy<Value = Axes> {
        proptest::collection::vec(-1.0e6..1.0e6_f64, dof).prop_map(|v| Axes::new(&v).unwrap())
    }

    fn method_strategy(dof: usize) -> impl Strategy<Value = MethodPayload> {
        prop_oneof![
            (axes_strategy(dof), axes_strategy(dof), axes_strategy(dof)).prop_map(
                |(acceleration, position, velocity)| MethodPayload::Reference(SlaveReference {
                    acceleration,
                    position,
                    velocity,
                })
            ),
            axes_strategy(dof).prop_map(MethodPayload::Wave),
            (axes_strategy(dof), axes_strategy(dof), axes_strategy(dof)).prop_map(|(k, d, c)| {
                MethodPayload::Environment(EnvironmentModel {
                    stiffness_n_per_m: k,
                    damping_n_s_per_m: d,
                    force_at_origin_n: c,
                })
            }),
        ]
    }

    /// The largest sample (six axes, the largest payload, every option) fits a frame.
    #[test]
    fn the_largest_sample_fits_a_frame() {
        let six = Axes::new(&[1.0e300; MAX_DOF]).unwrap();
        let payloads = [
            MethodPayload::Reference(SlaveReference {
                acceleration: six,
                position: six,
                velocity: six,
            }),
            MethodPayload::Wave(six),
            MethodPayload::Environment(EnvironmentModel {
                stiffness_n_per_m: six,
                damping_n_s_per_m: six,
                force_at_origin_n: six,
            }),
        ];
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let sizes = payloads.map(|p| {
            let s = Sample {
                seq: u32::MAX,
                sender_time_ns: u64::MAX,
                echo_seq: u32::MAX,
                echo_hold_ns: u32::MAX,
                position: six,
                velocity: six,
                force: six,
                method: Some(p),
                energy_j: Some(six),
                channel_energy_j: Some(six),
                flags: SafetyFlags(0xff),
            };
            encode(u32::MAX, &Message::Sample(s), &mut buf).unwrap()
        });
        assert_eq!(sizes, [430, 332, 430]);
    }

    fn sample_strategy() -> impl Strategy<Value = Sample> {
        (0..=MAX_DOF).prop_flat_map(|dof| {
            (
                any::<(u32, u64, u32, u32, u8)>(),
                axes_strategy(dof),
                axes_strategy(dof),
                axes_strategy(dof),
                proptest::option::of(method_strategy(dof)),
                proptest::option::of(axes_strategy(dof)),
                proptest::option::of(axes_strategy(dof)),
            )
                .prop_map(|((seq, t, echo, hold, flags), p, v, f, m, e, c)| Sample {
                    seq,
                    sender_time_ns: t,
                    echo_seq: echo,
                    echo_hold_ns: hold,
                    position: p,
                    velocity: v,
                    force: f,
                    method: m,
                    energy_j: e,
                    channel_energy_j: c,
                    flags: SafetyFlags(flags),
                })
        })
    }

    proptest! {
        #[test]
        fn samples_round_trip(sample in sample_strategy(), pair in any::<u32>()) {
            let mut buf = [0u8; MAX_FRAME_BYTES];
            let n = encode(pair, &Message::Sample(sample), &mut buf).unwrap();
            let (header, m) = decode(&buf[..n], &Expect { dof: Some(sample.position.dof()), ..Expect::ANY }).unwrap();
            prop_assert_eq!(header, Header { kind: MessageKind::Sample, pair_id: pair });
            prop_assert_eq!(m, Message::Sample(sample));
        }

        #[test]
        fn decode_never_panics_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = decode(&bytes, &Expect::ANY);
        }

        #[test]
        fn the_sample_reader_agrees_with_postcard(sample in sample_strategy(), at in 0usize..200, byte in any::<u8>(), cut in 0usize..8) {
            let mut buf = [0u8; MAX_FRAME_BYTES];
            let n = encode(3, &Message::Sample(sample), &mut buf).unwrap();
            let body_bytes = &mut buf[HEADER_BYTES..n];
            let len = body_bytes.len();
            // Into fresh storage and into storage holding another sample (the reuse case).
            let read = |bytes: &[u8], mut out: Sample| sample_body_into(bytes, &mut out).map(|()| out);
            prop_assert_eq!(read(body_bytes, Sample::zeros(0)), body::<Sample>(MessageKind::Sample, body_bytes));
            body_bytes[at % len] = byte;
            let mutated = &body_bytes[..len - cut.min(len)];
            let postcard = format!("{:?}", body::<Sample>(MessageKind::Sample, mutated));
            // Debug, not ==: a mutated float may be NaN, which both must read the same.
            prop_assert_eq!(format!("{:?}", read(mutated, Sample::zeros(0))), postcard.clone());
            prop_assert_eq!(format!("{:?}", read(mutated, sample_3dof())), postcard);
            if let (Ok(reused), Ok(fresh)) = (read(mutated, sample_3dof()), read(mutated, Sample::zeros(0)))
                && reused.first_non_finite().is_none()
            {
                prop_assert_eq!(reused, fresh, "no stale values survive in reused storage");
            }
        }

        #[test]
        fn decode_never_panics_on_mutated_frames(sample in sample_strategy(), at in 0usize..200, byte in any::<u8>()) {
            let mut buf = [0u8; MAX_FRAME_BYTES];
            let n = encode(3, &Message::Sample(sample), &mut buf).unwrap();
            buf[at % n] = byte;
            if let Ok((_, Message::Sample(s))) = decode(&buf[..n], &Expect::ANY) {
                prop_assert!(s.dof().is_some());
                prop_assert!(s.position.as_slice().iter().all(|v| v.is_finite()));
            }
        }
    }
}
