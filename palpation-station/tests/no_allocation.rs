//! The palpation station's control period allocates nothing, under a counting global
//! allocator.

use alloc_counter::allocations;
use palpation_station::{PalpationCore, PalpationTrial};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn the_palpation_period_does_not_allocate_through_every_phase_and_specimen_change() {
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
