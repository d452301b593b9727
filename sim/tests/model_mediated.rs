//! Model-mediated teleoperation in whole trials (`docs/model-mediated.md`): stable on the
//! satellite link where the 4-channel law is not, nothing on its network two-port, and an
//! unheld master that stays near where the hand let it go at 139 and 632 ms of round trip.

use sim::scenario::Scenario;
use sim::trial::{TrialMetrics, run};
use station_runtime::supervisor::SafetyLimits;

fn trial(
    instrument: &str,
    object: &str,
    operator: &str,
    profile: &str,
    method: &str,
) -> TrialMetrics {
    let mut s = Scenario::from_toml(&format!(
        "instrument = \"{instrument}\"\nenvironment = \"{object}\"\nseconds = 8.0\n\
         profile = \"{profile}\"\ncompensation = {{ method = \"{method}\" }}\nseed = 1\n"
    ))
    .unwrap();
    s.operator = operator.parse().unwrap();
    run(&s.virtual_trial().unwrap()).unwrap()
}

fn aligned_pct(m: &TrialMetrics) -> f64 {
    100.0 * m.position_rms_error_aligned_m / m.motion_amplitude_m
}

#[test]
fn mmt_holds_the_satellite_link_where_the_four_channel_law_does_not() {
    for (instrument, object, operator, none_holds) in [
        ("forceps", "hard", "grip-relaxed", false),
        // The cell whose first version tripped the instability check on a channel it does not
        // have (`docs/model-mediated.md`); Table 4.3's stiff operator holds `none` there too.
        ("probe", "soft", "table-4.3", true),
    ] {
        let mmt = trial(instrument, object, operator, "toumai-satellite", "mmt");
        let none = trial(instrument, object, operator, "toumai-satellite", "none");
        eprintln!(
            "{instrument} {object} {operator}: mmt {:.1} % aligned, tip {:.3} N; none stable {}",
            aligned_pct(&mmt),
            mmt.peak_tip_force_n,
            none.stable
        );
        assert!(mmt.stable, "{mmt:?}");
        assert!(aligned_pct(&mmt) < 10.0, "{mmt:?}");
        assert!(mmt.peak_tip_force_n < SafetyLimits::default().force_limit_n);
        // A model crosses the network, not power: the two-port's observer stays at zero.
        assert_eq!(mmt.channel_energy_min_j, 0.0);
        assert_eq!(none.stable, none_holds, "{none:?}");
    }
}

#[test]
fn an_unheld_mmt_master_stays_within_twice_the_travel_at_139_and_632_ms() {
    // The hand lets go at 3.52 s, with the forceps closed on the object; the commanded travel
    // is 0.6 mm. Over the satellite, before the master's energy tank, the model still adapting
    // out of contact pushed the unheld master 3.4 mm with Table 4.3's operator on the hard
    // block and with the relaxed hand on the soft gel (`docs/model-mediated.md`).
    for (object, operator, profile) in [
        ("hard", "table-4.3", "toumai-transcontinental"),
        ("hard", "grip-firm", "toumai-transcontinental"),
        ("hard", "grip-relaxed", "toumai-transcontinental"),
        ("hard", "table-4.3", "toumai-satellite"),
        ("soft", "grip-firm", "toumai-satellite"),
        ("soft", "grip-relaxed", "toumai-satellite"),
    ] {
        let m = trial(
            "forceps",
            object,
            &format!("{operator},release=3.52"),
            profile,
            "mmt",
        );
        let swing_m = m.release_excursion_m.unwrap();
        eprintln!(
            "{object} {operator} {profile}: swing {:.2} mm",
            swing_m * 1e3
        );
        assert!(m.stable, "{object} {operator} {profile}: {m:?}");
        assert!(
            swing_m <= 2.0 * 0.6e-3,
            "{object} {operator} {profile}: {m:?}"
        );
    }
}
