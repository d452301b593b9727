//! The network two-port in whole trials: `tdpa` keeps it passive by construction, and the
//! supervisor stops a channel that oscillates (`docs/network-passivity.md`).

use sim::scenario::Scenario;
use sim::trial::{Schedule, TracePoint, TrialMetrics, run, run_traced};
use station_runtime::supervisor::{FaultReason, SafetyLimits};

/// The rounding bound on a `tdpa` observer (J): each period's energy is scaled to exactly what
/// the observer holds, so `W` ends each period at zero to a few ulps of the sums it is made of
/// (millijoules): 10⁻¹² J is a thousand times that.
const EPSILON_J: f64 = 1e-12;

fn scenario(object: &str, operator: &str, profile: &str, method: &str, extra: &str) -> Scenario {
    Scenario::from_toml(&format!(
        "instrument = \"forceps\"\nenvironment = \"{object}\"\nseconds = 8.0\n\
         operator = \"{operator}\"\nprofile = \"{profile}\"\n\
         compensation = {{ method = \"{method}\" }}\nseed = 1\n{extra}"
    ))
    .unwrap()
}

fn run_scenario(s: &Scenario) -> TrialMetrics {
    run(&s.virtual_trial().unwrap()).unwrap()
}

#[test]
fn tdpa_keeps_the_channel_passive_and_the_relaxed_hand_stable_where_none_is_not() {
    for profile in ["C50", "L5", "toumai-satellite"] {
        let tdpa = run_scenario(&scenario("hard", "grip-relaxed", profile, "tdpa", ""));
        eprintln!(
            "{profile}: tdpa channel min {:.3e} J, {:.1} % aligned error",
            tdpa.channel_energy_min_j,
            100.0 * tdpa.position_rms_error_aligned_m / tdpa.motion_amplitude_m
        );
        assert!(
            tdpa.channel_energy_min_j >= -EPSILON_J,
            "{profile}: {tdpa:?}"
        );
        assert!(tdpa.stable, "{profile}: {tdpa:?}");
        assert!(tdpa.peak_tip_force_n < SafetyLimits::default().force_limit_n);
    }
    // The same hand and link without compensation: the 4-channel channel generates energy
    // until the supervisor stops it.
    let none = run_scenario(&scenario("hard", "grip-relaxed", "C50", "none", ""));
    assert!(!none.stable, "{none:?}");
    assert!(none.channel_energy_min_j < -1e-3, "{none:?}");
}

#[test]
fn every_method_reports_the_channel_and_none_has_no_channel_energy_to_speak_of_without_delay() {
    for method in ["none", "cdob", "tdpa", "wave"] {
        let n0 = run_scenario(&scenario("soft", "table-4.3", "N0", method, ""));
        let c50 = run_scenario(&scenario("soft", "table-4.3", "C50", method, ""));
        eprintln!(
            "{method}: channel min N0 {:.3e} J, C50 {:.3e} J",
            n0.channel_energy_min_j, c50.channel_energy_min_j
        );
        assert!(n0.channel_energy_min_j.is_finite());
        // One period of transport, no delay: the channel stores or generates next to nothing.
        assert!(n0.channel_energy_min_j > -1e-5, "{method}: {n0:?}");
        if method == "tdpa" {
            assert!(c50.channel_energy_min_j >= -EPSILON_J, "{c50:?}");
        } else {
            // 50 ms of delay puts energy in flight: the observer sees it.
            assert!(
                c50.channel_energy_min_j < n0.channel_energy_min_j,
                "{method}: {c50:?}"
            );
        }
    }
}

#[test]
fn the_supervisor_holds_an_oscillating_trial_within_half_a_second_of_its_onset() {
    // `none` with the relaxed hand on the hard block at 50 ms one way. Without the check the
    // master's swing passes the commanded travel (the trial's own oscillation bound) and the
    // master ends on its velocity limit.
    let unchecked = scenario(
        "hard",
        "grip-relaxed",
        "C50",
        "none",
        "[safety.instability]\nenabled = false\n",
    );
    let trial = unchecked.virtual_trial().unwrap();
    let travel_m = trial.rig.travel_m;
    let mut onset_s = None;
    let off = run_traced(&trial, &Schedule::Nominal, &mut |p: &TracePoint| {
        if onset_s.is_none() && p.master_position_m.abs() > travel_m {
            onset_s = Some(p.time_s);
        }
    })
    .unwrap();
    let onset_s = onset_s.expect("the unchecked trial oscillates");
    assert!(!off.stable, "{off:?}");
    assert_eq!(
        off.master_reason,
        Some(FaultReason::VelocityLimit),
        "{off:?}"
    );
    // With the check, on by default.
    let on = run_scenario(&scenario("hard", "grip-relaxed", "C50", "none", ""));
    let reasons = [on.master_reason, on.slave_reason];
    assert!(reasons.contains(&Some(FaultReason::Instability)), "{on:?}");
    let held_s = on.first_fault_s.expect("held");
    eprintln!(
        "onset {onset_s:.3} s, held at {held_s:.3} s; tip force peak {:.3} N",
        on.peak_tip_force_n
    );
    assert!(
        held_s <= onset_s + 0.5,
        "held at {held_s} s, onset {onset_s} s"
    );
    assert!(
        on.peak_tip_force_n < SafetyLimits::default().force_limit_n,
        "{on:?}"
    );
}

#[test]
fn tdpa_lets_go_in_contact_over_the_long_links_without_the_master_running_away() {
    // Hands-off in contact at 139 ms and 632 ms of round trip: the master's swing after the
    // relaxed hand lets go stays within twice the commanded travel.
    for profile in ["toumai-transcontinental", "toumai-satellite"] {
        let mut s = scenario("hard", "grip-relaxed", profile, "tdpa", "");
        s.operator = "grip-relaxed,release=3.52".parse().unwrap();
        let travel_m = s.virtual_trial().unwrap().rig.travel_m;
        let m = run_scenario(&s);
        let swing = m.release_excursion_m.expect("the hand let go");
        eprintln!("{profile}: swing {:.3} mm", swing * 1e3);
        assert!(swing <= 2.0 * travel_m, "{profile}: swing {swing} m: {m:?}");
        assert!(m.channel_energy_min_j >= -EPSILON_J, "{profile}: {m:?}");
    }
}
