//! A station's control period allocates nothing: `StationCore::step` for both roles and every
//! compensation method, with remote samples arriving, under a counting global allocator.

use alloc_counter::allocations;
use control_core::SamplePeriod;
use control_core::pipeline::Instrument;
use plant::rig::{RigConfig, RigEnvironment};
use sim::simulated_cores;
use station_runtime::compensation::Compensation;
use station_runtime::core::PassivityConfig;
use station_runtime::supervisor::SafetyLimits;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn the_station_period_does_not_allocate() {
    let dt = SamplePeriod::THESIS.as_secs();
    let mut cores_run = 0;
    for method in ["none", "cdob", "tdpa", "wave", "mmt"] {
        let compensation = Compensation::from_name(method).unwrap();
        let (mut master, mut slave) = simulated_cores(
            &RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft),
            compensation,
            PassivityConfig {
                controller: true,
                ..PassivityConfig::default()
            },
            SafetyLimits::default(),
        )
        .unwrap();
        master.supervisor().start();
        slave.supervisor().start();
        // The counter sees allocations (so a zero below means something).
        let probe_before = allocations();
        drop(std::hint::black_box(vec![0_u8; 64]));
        assert!(allocations() > probe_before);

        let before = allocations();
        let (mut from_master, mut from_slave) = (None, None);
        for k in 0..20_000 {
            let now_s = k as f64 * dt;
            let m = master.step(now_s, from_slave.as_ref().filter(|_| k % 3 != 0), false);
            let s = slave.step(now_s, from_master.as_ref(), k == 19_000);
            (from_slave, from_master) = (Some(s.sample), Some(m.sample));
            cores_run += 1;
        }
        assert_eq!(
            allocations() - before,
            0,
            "the station period allocated ({method})"
        );
    }
    assert_eq!(cores_run, 100_000);
}
