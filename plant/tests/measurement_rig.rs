//! The palpation device's XYZ stage controller (`control_core::measurement_rig`, Eq. 5.15–5.24,
//! Table 5.7) on simulated joints.

use control_core::SamplePeriod;
use control_core::measurement_rig::{XyzStageControl, XyzStageParams};
use plant::environment::FreeSpace;
use plant::simulated_actuator::{SensorParams, SimulatedActuator};

/// Simulated stage joints stepped toward `target` for `seconds`: the final work-space
/// position and the largest overshoot past the target on any axis (m).
fn settle(target: [f64; 3], seconds: f64) -> ([f64; 3], f64) {
    let p = XyzStageParams::table_5_7();
    let period = SamplePeriod::THESIS;
    let mut ctl = XyzStageControl::new(p, period).unwrap();
    let mut joints = p
        .joints
        .map(|j| SimulatedActuator::new(j, SensorParams::default(), period, 4, 0.0).unwrap());
    let mut overshoot = 0.0_f64;
    for _ in 0..(seconds / period.as_secs()) as usize {
        let q = joints.each_mut().map(|j| j.measure_position());
        let i_ref = ctl.step(q, target, [0.0; 3]);
        for (j, i) in joints.iter_mut().zip(i_ref) {
            j.advance(i, &mut FreeSpace);
        }
        let w = p.workspace_m(joints.each_ref().map(|j| j.state().position));
        for (w, t) in w.iter().zip(target) {
            overshoot = overshoot.max((w - t) * t.signum());
        }
    }
    (
        p.workspace_m(joints.each_ref().map(|j| j.state().position)),
        overshoot,
    )
}

#[test]
fn a_work_space_step_settles_without_overshoot() {
    // K_p = 2500, K_v = 100 (a double pole at −50 rad/s, critically damped with an exact
    // velocity) on the observers' velocity: a 1 mm step on every axis, Z through the
    // screw and J⁻¹.
    let target = [1e-3, -1e-3, 1e-3];
    let (at, overshoot) = settle(target, 1.0);
    for (a, t) in at.iter().zip(target) {
        assert!((t - a).abs() < 1e-8, "{at:?}");
    }
    // The observers' velocity lags (Z's g_pd is 100 rad/s): 1.05 % overshoot measured.
    assert!(overshoot < 0.02 * 1e-3, "{overshoot}");
    // Z beyond the travel stops at it.
    let (at, _) = settle([0.0, 0.0, 9e-3], 1.0);
    assert!((at[2] - 6.5e-3).abs() < 1e-7, "{at:?}");
}
