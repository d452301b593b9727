//! Chapter 2 in the time domain at the thesis's 0.1 ms: the discrete controllers driving the
//! simulated actuator, checked against closed forms and the thesis's experiments
//! (§2.3.6 Fig. 2-10, §2.3.7 Fig. 2-17/2-18).

use std::f64::consts::PI;

use control_core::SamplePeriod;
use control_core::actuator::NominalPlant;
use control_core::actuator::{ActuatorParams, FrictionModel};
use control_core::analysis::loops::dob_loop;
use control_core::analysis::{Mismatch, ObserverTransfer};
use control_core::control::{
    ForceGain, MotionCommand, PdGains, RobustForceControl, RobustPositionControl,
};
use control_core::observer::{
    DisturbanceObserver, FullOrderDob, FullOrderGains, MinOrderDob, ObserverModel,
    PseudoDifferentiator, ReactionForceObserver,
};
use plant::environment::{ConstantForce, Environment, KelvinVoigt};
use plant::experiment::{SineTracking, TrackingResult};
use plant::simulated_actuator::{SensorNoise, SensorParams, SimulatedActuator};

const PERIOD: SamplePeriod = SamplePeriod::THESIS;
const DT: f64 = 1.0e-4;
const SUBSTEPS: u32 = 10;
const NOMINAL: NominalPlant = NominalPlant::TABLE_2_1;

fn actuator(params: ActuatorParams, noise: SensorNoise, seed: u64) -> SimulatedActuator {
    let sensor = SensorParams {
        resolution: 0.0,
        noise,
        seed,
    };
    SimulatedActuator::new(params, sensor, PERIOD, SUBSTEPS, 0.0).unwrap()
}

fn min_dob(g: f64, g_pd: f64) -> MinOrderDob {
    MinOrderDob::new(NOMINAL, g, g_pd, PERIOD).unwrap()
}

fn full_dob(g: f64, omega_pc: f64) -> FullOrderDob {
    FullOrderDob::new(
        NOMINAL,
        FullOrderGains::from_crossovers(g, None, omega_pc).unwrap(),
        PERIOD,
    )
    .unwrap()
}

/// Acceleration control with a DOB and no outer loop (`q̈_ref = 0`): what is left is the DOB
/// loop of Eq. 2.34/2.50, whose estimate follows the disturbance through `T^DOB`.
fn acceleration_only<O: DisturbanceObserver>(observer: O) -> RobustPositionControl<O> {
    let zero = PdGains {
        kp_per_s2: 0.0,
        kv_per_s: 0.0,
    };
    RobustPositionControl::new(observer, zero, NOMINAL).unwrap()
}

/// Runs `steps` periods: measure, control, actuate. `f(k, controller, actuator)` sees each
/// period after the actuator advanced.
fn run<O: DisturbanceObserver, E: Environment>(
    ctrl: &mut RobustPositionControl<O>,
    act: &mut SimulatedActuator,
    env: &mut E,
    steps: usize,
    mut command: impl FnMut(f64) -> MotionCommand,
    mut each: impl FnMut(usize, &RobustPositionControl<O>, &SimulatedActuator, &mut E),
) {
    for k in 0..steps {
        let t = k as f64 * DT;
        let q = act.measure_position();
        let i = ctrl.step(q, command(t));
        act.advance(i, env);
        each(k, ctrl, act, env);
    }
}

/// Time from the step to the estimate's 63.2 % point, and the final estimate.
fn step_time_constant<O: DisturbanceObserver>(observer: O) -> (f64, f64) {
    let mut ctrl = acceleration_only(observer);
    let mut act = actuator(ActuatorParams::linear(0.5, 33.0), SensorNoise::None, 1);
    let mut env = ConstantForce { force_n: 0.0 };
    let step_at = 100; // 10 ms
    let mut crossing = None;
    let mut last = 0.0;
    run(
        &mut ctrl,
        &mut act,
        &mut env,
        1100,
        |_| MotionCommand::default(),
        |k, c, _, env| {
            if k + 1 == step_at {
                env.force_n = 1.0;
            }
            let d = c.estimate().disturbance_n;
            if k >= step_at && crossing.is_none() && d >= 1.0 - (-1.0_f64).exp() {
                // Interpolate within the period for sub-sample resolution.
                let frac = (1.0 - (-1.0_f64).exp() - last) / (d - last);
                crossing = Some(((k - step_at) as f64 + frac) * DT);
            }
            last = d;
        },
    );
    (crossing.expect("estimate never reached 63 %"), last)
}

#[test]
fn dob_estimate_follows_a_disturbance_step_with_time_constant_1_over_g_dob() {
    let g = 300.0;
    let tau = 1.0 / g;
    // Minimum order with g_pd ≫ g_dob, and full order with ω_pc ≫ g_dob: T^DOB ≈ g/(s+g).
    for (name, (t63, final_n)) in [
        ("min-order", step_time_constant(min_dob(g, 20.0 * g))),
        ("full-order", step_time_constant(full_dob(g, 10.0 * g))),
    ] {
        println!(
            "{name}: 63 % after {:.4} ms (1/g = {:.4} ms)",
            t63 * 1e3,
            tau * 1e3
        );
        assert!((t63 - tau).abs() < 0.05 * tau, "{name}: {t63} s vs {tau} s");
        assert!(
            (final_n - 1.0).abs() < 1e-3,
            "{name}: converges to {final_n}"
        );
    }
}

#[test]
fn min_order_dob_step_response_matches_its_closed_form() {
    // T = g g_pd / (s² + g_pd s + g g_pd) with real poles r1, r2 (Table 2.1 case 3):
    // y(t) = 1 + (r2 e^{r1 t} − r1 e^{r2 t}) / (r1 − r2).
    let (g, g_pd): (f64, f64) = (100.0, 578.0);
    let disc = (g_pd * g_pd - 4.0 * g * g_pd).sqrt();
    let (r1, r2) = ((-g_pd + disc) / 2.0, (-g_pd - disc) / 2.0);
    let closed = |t: f64| 1.0 + (r2 * (r1 * t).exp() - r1 * (r2 * t).exp()) / (r1 - r2);
    let mut ctrl = acceleration_only(min_dob(g, g_pd));
    let mut act = actuator(ActuatorParams::linear(0.5, 33.0), SensorNoise::None, 1);
    let mut env = ConstantForce { force_n: 1.0 };
    let mut worst: f64 = 0.0;
    run(
        &mut ctrl,
        &mut act,
        &mut env,
        1000,
        |_| MotionCommand::default(),
        |k, c, _, _| {
            // The force acts from t = 0; the estimate at the end of period k is for t = (k+1)·T.
            let t = (k + 1) as f64 * DT;
            worst = worst.max((c.estimate().disturbance_n - closed(t)).abs());
        },
    );
    println!("min-order step response: max deviation from closed form {worst:.2e} N of 1 N");
    assert!(worst < 0.01, "{worst}");
}

#[test]
fn discrete_dob_loop_reproduces_the_analytic_cosensitivity() {
    // A sinusoidal disturbance through the discrete loop; the estimate's amplitude and phase
    // against T^DOB(jω) from the analysis of the same observer model.
    let (g, g_pd) = (289.0, 578.0);
    let cl = dob_loop(
        &ObserverTransfer::from_model(&ObserverModel::min_order(0.5, g, g_pd)),
        Mismatch::NONE,
    )
    .unwrap();
    for omega in [20.0, 200.0, 600.0, 2000.0] {
        let mut ctrl = acceleration_only(min_dob(g, g_pd));
        let mut act = actuator(ActuatorParams::linear(0.5, 33.0), SensorNoise::None, 1);
        let mut env = ConstantForce { force_n: 0.0 };
        let periods = (2.0 * PI / omega / DT).round() as usize; // ≈ whole cycles below
        let settle = (0.3 / DT) as usize;
        let cycles = (1.0 / (periods as f64 * DT)).ceil().max(5.0) as usize;
        let n = settle + cycles * periods;
        let omega_used = 2.0 * PI / (periods as f64 * DT);
        let (mut c_sum, mut s_sum) = (0.0, 0.0);
        run(
            &mut ctrl,
            &mut act,
            &mut env,
            n,
            |_| MotionCommand::default(),
            |k, c, _, env| {
                let t_next = (k + 1) as f64 * DT;
                if k >= settle {
                    let t = t_next;
                    let d = c.estimate().disturbance_n;
                    c_sum += d * (omega_used * t).cos();
                    s_sum += d * (omega_used * t).sin();
                }
                // The disturbance held over the next period is sampled at its midpoint.
                env.force_n = (omega_used * (t_next + DT / 2.0)).sin();
            },
        );
        let samples = (n - settle) as f64;
        let measured = Complex64::new(2.0 * s_sum / samples, 2.0 * c_sum / samples);
        let analytic = cl.cosensitivity(omega_used);
        let gain_err_db = 20.0 * (measured.norm() / analytic.norm()).log10();
        let phase_err_deg = (measured.arg() - analytic.arg()).to_degrees();
        println!(
            "ω = {omega_used:.1} rad/s: |T| analytic {:.3} dB, discrete {:.3} dB, phase error {phase_err_deg:.2}°",
            20.0 * analytic.norm().log10(),
            20.0 * measured.norm().log10()
        );
        // One sample of computation delay at 10 kHz: ωT ≤ 0.2 rad at 2000 rad/s.
        assert!(gain_err_db.abs() < 0.25, "ω = {omega}: {gain_err_db} dB");
        assert!(phase_err_deg.abs() < (omega_used * DT * 1.5).to_degrees() + 0.5);
    }
}

use nalgebra::Complex as NComplex;
type Complex64 = NComplex<f64>;

fn sine_tracking<O: DisturbanceObserver>(observer: O, seed: u64) -> TrackingResult {
    SineTracking::thesis_fig_2_10(seed)
        .run(observer, PERIOD)
        .unwrap()
}

#[test]
fn dob_makes_oil_pressure_position_control_track_ten_times_better() {
    // Table 2.1 case 1 designs for both DOBs; the baseline differentiates at the same g_pd.
    let without = sine_tracking(PseudoDifferentiator::new(578.0, PERIOD).unwrap(), 3).rms_error_m;
    let with_min = sine_tracking(min_dob(289.0, 578.0), 3).rms_error_m;
    let with_full = sine_tracking(full_dob(300.0, 550.0), 3).rms_error_m;
    println!(
        "RMS error: without DOB {:.2} µm, min-order {:.3} µm ({:.0}×), full-order {:.3} µm ({:.0}×)",
        without * 1e6,
        with_min * 1e6,
        without / with_min,
        with_full * 1e6,
        without / with_full
    );
    assert!(without / with_min >= 10.0);
    assert!(without / with_full >= 10.0);
}

#[test]
fn full_order_estimate_is_less_noisy_than_min_order_at_equal_bandwidth() {
    // Fig. 2-10: same −3 dB bandwidth of T^DOB (the minimum-order case 1 design, 408.7 rad/s),
    // same 1 µm sensor noise, same sine tracking task.
    let min_cut = dob_loop(
        &ObserverTransfer::from_model(&ObserverModel::min_order(0.5, 289.0, 578.0)),
        Mismatch::NONE,
    )
    .unwrap()
    .report()
    .cutoff_3db_rad_s
    .unwrap();
    // Full order with the case-1 ratio ω_pc/g = 550/300, g chosen for the same cut-off.
    let full_cut = |g: f64| {
        let gains = FullOrderGains::from_crossovers(g, None, g * 550.0 / 300.0).unwrap();
        dob_loop(
            &ObserverTransfer::from_model(&ObserverModel::full_order(0.5, gains)),
            Mismatch::NONE,
        )
        .unwrap()
        .report()
        .cutoff_3db_rad_s
        .unwrap()
    };
    let (mut lo, mut hi) = (50.0, 600.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if full_cut(mid) < min_cut {
            lo = mid
        } else {
            hi = mid
        }
    }
    let g_full = 0.5 * (lo + hi);
    assert!((full_cut(g_full) - min_cut).abs() < 1e-6 * min_cut);
    let r_min = sine_tracking(min_dob(289.0, 578.0), 11).disturbance_estimate_roughness_n;
    let r_full = sine_tracking(full_dob(g_full, g_full * 550.0 / 300.0), 11)
        .disturbance_estimate_roughness_n;
    println!(
        "equal −3 dB bandwidth {min_cut:.1} rad/s (full-order g = {g_full:.1}): estimate noise \
         min-order {:.2} mN, full-order {:.2} mN per sample ({:.1}× less)",
        r_min * 1e3,
        r_full * 1e3,
        r_min / r_full
    );
    assert!(r_full < r_min / 2.0);
}

/// Force control against a Kelvin–Voigt environment at the actuator's start position.
fn force_control_steady_state<D: DisturbanceObserver, R: DisturbanceObserver>(
    dob: D,
    rfob: R,
    k_env: f64,
) -> (f64, f64) {
    let mut ctrl = RobustForceControl::new(dob, rfob, ForceGain { kf: 2.0 }, NOMINAL).unwrap();
    let params = ActuatorParams {
        friction: FrictionModel::coulomb_viscous(0.0, 2.0),
        ..ActuatorParams::linear(0.5, 33.0)
    };
    let mut act = actuator(params, SensorNoise::Uniform { amplitude: 1.0e-6 }, 5);
    let mut env = KelvinVoigt::new(k_env, 20.0, 0.0).unwrap();
    let f_cmd = 1.0;
    let (steps, tail) = (40_000, 5_000);
    let (mut f_true, mut f_est) = (0.0, 0.0);
    for k in 0..steps {
        let q = act.measure_position();
        let cmd = if k >= 1000 { f_cmd } else { 0.0 };
        let i = ctrl.step(q, cmd);
        act.advance(i, &mut env);
        if k >= steps - tail {
            f_true += act.state().reaction_force;
            f_est += ctrl.reaction_force_n();
        }
    }
    (f_true / tail as f64, f_est / tail as f64)
}

#[test]
fn force_control_with_dob_and_rfob_settles_to_the_command() {
    // Table 2.3 environments; DOB and RFOB at Table 2.1 case 1 (g_rfob = g_dob); K_f = 2
    // (Table 4.3); the RFOB knows the actuator's viscous friction (identified, Eq. 2.60).
    let friction = FrictionModel::coulomb_viscous(0.0, 2.0);
    for k_env in [500.0, 2000.0] {
        let gains = FullOrderGains::from_crossovers(300.0, None, 550.0).unwrap();
        let cases = [
            (
                "min-order",
                force_control_steady_state(
                    min_dob(289.0, 578.0),
                    ReactionForceObserver::min_order(NOMINAL, 289.0, 578.0, friction, PERIOD)
                        .unwrap(),
                    k_env,
                ),
            ),
            (
                "full-order",
                force_control_steady_state(
                    full_dob(300.0, 550.0),
                    ReactionForceObserver::full_order(NOMINAL, gains, friction, PERIOD).unwrap(),
                    k_env,
                ),
            ),
        ];
        for (name, (f_true, f_est)) in cases {
            println!(
                "K_env = {k_env}: {name}: true force {f_true:.5} N, RFOB {f_est:.5} N (command 1 N)"
            );
            assert!(
                (f_true - 1.0).abs() < 0.01,
                "{name}, K_env {k_env}: {f_true}"
            );
            assert!((f_est - 1.0).abs() < 0.01, "{name}, K_env {k_env}: {f_est}");
        }
    }
}

#[test]
fn simulations_are_deterministic_given_a_seed() {
    let run = |seed| sine_tracking(full_dob(300.0, 550.0), seed);
    assert_eq!(run(21), run(21));
    assert_ne!(run(21), run(22));
}
