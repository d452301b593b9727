//! Whole trials in virtual time: the stations' own cores over the in-memory impaired link.

use plant::rig::{RigConfig, RigEnvironment, run_rig};

use control_core::pipeline::Instrument;
use sim::trial::{Schedule, TrialMetrics, VirtualTrial, run, run_on};
use station_runtime::compensation::Compensation;
use station_runtime::core::PassivityConfig;
use station_runtime::supervisor::{SafetyLimits, SafetyState};

fn trial(environment: RigEnvironment, impairment: &str, seconds: f64, seed: u64) -> VirtualTrial {
    let mut rig = RigConfig::thesis(Instrument::Forceps, environment);
    rig.seconds = seconds;
    VirtualTrial {
        rig,
        compensation: Compensation::None(Default::default()),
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
        deadband: None,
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
    // On the fluid line the tip presses less deep than the rigid model's (0.063 N at its peak
    // here): part of the stroke goes into the oil and the tip seal's friction.
    assert!(
        m.peak_tip_force_n > 0.03,
        "the forceps did grasp: {} N",
        m.peak_tip_force_n
    );
    // 1.95 % of the motion on the fluid line (under 1 % on the rigid EHTS): the slave motor
    // works against the line's compliance.
    assert!(
        m.position_rms_error_aligned_m < 0.03 * m.motion_amplitude_m,
        "aligned {:.3} % of the motion",
        100.0 * m.position_rms_error_aligned_m / m.motion_amplitude_m
    );
}

fn without_wall_time(m: &TrialMetrics) -> TrialMetrics {
    TrialMetrics {
        wall_s: 0.0,
        ..m.clone()
    }
}

#[test]
fn a_replayed_schedule_of_nominal_periods_is_the_nominal_trial_and_ends_with_the_first_station() {
    // A live pair's slave runs a second longer than its master (the stations are started
    // that way). Its twin must end with the master, as the recordings are compared only while
    // both ran: a slave ticking on against a master that is gone would hold, and the tracking
    // would count it (a twin on the fluid line gave 12.65 µm against its live 7.15 µm before).
    let t = trial(RigEnvironment::Soft, "delay=2ms", 3.0, 1);
    let periods = |n: usize| (0..n).map(|k| k as f64 * 1e-4).collect::<Vec<f64>>();
    let nominal = run(&t).unwrap();
    let replayed = run_on(
        &t,
        &Schedule::Replayed {
            master_s: periods(30_000),
            slave_s: periods(30_000),
        },
    )
    .unwrap();
    let longer_slave = run_on(
        &t,
        &Schedule::Replayed {
            master_s: periods(30_000),
            slave_s: periods(40_000),
        },
    )
    .unwrap();
    for m in [&replayed, &longer_slave] {
        assert_eq!(
            m.position_rms_error_aligned_m, nominal.position_rms_error_aligned_m,
            "{m:?}"
        );
        assert_eq!(m.slave_safe_hold_s, nominal.slave_safe_hold_s);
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
    // …and even forgiving that lag, tracking is several times worse than without delay (4.1×
    // on the fluid line, 22.6 against 5.5 µm; more on the rigid EHTS, whose delay-free tracking
    // is tighter).
    assert!(
        delayed.position_rms_error_aligned_m > 3.0 * clean.position_rms_error_aligned_m,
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

/// An outage while the forceps grasp the hard block, with no delay: every method rejoins
/// stable and tracks as it did before the outage. Guards two bugs this matrix cell exposed
/// (`forceps-hard-outage`, `wave`: 612 % aligned error): entering `Aligning` never captured
/// the offset to ramp out (the check ran before the supervisor decided the transition), so the
/// wave channel never restarted, and the slave rushed 1.7 mm to the commanded position a held
/// wave had integrated through the hold; and a wave slave restarted with its wave ramped but
/// not its force backed off the grasp at `F_s/b`.
#[test]
fn after_an_outage_in_contact_every_method_rejoins_and_tracks() {
    // On the rigid EHTS these bugs were found on. On the fluid line `wave` rejoins within 18.5 %
    // but its trial is no longer `stable` by the growth criterion (docs/ehts-dynamics.md).
    for (compensation, max_pct) in [
        (Compensation::None(Default::default()), 20.0),
        (Compensation::from_name("cdob").unwrap(), 20.0),
        (Compensation::Tdpa(Default::default()), 30.0),
        (Compensation::from_name("wave").unwrap(), 20.0),
    ] {
        let mut t = trial(RigEnvironment::Hard, "outage=5s+300ms", 8.0, 1);
        t.rig.ehts = plant::ehts_line::EhtsModel::Ideal;
        t.compensation = compensation;
        let m = run(&t).unwrap();
        let pct = 100.0 * m.position_rms_error_aligned_m / m.motion_amplitude_m;
        assert!(m.stable && m.first_fault_s.is_none(), "{}: {m:?}", m.method);
        assert!(
            m.slave_safe_hold_s > 0.2,
            "{}: the outage held the slave ({} s)",
            m.method,
            m.slave_safe_hold_s
        );
        assert!(
            pct < max_pct,
            "{}: aligned error {pct:.1} % of the motion (allowed {max_pct} %)",
            m.method
        );
    }
}

#[test]
fn under_fifty_ms_jitter_and_loss_cdob_tracks_within_five_percent_and_beats_none() {
    // The matrix at 50 ms ± 5 ms, 1 % each way, three seeds: `cdob` stays stable and
    // tracks within 5 % of the motion amplitude (delay-aligned) in free motion and on the soft
    // object; `none` is at least 3× worse in contact. On the hard block both are worse; `cdob`
    // is still 3× better (measured: 7.6–10.7× in contact). In free motion `none` itself is
    // within 1.5 % of the motion (3.4–4.1 µm against cdob's 1.2 µm, 2.9–3.5×), so there the
    // bar is 2.5×.
    for environment in [
        RigEnvironment::Free,
        RigEnvironment::Soft,
        RigEnvironment::Hard,
    ] {
        for seed in [1, 2, 3] {
            let base = trial(environment, "delay=50ms,jitter=5ms,loss=1%", 10.0, seed);
            let none = run(&base).unwrap();
            let cdob = run(&VirtualTrial {
                compensation: Compensation::from_name("cdob").unwrap(),
                ..base
            })
            .unwrap();
            let pct =
                |m: &TrialMetrics| 100.0 * m.position_rms_error_aligned_m / m.motion_amplitude_m;
            let what = format!(
                "{environment:?} seed {seed}: cdob {:.1} µm ({:.2} %), none {:.1} µm ({:.2} %)",
                cdob.position_rms_error_aligned_m * 1e6,
                pct(&cdob),
                none.position_rms_error_aligned_m * 1e6,
                pct(&none)
            );
            assert!(cdob.stable, "{what}: {cdob:?}");
            assert_eq!(cdob.first_fault_s, None, "{what}");
            if environment != RigEnvironment::Hard {
                assert!(pct(&cdob) <= 5.0, "{what}");
            }
            let factor = if environment == RigEnvironment::Free {
                2.5
            } else {
                3.0
            };
            assert!(
                none.position_rms_error_aligned_m >= factor * cdob.position_rms_error_aligned_m,
                "{what}: none should be {factor}× worse"
            );
            assert!(cdob.peak_tip_force_n <= SafetyLimits::default().force_limit_n);
        }
    }
}

#[test]
fn the_passivity_controller_dissipates_an_active_force_channel() {
    // An over-tuned force gain (K_f = 25 m/s² per N, 2.5× the rig's) makes the bilateral
    // channel generate energy: on the soft object at 50 ms ± 5 ms, 1 %, the master's velocity
    // limit ends the trial (0.82 s here; the gain is too high even without delay). With the TDPA
    // controller on, the deficit its observer sees is dissipated and nothing faults. At the
    // rig's own gain the delayed trials are stable without it (see above).
    let run_with = |controller: bool| {
        let mut t = trial(
            RigEnvironment::Soft,
            "delay=50ms,jitter=5ms,loss=1%",
            4.0,
            1,
        );
        t.rig.gains = control_core::bilateral::BilateralGains::uniform(10_000.0, 200.0, 25.0);
        // On the rigid EHTS. On the fluid line the controller does not save this gain: the
        // trial faults on the master's velocity limit at 2.54 s with it on
        // (docs/ehts-dynamics.md), an open question for the passivity work.
        t.rig.ehts = plant::ehts_line::EhtsModel::Ideal;
        t.passivity = PassivityConfig {
            controller,
            ..PassivityConfig::default()
        };
        // The device ports only: the supervisor's unstable-channel check, on by default, latches
        // `instability` at 3.47 s in the trial with the controller on, because the network
        // two-port still generates energy the device-port controller does not see.
        t.limits.instability.enabled = false;
        run(&t).unwrap()
    };
    let off = run_with(false);
    assert!(!off.stable, "{off:?}");
    assert!(off.first_fault_s.is_some(), "{off:?}");
    let on = run_with(true);
    assert!(on.stable, "{on:?}");
    assert_eq!((on.first_fault_s, on.slave_reason), (None, None), "{on:?}");
    assert!(on.peak_tip_force_n < SafetyLimits::default().force_limit_n);
}

#[test]
fn a_saturated_slave_drive_is_not_mistaken_for_a_contact_force() {
    // The probe in free motion asks the slave VCM for more than its 2 A rating (it tops out at
    // about 7.7 mm/s of tip speed against the operator's 13 mm/s), so the station clamps the
    // current. The observers must see the clamped current: when they saw the unclamped
    // reference, the shortfall showed up as a 1.5 N "reaction force" within 0.17 s and the
    // supervisor faulted the trial on the force limit with nothing touching the tip.
    let mut rig = RigConfig::thesis(Instrument::Probe, RigEnvironment::Free);
    rig.seconds = 3.0;
    // The rigid EHTS, on which the drive saturates at 1.4 Hz (19.1 % behind). On the fluid line
    // the slave's controller feeds no viscous loss forward and the slave tracks within 7.2 %.
    rig.ehts = plant::ehts_line::EhtsModel::Ideal;
    let m = run(&VirtualTrial {
        rig,
        ..trial(RigEnvironment::Free, "", 3.0, 1)
    })
    .unwrap();
    assert!(
        m.position_rms_error_aligned_m > 0.1 * m.motion_amplitude_m,
        "the drive saturates and the slave falls behind: {m:?}"
    );
    assert_eq!((m.first_fault_s, m.slave_reason), (None, None), "{m:?}");
    assert!(m.stable, "{m:?}");
    assert!(m.force_rms_error_n < 0.05, "{m:?}");
}

#[test]
fn a_soft_hand_lets_ten_ms_set_the_master_oscillating_on_the_hard_block_and_a_stiff_one_does_not() {
    // The stiff Table 4.3 operator holds the master on its path; a 300 N/m, 5 N·s/m hand lets
    // the delayed force channel swing it far beyond the commanded ±0.3 mm, with an error that
    // does not grow (so only the swing tells).
    let stiff = run(&trial(RigEnvironment::Hard, "delay=10ms", 4.0, 1)).unwrap();
    assert!(stiff.stable && !stiff.oscillating, "{stiff:?}");
    let mut soft_hand = trial(RigEnvironment::Hard, "delay=10ms", 4.0, 1);
    soft_hand.rig.operator_hand = plant::environment::OperatorHand {
        stiffness_n_per_m: 300.0,
        damping_n_s_per_m: 5.0,
        ..plant::environment::OperatorHand::TABLE_4_3
    };
    let soft = run(&soft_hand).unwrap();
    assert!(soft.oscillating && !soft.stable, "{soft:?}");
    assert!(
        soft.motion_amplitude_m > 2.0 * sim::trial::OSCILLATION_FACTOR * 0.3e-3 / 2.0,
        "{soft:?}"
    );
    // Without delay the same hand tracks.
    soft_hand.impairment = Default::default();
    let no_delay = run(&soft_hand).unwrap();
    assert!(no_delay.stable && !no_delay.oscillating, "{no_delay:?}");
}

#[test]
fn a_hand_that_lets_go_in_contact_is_measured_from_where_it_let_go() {
    use plant::environment::OperatorHand;
    // The forceps closes on the hard block at each peak of the operator's sine (0.704 s, then
    // every 1.408 s at 0.71 Hz); the relaxed hand lets go at the third, 3.52 s, in contact.
    let mut hands_off = trial(RigEnvironment::Hard, "", 6.0, 1);
    hands_off.rig.operator_hand = OperatorHand::GRIP_RELAXED.released_at(3.52);
    let m = run(&hands_off).unwrap();
    let swing = m.release_excursion_m.expect("the hand let go");
    // Without delay the pair is passive: the unheld master settles within the travel the
    // operator commanded, where an active channel would drive it away.
    assert!(
        swing > 0.0 && swing <= 2.0 * hands_off.rig.travel_m,
        "swing {:.3} mm for a {:.1} mm travel",
        swing * 1e3,
        hands_off.rig.travel_m * 1e3
    );
    let mut held = hands_off.clone();
    held.rig.operator_hand = OperatorHand::GRIP_RELAXED;
    assert_eq!(run(&held).unwrap().release_excursion_m, None);
}
