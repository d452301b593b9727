//! Tissue model → stiffness index → statistics, without a device: seeded synthetic cohorts of
//! testes and tubules drawn with the thesis's group statistics, each pushed quasi-statically
//! at 10 µm/s in the model and analysed. (The measurement through the simulated slave station
//! and sensor is the slave's palpation trial, not this crate's.)

use palpation::stats::{Group, welch};
use palpation::stiffness::stiffness_index;
use palpation::tissue::{Cohort, Specimen};
use rand::SeedableRng;

/// An ideal push of `specimen` at `velocity_m_s` to its reference depth, sampled every µm.
fn push(specimen: &Specimen, velocity_m_s: f64) -> (Vec<f64>, Vec<f64>) {
    let n = (specimen.reference_depth_m / 1e-6).round() as u32;
    (0..=n)
        .map(|i| {
            let q = f64::from(i) * 1e-6;
            (q, specimen.force_n(q, velocity_m_s))
        })
        .unzip()
}

fn measured(cohort: &Cohort, n: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let s = cohort.draw(&mut rng).unwrap();
            let (q, f) = push(&s, 10e-6);
            let k = stiffness_index(&q, &f, 10).unwrap().k_tilde_n_per_m;
            let truth = s.stiffness_index_n_per_m();
            assert!(
                (k - truth).abs() <= 0.05 * truth,
                "{}: measured {k} N/m against the model's {truth} N/m",
                cohort.name
            );
            k
        })
        .collect()
}

#[test]
fn synthetic_cohorts_separate_as_in_the_thesis() {
    // Tables 5.5 and 5.10 report p < 0.01 for both organs; group sizes like the thesis's.
    for (control, crypt, n) in [
        (Cohort::testis_control(), Cohort::testis_crypt(), 8),
        (Cohort::tubule_control(), Cohort::tubule_crypt(), 30),
    ] {
        let a = measured(&control, n, 1);
        let b = measured(&crypt, n, 2);
        let t = welch(
            &Group {
                name: &control.name,
                values: &a,
            },
            &Group {
                name: &crypt.name,
                values: &b,
            },
        )
        .unwrap();
        assert!(t.statistic > 0.0 && t.p_value < 0.01, "{t:?}");
    }
}
