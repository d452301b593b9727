//! What the service knows about stations and trials: pure state, updated from what arrives
//! over Zenoh and read by the HTTP handlers, with time passed in so tests need no clock.
//!
//! A station is identified by its trial and role, written `<trial>.<role>` in URLs (trial
//! names are `[a-z0-9_-]`, so the dot is unambiguous). It is **alive** while its Zenoh
//! liveliness token is present, and **stale** when its last status is older than the
//! configured age: a station that hangs without leaving Zenoh goes stale, one that exits
//! loses its token at once. A status arriving marks the station alive again (seen after a
//! station restarts under a running service: its new token was not always reported).

use std::collections::{BTreeMap, VecDeque};
use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use protocol::Role;
use protocol::keyexpr::{KeyError, PREFIX, TrialName};
use protocol::status::{STATUS_SCHEMA, StationStatus, TracePoint};
use serde::Serialize;

/// A station: its trial and role.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct StationId {
    /// The trial.
    pub trial: String,
    /// The role.
    pub role: Role,
}

/// A station id that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StationIdError {
    /// Not `<trial>.<role>`.
    #[error("a station id is `<trial>.<role>`, e.g. `default.slave`")]
    Shape,
    /// The trial name is invalid.
    #[error(transparent)]
    Trial(#[from] KeyError),
    /// The role is neither `master` nor `slave`.
    #[error("unknown role {0:?} (master | slave)")]
    Role(String),
}

fn parse_role(role: &str) -> Result<Role, StationIdError> {
    match role {
        "master" => Ok(Role::Master),
        "slave" => Ok(Role::Slave),
        other => Err(StationIdError::Role(other.to_owned())),
    }
}

impl StationId {
    /// The station of `trial` (validated) and `role`.
    ///
    /// # Errors
    /// An invalid trial name.
    pub fn new(trial: &str, role: Role) -> Result<Self, StationIdError> {
        Ok(Self {
            trial: TrialName::new(trial)?.as_str().to_owned(),
            role,
        })
    }

    /// The station a liveliness key `telehaptic/<trial>/<role>` names.
    ///
    /// # Errors
    /// Any other key.
    pub fn from_liveliness_key(key: &str) -> Result<Self, StationIdError> {
        let mut parts = key.split('/');
        match (parts.next(), parts.next(), parts.next(), parts.next()) {
            (Some(PREFIX), Some(trial), Some(role), None) => Self::new(trial, parse_role(role)?),
            _ => Err(StationIdError::Shape),
        }
    }
}

impl StationId {
    /// The key of one of this station's streams, e.g. its `…/command` key (`None` cannot
    /// happen for an id built by this module, whose trial names are validated).
    #[must_use]
    pub fn key(&self, stream: protocol::keyexpr::Stream) -> Option<String> {
        let trial = TrialName::new(&self.trial).ok()?;
        Some(protocol::keyexpr::StationKey::new(trial, self.role, stream).to_string())
    }
}

impl fmt::Display for StationId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.trial, self.role.as_str())
    }
}

impl FromStr for StationId {
    type Err = StationIdError;
    fn from_str(s: &str) -> Result<Self, StationIdError> {
        let (trial, role) = s.rsplit_once('.').ok_or(StationIdError::Shape)?;
        Self::new(trial, parse_role(role)?)
    }
}

/// A status document that was not accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatusError {
    /// Another schema version.
    #[error("status schema {got}, this service reads {STATUS_SCHEMA}")]
    Schema {
        /// What the document says.
        got: u32,
    },
    /// The trial name is invalid.
    #[error(transparent)]
    Id(#[from] StationIdError),
    /// The body names another station than the key it was published on: a party allowed to
    /// publish on one station's key posing as another.
    #[error("a status on {key}'s key says it is {body}'s")]
    KeyMismatch {
        /// The station the key names.
        key: String,
        /// The station the body names.
        body: String,
    },
    /// The registry holds [`MAX_STATIONS`] stations, none of them ended.
    #[error("the registry is full ({MAX_STATIONS} stations, none ended)")]
    Full,
}

/// Stations the registry holds at most. A new one beyond it takes the place of the ended
/// station heard from longest ago (no liveliness token, stale); with none ended it is
/// refused.
pub const MAX_STATIONS: usize = 256;

/// Status documents dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rejections {
    /// Too large, not UTF-8, not a status, another schema, a bad trial name.
    pub malformed: u64,
    /// The body names another station than its key.
    pub key_mismatch: u64,
    /// A new station while the registry was full of live ones.
    pub registry_full: u64,
}

/// One station as last heard.
#[derive(Debug, Clone)]
struct Entry {
    status: Option<StationStatus>,
    alive: bool,
    /// Its liveliness token is present (as last reported by liveliness alone).
    token: bool,
    first_seen: SystemTime,
    last_heard: Instant,
    last_heard_wall: SystemTime,
    statuses: u64,
    /// The last [`LIVE_TRACE_POINTS`] trace points, for the live page.
    trace: VecDeque<TracePoint>,
}

/// Trace points kept per station for the live page (5 s at the stations' 100 Hz).
pub const LIVE_TRACE_POINTS: usize = 500;

/// A station on the live page: its state and timing, and its recent trace.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveStation {
    /// `<trial>.<role>`.
    pub id: String,
    /// Safety state, if a status arrived.
    pub state: Option<String>,
    /// Latched fault.
    pub fault: Option<String>,
    /// Liveliness token present.
    pub alive: bool,
    /// No recent status.
    pub stale: bool,
    /// Loop rate (Hz), lateness p99 (µs), round trip (µs), samples lost.
    pub rate_hz: Option<f64>,
    /// See `rate_hz`.
    pub lateness_p99_us: Option<f64>,
    /// See `rate_hz`.
    pub rtt_us: Option<f64>,
    /// See `rate_hz`.
    pub samples_lost: Option<u64>,
    /// Frames the station refused (garbage, oversized, another pair's).
    pub frames_rejected: Option<u64>,
    /// Commands the station refused (a peer's acknowledge, an unsigned start).
    pub commands_refused: Option<u64>,
    /// The recent trace, oldest first.
    pub trace: Vec<TracePoint>,
}

/// The registry of every station heard of.
#[derive(Debug, Clone)]
pub struct Registry {
    stations: BTreeMap<StationId, Entry>,
    stale_after: Duration,
    rejected: Rejections,
    evicted: u64,
}

/// A station as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct StationView {
    /// `<trial>.<role>`.
    pub id: String,
    /// The trial.
    pub trial: String,
    /// `master` or `slave`.
    #[schema(value_type = String)]
    pub role: &'static str,
    /// Its liveliness token is present.
    pub alive: bool,
    /// Its last status is older than the configured age (or none arrived).
    pub stale: bool,
    /// Seconds since anything was heard from it.
    pub last_seen_age_s: f64,
    /// When it was first heard of (Unix seconds).
    pub first_seen_unix_s: f64,
    /// Status documents received.
    pub statuses_received: u64,
    /// The last status, as the station published it.
    pub status: Option<StationStatus>,
}

/// A trial as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TrialView {
    /// The trial.
    pub trial: String,
    /// Its stations' ids.
    pub stations: Vec<String>,
    /// When its first station was first heard of (Unix seconds).
    pub first_seen_unix_s: f64,
    /// When anything was last heard from it (Unix seconds).
    pub last_seen_unix_s: f64,
    /// `faulted` if a station latched a fault; else `recording_failed` if a station's
    /// recording failed (it held and ended the trial); else `running` while a station is alive
    /// and fresh; otherwise `ended`.
    #[schema(value_type = String)]
    pub outcome: &'static str,
}

fn unix_s(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl Registry {
    /// An empty registry calling a station stale after `stale_after`.
    #[must_use]
    pub fn new(stale_after: Duration) -> Self {
        Self {
            stations: BTreeMap::new(),
            stale_after,
            rejected: Rejections::default(),
            evicted: 0,
        }
    }

    /// Makes room for a new station: forgets the ended station heard from longest ago.
    ///
    /// # Errors
    /// [`StatusError::Full`] when every station held is alive or fresh.
    fn make_room(&mut self, now: Instant) -> Result<(), StatusError> {
        let oldest_ended = self
            .stations
            .iter()
            .filter(|(_, e)| {
                !e.token && now.saturating_duration_since(e.last_heard) > self.stale_after
            })
            .min_by_key(|(_, e)| e.last_heard)
            .map(|(id, _)| id.clone());
        let id = oldest_ended.ok_or(StatusError::Full)?;
        self.stations.remove(&id);
        self.evicted += 1;
        Ok(())
    }

    fn entry(
        &mut self,
        id: StationId,
        now: Instant,
        wall: SystemTime,
    ) -> Result<&mut Entry, StatusError> {
        if !self.stations.contains_key(&id) && self.stations.len() >= MAX_STATIONS {
            self.make_room(now)?;
        }
        let e = self.stations.entry(id).or_insert_with(|| Entry {
            status: None,
            alive: false,
            token: false,
            first_seen: wall,
            last_heard: now,
            last_heard_wall: wall,
            statuses: 0,
            trace: VecDeque::with_capacity(LIVE_TRACE_POINTS),
        });
        e.last_heard = now;
        e.last_heard_wall = wall;
        Ok(e)
    }

    /// A status document arrived at `now` (`wall` on the wall clock) on the status key of
    /// station `key`: the station is the key's, and a body that names another is refused.
    ///
    /// # Errors
    /// Another schema version, an invalid trial name, a body naming another station than the
    /// key, or a full registry: the document is dropped and counted by reason.
    pub fn on_status(
        &mut self,
        now: Instant,
        wall: SystemTime,
        key: &StationId,
        status: StationStatus,
    ) -> Result<(), StatusError> {
        let accepted = if status.schema == STATUS_SCHEMA {
            StationId::new(&status.trial, status.role).map_err(StatusError::from)
        } else {
            Err(StatusError::Schema { got: status.schema })
        };
        let id = accepted.inspect_err(|_| self.rejected.malformed += 1)?;
        if id != *key {
            self.rejected.key_mismatch += 1;
            return Err(StatusError::KeyMismatch {
                key: key.to_string(),
                body: id.to_string(),
            });
        }
        let e = match self.entry(id, now, wall) {
            Ok(e) => e,
            Err(full) => {
                self.rejected.registry_full += 1;
                return Err(full);
            }
        };
        // A station that publishes is in Zenoh, even if its token's re-appearance after a
        // restart was not seen (the liveliness subscriber may miss it across a reconnect).
        e.alive = true;
        // A new trial run restarts the station's clock: its old trace no longer lines up.
        if e.trace.back().is_some_and(|last| {
            status
                .trace
                .first()
                .is_some_and(|p| p.time_ns < last.time_ns)
        }) {
            e.trace.clear();
        }
        for p in &status.trace {
            if e.trace.len() == LIVE_TRACE_POINTS {
                e.trace.pop_front();
            }
            e.trace.push_back(*p);
        }
        e.status = Some(status);
        e.statuses += 1;
        Ok(())
    }

    /// A station's liveliness token appeared (`alive`) or went away (a station never heard
    /// of that goes away is not added; one that appears while the registry is full of live
    /// stations is not either).
    pub fn on_liveliness(&mut self, now: Instant, wall: SystemTime, id: StationId, alive: bool) {
        if !alive && !self.stations.contains_key(&id) {
            return;
        }
        if let Ok(e) = self.entry(id, now, wall) {
            e.alive = alive;
            e.token = alive;
        }
    }

    /// A document on a status key that is not a status (too large, not UTF-8, not JSON of
    /// the schema, a key that names no station): counted with the rejected ones.
    pub fn on_malformed(&mut self) {
        self.rejected.malformed += 1;
    }

    /// Status documents dropped so far, by reason.
    #[must_use]
    pub fn rejections(&self) -> Rejections {
        self.rejected
    }

    /// Stations held now, and ended ones forgotten to make room so far.
    #[must_use]
    pub fn occupancy(&self) -> (usize, u64) {
        (self.stations.len(), self.evicted)
    }

    fn view(&self, now: Instant, id: &StationId, e: &Entry) -> StationView {
        let age = now.saturating_duration_since(e.last_heard);
        StationView {
            id: id.to_string(),
            trial: id.trial.clone(),
            role: id.role.as_str(),
            alive: e.alive,
            stale: e.status.is_none() || age > self.stale_after,
            last_seen_age_s: age.as_secs_f64(),
            first_seen_unix_s: unix_s(e.first_seen),
            statuses_received: e.statuses,
            status: e.status.clone(),
        }
    }

    /// Every station, by id.
    #[must_use]
    pub fn stations(&self, now: Instant) -> Vec<StationView> {
        self.stations
            .iter()
            .map(|(id, e)| self.view(now, id, e))
            .collect()
    }

    /// Every station for the live page.
    #[must_use]
    pub fn live(&self, now: Instant) -> Vec<LiveStation> {
        self.stations
            .iter()
            .map(|(id, e)| {
                let v = self.view(now, id, e);
                let s = e.status.as_ref();
                LiveStation {
                    id: v.id,
                    state: s.map(|s| s.state.clone()),
                    fault: s.and_then(|s| s.fault.clone()),
                    alive: v.alive,
                    stale: v.stale,
                    rate_hz: s.map(|s| s.timing.rate_hz),
                    lateness_p99_us: s.map(|s| s.timing.lateness_p99_us),
                    rtt_us: s.and_then(|s| s.link.rtt_us),
                    samples_lost: s.map(|s| s.link.samples_lost),
                    frames_rejected: s.map(|s| s.link.frames_rejected),
                    commands_refused: s.map(|s| s.link.commands_refused),
                    trace: e.trace.iter().copied().collect(),
                }
            })
            .collect()
    }

    /// One station.
    #[must_use]
    pub fn station(&self, now: Instant, id: &StationId) -> Option<StationView> {
        self.stations.get(id).map(|e| self.view(now, id, e))
    }

    /// Every trial, by name.
    #[must_use]
    pub fn trials(&self, now: Instant) -> Vec<TrialView> {
        let mut trials: BTreeMap<&str, TrialView> = BTreeMap::new();
        for (id, e) in &self.stations {
            let v = self.view(now, id, e);
            let t = trials.entry(&id.trial).or_insert_with(|| TrialView {
                trial: id.trial.clone(),
                stations: Vec::new(),
                first_seen_unix_s: f64::INFINITY,
                last_seen_unix_s: 0.0,
                outcome: "ended",
            });
            t.stations.push(v.id);
            t.first_seen_unix_s = t.first_seen_unix_s.min(unix_s(e.first_seen));
            t.last_seen_unix_s = t.last_seen_unix_s.max(unix_s(e.last_heard_wall));
            let faulted = e.status.as_ref().is_some_and(|s| s.state == "faulted");
            let unrecorded = e
                .status
                .as_ref()
                .is_some_and(|s| s.fault.as_deref() == Some("recording_failed"));
            t.outcome = match (t.outcome, faulted, unrecorded, v.alive && !v.stale) {
                ("faulted", ..) | (_, true, ..) => "faulted",
                ("recording_failed", ..) | (_, _, true, _) => "recording_failed",
                (_, _, _, true) | ("running", ..) => "running",
                _ => "ended",
            };
        }
        trials.into_values().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(trial: &str, role: Role, state: &str) -> StationStatus {
        StationStatus {
            trial: trial.into(),
            role,
            state: state.into(),
            ..StationStatus::example()
        }
    }

    #[test]
    fn station_ids_round_trip_and_refuse_what_is_not_one() {
        let id: StationId = "live-soft.slave".parse().unwrap();
        assert_eq!((id.trial.as_str(), id.role), ("live-soft", Role::Slave));
        assert_eq!(id.to_string(), "live-soft.slave");
        for bad in [
            "../etc.slave",
            "a.b",
            "noslash",
            ".master",
            "UP.master",
            "a.master.x",
        ] {
            assert!(bad.parse::<StationId>().is_err(), "{bad}");
        }
        let live = StationId::from_liveliness_key("telehaptic/t1/master").unwrap();
        assert_eq!(live.to_string(), "t1.master");
        assert!(StationId::from_liveliness_key("telehaptic/t1/master/status").is_err());
        assert!(StationId::from_liveliness_key("other/t1/master").is_err());
    }

    #[test]
    fn stations_go_stale_without_status_and_trials_say_how_they_ended() {
        let t0 = Instant::now();
        let wall = SystemTime::now();
        let mut r = Registry::new(Duration::from_secs(2));
        let m = StationId::new("t1", Role::Master).unwrap();
        let sl = StationId::new("t1", Role::Slave).unwrap();
        r.on_liveliness(t0, wall, m.clone(), true);
        assert!(r.station(t0, &m).unwrap().stale, "alive but no status yet");
        r.on_status(t0, wall, &m, status("t1", Role::Master, "engaged"))
            .unwrap();
        r.on_status(t0, wall, &sl, status("t1", Role::Slave, "engaged"))
            .unwrap();
        let now = t0 + Duration::from_secs(1);
        let v = r.station(now, &m).unwrap();
        assert!(v.alive && !v.stale, "{v:?}");
        assert_eq!(v.statuses_received, 1);
        assert_eq!(r.trials(now)[0].outcome, "running");
        assert_eq!(r.trials(now)[0].stations, ["t1.master", "t1.slave"]);
        // Three seconds without status: stale, and the trial has ended.
        let later = t0 + Duration::from_secs(3);
        assert!(r.station(later, &m).unwrap().stale);
        assert_eq!(r.trials(later)[0].outcome, "ended");
        // A station whose recording failed marks it, unless a fault does.
        let mut held = status("t1", Role::Master, "safe_hold");
        held.fault = Some("recording_failed".into());
        r.on_status(later, wall, &m, held).unwrap();
        assert_eq!(r.trials(later)[0].outcome, "recording_failed");
        // A latched fault marks the trial, whatever else is true.
        r.on_status(later, wall, &sl, status("t1", Role::Slave, "faulted"))
            .unwrap();
        assert_eq!(r.trials(later)[0].outcome, "faulted");
    }

    #[test]
    fn foreign_documents_are_counted_not_kept() {
        let mut r = Registry::new(Duration::from_secs(2));
        let (now, wall) = (Instant::now(), SystemTime::now());
        let key = StationId::new("t1", Role::Master).unwrap();
        let mut old = status("t1", Role::Master, "idle");
        old.schema = 1;
        assert_eq!(
            r.on_status(now, wall, &key, old),
            Err(StatusError::Schema { got: 1 })
        );
        assert!(
            r.on_status(now, wall, &key, status("Bad Name", Role::Master, "idle"))
                .is_err()
        );
        // Published on the master's key, a body claiming the slave, or another trial.
        for (trial, role) in [("t1", Role::Slave), ("t2", Role::Master)] {
            assert!(matches!(
                r.on_status(now, wall, &key, status(trial, role, "engaged")),
                Err(StatusError::KeyMismatch { .. })
            ));
        }
        assert_eq!(
            r.rejections(),
            Rejections {
                malformed: 2,
                key_mismatch: 2,
                registry_full: 0
            }
        );
        assert!(r.stations(now).is_empty());
        // A station never heard of that leaves adds nothing.
        r.on_liveliness(now, wall, key, false);
        assert!(r.stations(now).is_empty());
    }

    #[test]
    fn the_registry_is_bounded_and_makes_room_from_ended_stations_only() {
        let mut r = Registry::new(Duration::from_secs(2));
        let (t0, wall) = (Instant::now(), SystemTime::now());
        let station = |i: usize| StationId::new(&format!("trial-{i}"), Role::Slave).unwrap();
        for i in 0..MAX_STATIONS {
            r.on_status(
                t0,
                wall,
                &station(i),
                status(&format!("trial-{i}"), Role::Slave, "engaged"),
            )
            .unwrap();
        }
        // All fresh: a new one is refused, and counted.
        let next = MAX_STATIONS;
        assert_eq!(
            r.on_status(
                t0,
                wall,
                &station(next),
                status(&format!("trial-{next}"), Role::Slave, "idle")
            ),
            Err(StatusError::Full)
        );
        assert_eq!(r.rejections().registry_full, 1);
        // Stations heard from once, 3 s apart (each is stale when the next arrives): 10^4 new
        // names keep it at the bound, each taking the place of the oldest ended one.
        let mut at = t0;
        for i in 0..10_000_u64 {
            at += Duration::from_secs(3);
            let name = format!("random-{i}");
            let id = StationId::new(&name, Role::Master).unwrap();
            r.on_status(at, wall, &id, status(&name, Role::Master, "idle"))
                .unwrap();
        }
        assert_eq!(r.occupancy(), (MAX_STATIONS, 10_000));
        assert!(
            r.station(at, &station(0)).is_none(),
            "the oldest went first"
        );
        assert!(
            r.station(at, &StationId::new("random-9999", Role::Master).unwrap())
                .is_some()
        );
    }
}
