//! Chapter 2's frequency-domain results, checked against their closed forms and the thesis's
//! tables: DOB co-sensitivity (Eq. 2.34, 2.46, 2.50–2.52), Table 2.1, the position loop
//! (Eq. 2.57) and the force loop (Eq. 2.65, Fig. 2-13).

use control_core::analysis::closed_form::{
    full_order_cosensitivity_magnitude, full_order_peak, min_order_mode, min_order_well_damped,
};
use control_core::analysis::loops::{EnvironmentImpedance, dob_loop, force_loop, position_loop};
use control_core::analysis::response::log_space;
use control_core::analysis::stability::routh_hurwitz;
use control_core::analysis::{ClosedLoop, Mismatch, ObserverTransfer, Polynomial};
use control_core::control::{ForceGain, PdGains};
use control_core::observer::{FullOrderGains, ObserverModel};
use nalgebra::Complex;

const M_N: f64 = 0.5; // Table 2.1

fn min_tf(g: f64, g_pd: f64) -> ObserverTransfer {
    ObserverTransfer::from_model(&ObserverModel::min_order(M_N, g, g_pd))
}

fn full_tf(gains: FullOrderGains) -> ObserverTransfer {
    ObserverTransfer::from_model(&ObserverModel::full_order(M_N, gains))
}

fn db(x: f64) -> f64 {
    20.0 * x.log10()
}

fn max_db_error(cl: &ClosedLoop, analytic: impl Fn(Complex<f64>) -> Complex<f64>) -> f64 {
    max_db_error_in(cl, 1.0, 1.0e5, analytic)
}

fn max_db_error_in(
    cl: &ClosedLoop,
    from_rad_s: f64,
    to_rad_s: f64,
    analytic: impl Fn(Complex<f64>) -> Complex<f64>,
) -> f64 {
    log_space(from_rad_s, to_rad_s, 400)
        .into_iter()
        .map(|w| {
            let ours = cl.cosensitivity(w).norm();
            let theirs = analytic(Complex::new(0.0, w)).norm();
            (db(ours) - db(theirs)).abs()
        })
        .fold(0.0, f64::max)
}

#[test]
fn min_order_dob_cosensitivity_matches_eq_2_51_over_frequency() {
    for (g, g_pd) in [(289.0, 578.0), (1000.0, 578.0), (100.0, 578.0)] {
        for xi in [1.0, 0.7, 1.5] {
            let cl = dob_loop(&min_tf(g, g_pd), Mismatch::from_xi(xi)).unwrap();
            // T = L/(1+L), L = ξ g g_pd / (s (s + g_pd))  (Eq. 2.51)
            let err = max_db_error(&cl, |s| xi * g * g_pd / (s * (s + g_pd) + xi * g * g_pd));
            assert!(err <= 0.01, "g={g} g_pd={g_pd} xi={xi}: {err} dB");
        }
    }
}

#[test]
fn full_order_dob_cosensitivity_matches_eq_2_34_and_2_46_over_frequency() {
    for (g, w_pc) in [
        (300.0, 550.0),
        (300.0, 60_000.0),
        (100.0, 280.0),
        (600.0, 1800.0),
    ] {
        let gains = FullOrderGains::from_crossovers(g, None, w_pc).unwrap();
        let (l1, l2) = (gains.l1_per_s, gains.l2_per_s2);
        let tf = full_tf(gains);
        let cl = dob_loop(&tf, Mismatch::NONE).unwrap();
        let err = max_db_error(&cl, |s| {
            Complex::new(full_order_cosensitivity_magnitude(g, w_pc, s.im), 0.0)
        });
        assert!(err <= 0.01, "Eq. 2.46, g={g} w_pc={w_pc}: {err} dB");
        for xi in [0.7, 1.5] {
            let cl = dob_loop(&tf, Mismatch::from_xi(xi)).unwrap();
            let err = max_db_error(&cl, |s| {
                xi * g * l2 / (s * (s * s + l1 * s + l2) + xi * g * l2)
            });
            assert!(err <= 0.01, "Eq. 2.34, g={g} w_pc={w_pc} xi={xi}: {err} dB");
        }
    }
}

#[test]
fn table_2_1_min_order_natural_frequencies() {
    for ((g, g_pd), expected) in [
        ((289.0, 578.0), 408.7),
        ((1000.0, 578.0), 760.3),
        ((100.0, 578.0), 240.4),
    ] {
        let report = dob_loop(&min_tf(g, g_pd), Mismatch::NONE).unwrap().report();
        let wn = report.natural_frequency_rad_s.unwrap();
        assert!(report.stable);
        assert!(
            (wn - expected).abs() < 0.05,
            "g={g}: ωn = {wn}, Table 2.1 says {expected}"
        );
        let (wn_closed, zeta_closed) = min_order_mode(g, g_pd);
        assert!((wn - wn_closed).abs() < 1e-6 * wn);
        assert!((report.damping_ratio.unwrap() - zeta_closed).abs() < 1e-9);
        // Eq. 2.53: ζ ≥ 0.707 ⇔ g_dob ≤ g_pd/2.
        assert_eq!(
            zeta_closed >= std::f64::consts::FRAC_1_SQRT_2 - 1e-12,
            min_order_well_damped(g, g_pd)
        );
    }
    // Case 1 (ζ = 1/√2) is the design whose −3 dB cut-off equals its natural frequency.
    let case1 = dob_loop(&min_tf(289.0, 578.0), Mismatch::NONE)
        .unwrap()
        .report();
    assert!((case1.cutoff_3db_rad_s.unwrap() - 408.7).abs() < 0.2);
}

#[test]
fn table_2_1_full_order_case_2_is_unstable_and_cases_1_3_are_stable() {
    // Case 2: ω_gc = ω_pc = 300 violates Eq. 2.42; l1 = g, a root pair on the jω axis.
    let case2 = FullOrderGains::from_crossovers(300.0, Some(300.0), 300.0).unwrap();
    assert_eq!(case2.l1_per_s, 300.0);
    let r = dob_loop(&full_tf(case2), Mismatch::NONE).unwrap().report();
    assert!(!r.stable);
    assert!(r.peak_gain_db.is_none() && r.cutoff_3db_rad_s.is_none());
    for w_pc in [550.0, 60_000.0] {
        let g = FullOrderGains::from_crossovers(300.0, Some(300.0), w_pc).unwrap();
        assert!(
            dob_loop(&full_tf(g), Mismatch::NONE)
                .unwrap()
                .report()
                .stable,
            "w_pc = {w_pc}"
        );
    }
}

#[test]
fn full_order_peak_agrees_with_eq_2_45_2_46() {
    for (g, w_pc) in [(300.0, 550.0), (300.0, 320.0), (100.0, 150.0)] {
        let gains = FullOrderGains::from_crossovers(g, None, w_pc).unwrap();
        let report = dob_loop(&full_tf(gains), Mismatch::NONE).unwrap().report();
        let (wp, peak) = full_order_peak(g, w_pc).expect("interior peak");
        assert!(
            (report.peak_frequency_rad_s.unwrap() - wp).abs() < 1e-4 * wp,
            "{report:?}"
        );
        assert!(
            (report.peak_gain_db.unwrap() - db(peak)).abs() < 1e-6,
            "{report:?}"
        );
        println!(
            "g={g} w_pc={w_pc}: peak {:.4} dB at {wp:.1} rad/s",
            db(peak)
        );
    }
    // Table 4.3's designs have no interior peak: |T| ≤ 1 everywhere (robust by Eq. 2.47).
    for (g, w_pc) in [(100.0, 280.0), (600.0, 1800.0)] {
        assert!(full_order_peak(g, w_pc).is_none());
        let gains = FullOrderGains::from_crossovers(g, None, w_pc).unwrap();
        let r = dob_loop(&full_tf(gains), Mismatch::NONE).unwrap().report();
        assert!(r.peak_gain_db.unwrap() < 1e-6, "{r:?}");
    }
}

#[test]
fn sensitivity_and_cosensitivity_sum_to_one() {
    // Eq. 2.36 for every loop kind.
    let gains = FullOrderGains::from_crossovers(300.0, None, 550.0).unwrap();
    let env = EnvironmentImpedance {
        stiffness_n_per_m: 500.0,
        damping_n_s_per_m: 20.0,
    };
    let loops = [
        dob_loop(&min_tf(289.0, 578.0), Mismatch::NONE).unwrap(),
        dob_loop(&full_tf(gains), Mismatch::from_xi(1.3)).unwrap(),
        position_loop(
            &full_tf(gains),
            PdGains::critically_damped(2500.0).unwrap(),
            Mismatch::NONE,
        ),
        force_loop(
            &full_tf(gains),
            &full_tf(gains),
            ForceGain { kf: 50.0 },
            &env,
            Mismatch::NONE,
        ),
    ];
    for cl in &loops {
        for w in log_space(1.0, 1e5, 50) {
            assert!((cl.sensitivity(w) + cl.cosensitivity(w) - 1.0).norm() < 1e-9);
        }
    }
}

#[test]
fn min_order_position_loop_tends_to_eq_2_57() {
    // With an ideal differentiator (g_pd → ∞ for the velocity) the loop is Eq. 2.57.
    let (g, g_pd, kp, kv) = (289.0, 1.0e7, 2500.0, 100.0);
    let cl = position_loop(
        &min_tf(g, g_pd),
        PdGains {
            kp_per_s2: kp,
            kv_per_s: kv,
        },
        Mismatch::NONE,
    );
    let err = max_db_error(&cl, |s| {
        let l =
            (g_pd * g * s * s + (s + g_pd) * (s + g) * (kv * s + kp)) / (s * s * s * (s + g_pd));
        l / (1.0 + l)
    });
    assert!(err < 0.01, "{err} dB");
    assert!(cl.report().stable);
}

#[test]
fn min_order_force_loop_tends_to_eq_2_65() {
    // First-order observers (g_pd → ∞), g_rfob = g_dob = g; C_f = K_f / M_n (see ForceGain).
    // The pseudo-differentiator's lag leaves a term g·M·s³ in the RFOB's inertial-force
    // cancellation that only vanishes for ω² ≪ g_pd·D_env/M, so the comparison covers the
    // loop's own band (up to 1000 rad/s) with g_pd = 1e9.
    let (g, g_pd) = (300.0, 1.0e9);
    for (kf, k_env, d_env) in [
        (50.0, 500.0, 20.0),
        (100.0, 2000.0, 20.0),
        (1.0, 500.0, 1000.0),
    ] {
        let env = EnvironmentImpedance {
            stiffness_n_per_m: k_env,
            damping_n_s_per_m: d_env,
        };
        let tf = min_tf(g, g_pd);
        let cl = force_loop(&tf, &tf, ForceGain { kf }, &env, Mismatch::NONE);
        let cf = kf / M_N;
        let err = max_db_error_in(&cl, 0.1, 1.0e3, |s| {
            let z = d_env * s + k_env;
            let l = cf * g * M_N * z / (s * (M_N * s * (s + g) + z));
            l / (1.0 + l)
        });
        assert!(err < 0.01, "kf={kf}: {err} dB");
        assert!((cl.dc_gain().unwrap() - 1.0).abs() < 1e-9);
    }
}

fn full_rfob_tf(gains: FullOrderGains) -> ObserverTransfer {
    ObserverTransfer::from_model(&ObserverModel::full_order_rfob(M_N, gains))
}

#[test]
fn force_loop_peak_grows_with_force_gain_as_in_fig_2_13() {
    // Full-order DOB (Eq. 2.34) and full-order RFOB (Eq. 2.60–2.61) with Table 2.1 case 1,
    // against Table 2.3 case 1.
    let gains = FullOrderGains::from_crossovers(300.0, None, 550.0).unwrap();
    let (dob, rfob) = (full_tf(gains), full_rfob_tf(gains));
    let env = EnvironmentImpedance {
        stiffness_n_per_m: 500.0,
        damping_n_s_per_m: 20.0,
    };
    let report = |kf: f64| force_loop(&dob, &rfob, ForceGain { kf }, &env, Mismatch::NONE).report();
    let peaks: Vec<f64> = [2.0, 5.0, 10.0]
        .iter()
        .map(|&kf| {
            let r = report(kf);
            assert!(r.stable, "kf = {kf}");
            println!(
                "full-order force loop, K_f = {kf}: peak {:.2} dB at {:.0} rad/s",
                r.peak_gain_db.unwrap(),
                r.peak_frequency_rad_s.unwrap()
            );
            r.peak_gain_db.unwrap()
        })
        .collect();
    assert!(peaks.windows(2).all(|w| w[0] < w[1]), "{peaks:?}");
    // The peak grows without bound towards the stability limit; Table 2.2's K_f = 50 and 100
    // lie beyond it in this model (and in the thesis's own Eq. 2.64a, see below).
    let (mut lo, mut hi) = (10.0, 50.0);
    while hi - lo > 1e-3 {
        let mid = 0.5 * (lo + hi);
        if report(mid).stable {
            lo = mid
        } else {
            hi = mid
        }
    }
    println!("full-order force loop: stable for K_f < {lo:.3}");
    assert!(lo > 10.0 && lo < 50.0);
    assert!(!report(50.0).stable && !report(100.0).stable);
}

#[test]
fn thesis_eq_2_64a_as_printed_is_unstable_at_table_2_2_gains() {
    // L^FC of Eq. 2.64a with ξ = 1, M = 0.5, g = g_rfob = 300, ω_pc = 550 (Table 2.1 case 1):
    // the closed loop 1 + L has right-half-plane roots for C_f = 50 and 100 although its Bode
    // magnitude shows almost no peak, which is what Fig. 2-13 plots.
    let gains = FullOrderGains::from_crossovers(300.0, None, 550.0).unwrap();
    let (g, l1, l2, m) = (300.0, gains.l1_per_s, gains.l2_per_s2, M_N);
    let p = |c: &[f64]| Polynomial::new(c.to_vec());
    let s = p(&[0.0, 1.0]);
    let a = p(&[l2, l1, 1.0]);
    let b = p(&[g, 1.0]);
    let z = p(&[500.0, 20.0]);
    let unstable_at = |cf: f64| {
        let num = (&(&s * &a) + &p(&[l2 * g])) * &a * &z;
        let num = num.scale(cf * g);
        let t1 = (&(&(&a * &a) * &b) + &p(&[l1, 1.0]).scale(g * g * cf * l2)) * &s * &s;
        let t2 = (&(&a * &p(&[g, 1.0])) - &(&s * &p(&[l1, 1.0])).scale(g * cf))
            * (&(&a * &z) + &s.scale(l2 * g));
        let den = &s * &(&t1.scale(m) + &t2);
        !routh_hurwitz(&(&den + &num)).stable
    };
    assert!(!unstable_at(1.0));
    assert!(unstable_at(50.0) && unstable_at(100.0));
}

proptest::proptest! {
    /// For any full-order design, the DOB loop s³ + l₁s² + l₂s + ξ g l₂ is stable exactly when
    /// l₁ > ξ g (Routh–Hurwitz in closed form), and S + T = 1.
    #[test]
    fn full_order_dob_stability_is_l1_above_xi_g(
        g in 10.0..3000.0_f64,
        l1 in 10.0..10_000.0_f64,
        omega_pc in 10.0..10_000.0_f64,
        xi in 0.2..3.0_f64,
    ) {
        proptest::prop_assume!((l1 - xi * g).abs() > 1e-3 * l1);
        let gains = FullOrderGains { g_dob_rad_s: g, l1_per_s: l1, l2_per_s2: omega_pc * omega_pc };
        let cl = dob_loop(&full_tf(gains), Mismatch::from_xi(xi)).unwrap();
        proptest::prop_assert_eq!(cl.report().stable, l1 > xi * g);
        for w in [0.1 * g, g, 10.0 * g] {
            proptest::prop_assert!((cl.sensitivity(w) + cl.cosensitivity(w) - 1.0).norm() < 1e-9);
        }
    }

    /// The minimum-order DOB loop s² + g_pd s + ξ g g_pd is stable for every positive design,
    /// with ωn and ζ of Eq. 2-52a/b.
    #[test]
    fn min_order_dob_is_always_stable_with_eq_2_52_mode(
        g in 1.0..5000.0_f64,
        g_pd in 1.0..20_000.0_f64,
    ) {
        let r = dob_loop(&min_tf(g, g_pd), Mismatch::NONE).unwrap().report();
        proptest::prop_assert!(r.stable);
        let (wn, zeta) = min_order_mode(g, g_pd);
        proptest::prop_assert!((r.natural_frequency_rad_s.unwrap() - wn).abs() < 1e-6 * wn);
        proptest::prop_assert!((r.damping_ratio.unwrap() - zeta).abs() < 1e-6 * zeta.max(1.0));
    }
}
