//! `cdob`: the communication disturbance observer at the master, with echo re-basing
//! ([`control_core::cdob`]), plus a slave-side servo.
//!
//! The **master** runs the [`Cdob`] on the slave references it sends, evaluates the law with
//! the *compensated* slave position and velocity (the force stays delayed), computes both
//! sides' acceleration references, and sends its own state plus a [`SlaveReference`]: the
//! slave's acceleration reference and the state of the master's nominal slave model it is
//! applied from, numbered by the CDOB's sequence. The **slave** plays the references out of a
//! jitter buffer and applies each through its DOB *plus a PD servo (Table 4.3's K_p, K_v) from
//! its measured state to that model state* (less the offset found when it started applying
//! references), and echoes the sequence number of the reference its measurement reflects.
//!
//! The servo is what makes the slave the nominal `1/s²` plant the CDOB predicts: the EHTS's
//! static friction and the contact force no longer wait a round trip to be corrected. Sending
//! the model state (not just the acceleration) keeps a lost or late reference from leaving the
//! slave a velocity step apart from the master's model. Why each piece is there, with the
//! figures that showed it, is in `docs/architecture.md` ("Delay compensation").

use control_core::DesignError;
use control_core::bilateral::{Role, SideState};
use control_core::cdob::{Cdob, EchoedState};
use nalgebra::SVector;
use protocol::{MethodPayload, Sample, SlaveReference};
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, Compensated, DelayCompensation, LawChoice, LawStage, Outgoing, RemoteStage,
    axes1, first,
};
use crate::supervisor::{SafetyLimits, SafetyState};

/// The method's name.
pub const NAME: &str = "cdob";

/// The CDOB's reference history: 3.28 s of round trip at 10 kHz, past the ISS link's 3 s
/// outliers (`deploy/profiles/analog-1.toml`).
pub const CDOB_HISTORY_TICKS: usize = 32_768;

/// The CDOB's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Correction filter cut-off `g_c` (rad/s); well above the position loop's crossover
    /// (√K_p = 100 rad/s with Table 4.3's gains), below the slave DOB's bandwidth.
    #[serde(default = "default_cutoff")]
    pub cutoff_rad_s: f64,
    /// Re-basing bandwidth `g_r` (rad/s): how fast model offsets seen in the echoes are
    /// removed; well below the position loop's crossover, so the slave's mismatch with the
    /// nominal model is not fed back through the delay.
    #[serde(default = "default_rebase")]
    pub rebase_rad_s: f64,
}

fn default_cutoff() -> f64 {
    1_000.0
}

fn default_rebase() -> f64 {
    10.0
}

impl Default for Params {
    fn default() -> Self {
        Self {
            cutoff_rad_s: default_cutoff(),
            rebase_rad_s: default_rebase(),
        }
    }
}

/// The method at one station.
#[derive(Debug, Clone)]
pub enum State {
    /// The master's CDOB.
    Master(Box<Cdob<1>>),
    /// The slave's playout and servo.
    Slave(Box<SlaveEnd>),
}

/// Builds the master's CDOB or the slave's playout.
///
/// # Errors
/// Refused CDOB parameters.
pub fn build(params: &Params, context: &BuildContext) -> Result<State, DesignError> {
    Ok(match context.role {
        Role::Master => State::Master(Box::new(Cdob::new(
            params.cutoff_rad_s,
            params.rebase_rad_s,
            context.period,
            CDOB_HISTORY_TICKS,
            SVector::zeros(),
        )?)),
        Role::Slave => State::Slave(Box::new(SlaveEnd {
            peer_sends_references: false,
            playout: Playout::new(PLAYOUT_LAG_TICKS, context.period.as_secs()),
            played: None,
            played_m_s2: None,
            servo_offset_m: None,
            servo_target_m: None,
            applied_seq: None,
        })),
    })
}

/// A `cdob` slave: the references received, and the servo to the master's model.
#[derive(Debug, Clone)]
pub struct SlaveEnd {
    /// Whether the peer sends references (a `cdob` master).
    peer_sends_references: bool,
    playout: Playout,
    /// This period's reference from the playout.
    played: Option<PlayoutStep>,
    /// The acceleration this period applies, the played reference plus the servo.
    played_m_s2: Option<f64>,
    /// The constant offset between the master's nominal model and this slave, captured when it
    /// starts applying references (m).
    servo_offset_m: Option<f64>,
    /// The position this period's reference servos it to (m).
    servo_target_m: Option<f64>,
    /// The sequence number of the reference applied in the previous period, i.e. the last one
    /// reflected in this period's measurement.
    applied_seq: Option<u32>,
}

impl SlaveEnd {
    /// The played reference plus a PD servo (the hold's gains, Table 4.3) from the slave's
    /// state to the master's nominal model at that reference, less the offset captured when
    /// the slave started applying references.
    fn servo_to_model(&mut self, stage: &RemoteStage<'_>, played: &PlayoutStep) -> f64 {
        let model = played.reference;
        let local = stage.local;
        if played.resumed || !matches!(stage.state, SafetyState::Aligning | SafetyState::Engaged) {
            self.servo_offset_m = None;
        }
        let offset = *self
            .servo_offset_m
            .get_or_insert(model.model_position_m - local.position_m[0]);
        self.servo_target_m = Some(model.model_position_m - offset);
        model.acceleration_m_s2
            + stage.hold.kp_per_s2 * (model.model_position_m - offset - local.position_m[0])
            + stage.hold.kv_per_s * (model.model_velocity_m_s - local.velocity_m_s[0])
    }
}

impl DelayCompensation for State {
    fn receive(&mut self, s: &Sample) {
        if let (State::Slave(end), Some(r)) = (self, s.reference()) {
            end.peer_sends_references = true;
            end.playout.receive(
                s.seq,
                Played {
                    acceleration_m_s2: first(&r.acceleration),
                    model_position_m: first(&r.position),
                    model_velocity_m_s: first(&r.velocity),
                },
            );
        }
    }

    fn remote(&mut self, stage: &RemoteStage<'_>) {
        if let State::Slave(end) = self {
            end.played = if end.peer_sends_references {
                end.playout.next()
            } else {
                None
            };
            end.servo_target_m = None;
            end.played_m_s2 = end.played.map(|p| end.servo_to_model(stage, &p));
        }
    }

    fn compensate(&mut self, received: &SideState<1>, remote: &Sample) -> Option<Compensated> {
        let State::Master(cdob) = self else {
            return None;
        };
        let est = cdob.estimate(&EchoedState {
            position_m: received.position_m,
            velocity_m_s: received.velocity_m_s,
            echo_seq: remote.echo_seq,
        });
        let mut used = *received;
        used.position_m = est.position_m;
        used.velocity_m_s = est.velocity_m_s;
        Some(Compensated {
            remote: used,
            round_trip_ticks: est.round_trip_ticks,
        })
    }

    fn law(&mut self, _stage: &LawStage<'_>) -> LawChoice {
        match self {
            State::Master(_) => LawChoice::FourChannel {
                slave_reference: true,
            },
            // The slave applies the reference the master computed for it, in playout order.
            State::Slave(end) => end.played_m_s2.map_or(
                LawChoice::FourChannel {
                    slave_reference: false,
                },
                LawChoice::Replaced,
            ),
        }
    }

    /// The reference's model velocity within the velocity limit.
    fn remote_in_envelope(&self, remote: &Sample, limits: &SafetyLimits) -> bool {
        remote
            .reference()
            .is_none_or(|r| first(&r.velocity).abs() <= limits.velocity_limit_m_s)
    }

    fn envelope_position_m(&self) -> Option<f64> {
        // The reference's model position is the master's nominal model, offset from the slave
        // by the offset captured when it started applying references: what the slave servos
        // to, and what must lie in the stroke, is the model less that offset.
        match self {
            State::Slave(end) => end.servo_target_m,
            State::Master(_) => None,
        }
    }

    fn begin_session(&mut self) {
        if let State::Slave(end) = self {
            end.applied_seq = None;
            end.playout.reset();
            end.servo_offset_m = None;
            end.peer_sends_references = false;
        }
    }

    fn owns_sequence(&self) -> bool {
        matches!(self, State::Master(_))
    }

    fn outgoing(&mut self, slave_reference_m_s2: Option<f64>, seq: &mut u32) -> Outgoing {
        let (State::Master(cdob), Some(a)) = (self, slave_reference_m_s2) else {
            return Outgoing::default();
        };
        let (x, v) = cdob.nominal();
        *seq = cdob.push_reference(&SVector::<f64, 1>::new(a));
        Outgoing {
            method: Some(MethodPayload::Reference(SlaveReference {
                acceleration: axes1(a),
                position: axes1(x[0]),
                velocity: axes1(v[0]),
            })),
            ..Outgoing::default()
        }
    }

    fn echo_seq(&self) -> Option<u32> {
        // A cdob slave echoes the reference its measurement reflects.
        match self {
            State::Slave(end) => end.applied_seq,
            State::Master(_) => None,
        }
    }

    fn period_end(&mut self, law_applied: bool) {
        // The reference this period applied is what the next measurement reflects.
        if let State::Slave(end) = self
            && law_applied
            && let Some(p) = end.played
        {
            end.applied_seq = Some(p.seq);
        }
    }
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

/// Whether `seq` is newer than `than` in wrapping sequence arithmetic.
fn newer(seq: u32, than: u32) -> bool {
    seq != than && seq.wrapping_sub(than) < u32::MAX / 2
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
