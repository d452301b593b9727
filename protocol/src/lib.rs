//! # protocol
//!
//! Everything that crosses the network between Telehaptic stations, as a library both stations
//! and the status service use:
//!
//! - [`message`]: the messages and their one codec (header, postcard body, typed rejection of
//!   anything malformed), and [`batch`], the container that carries several frames at once;
//! - [`keyexpr`]: `telehaptic/<trial>/<role>/<stream>` key expressions;
//! - [`clock`]: monotonic and hand-driven clocks;
//! - [`link`]: the `Link` trait, and [`memory`] its in-memory pair;
//! - [`impair`]: the impairment profile and model, pure: seeded latency, jitter, loss,
//!   reordering, duplication, rate limits and outages; [`impaired`] applies them to any link;
//! - [`link_timing`]: RTT, clock offset, one-way delay, jitter and loss statistics from the
//!   timestamps every sample carries;
//! - [`deadband`]: the perceptual deadband codec for haptic data reduction;
//! - [`status`]: the JSON status any client can read; [`supervision`], the channel it and
//!   operator commands travel on, apart from the peer's link;
//! - [`recordings_api`]: how a station serves its recordings to other hosts (keys, documents);
//! - `zenoh_link` (feature `zenoh`, on by default): the Zenoh link;
//! - `quic_link` (feature `quic`, on by default): QUIC datagrams point to point (quinn).
//!
//! Nothing here allocates per message on the sample path: frames are fixed-capacity buffers and
//! N-DoF vectors are inline arrays.

pub mod batch;
pub mod clock;
pub mod deadband;
pub mod impair;
pub mod impaired;
pub mod keyexpr;
pub mod link;
pub mod link_timing;
pub mod memory;
pub mod message;
pub mod operator;
pub mod profiles;
#[cfg(feature = "quic")]
pub mod quic_link;
pub mod recordings_api;
pub mod sample_path;
pub mod sealed;
pub mod sequence;
pub mod shm_ring;
pub mod status;
pub mod supervision;
#[cfg(feature = "zenoh")]
pub mod zenoh_link;

pub use batch::{
    BATCH_MAGIC, BatchError, MAX_BATCH_BYTES, MAX_BATCH_FRAMES, batch_frames, encode_batch,
};
pub use link::{Frame, FrameReceiver, Link, LinkError};
pub use message::{
    Axes, ControlCommand, ControlMessage, DecodeError, EncodeError, EnvironmentModel, Expect,
    Header, Heartbeat, Hello, MAX_DOF, MAX_FRAME_BYTES, Message, MessageKind, MethodPayload,
    PROTOCOL_VERSION, RejectReason, Role, SafetyFlags, Sample, SlaveReference, Welcome, decode,
    decode_into, encode,
};
