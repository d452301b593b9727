//! A station's control period allocates nothing: `StationCore::step` for both roles and both
//! compensation methods, with remote samples arriving, under a counting global allocator.

use alloc_counter::allocations;
use control_core::SamplePeriod;
use control_core::bilateral::Role;
use control_core::compensation::Cdob;
use control_core::rig::{Instrument, RigConfig, RigEnvironment, RigParts};
use nalgebra::SVector;
use station_runtime::core::{HoldGains, StationCore};
use station_runtime::device::{SimulatedMaster, SimulatedSlave};
use station_runtime::supervisor::{SafetyLimits, Supervisor};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn the_station_period_does_not_allocate() {
    let period = SamplePeriod::THESIS;
    let dt = period.as_secs();
    let mut cores_run = 0;
    for cdob in [false, true] {
        let parts = RigParts::build(&RigConfig::thesis(
            Instrument::Forceps,
            RigEnvironment::Soft,
        ))
        .unwrap();
        let compensator =
            cdob.then(|| Cdob::new(1000.0, 2.0, period, 8192, SVector::zeros()).unwrap());
        let mut master = StationCore::new(
            Role::Master,
            SimulatedMaster::new(parts.master_plant, parts.operator, dt),
            parts.master,
            parts.law,
            Supervisor::new(SafetyLimits::default()).unwrap(),
            HoldGains::TABLE_4_3,
            compensator,
        );
        let mut slave = StationCore::new(
            Role::Slave,
            SimulatedSlave::new(parts.slave_plant, parts.slave_load, parts.gamma),
            parts.slave,
            parts.law,
            Supervisor::new(SafetyLimits::default()).unwrap(),
            HoldGains::TABLE_4_3,
            None,
        );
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
            "the station period allocated (cdob: {cdob})"
        );
    }
    assert_eq!(cores_run, 40_000);
}
