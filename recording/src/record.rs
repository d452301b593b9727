//! What a recording holds: one [`PeriodRecord`] per control period on the state channel and a
//! [`TransitionEvent`] per safety-state change on the events channel, both JSON with a JSON
//! Schema, so Foxglove plots every field directly and any JSON reader can use the file.
//!
//! The field table [`PERIOD_FIELDS`] is the single source of the schema, of the CSV columns and
//! of their order; a test checks that the serialised record has exactly these keys.

use serde::Serialize;

/// Topic of the per-period state channel.
pub const STATE_TOPIC: &str = "/state";
/// Topic of the safety-transition channel.
pub const EVENTS_TOPIC: &str = "/events";
/// Topic of the command channel: every command a station received, whom from, and what it did
/// with it.
pub const COMMANDS_TOPIC: &str = "/commands";
/// Topic of the link channel: the station's link counters, every status interval.
pub const LINK_TOPIC: &str = "/link";
/// Topic of a palpation trial's measurement channel.
pub const PALPATION_TOPIC: &str = "/palpation";
/// Metadata record naming a palpation trial's specimens (`specimens`: a JSON array, one object
/// per specimen with its `group` and model parameters) and settings.
pub const PALPATION_METADATA: &str = "palpation";

/// One control period of one station, as its control thread saw it (1-DoF, SI units).
///
/// `Copy` and fixed-size: the control thread pushes it through a lock-free ring without
/// allocating.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PeriodRecord {
    /// `CLOCK_MONOTONIC` at the period's start (ns): one clock for every process on a host, so
    /// master and slave recordings made on one machine line up.
    pub time_ns: u64,
    /// Period index since the loop started.
    pub period: u64,
    /// How late the period started against its deadline (ns).
    pub lateness_ns: u64,
    /// Safety state after this period's check.
    pub state: &'static str,
    /// Latched reason, if any.
    pub reason: Option<&'static str>,
    /// Sensed position (m).
    pub position_m: f64,
    /// DOB velocity estimate (m/s).
    pub velocity_m_s: f64,
    /// Reaction-force estimate (N).
    pub force_n: f64,
    /// Sequence number of the newest remote sample, if one arrived yet.
    pub remote_seq: Option<u32>,
    /// Time since that sample arrived (s).
    pub remote_age_s: Option<f64>,
    /// Upper bound of that sample's age from sequence numbers (s): `(seq − echo_seq)` periods
    /// less the peer's hold; `None` until the peer echoes this station.
    pub data_age_s: Option<f64>,
    /// The remote position as received (m), before any compensation.
    pub received_position_m: Option<f64>,
    /// The remote position the law used (m): compensated when a compensator runs.
    pub remote_position_m: f64,
    /// The remote velocity the law used (m/s).
    pub remote_velocity_m_s: f64,
    /// The remote force the law used (N).
    pub remote_force_n: f64,
    /// The acceleration reference this station's device was driven with (m/s²).
    pub acceleration_ref_m_s2: f64,
    /// The current written to the device (A).
    pub current_a: f64,
    /// Round trip to the peer from the newest echo (s).
    pub rtt_s: Option<f64>,
    /// The CDOB's round trip in periods, at a master running it.
    pub cdob_round_trip_ticks: Option<u32>,
    /// Energy that entered the channel at this port minus what left it at the peer's (J): the
    /// time-domain passivity observer; negative means the channel generated energy.
    pub passivity_observer_j: f64,
    /// Damping the passivity controller added this period (N·s/m), zero when off.
    pub passivity_damping_n_s_m: f64,
    /// The network two-port's observer at this end (J): what the peer put into the channel
    /// minus what it delivered here; negative means the channel generated energy
    /// (`control_core::network_port`).
    pub channel_observer_j: f64,
    /// A simulated device's true position (m); absent on hardware.
    pub true_position_m: Option<f64>,
    /// A simulated slave's true tip (contact) force (N); absent otherwise.
    pub contact_force_n: Option<f64>,
}

/// A JSON Schema type of a record field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    /// Always a number.
    Number,
    /// A number or null.
    OptionalNumber,
    /// Always a string.
    Text,
    /// A string or null.
    OptionalText,
    /// Always `true` or `false`.
    Bool,
}

impl FieldType {
    fn json_schema(self) -> &'static str {
        match self {
            Self::Number => r#"{"type":"number"}"#,
            Self::OptionalNumber => r#"{"type":["number","null"]}"#,
            Self::Text => r#"{"type":"string"}"#,
            Self::OptionalText => r#"{"type":["string","null"]}"#,
            Self::Bool => r#"{"type":"boolean"}"#,
        }
    }
}

/// Every [`PeriodRecord`] field in declaration order, with its type.
pub const PERIOD_FIELDS: &[(&str, FieldType)] = &[
    ("time_ns", FieldType::Number),
    ("period", FieldType::Number),
    ("lateness_ns", FieldType::Number),
    ("state", FieldType::Text),
    ("reason", FieldType::OptionalText),
    ("position_m", FieldType::Number),
    ("velocity_m_s", FieldType::Number),
    ("force_n", FieldType::Number),
    ("remote_seq", FieldType::OptionalNumber),
    ("remote_age_s", FieldType::OptionalNumber),
    ("data_age_s", FieldType::OptionalNumber),
    ("received_position_m", FieldType::OptionalNumber),
    ("remote_position_m", FieldType::Number),
    ("remote_velocity_m_s", FieldType::Number),
    ("remote_force_n", FieldType::Number),
    ("acceleration_ref_m_s2", FieldType::Number),
    ("current_a", FieldType::Number),
    ("rtt_s", FieldType::OptionalNumber),
    ("cdob_round_trip_ticks", FieldType::OptionalNumber),
    ("passivity_observer_j", FieldType::Number),
    ("passivity_damping_n_s_m", FieldType::Number),
    ("channel_observer_j", FieldType::Number),
    ("true_position_m", FieldType::OptionalNumber),
    ("contact_force_n", FieldType::OptionalNumber),
];

/// A safety-state change.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionEvent {
    /// `CLOCK_MONOTONIC` when it happened (ns).
    pub time_ns: u64,
    /// The period it happened in.
    pub period: u64,
    /// State before.
    pub from: &'static str,
    /// State after.
    pub to: &'static str,
    /// The latched reason after, if any.
    pub reason: Option<&'static str>,
}

/// Every [`TransitionEvent`] field.
pub const EVENT_FIELDS: &[(&str, FieldType)] = &[
    ("time_ns", FieldType::Number),
    ("period", FieldType::Number),
    ("from", FieldType::Text),
    ("to", FieldType::Text),
    ("reason", FieldType::OptionalText),
];

/// A command a station received: an operator's (signed or not) or its peer's, and whether it
/// was taken. Safety commands are recorded with their origin, accepted or refused.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommandEvent {
    /// `CLOCK_MONOTONIC` when the station's link thread took it (ns).
    pub time_ns: u64,
    /// `operator` (the station's `…/command` key) or `peer` (the peer station's control
    /// channel).
    pub channel: &'static str,
    /// Who sent it: the signed origin (`web-status`, `console`…), `unsigned` for an operator
    /// command without proof of identity, or `peer`.
    pub origin: String,
    /// `e_stop`, `acknowledge`, `start`, `fault`, `peer_e_stop`, or another command's name.
    pub command: &'static str,
    /// Whether the station acted on it.
    pub accepted: bool,
    /// Why it was refused, when it was.
    pub refused_because: Option<String>,
}

/// The station's link counters since it started, as its status publishes them (every 100 ms):
/// loss as RTP counts it (RFC 3550 §6.4.1), refusals.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkRecord {
    /// `CLOCK_MONOTONIC` of the newest period recorded (ns).
    pub time_ns: u64,
    /// Samples sent to the peer.
    pub samples_sent: u64,
    /// Samples received from the peer (late and reordered ones included).
    pub samples_received: u64,
    /// Samples lost: expected from the highest sequence number, minus received.
    pub samples_lost: u64,
    /// Frames refused (undecodable, oversized, out of any sequence window).
    pub frames_rejected: u64,
    /// Commands refused (a peer's acknowledge or start, an unsigned one).
    pub commands_refused: u64,
}

/// Every [`LinkRecord`] field.
pub const LINK_FIELDS: &[(&str, FieldType)] = &[
    ("time_ns", FieldType::Number),
    ("samples_sent", FieldType::Number),
    ("samples_received", FieldType::Number),
    ("samples_lost", FieldType::Number),
    ("frames_rejected", FieldType::Number),
    ("commands_refused", FieldType::Number),
];

/// Every [`CommandEvent`] field.
pub const COMMAND_FIELDS: &[(&str, FieldType)] = &[
    ("time_ns", FieldType::Number),
    ("channel", FieldType::Text),
    ("origin", FieldType::Text),
    ("command", FieldType::Text),
    ("accepted", FieldType::Bool),
    ("refused_because", FieldType::OptionalText),
];

/// One recorded instant of a palpation trial (thesis ch. 5): the probe, the force sensor, the
/// stage and where the measurement protocol is. Recorded every `record_every` control periods;
/// `probe_position_m` and `force_n` are the means of the readings since the last record (a
/// boxcar before the decimation, the same window for both), the other values are this
/// period's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PalpationRecord {
    /// Clock at the period's start (ns): `CLOCK_MONOTONIC` live, trial time in virtual time.
    pub time_ns: u64,
    /// Control period index since the trial started.
    pub period: u64,
    /// How late the period started against its deadline (ns); 0 in virtual time.
    pub lateness_ns: u64,
    /// Specimen index (its group and model are in the `palpation` metadata).
    pub specimen: u32,
    /// Measurement point index.
    pub point: u32,
    /// Pushes completed on this specimen before this one.
    pub push: u32,
    /// The protocol's phase (`positioning`, `approach`, `backoff`, `push`, `retract`,
    /// `stopping`, `done`, `aborted`).
    pub phase: &'static str,
    /// The velocity this push runs at (m/s).
    pub push_velocity_m_s: f64,
    /// Probe position measured, mean since the last record (m, from home, into the tissue).
    pub probe_position_m: f64,
    /// Probe position commanded (m).
    pub probe_command_m: f64,
    /// Sensor force, mean since the last record (N).
    pub force_n: f64,
    /// Sensor force low-passed at 10 Hz, as the contact detection sees it (N).
    pub filtered_force_n: f64,
    /// Where this push detected contact (m), once it has.
    pub contact_m: Option<f64>,
    /// Stage work-space position measured (m).
    pub stage_x_m: f64,
    /// See `stage_x_m`.
    pub stage_y_m: f64,
    /// See `stage_x_m`.
    pub stage_z_m: f64,
    /// Current written to the probe's VCM (A).
    pub current_a: f64,
    /// A simulated rig's true tissue reaction (N); absent on hardware.
    pub true_force_n: Option<f64>,
    /// Why the measurement stopped, once it has.
    pub fault: Option<&'static str>,
}

/// Every [`PalpationRecord`] field in declaration order, with its type.
pub const PALPATION_FIELDS: &[(&str, FieldType)] = &[
    ("time_ns", FieldType::Number),
    ("period", FieldType::Number),
    ("lateness_ns", FieldType::Number),
    ("specimen", FieldType::Number),
    ("point", FieldType::Number),
    ("push", FieldType::Number),
    ("phase", FieldType::Text),
    ("push_velocity_m_s", FieldType::Number),
    ("probe_position_m", FieldType::Number),
    ("probe_command_m", FieldType::Number),
    ("force_n", FieldType::Number),
    ("filtered_force_n", FieldType::Number),
    ("contact_m", FieldType::OptionalNumber),
    ("stage_x_m", FieldType::Number),
    ("stage_y_m", FieldType::Number),
    ("stage_z_m", FieldType::Number),
    ("current_a", FieldType::Number),
    ("true_force_n", FieldType::OptionalNumber),
    ("fault", FieldType::OptionalText),
];

/// The JSON Schema (draft 2020-12) of an object with `fields`, all required.
#[must_use]
pub fn json_schema(title: &str, fields: &[(&str, FieldType)]) -> String {
    let properties: Vec<String> = fields
        .iter()
        .map(|(name, ty)| format!("\"{name}\":{}", ty.json_schema()))
        .collect();
    let required: Vec<String> = fields
        .iter()
        .map(|(name, _)| format!("\"{name}\""))
        .collect();
    format!(
        r#"{{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"{title}","type":"object","properties":{{{}}},"required":[{}],"additionalProperties":false}}"#,
        properties.join(","),
        required.join(",")
    )
}

#[cfg(test)]
pub(crate) fn example_record(period: u64) -> PeriodRecord {
    PeriodRecord {
        time_ns: 1_000_000 + period * 100_000,
        period,
        lateness_ns: 3_000,
        state: "engaged",
        reason: None,
        position_m: 1e-3,
        velocity_m_s: -2e-3,
        force_n: 0.25,
        remote_seq: Some(period as u32),
        remote_age_s: Some(5e-5),
        data_age_s: Some(0.021),
        received_position_m: Some(0.9e-3),
        remote_position_m: 0.95e-3,
        remote_velocity_m_s: 0.0,
        remote_force_n: -0.2,
        acceleration_ref_m_s2: 12.5,
        current_a: 0.1,
        rtt_s: None,
        cdob_round_trip_ticks: None,
        passivity_observer_j: 1e-6,
        passivity_damping_n_s_m: 0.0,
        channel_observer_j: -2e-6,
        true_position_m: Some(1.01e-3),
        contact_force_n: None,
    }
}

#[cfg(test)]
pub(crate) fn example_palpation(period: u64) -> PalpationRecord {
    PalpationRecord {
        time_ns: period * 100_000,
        period,
        lateness_ns: 0,
        specimen: 1,
        point: 2,
        push: 0,
        phase: "push",
        push_velocity_m_s: 10e-6,
        probe_position_m: 300e-6,
        probe_command_m: 300.1e-6,
        force_n: 0.1e-3,
        filtered_force_n: 0.09e-3,
        contact_m: Some(200e-6),
        stage_x_m: 0.0,
        stage_y_m: 1e-3,
        stage_z_m: 0.0,
        current_a: 0.01,
        true_force_n: Some(0.1e-3),
        fault: None,
    }
}

/// Named groups of strings stored as MCAP metadata records (resolved config, impairment,
/// versions, clocks).
pub type RecordingMetadata =
    std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>;

#[cfg(test)]
mod tests {
    use super::*;

    /// The object's keys, in the order the text has them.
    fn keys_in_order(json: &str) -> Vec<String> {
        let map: serde_json::Map<String, serde_json::Value> = serde_json::from_str(json).unwrap();
        let mut keys: Vec<(usize, String)> = map
            .keys()
            .map(|k| (json.find(&format!("\"{k}\":")).unwrap(), k.clone()))
            .collect();
        keys.sort();
        keys.into_iter().map(|(_, k)| k).collect()
    }

    #[test]
    fn the_field_tables_match_the_serialised_records_in_order() {
        let json = serde_json::to_string(&example_record(7)).unwrap();
        let names: Vec<&str> = PERIOD_FIELDS.iter().map(|(n, _)| *n).collect();
        assert_eq!(keys_in_order(&json), names);
        let event = TransitionEvent {
            time_ns: 1,
            period: 2,
            from: "aligning",
            to: "engaged",
            reason: None,
        };
        let json = serde_json::to_string(&event).unwrap();
        let names: Vec<&str> = EVENT_FIELDS.iter().map(|(n, _)| *n).collect();
        assert_eq!(keys_in_order(&json), names);
        let json = serde_json::to_string(&example_palpation(3)).unwrap();
        let names: Vec<&str> = PALPATION_FIELDS.iter().map(|(n, _)| *n).collect();
        assert_eq!(keys_in_order(&json), names);
        let command = CommandEvent {
            time_ns: 1,
            channel: "operator",
            origin: "web-status".into(),
            command: "acknowledge",
            accepted: false,
            refused_because: Some("the command's MAC does not verify".into()),
        };
        let json = serde_json::to_string(&command).unwrap();
        let names: Vec<&str> = COMMAND_FIELDS.iter().map(|(n, _)| *n).collect();
        assert_eq!(keys_in_order(&json), names);
        let link = LinkRecord {
            time_ns: 1,
            samples_sent: 2,
            samples_received: 3,
            samples_lost: 4,
            frames_rejected: 5,
            commands_refused: 6,
        };
        let json = serde_json::to_string(&link).unwrap();
        let names: Vec<&str> = LINK_FIELDS.iter().map(|(n, _)| *n).collect();
        assert_eq!(keys_in_order(&json), names);
    }

    #[test]
    fn the_schema_is_json_that_requires_every_field_with_its_type() {
        let schema: serde_json::Value =
            serde_json::from_str(&json_schema("PeriodRecord", PERIOD_FIELDS)).unwrap();
        let props = schema["properties"].as_object().unwrap();
        assert_eq!(props.len(), PERIOD_FIELDS.len());
        assert_eq!(props["position_m"]["type"], "number");
        assert_eq!(props["rtt_s"]["type"][1], "null");
        assert_eq!(
            schema["required"].as_array().unwrap().len(),
            PERIOD_FIELDS.len()
        );
        // A record's values have the declared types.
        let record: serde_json::Value = serde_json::to_value(example_record(1)).unwrap();
        for (name, ty) in PERIOD_FIELDS {
            let v = &record[*name];
            let ok = match ty {
                FieldType::Number => v.is_number(),
                FieldType::OptionalNumber => v.is_number() || v.is_null(),
                FieldType::Text => v.is_string(),
                FieldType::OptionalText => v.is_string() || v.is_null(),
                FieldType::Bool => v.is_boolean(),
            };
            assert!(ok, "{name}: {v}");
        }
    }
}
