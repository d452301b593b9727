//! What a station does with remote values outside the envelope, in virtual time: a slave that
//! reports an absurd force cannot drive the master beyond its force limit, a commanded position
//! beyond the stroke faults the slave instead of reaching its actuator, and a peer's e-stop
//! or stale data stops the station that receives it.

use plant::rig::{RigConfig, RigEnvironment};

use control_core::pipeline::{Instrument, MASTER};
use plant::simulated_device::{SimulatedMaster, SimulatedSlave};
use protocol::Sample;
use sim::simulated_cores;
use station_runtime::compensation::Compensation;
use station_runtime::core::{PassivityConfig, StationCore};
use station_runtime::supervisor::{FaultReason, SafetyLimits, SafetyState};

/// The thesis's 0.1 ms period.
const DT: f64 = 1e-4;

type Pair = (StationCore<SimulatedMaster>, StationCore<SimulatedSlave>);

fn pair(limits: SafetyLimits) -> Pair {
    assert_eq!(control_core::SamplePeriod::THESIS.as_secs(), DT);
    let (mut master, mut slave) = simulated_cores(
        &RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft),
        Compensation::None(Default::default()),
        PassivityConfig::default(),
        limits,
    )
    .unwrap();
    master.supervisor().start();
    slave.supervisor().start();
    (master, slave)
}

/// Runs the pair for `periods` from period `k0`, each side receiving the other's previous
/// sample after `to_master`/`to_slave` rewrite it; returns the last period index and the
/// largest |current| each wrote.
fn run(
    (master, slave): &mut Pair,
    k0: u64,
    periods: u64,
    to_master: impl Fn(&mut Sample),
    to_slave: impl Fn(&mut Sample),
) -> (u64, f64, f64) {
    let (mut from_master, mut from_slave): (Option<Sample>, Option<Sample>) = (None, None);
    let (mut peak_m, mut peak_s) = (0.0_f64, 0.0_f64);
    for k in k0..k0 + periods {
        let now_s = k as f64 * DT;
        let m = master.step(now_s, from_slave.as_ref(), false);
        let s = slave.step(now_s, from_master.as_ref(), false);
        peak_m = peak_m.max(m.current_a.abs());
        peak_s = peak_s.max(s.current_a.abs());
        let (mut sm, mut ss) = (m.sample, s.sample);
        to_slave(&mut sm);
        to_master(&mut ss);
        (from_master, from_slave) = (Some(sm), Some(ss));
    }
    (k0 + periods, peak_m, peak_s)
}

fn set_force(s: &mut Sample, f: f64) {
    s.force.as_mut_slice()[0] = f;
}

#[test]
fn a_slave_reporting_1e5_n_cannot_drive_the_master_beyond_its_force_limit() {
    // Without a configured limit, the rating (5 A × 33 N/A) bounds the current, and the
    // received force, clamped to the slave's 1.5 N limit, keeps it far below: 0.243 A measured
    // (8 N), where 1e5 N would saturate the 5 A. With 2 N configured, 2/33 A.
    for (limit_n, bound_a) in [
        (None, 0.5),
        (Some(2.0), 2.0 / MASTER.force_constant_n_per_a),
    ] {
        let mut p = pair(SafetyLimits {
            master_force_limit_n: limit_n,
            ..SafetyLimits::default()
        });
        let (k, _, _) = run(&mut p, 0, 5_000, |_| {}, |_| {});
        assert_eq!(p.0.supervisor().state(), SafetyState::Engaged);
        let (_, peak_m, _) = run(&mut p, k, 5_000, |s| set_force(s, 1e5), |_| {});
        eprintln!("master force limit {limit_n:?}: peak current {peak_m:.4} A");
        assert!(
            peak_m <= bound_a + 1e-12,
            "limit {limit_n:?}: the master wrote {peak_m} A (bound {bound_a} A)"
        );
        // Every rewritten sample clamped and counted (the run's first period still has the
        // sample from before).
        assert_eq!(p.0.envelope_violations(), 4_999);
        // The force the law saw was the slave's limit, not 1e5 N: the master did not saturate
        // under a configured limit above what 1.5 N calls for.
        assert_eq!(p.0.supervisor().state(), SafetyState::Engaged);
    }
}

#[test]
fn a_commanded_position_beyond_the_stroke_faults_the_slave_before_it_moves_there() {
    let mut p = pair(SafetyLimits::default());
    let (k, _, _) = run(&mut p, 0, 5_000, |_| {}, |_| {});
    assert_eq!(p.1.supervisor().state(), SafetyState::Engaged);
    let before_m = p.1.device().true_position_m();
    // The master's position arrives 5 mm beyond the 10 mm stroke (the master itself is fine).
    let (_, _, peak_s) = run(
        &mut p,
        k,
        2_000,
        |_| {},
        |s| s.position.as_mut_slice()[0] = 15e-3,
    );
    assert_eq!(p.1.supervisor().state(), SafetyState::Faulted);
    assert_eq!(p.1.supervisor().reason(), Some(FaultReason::RemoteEnvelope));
    let moved_m = (p.1.device().true_position_m() - before_m).abs();
    assert!(
        moved_m < 0.1e-3,
        "the slave held its pose: moved {moved_m} m, peak {peak_s} A"
    );
    // Its fault reached the master through its samples' flags.
    assert_eq!(p.0.supervisor().state(), SafetyState::Faulted);
    assert_eq!(p.0.supervisor().reason(), Some(FaultReason::PeerFault));
}

#[test]
fn an_e_stop_at_either_station_faults_the_other_within_a_period() {
    for stopped_master in [true, false] {
        let (mut master, mut slave) = pair(SafetyLimits::default());
        let (mut from_master, mut from_slave): (Option<Sample>, Option<Sample>) = (None, None);
        let mut stopped_at = None;
        let mut other_at = None;
        for k in 0..8_000u64 {
            let now_s = k as f64 * DT;
            let stop = k >= 5_000;
            let m = master.step(now_s, from_slave.as_ref(), stop && stopped_master);
            let s = slave.step(now_s, from_master.as_ref(), stop && !stopped_master);
            (from_master, from_slave) = (Some(m.sample), Some(s.sample));
            let (own, other) = if stopped_master { (&m, &s) } else { (&s, &m) };
            if own.state == SafetyState::Faulted {
                stopped_at.get_or_insert(k);
            }
            if other.state == SafetyState::Faulted {
                other_at.get_or_insert(k);
            }
        }
        let (own, other) = (stopped_at.unwrap(), other_at.unwrap());
        assert_eq!(own, 5_000);
        // One period later here: each station receives the other's previous sample.
        assert_eq!(other - own, 1, "master stopped: {stopped_master}");
        let reasons = (master.supervisor().reason(), slave.supervisor().reason());
        let expected = if stopped_master {
            (Some(FaultReason::EStop), Some(FaultReason::PeerEStop))
        } else {
            (Some(FaultReason::PeerEStop), Some(FaultReason::EStop))
        };
        assert_eq!(reasons, expected);
    }
}

#[test]
fn data_as_old_as_a_two_second_delay_holds_the_slave_while_it_lasts() {
    // The pair runs with no delay; from 1 s the master's samples reach the slave 2 s late; from
    // 4 s they arrive at once again, overtaking the backlog still in flight.
    let (mut master, mut slave) = pair(SafetyLimits::default());
    let mut delayed: std::collections::VecDeque<(u64, Sample)> = Default::default();
    let mut from_slave: Option<Sample> = None;
    let mut states = Vec::new();
    for k in 0..60_000u64 {
        let now_s = k as f64 * DT;
        let m = master.step(now_s, from_slave.as_ref(), false);
        if (10_000..40_000).contains(&k) {
            delayed.push_back((k + 20_000, m.sample));
        } else {
            slave.receive(now_s, &m.sample);
        }
        while delayed.front().is_some_and(|(due, _)| *due <= k) {
            let (_, s) = delayed.pop_front().unwrap();
            slave.receive(now_s, &s);
        }
        let s = slave.step(now_s, None, false);
        from_slave = Some(s.sample);
        states.push((s.state, slave.supervisor().reason()));
    }
    assert_eq!(states[9_999].0, SafetyState::Engaged);
    // Samples stop for 2 s: the watchdog holds within its 20 ms.
    let held = (10_000..)
        .find(|&k| states[k].0 == SafetyState::SafeHold)
        .unwrap();
    assert!(held - 10_000 <= 201, "held {} periods after", held - 10_000);
    // Then 2 s old samples arrive (from 3 s on): held all through, as stale data.
    assert!(
        states[held..40_000]
            .iter()
            .all(|s| s.0 == SafetyState::SafeHold)
    );
    assert_eq!(
        states[35_000],
        (SafetyState::SafeHold, Some(FaultReason::StaleData))
    );
    // Undelayed again: it re-aligns and engages.
    let engaged = (40_000..)
        .find(|&k| states[k].0 == SafetyState::Engaged)
        .unwrap();
    assert!(
        engaged - 40_000 < 3_000,
        "engaged {} periods after",
        engaged - 40_000
    );
    assert_eq!(states[59_999].0, SafetyState::Engaged);
}
