//! A station's status, published as JSON about ten times a second on
//! `telehaptic/<trial>/<role>/status` so that any Zenoh client — the status service, a Python
//! notebook, `z_sub` — can read it without this crate.

use serde::{Deserialize, Serialize};

use crate::impair::ImpairmentProfile;
use crate::message::Role;

/// What a station says about itself.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationStatus {
    /// Schema version of this document ([`STATUS_SCHEMA`]).
    pub schema: u32,
    /// The trial.
    pub trial: String,
    /// The station's role.
    pub role: Role,
    /// Safety state (`idle`, `aligning`, `engaged`, `safe_hold`, `faulted`).
    pub state: String,
    /// Latched fault reason, if any.
    pub fault: Option<String>,
    /// Station monotonic time (ns).
    pub time_ns: u64,
    /// The delay compensation running (`none`, `cdob`, …).
    pub compensation: String,
    /// Whether the handshake with the peer succeeded (and how many sessions so far).
    pub sessions: u32,
    /// The control loop over the last status interval.
    pub timing: LoopStatus,
    /// The link to the peer.
    pub link: LinkStatus,
    /// Tracking and forces.
    pub tracking: TrackingStatus,
    /// The recorder, if recording.
    pub recorder: Option<RecorderStatus>,
    /// The impairment injected on this station's receive side, if any.
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub impairment: Option<ImpairmentProfile>,
    /// Position and force over the status interval at [`TRACE_RATE_HZ`], oldest first (at most
    /// [`MAX_TRACE_POINTS`]), for live plots.
    pub trace: Vec<TracePoint>,
}

/// The rate of a status's trace points.
pub const TRACE_RATE_HZ: f64 = 100.0;
/// The most trace points one status carries.
pub const MAX_TRACE_POINTS: usize = 64;

/// One decimated control period, for live plots.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TracePoint {
    /// Station monotonic time (ns).
    pub time_ns: u64,
    /// Sensed position (m).
    pub position_m: f64,
    /// The remote position the law used (m).
    pub remote_position_m: f64,
    /// Reaction-force estimate (N).
    pub force_n: f64,
    /// The remote force the law used (N).
    pub remote_force_n: f64,
}

/// Control-loop timing over the last status interval.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopStatus {
    /// Measured control rate (Hz).
    pub rate_hz: f64,
    /// Periods run since start.
    pub periods: u64,
    /// Start lateness, median (µs).
    pub lateness_p50_us: f64,
    /// Start lateness, 99th percentile (µs).
    pub lateness_p99_us: f64,
    /// Largest start lateness (µs).
    pub lateness_max_us: f64,
    /// Periods that started a whole period late or later, since start.
    pub late_periods: u64,
}

/// The link to the peer.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkStatus {
    /// Latest round-trip time (µs), from the echoes.
    pub rtt_us: Option<f64>,
    /// One-way delay estimate (µs): half the round trip.
    pub one_way_delay_us: Option<f64>,
    /// Age of the newest remote sample when last used (µs).
    pub remote_age_us: Option<f64>,
    /// Samples sent since start.
    pub samples_sent: u64,
    /// Samples received since start.
    pub samples_received: u64,
    /// Remote samples lost since start, as RTP counts them (RFC 3550 §6.4.1: expected from
    /// the highest sequence number, minus received; late and reordered samples are received).
    pub samples_lost: u64,
    /// Frames refused since start: ones on the station's keys that did not decode (garbage,
    /// another pair's or protocol version's), oversized ones dropped on arrival, and samples
    /// whose sequence number is out of any window the peer's rate allows.
    pub frames_rejected: u64,
    /// Commands refused since start: a peer's acknowledge or start, or an operator command
    /// without valid proof of the operator's identity.
    #[serde(default)]
    pub commands_refused: u64,
}

/// Tracking and forces over the last status interval.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingStatus {
    /// RMS of `q_m − α q_s` as this station saw it (m).
    pub position_rms_error_m: f64,
    /// This station's force estimate, latest (N).
    pub force_n: f64,
    /// The peer's force as used, latest (N).
    pub remote_force_n: f64,
    /// Largest |force estimate| in the interval (N).
    pub peak_force_n: f64,
    /// The device-port passivity observer's energy, latest (J).
    pub passivity_observer_j: f64,
    /// The network two-port's observer at this end, latest (J; `control_core::network_port`).
    pub channel_observer_j: f64,
    /// Its lowest value since the station started (J, at most 0): below zero, the channel
    /// has generated energy.
    pub channel_energy_min_j: f64,
}

/// The recorder's health.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderStatus {
    /// The file being written.
    pub file: String,
    /// Periods written.
    pub periods_written: u64,
    /// Periods lost because the ring to the recorder was full.
    pub overflows: u64,
    /// Periods waiting in the ring.
    pub lag_periods: u64,
    /// Why the recording failed, when it did: the station then holds (`recording_failed`).
    #[serde(default)]
    pub error: Option<String>,
}

/// The current schema version.
pub const STATUS_SCHEMA: u32 = 5;

impl StationStatus {
    /// A complete status as a station would publish it, for tests here and in other crates.
    #[cfg(any(test, feature = "test-support"))]
    #[must_use]
    pub fn example() -> StationStatus {
        StationStatus {
            schema: STATUS_SCHEMA,
            trial: "t1".into(),
            role: Role::Slave,
            state: "engaged".into(),
            fault: None,
            time_ns: 5,
            compensation: "none".into(),
            sessions: 1,
            timing: LoopStatus {
                rate_hz: 9998.7,
                periods: 10_000,
                lateness_p50_us: 3.5,
                lateness_p99_us: 61.0,
                lateness_max_us: 140.0,
                late_periods: 3,
            },
            link: LinkStatus {
                rtt_us: Some(310.5),
                one_way_delay_us: Some(155.25),
                remote_age_us: Some(40.0),
                samples_sent: 10_000,
                samples_received: 9_990,
                samples_lost: 10,
                frames_rejected: 2,
                commands_refused: 1,
            },
            tracking: TrackingStatus {
                position_rms_error_m: 2e-6,
                force_n: 0.3,
                remote_force_n: -0.3,
                peak_force_n: 0.4,
                passivity_observer_j: 1e-5,
                channel_observer_j: 2e-5,
                channel_energy_min_j: -1e-6,
            },
            recorder: Some(RecorderStatus {
                file: "recordings/t1-slave.mcap".into(),
                periods_written: 9_000,
                overflows: 0,
                lag_periods: 12,
                error: None,
            }),
            impairment: Some("delay=50ms,loss=1%".parse().unwrap()),
            trace: vec![TracePoint {
                time_ns: 5,
                position_m: 1e-3,
                remote_position_m: 0.9e-3,
                force_n: 0.3,
                remote_force_n: -0.3,
            }],
        }
    }

    /// The JSON text.
    ///
    /// # Errors
    /// Only if a number cannot be represented (serde_json refuses NaN).
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string(self)
    }

    /// Parses JSON.
    ///
    /// # Errors
    /// Malformed JSON or unknown fields.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_round_trips_as_json() {
        let s = StationStatus::example();
        let text = s.to_json().unwrap();
        assert!(text.contains("\"role\":\"slave\""), "{text}");
        assert_eq!(StationStatus::from_json(&text).unwrap(), s);
        assert!(StationStatus::from_json("{\"schema\":1}").is_err());
    }
}
