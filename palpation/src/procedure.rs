//! The measurement protocol of §5.2.2 and §5.3.2 as a pure, allocation-free state machine: the
//! stage carries the specimen to each measurement point (the five of Fig. 5-6, in the thesis's
//! order Center–Right–Left–Down–Up), the probe finds the surface, backs off, and pushes at a
//! slow constant velocity until it has deformed the tissue by the set depth (Fig. 5-5), then
//! retracts. The station's control loop calls [`Measurement::step`] every period and tracks
//! the targets it returns with position control; this module never sees an actuator.
//!
//! # Phases of one push
//!
//! ```text
//!   Positioning ─► Approach ─(force ≥ threshold)─► Backoff ─► Push ─(q ≥ contact + depth)─► Retract ─► next
//!                  probe forward at the approach     back by     at the push velocity,          to home
//!                  velocity, looking for the surface  backoff_m  contact found again
//! ```
//!
//! The push starts `backoff_m` short of the surface, so the probe crosses first contact at the
//! push velocity: the recording holds the force from zero, and the deformation reference can be
//! read from it ([`crate::push`]). Contact is a 10 Hz low-passed force above the threshold
//! (default ten times the sensor's resolution): the raw samples carry the sensor's full-band
//! noise, 22 times the resolution at 10 kHz.
//!
//! # Safety
//!
//! Every period, before anything else, the raw reading is checked: a non-finite input, a
//! saturated sensor or a force beyond the limit (default 80 % of the sensor's range) ends the
//! measurement. The probe then retracts from where it *is* to home at the approach velocity and
//! the protocol ends in [`Phase::Aborted`] with the reason; no further push starts. (The
//! station's loop enforces its own current limit and non-finite checks on top.)

use serde::{Deserialize, Serialize};

use crate::sensor::{ForceReading, ForceSensorSpec};

/// A protocol's settings (TOML `[palpation.protocol]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushProtocol {
    /// Push velocities (m/s), each point pushed once at each, in order: one for a stiffness
    /// measurement (10 µm/s in the thesis), several for the viscosity check of §5.2.2.
    pub velocities_m_s: Vec<f64>,
    /// Deformation at which a push stops (m): 500 µm for a testis, 100 µm for a tubule.
    pub max_deformation_m: f64,
    /// Speed of the approach, backoff and retraction (m/s).
    pub approach_velocity_m_s: f64,
    /// How far short of the surface a push starts (m).
    pub backoff_m: f64,
    /// How far the probe may travel from home looking for the surface (m).
    pub max_approach_m: f64,
    /// Low-passed force that means contact (N); default ten times the sensor's resolution.
    pub contact_threshold_n: Option<f64>,
    /// Force at which the measurement stops (N); default 80 % of the sensor's range.
    pub force_limit_n: Option<f64>,
    /// Stage positions of the measurement points (m, work space X Y Z).
    pub points_m: Vec<[f64; 3]>,
    /// The stage's travel speed between points (m/s).
    pub stage_speed_m_s: f64,
    /// Stage error below which it has arrived (m).
    pub stage_tolerance_m: f64,
}

/// Fig. 5-6's five points, 1 mm apart on the stage's Y (right, left) and Z (down, up) axes, in
/// the thesis's order Center–Right–Left–Down–Up.
pub const FIVE_POINTS_M: [[f64; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [0.0, 1e-3, 0.0],
    [0.0, -1e-3, 0.0],
    [0.0, 0.0, -1e-3],
    [0.0, 0.0, 1e-3],
];

impl Default for PushProtocol {
    fn default() -> Self {
        Self {
            velocities_m_s: vec![10e-6],
            max_deformation_m: 500e-6,
            approach_velocity_m_s: 100e-6,
            backoff_m: 20e-6,
            max_approach_m: 3e-3,
            contact_threshold_n: None,
            force_limit_n: None,
            points_m: FIVE_POINTS_M.to_vec(),
            stage_speed_m_s: 1e-3,
            stage_tolerance_m: 1e-6,
        }
    }
}

/// A protocol that cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("palpation.protocol.{field}: {reason}")]
pub struct ProtocolError {
    /// The field.
    pub field: &'static str,
    /// Why.
    pub reason: String,
}

fn positive(field: &'static str, v: f64) -> Result<(), ProtocolError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ProtocolError {
            field,
            reason: format!("{v} must be positive and finite"),
        })
    }
}

impl PushProtocol {
    /// The contact threshold for `sensor` (N).
    #[must_use]
    pub fn contact_threshold_for(&self, sensor: &ForceSensorSpec) -> f64 {
        self.contact_threshold_n
            .unwrap_or(10.0 * sensor.resolution_n)
    }

    /// The force limit for `sensor` (N).
    #[must_use]
    pub fn force_limit_for(&self, sensor: &ForceSensorSpec) -> f64 {
        self.force_limit_n.unwrap_or(0.8 * sensor.range_n)
    }

    /// Checks every field against `sensor`, naming the first bad one.
    ///
    /// # Errors
    /// [`ProtocolError`].
    pub fn validate(&self, sensor: &ForceSensorSpec) -> Result<(), ProtocolError> {
        if self.velocities_m_s.is_empty() {
            return Err(ProtocolError {
                field: "velocities_m_s",
                reason: "needs at least one velocity".into(),
            });
        }
        for v in &self.velocities_m_s {
            positive("velocities_m_s", *v)?;
        }
        positive("max_deformation_m", self.max_deformation_m)?;
        positive("approach_velocity_m_s", self.approach_velocity_m_s)?;
        positive("backoff_m", self.backoff_m)?;
        positive("max_approach_m", self.max_approach_m)?;
        positive("stage_speed_m_s", self.stage_speed_m_s)?;
        positive("stage_tolerance_m", self.stage_tolerance_m)?;
        let threshold = self.contact_threshold_for(sensor);
        positive("contact_threshold_n", threshold)?;
        let limit = self.force_limit_for(sensor);
        positive("force_limit_n", limit)?;
        if limit <= threshold || limit > sensor.range_n {
            return Err(ProtocolError {
                field: "force_limit_n",
                reason: format!(
                    "{limit} N must lie above the contact threshold ({threshold} N) and within \
                     the sensor's range ({} N)",
                    sensor.range_n
                ),
            });
        }
        if self.points_m.is_empty() {
            return Err(ProtocolError {
                field: "points_m",
                reason: "needs at least one measurement point".into(),
            });
        }
        if self.points_m.iter().flatten().any(|v| !v.is_finite()) {
            return Err(ProtocolError {
                field: "points_m",
                reason: "every coordinate must be finite".into(),
            });
        }
        Ok(())
    }
}

/// Where the measurement is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// The stage carries the specimen to the next point; the probe waits at home.
    Positioning,
    /// The probe moves forward looking for the surface.
    Approach,
    /// The probe backs off the surface to start the push.
    Backoff,
    /// The constant-velocity push.
    Push,
    /// The probe returns home.
    Retract,
    /// A fault stopped the measurement; the probe retracts home.
    Stopping,
    /// Every point and velocity measured.
    Done,
    /// Stopped by a fault, probe home.
    Aborted,
}

impl Phase {
    /// Its name, as recorded.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Positioning => "positioning",
            Self::Approach => "approach",
            Self::Backoff => "backoff",
            Self::Push => "push",
            Self::Retract => "retract",
            Self::Stopping => "stopping",
            Self::Done => "done",
            Self::Aborted => "aborted",
        }
    }

    /// Whether the measurement has ended.
    #[must_use]
    pub fn finished(self) -> bool {
        matches!(self, Self::Done | Self::Aborted)
    }
}

/// Why a measurement stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProtocolFault {
    /// The force exceeded the limit.
    ForceLimit,
    /// The sensor reported the end of its range.
    SensorSaturated,
    /// A position or force was NaN or infinite.
    NonFinite,
    /// The probe travelled `max_approach_m` without finding the surface.
    NoContact,
    /// The operator (a signal) stopped the trial.
    Operator,
}

impl ProtocolFault {
    /// Its name, as recorded.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::ForceLimit => "force_limit",
            Self::SensorSaturated => "sensor_saturated",
            Self::NonFinite => "non_finite",
            Self::NoContact => "no_contact",
            Self::Operator => "operator",
        }
    }
}

/// What the loop should do this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProtocolCommand {
    /// Probe position target (m, from home, positive into the tissue).
    pub probe_position_m: f64,
    /// Its velocity feed-forward (m/s).
    pub probe_velocity_m_s: f64,
    /// Stage position target (m, work space).
    pub stage_position_m: [f64; 3],
    /// Its velocity feed-forward (m/s).
    pub stage_velocity_m_s: [f64; 3],
    /// The phase after this period.
    pub phase: Phase,
    /// The measurement point (index into `points_m`).
    pub point: usize,
    /// The push velocity's index into `velocities_m_s`.
    pub velocity_index: usize,
    /// Pushes completed so far.
    pub pushes_done: usize,
    /// Where this push found the surface (m), once it has.
    pub contact_m: Option<f64>,
    /// The 10 Hz low-passed force (N).
    pub filtered_force_n: f64,
    /// The fault, once one stopped the measurement.
    pub fault: Option<ProtocolFault>,
}

/// A constant-speed move from `from_m` to `to_m` starting at `t0_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    from_m: f64,
    to_m: f64,
    speed_m_s: f64,
    t0_s: f64,
}

impl Ramp {
    fn hold(at_m: f64) -> Self {
        Self {
            from_m: at_m,
            to_m: at_m,
            speed_m_s: 1.0,
            t0_s: 0.0,
        }
    }

    fn at(&self, t_s: f64) -> (f64, f64) {
        let span = self.to_m - self.from_m;
        let travelled = self.speed_m_s * (t_s - self.t0_s).max(0.0);
        if travelled >= span.abs() {
            (self.to_m, 0.0)
        } else {
            let dir = span.signum();
            (self.from_m + dir * travelled, dir * self.speed_m_s)
        }
    }

    fn arrived(&self, t_s: f64) -> bool {
        self.at(t_s).1 == 0.0
    }
}

/// Consecutive periods within tolerance before the stage counts as arrived.
const STAGE_SETTLE_PERIODS: u32 = 100;

/// A running measurement of one specimen.
#[derive(Debug, Clone)]
pub struct Measurement {
    protocol: PushProtocol,
    threshold_n: f64,
    limit_n: f64,
    filter_tau_s: f64,
    filtered_n: f64,
    phase: Phase,
    point: usize,
    velocity_index: usize,
    pushes_done: usize,
    probe: Ramp,
    stage: [Ramp; 3],
    stage_settled: u32,
    surface_m: Option<f64>,
    contact_m: Option<f64>,
    fault: Option<ProtocolFault>,
}

impl Measurement {
    /// A measurement with `protocol` on `sensor`, the probe at home (0) and the stage at
    /// `stage_at_m`, starting at `now_s`.
    ///
    /// # Errors
    /// [`ProtocolError`] for a protocol that cannot run.
    pub fn new(
        protocol: PushProtocol,
        sensor: &ForceSensorSpec,
        stage_at_m: [f64; 3],
        now_s: f64,
    ) -> Result<Self, ProtocolError> {
        protocol.validate(sensor)?;
        let mut m = Self {
            threshold_n: protocol.contact_threshold_for(sensor),
            limit_n: protocol.force_limit_for(sensor),
            filter_tau_s: 1.0
                / (2.0 * std::f64::consts::PI * crate::sensor::RESOLUTION_BANDWIDTH_HZ),
            protocol,
            filtered_n: 0.0,
            phase: Phase::Positioning,
            point: 0,
            velocity_index: 0,
            pushes_done: 0,
            probe: Ramp::hold(0.0),
            stage: stage_at_m.map(Ramp::hold),
            stage_settled: 0,
            surface_m: None,
            contact_m: None,
            fault: None,
        };
        m.start_positioning(stage_at_m, now_s);
        Ok(m)
    }

    /// The protocol being run.
    #[must_use]
    pub fn protocol(&self) -> &PushProtocol {
        &self.protocol
    }

    /// The force limit in force (N).
    #[must_use]
    pub fn force_limit_n(&self) -> f64 {
        self.limit_n
    }

    /// The contact threshold in force (N).
    #[must_use]
    pub fn contact_threshold_n(&self) -> f64 {
        self.threshold_n
    }

    /// Starts the protocol again from its first point (the next specimen), the stage at
    /// `stage_at_m`. Never allocates.
    pub fn restart(&mut self, stage_at_m: [f64; 3], now_s: f64) {
        self.point = 0;
        self.velocity_index = 0;
        self.pushes_done = 0;
        self.surface_m = None;
        self.contact_m = None;
        self.fault = None;
        self.filtered_n = 0.0;
        self.probe = Ramp::hold(0.0);
        self.start_positioning(stage_at_m, now_s);
    }

    /// Stops the measurement as a fault would (the probe retracts home from `probe_m`), unless
    /// it has already ended.
    pub fn operator_stop(&mut self, probe_m: f64, now_s: f64) {
        if !matches!(self.phase, Phase::Stopping | Phase::Aborted | Phase::Done) {
            self.stop(ProtocolFault::Operator, probe_m, now_s);
        }
    }

    fn start_positioning(&mut self, stage_at_m: [f64; 3], now_s: f64) {
        let target = self.protocol.points_m[self.point];
        let distance = stage_at_m
            .iter()
            .zip(target)
            .map(|(a, b)| (b - a).powi(2))
            .sum::<f64>()
            .sqrt();
        // One straight line in work space: each axis's speed is its share of the distance.
        for (axis, ramp) in self.stage.iter_mut().enumerate() {
            let share = if distance > 0.0 {
                (target[axis] - stage_at_m[axis]).abs() / distance
            } else {
                1.0
            };
            *ramp = Ramp {
                from_m: stage_at_m[axis],
                to_m: target[axis],
                speed_m_s: (self.protocol.stage_speed_m_s * share).max(f64::MIN_POSITIVE),
                t0_s: now_s,
            };
        }
        self.stage_settled = 0;
        self.phase = Phase::Positioning;
    }

    fn move_probe(&mut self, from_m: f64, to_m: f64, speed_m_s: f64, now_s: f64) {
        self.probe = Ramp {
            from_m,
            to_m,
            speed_m_s,
            t0_s: now_s,
        };
    }

    fn stop(&mut self, fault: ProtocolFault, probe_m: f64, now_s: f64) {
        self.fault = Some(fault);
        self.phase = Phase::Stopping;
        // From where the probe is, not where it was told to be; a non-finite reading leaves the
        // target where it was (the loop cuts the current on its own check).
        let from = if probe_m.is_finite() {
            probe_m
        } else {
            self.probe.at(now_s).0
        };
        self.move_probe(from, 0.0, self.protocol.approach_velocity_m_s, now_s);
    }

    /// One period at `now_s` (`period_s` since the last): the probe's measured position
    /// `probe_m`, the sensor's `reading` and the stage's measured work-space position. Never
    /// allocates.
    pub fn step(
        &mut self,
        now_s: f64,
        period_s: f64,
        probe_m: f64,
        reading: ForceReading,
        stage_m: [f64; 3],
    ) -> ProtocolCommand {
        let f = reading.force_n;
        if period_s.is_finite() && period_s > 0.0 && f.is_finite() {
            let a = period_s / (self.filter_tau_s + period_s);
            self.filtered_n += a * (f - self.filtered_n);
        }
        if !matches!(self.phase, Phase::Stopping | Phase::Aborted) {
            let fault = if !(probe_m.is_finite() && f.is_finite())
                || stage_m.iter().any(|v| !v.is_finite())
            {
                Some(ProtocolFault::NonFinite)
            } else if reading.saturated {
                Some(ProtocolFault::SensorSaturated)
            } else if f.abs() > self.limit_n {
                Some(ProtocolFault::ForceLimit)
            } else {
                None
            };
            if let Some(fault) = fault {
                self.stop(fault, probe_m, now_s);
            }
        }
        let v_push = self.protocol.velocities_m_s[self.velocity_index];
        let depth = self.protocol.max_deformation_m;
        let slow = self.protocol.approach_velocity_m_s;
        match self.phase {
            Phase::Positioning => {
                let arrived = self.stage.iter().zip(stage_m).all(|(r, q)| {
                    r.arrived(now_s) && (r.to_m - q).abs() <= self.protocol.stage_tolerance_m
                });
                self.stage_settled = if arrived { self.stage_settled + 1 } else { 0 };
                if self.stage_settled >= STAGE_SETTLE_PERIODS {
                    self.phase = Phase::Approach;
                    self.surface_m = None;
                    self.contact_m = None;
                    self.move_probe(0.0, self.protocol.max_approach_m, slow, now_s);
                }
            }
            Phase::Approach => {
                if self.filtered_n >= self.threshold_n {
                    self.surface_m = Some(probe_m);
                    self.phase = Phase::Backoff;
                    let back = (probe_m - self.protocol.backoff_m).max(0.0);
                    self.move_probe(probe_m, back, slow, now_s);
                } else if self.probe.arrived(now_s) {
                    self.stop(ProtocolFault::NoContact, probe_m, now_s);
                }
            }
            Phase::Backoff => {
                // Out of contact again (the filter has let go) and at the start point.
                if self.probe.arrived(now_s) && self.filtered_n < 0.5 * self.threshold_n {
                    self.phase = Phase::Push;
                    let start = self.probe.to_m;
                    let end =
                        start + self.protocol.backoff_m + depth + self.protocol.max_approach_m;
                    self.move_probe(start, end, v_push, now_s);
                }
            }
            Phase::Push => {
                if self.contact_m.is_none() && self.filtered_n >= self.threshold_n {
                    self.contact_m = Some(probe_m);
                }
                match self.contact_m {
                    Some(c) if probe_m >= c + depth => {
                        self.pushes_done += 1;
                        self.phase = Phase::Retract;
                        self.move_probe(probe_m, 0.0, slow, now_s);
                    }
                    None if self.probe.arrived(now_s) => {
                        self.stop(ProtocolFault::NoContact, probe_m, now_s);
                    }
                    _ => {}
                }
            }
            Phase::Retract => {
                if self.probe.arrived(now_s) {
                    if self.velocity_index + 1 < self.protocol.velocities_m_s.len() {
                        self.velocity_index += 1;
                        // Same point: find the surface again (it may have crept) and push.
                        self.phase = Phase::Approach;
                        self.surface_m = None;
                        self.contact_m = None;
                        self.move_probe(0.0, self.protocol.max_approach_m, slow, now_s);
                    } else if self.point + 1 < self.protocol.points_m.len() {
                        self.point += 1;
                        self.velocity_index = 0;
                        let at = self.stage.map(|r| r.at(now_s).0);
                        self.start_positioning(at, now_s);
                    } else {
                        self.phase = Phase::Done;
                    }
                }
            }
            Phase::Stopping => {
                if self.probe.arrived(now_s) {
                    self.phase = Phase::Aborted;
                }
            }
            Phase::Done | Phase::Aborted => {}
        }
        let (probe_position_m, probe_velocity_m_s) = self.probe.at(now_s);
        let stage = self.stage.map(|r| r.at(now_s));
        ProtocolCommand {
            probe_position_m,
            probe_velocity_m_s,
            stage_position_m: stage.map(|s| s.0),
            stage_velocity_m_s: stage.map(|s| s.1),
            phase: self.phase,
            point: self.point,
            velocity_index: self.velocity_index,
            pushes_done: self.pushes_done,
            contact_m: self.contact_m,
            filtered_force_n: self.filtered_n,
            fault: self.fault,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ideal rig: the probe and stage sit exactly on their targets; a linear tissue of
    /// `k` N/m whose surface is `surface_m` from home.
    fn run(protocol: PushProtocol, k: f64, surface_m: f64, max_s: f64) -> Vec<ProtocolCommand> {
        let sensor = ForceSensorSpec::FTS_10000;
        let dt = 1e-4;
        let mut m = Measurement::new(protocol, &sensor, [0.0; 3], 0.0).unwrap();
        let (mut probe, mut stage) = (0.0, [0.0; 3]);
        let mut out = Vec::new();
        let mut t = 0.0;
        while t < max_s {
            let f = k * (probe - surface_m).max(0.0);
            let c = m.step(
                t,
                dt,
                probe,
                ForceReading {
                    force_n: f,
                    saturated: false,
                },
                stage,
            );
            probe = c.probe_position_m;
            stage = c.stage_position_m;
            out.push(c);
            if c.phase.finished() {
                break;
            }
            t += dt;
        }
        out
    }

    #[test]
    fn every_point_is_pushed_to_the_depth_from_first_contact_in_order() {
        let p = PushProtocol {
            velocities_m_s: vec![100e-6],
            max_deformation_m: 100e-6,
            ..PushProtocol::default()
        };
        let out = run(p, 1.46, 200e-6, 60.0);
        let last = out.last().unwrap();
        assert_eq!(
            (last.phase, last.pushes_done, last.fault),
            (Phase::Done, 5, None)
        );
        // Each push's deepest point: contact (where the low-passed force crossed 5 µN, a few
        // µm past the surface) plus 100 µm.
        let mut deepest = [0.0_f64; 5];
        let mut visited = Vec::new();
        for c in &out {
            if c.phase == Phase::Push {
                deepest[c.point] = deepest[c.point].max(c.probe_position_m);
            }
            if c.phase == Phase::Approach && visited.last() != Some(&c.point) {
                visited.push(c.point);
                assert_eq!(c.stage_position_m, FIVE_POINTS_M[c.point]);
            }
        }
        assert_eq!(visited, [0, 1, 2, 3, 4]);
        for d in deepest {
            assert!(d > 300e-6 && d < 310e-6, "{deepest:?}");
        }
        // The push runs at its velocity from before first contact.
        let push_start = out.iter().find(|c| c.phase == Phase::Push).unwrap();
        assert!((push_start.probe_velocity_m_s - 100e-6).abs() < 1e-12);
        assert!(push_start.probe_position_m < 200e-6 - 10e-6);
    }

    #[test]
    fn an_over_limit_push_stops_and_retracts_home() {
        // 10 N/m over 1 mm would reach 10 mN, past the 8 mN limit: it stops at the limit.
        let p = PushProtocol {
            max_deformation_m: 1e-3,
            velocities_m_s: vec![100e-6],
            ..PushProtocol::default()
        };
        let out = run(p, 10.0, 100e-6, 60.0);
        let last = out.last().unwrap();
        assert_eq!(
            (last.phase, last.fault, last.pushes_done),
            (Phase::Aborted, Some(ProtocolFault::ForceLimit), 0)
        );
        assert_eq!(last.probe_position_m, 0.0);
        let deepest = out.iter().map(|c| c.probe_position_m).fold(0.0, f64::max);
        // 8 mN at 10 N/m is 800 µm past the surface; one period's motion beyond at most.
        assert!(deepest <= 100e-6 + 800e-6 + 1e-8, "{deepest}");
        // Once stopping, it only ever moves back.
        let i = out.iter().position(|c| c.phase == Phase::Stopping).unwrap();
        assert!(
            out[i..]
                .windows(2)
                .all(|w| w[1].probe_position_m <= w[0].probe_position_m)
        );
    }

    #[test]
    fn no_surface_within_reach_and_bad_inputs_abort() {
        let out = run(PushProtocol::default(), 1.0, 5e-3, 120.0);
        assert_eq!(out.last().unwrap().fault, Some(ProtocolFault::NoContact));
        let sensor = ForceSensorSpec::FTS_10000;
        let mut m = Measurement::new(PushProtocol::default(), &sensor, [0.0; 3], 0.0).unwrap();
        // At home already, so stopped at once.
        let c = m.step(0.0, 1e-4, f64::NAN, ForceReading::default(), [0.0; 3]);
        assert_eq!(
            (c.phase, c.fault),
            (Phase::Aborted, Some(ProtocolFault::NonFinite))
        );
        let mut m = Measurement::new(PushProtocol::default(), &sensor, [0.0; 3], 0.0).unwrap();
        let sat = ForceReading {
            force_n: 1e-3,
            saturated: true,
        };
        assert_eq!(
            m.step(0.0, 1e-4, 0.0, sat, [0.0; 3]).fault,
            Some(ProtocolFault::SensorSaturated)
        );
    }

    #[test]
    fn bad_protocols_name_the_field() {
        let sensor = ForceSensorSpec::FTS_100;
        let e = PushProtocol {
            velocities_m_s: vec![],
            ..PushProtocol::default()
        }
        .validate(&sensor)
        .unwrap_err();
        assert_eq!(e.field, "velocities_m_s");
        let e = PushProtocol {
            force_limit_n: Some(1e-3),
            ..PushProtocol::default()
        }
        .validate(&sensor)
        .unwrap_err();
        assert_eq!(e.field, "force_limit_n", "{e}");
        let e = PushProtocol {
            max_deformation_m: -1.0,
            ..PushProtocol::default()
        }
        .validate(&sensor)
        .unwrap_err();
        assert_eq!(e.field, "max_deformation_m");
    }
}
