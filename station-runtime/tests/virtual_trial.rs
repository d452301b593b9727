//! Whole trials in virtual time: the stations' own cores over the in-memory impaired link.

use control_core::rig::{Instrument, RigConfig, RigEnvironment, run_rig};
use station_runtime::core::{Compensation, PassivityConfig};
use station_runtime::sim::{TrialMetrics, VirtualTrial, run};
use station_runtime::supervisor::{SafetyLimits, SafetyState};

fn trial(environment: RigEnvironment, impairment: &str, seconds: f64, seed: u64) -> VirtualTrial {
    let mut rig = RigConfig::thesis(Instrument::Forceps, environment);
    rig.seconds = seconds;
    VirtualTrial {
        rig,
        compensation: Compensation::None,
        passivity: PassivityConfig::default(),
        impairment: if impairment.is_empty() {
            Default::default()
        } else {
            impairment.parse().expect("valid profile")
        },
        limits: SafetyLimits::default(),
        seconds,
        settle_s: 1.0,
        seed,
    }
}

#[test]
fn without_delay_the_networked_stations_track_like_the_one_process_rig() {
    let m = run(&trial(RigEnvironment::Soft, "", 4.0, 1)).unwrap();
    assert!(m.stable, "{m:?}");
    assert_eq!(
        (m.master_state, m.slave_state),
        (SafetyState::Engaged, SafetyState::Engaged)
    );
    // The rig runs both sides in one loop with no link at all; the stations exchange encoded
    // samples one period apart. Same models, same law: the tracking error agrees within 10 %
    // or 1 % of the motion amplitude.
    let mut rig = RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft);
    rig.seconds = 4.0;
    let (r, _) = run_rig(&rig).unwrap();
    let tolerance = (0.1 * r.position_rms_error_m).max(0.01 * m.motion_amplitude_m);
    assert!(
        (m.position_rms_error_m - r.position_rms_error_m).abs() <= tolerance,
        "stations {:.3} µm vs rig {:.3} µm",
        m.position_rms_error_m * 1e6,
        r.position_rms_error_m * 1e6
    );
    assert!(
        m.peak_tip_force_n > 0.1,
        "the forceps did grasp: {} N",
        m.peak_tip_force_n
    );
    assert!(m.position_rms_error_aligned_m < 0.01 * m.motion_amplitude_m);
}

fn without_wall_time(m: &TrialMetrics) -> TrialMetrics {
    TrialMetrics {
        wall_s: 0.0,
        ..m.clone()
    }
}

#[test]
fn a_trial_is_deterministic_per_seed() {
    let profile = "delay=20ms,jitter=normal:3ms,loss=ge:0.01:0.3";
    let a = run(&trial(RigEnvironment::Soft, profile, 2.0, 7)).unwrap();
    let b = run(&trial(RigEnvironment::Soft, profile, 2.0, 7)).unwrap();
    let c = run(&trial(RigEnvironment::Soft, profile, 2.0, 8)).unwrap();
    assert_eq!(without_wall_time(&a), without_wall_time(&b));
    assert_ne!(
        a.position_rms_error_m, c.position_rms_error_m,
        "another seed, another network"
    );
}

#[test]
fn fifty_ms_with_jitter_and_loss_costs_tracking_but_stays_stable_uncompensated() {
    let clean = run(&trial(RigEnvironment::Soft, "", 6.0, 1)).unwrap();
    let delayed = run(&trial(
        RigEnvironment::Soft,
        "delay=50ms,jitter=5ms,loss=1%",
        6.0,
        1,
    ))
    .unwrap();
    assert!(delayed.stable, "{delayed:?}");
    // The slave lags the master by about the forward delay plus the loop's own lag…
    assert!(
        (0.04..0.12).contains(&delayed.alignment_delay_s),
        "lag {} s",
        delayed.alignment_delay_s
    );
    // …and even forgiving that lag, tracking is several times worse than without delay.
    assert!(
        delayed.position_rms_error_aligned_m > 5.0 * clean.position_rms_error_aligned_m,
        "aligned {:.2} µm vs {:.2} µm without delay",
        delayed.position_rms_error_aligned_m * 1e6,
        clean.position_rms_error_aligned_m * 1e6
    );
    assert!(delayed.peak_tip_force_n <= SafetyLimits::default().force_limit_n);
}

#[test]
fn an_outage_puts_the_slave_in_safe_hold_and_it_rejoins_without_a_fault() {
    // 5 ms each way; the link goes dark for 200 ms at t = 2 s.
    let m = run(&trial(
        RigEnvironment::Soft,
        "delay=5ms,outage=2s+200ms",
        5.0,
        1,
    ))
    .unwrap();
    let limits = SafetyLimits::default();
    // SafeHold from one watchdog after the last arrival until samples return (≈ 200 ms less
    // the watchdog, plus the delay), not a latched fault.
    assert!(
        (0.15..0.25).contains(&m.slave_safe_hold_s),
        "safe hold for {} s",
        m.slave_safe_hold_s
    );
    assert_eq!(m.first_fault_s, None, "{m:?}");
    assert_eq!(
        (m.master_state, m.slave_state),
        (SafetyState::Engaged, SafetyState::Engaged)
    );
    assert!(
        m.peak_tip_force_n <= limits.force_limit_n,
        "{} N",
        m.peak_tip_force_n
    );
    assert!(m.stable, "{m:?}");
}

#[test]
fn cdob_with_the_slave_playout_stays_stable_and_bounded_under_jitter() {
    // Regression bound for the slave's jitter buffer (core module docs): applying the newest
    // reference instead tracked free motion at 1 868 µm aligned RMS (6× the amplitude) here;
    // with the playout it is 39.7 µm (13 %). The goal (≤ 5 %, better than `none`) is
    // not met yet, and this test does not pretend it is.
    for environment in [RigEnvironment::Free, RigEnvironment::Soft] {
        let mut t = trial(environment, "delay=50ms,jitter=5ms,loss=1%", 10.0, 1);
        t.compensation = Compensation::from_name("cdob").unwrap();
        let m = run(&t).unwrap();
        assert!(m.stable, "{environment:?}: {m:?}");
        assert!(
            m.position_rms_error_aligned_m < 0.6 * m.motion_amplitude_m,
            "{environment:?}: aligned {:.1} µm of {:.1} µm",
            m.position_rms_error_aligned_m * 1e6,
            m.motion_amplitude_m * 1e6
        );
        if environment == RigEnvironment::Free {
            assert!(
                m.position_rms_error_aligned_m < 0.2 * m.motion_amplitude_m,
                "free motion: aligned {:.1} µm",
                m.position_rms_error_aligned_m * 1e6
            );
        }
    }
}

#[test]
fn the_passivity_controller_turns_an_unstable_delayed_palpation_into_a_stable_one() {
    // The probe pressing the soft gel at 50 ms ± 5 ms, 1 %: uncompensated, the grasp force
    // grows until the supervisor's force limit ends the trial (at 0.31 s here); with the TDPA
    // controller on, the channel's energy deficit is dissipated and nothing faults.
    let run_probe = |controller: bool| {
        let mut rig = RigConfig::thesis(Instrument::Probe, RigEnvironment::Soft);
        rig.seconds = 4.0;
        let t = VirtualTrial {
            rig,
            passivity: PassivityConfig {
                controller,
                ..PassivityConfig::default()
            },
            ..trial(
                RigEnvironment::Soft,
                "delay=50ms,jitter=5ms,loss=1%",
                4.0,
                1,
            )
        };
        run(&t).unwrap()
    };
    let off = run_probe(false);
    assert!(!off.stable, "{off:?}");
    assert!(off.first_fault_s.is_some(), "{off:?}");
    let on = run_probe(true);
    assert!(on.stable, "{on:?}");
    assert_eq!((on.first_fault_s, on.slave_reason), (None, None), "{on:?}");
    assert!(on.peak_tip_force_n < SafetyLimits::default().force_limit_n);
}
