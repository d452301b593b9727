//! A station's control period allocates nothing: `StationCore::step` for both roles and both
//! compensation methods, with remote samples arriving, under a counting global allocator.

use alloc_counter::allocations;
use control_core::SamplePeriod;
use control_core::rig::{Instrument, RigConfig, RigEnvironment};
use station_runtime::core::{Compensation, PassivityConfig, simulated_cores};
use station_runtime::supervisor::SafetyLimits;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn the_station_period_does_not_allocate() {
    let dt = SamplePeriod::THESIS.as_secs();
    let mut cores_run = 0;
    for cdob in [false, true] {
        let compensation = if cdob {
            Compensation::Cdob {
                cutoff_rad_s: 1000.0,
                rebase_rad_s: 2.0,
            }
        } else {
            Compensation::None
        };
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
            "the station period allocated (cdob: {cdob})"
        );
    }
    assert_eq!(cores_run, 40_000);
}

#[test]
fn the_palpation_period_does_not_allocate_through_every_phase_and_specimen_change() {
    use station_runtime::palpation::{PalpationCore, PalpationTrial};
    // Two tubules, two points, two velocities: positioning, approach, backoff, push, retract,
    // the next point, the next velocity, the next specimen and the end all run below.
    let trial = PalpationTrial::from_toml(
        "sensor = \"fts-100\"\n[protocol]\nmax_deformation_m = 100e-6\nvelocities_m_s = [100e-6, 200e-6]\n\
         points_m = [[0.0, 0.0, 0.0], [0.0, 0.5e-3, 0.0]]\n\
         [[cohorts]]\npreset = \"tubule-control\"\nn = 2\n",
    )
    .unwrap();
    let specimens = trial.specimens().unwrap();
    let mut core = PalpationCore::new(&trial, trial.simulated_rig(&specimens).unwrap()).unwrap();
    let dt = 1e-4;
    let before = allocations();
    let (mut k, mut last) = (0_u64, None);
    let mut specimens_seen = [false; 2];
    while k < 2_000_000 {
        let step = core.step(k as f64 * dt, dt, k * 100_000, 0);
        specimens_seen[step.specimen as usize] = true;
        k += 1;
        if step.finished {
            last = Some(step);
            break;
        }
    }
    assert_eq!(allocations() - before, 0, "the palpation period allocated");
    let last = last.expect("the trial ended");
    assert_eq!(
        (last.phase.name(), last.specimen, last.pushes_done),
        ("done", 1, 4)
    );
    assert_eq!(specimens_seen, [true, true]);
}
