//! The stiffness index of a push (thesis Eqs. 5.6–5.8 for the testis, 5.13–5.14 for the
//! seminiferous tubule): the linear approximation `K̃` of a non-linear stiffness, and the minor
//! stiffnesses `K_j` whose trend over the depth tells a tissue that stiffens from one that does
//! not.
//!
//! # How Eqs. 5.7 and 5.13 are read
//!
//! The thesis writes `K̃ = f_init/q_init + (1/m) Σ_{j=1}^m K_j`. Taken literally, that counts a
//! linear spring twice: every term is its stiffness `k`, and the sum is `2k`. The index has
//! to equal the spring's stiffness, and Eq. 5.6 defines it as the linear approximation
//! `f_t(q) ≈ K̃ q`. So it is read as the mean over every section of the push, the initial
//! one included, each section counting once:
//!
//! ```text
//!   sections:  [0, q_init], [q_init, q_init + Δq], …, [q_max − Δq, q_max],  q_init = Δq = q_max/(m+1)
//!   K̃ = (f_init/q_init + Σ_{j=1}^m K_j)/(m + 1),   K_j = (F(q_j) − F(q_{j−1}))/(q_j − q_{j−1})   (5.8, 5.14)
//! ```
//!
//! With equal sections the sum telescopes: `K̃ = F(q_max)/q_max`, the secant from first
//! contact to the deepest point. That is the linear approximation of Eq. 5.6 through the
//! origin at full depth, and it equals `k` for a linear spring and the thesis's Fig. 5-2
//! picture (the initial secant plus the section slopes) for a stiffening one.
//!
//! # The force at a section boundary
//!
//! The sensor is noisy (Tables 5.2 and 5.6). Eq. 5.8 takes two single samples; here `F(q_j)` is
//! the value at `q_j` of the least-squares line through the samples within half a section
//! either side of `q_j` (one side at the ends). That averages the noise of every sample in the
//! window and is exact for any force that is linear across it.

use serde::Serialize;

/// A push that cannot be analysed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StiffnessError {
    /// The columns differ in length.
    #[error("{positions} positions against {forces} forces")]
    Lengths {
        /// Positions given.
        positions: usize,
        /// Forces given.
        forces: usize,
    },
    /// A value is NaN or infinite.
    #[error("sample {index}: {what} is not finite")]
    NonFinite {
        /// Which sample.
        index: usize,
        /// `position` or `force`.
        what: &'static str,
    },
    /// Fewer than one section.
    #[error("sections must be at least 1")]
    NoSections,
    /// The push does not reach into the tissue.
    #[error("the deepest deformation is {max_m} m: the push never deformed the tissue")]
    NoDeformation {
        /// The deepest deformation in the record.
        max_m: f64,
    },
    /// A section boundary has too few samples near it to fit a line.
    #[error(
        "too few samples near the section boundary at {at_m} m ({found} within ±{half_window_m} m): \
         record more densely or use fewer sections"
    )]
    Sparse {
        /// The boundary.
        at_m: f64,
        /// Samples within the window.
        found: usize,
        /// The window's half-width.
        half_window_m: f64,
    },
}

/// The stiffness index of one push.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StiffnessIndex {
    /// Force at the end of the initial section (N).
    pub f_init_n: f64,
    /// Deformation at the end of the initial section, `q_max/(m+1)` (m).
    pub q_init_m: f64,
    /// The linear approximation `K̃` (N/m; module docs).
    pub k_tilde_n_per_m: f64,
    /// The minor stiffnesses `K_1 … K_m` (N/m).
    pub k_j_n_per_m: Vec<f64>,
    /// Slope of the least-squares line `K_j ≈ intercept + slope · j` (N/m per section).
    pub k_j_slope: f64,
    /// Its intercept (N/m).
    pub k_j_intercept: f64,
    /// `m`, the number of minor stiffnesses.
    pub sections: usize,
}

/// The least-squares line `y ≈ a + b x`: `(a, b)`, or `None` if the `x` do not spread.
pub(crate) fn line(points: impl Iterator<Item = (f64, f64)> + Clone) -> Option<(f64, f64)> {
    let n = points.clone().count() as f64;
    let (mx, my) = points
        .clone()
        .fold((0.0, 0.0), |(sx, sy), (x, y)| (sx + x / n, sy + y / n));
    let (sxx, sxy) = points.fold((0.0, 0.0), |(sxx, sxy), (x, y)| {
        (sxx + (x - mx).powi(2), sxy + (x - mx) * (y - my))
    });
    (n >= 2.0 && sxx > 0.0).then(|| {
        let b = sxy / sxx;
        (my - b * mx, b)
    })
}

/// The stiffness index of a push recorded as deformation from first contact `position_m` and
/// reaction force `force_n` (same length, in time order), with `sections` minor stiffnesses.
/// Only the loading part counts: the samples up to the deepest point (a tissue relaxes and
/// unloads along another curve on the way back).
///
/// # Errors
/// [`StiffnessError`].
pub fn stiffness_index(
    position_m: &[f64],
    force_n: &[f64],
    sections: usize,
) -> Result<StiffnessIndex, StiffnessError> {
    if position_m.len() != force_n.len() {
        return Err(StiffnessError::Lengths {
            positions: position_m.len(),
            forces: force_n.len(),
        });
    }
    for (index, (q, f)) in position_m.iter().zip(force_n).enumerate() {
        for (v, what) in [(q, "position"), (f, "force")] {
            if !v.is_finite() {
                return Err(StiffnessError::NonFinite { index, what });
            }
        }
    }
    if sections == 0 {
        return Err(StiffnessError::NoSections);
    }
    let deepest = position_m
        .iter()
        .enumerate()
        .fold(None, |best: Option<(usize, f64)>, (i, q)| match best {
            Some((_, b)) if b >= *q => best,
            _ => Some((i, *q)),
        });
    let (deepest, q_max) = deepest.unwrap_or((0, 0.0));
    if q_max <= 0.0 {
        return Err(StiffnessError::NoDeformation { max_m: q_max });
    }
    let (position_m, force_n) = (&position_m[..=deepest], &force_n[..=deepest]);
    let dq = q_max / (sections + 1) as f64;
    let half = dq / 2.0;
    // F at each boundary q_1 … q_{m+1} (q_0 = 0 is first contact, F = 0 there).
    let force_at = |at_m: f64| -> Result<f64, StiffnessError> {
        let near = position_m
            .iter()
            .zip(force_n)
            .filter(|(q, _)| (**q - at_m).abs() <= half)
            .map(|(q, f)| (*q, *f));
        let found = near.clone().count();
        line(near)
            .map(|(a, b)| a + b * at_m)
            .filter(|_| found >= 3)
            .ok_or(StiffnessError::Sparse {
                at_m,
                found,
                half_window_m: half,
            })
    };
    let boundaries: Vec<f64> = (1..=sections + 1)
        .map(|j| force_at(j as f64 * dq))
        .collect::<Result<_, _>>()?;
    let f_init_n = boundaries[0];
    let k_j: Vec<f64> = boundaries.windows(2).map(|w| (w[1] - w[0]) / dq).collect();
    let k_tilde = (f_init_n / dq + k_j.iter().sum::<f64>()) / (sections + 1) as f64;
    let (intercept, slope) =
        line(k_j.iter().enumerate().map(|(j, k)| ((j + 1) as f64, *k))).unwrap_or((k_j[0], 0.0));
    Ok(StiffnessIndex {
        f_init_n,
        q_init_m: dq,
        k_tilde_n_per_m: k_tilde,
        k_j_n_per_m: k_j,
        k_j_slope: slope,
        k_j_intercept: intercept,
        sections,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A push to `q_max` sampled every `step` m, with force `f(q)`.
    fn push(q_max: f64, step: f64, f: impl Fn(f64) -> f64) -> (Vec<f64>, Vec<f64>) {
        let n = (q_max / step).round() as usize;
        (0..=n)
            .map(|i| {
                let q = i as f64 * step;
                (q, f(q))
            })
            .unzip()
    }

    #[test]
    fn a_linear_spring_s_index_is_its_stiffness() {
        // Table 5.5's control mean, 1.46 N/m, pushed 500 µm (0.73 mN at the bottom).
        let (q, f) = push(500e-6, 0.1e-6, |q| 1.46 * q);
        let s = stiffness_index(&q, &f, 10).unwrap();
        assert!((s.k_tilde_n_per_m - 1.46).abs() < 1e-9, "{s:?}");
        assert!(s.k_j_n_per_m.iter().all(|k| (k - 1.46).abs() < 1e-9));
        assert!(s.k_j_slope.abs() < 1e-9 && (s.k_j_intercept - 1.46).abs() < 1e-9);
        assert_eq!((s.sections, s.k_j_n_per_m.len()), (10, 10));
        assert!((s.q_init_m - 500e-6 / 11.0).abs() < 1e-15);
        assert!((s.f_init_n - 1.46 * 500e-6 / 11.0).abs() < 1e-12);
    }

    #[test]
    fn a_stiffening_tissue_s_minor_stiffness_grows_linearly_and_its_index_is_the_secant() {
        // f = k q + c q²: K_j over a section of width Δq is k + c (q_{j−1} + q_j), linear in j
        // with slope 2cΔq; K̃ is the secant f(q_max)/q_max = k + c q_max.
        let (k, c) = (0.4, 2_000.0);
        let (q, f) = push(500e-6, 0.1e-6, |q| k * q + c * q * q);
        // A line fitted over a window of a curved force is off by terms of order c h² (h the
        // half-window), the same at every interior boundary (so it cancels in K_j) but not at
        // the one-sided last one: measured 0.02 % on K̃ and 0.5 % on K_m here.
        let s = stiffness_index(&q, &f, 10).unwrap();
        let dq = 500e-6 / 11.0;
        let near = |ours: f64, exact: f64, rel: f64| (ours - exact).abs() <= rel * exact.abs();
        assert!(near(s.k_tilde_n_per_m, k + c * 500e-6, 1e-3), "{s:?}");
        assert!(near(s.k_j_slope, 2.0 * c * dq, 1e-2), "{s:?}");
        // K_j covers [j Δq, (j+1) Δq]: k + c (2j + 1) Δq.
        for (j, kj) in s.k_j_n_per_m.iter().enumerate() {
            let j = (j + 1) as f64;
            assert!(
                near(*kj, k + c * (2.0 * j + 1.0) * dq, 1e-2),
                "K_{j}: {s:?}"
            );
        }
        // Interior sections nearly cancel the windows' bias (to the sampling grid's asymmetry).
        for (j, kj) in s.k_j_n_per_m.iter().take(9).enumerate() {
            let j = (j + 1) as f64;
            assert!(
                near(*kj, k + c * (2.0 * j + 1.0) * dq, 1e-4),
                "K_{j}: {s:?}"
            );
        }
    }

    #[test]
    fn noise_averages_out_over_each_boundary_window() {
        // A deterministic ±2 µN alternation on 1.46 N/m: each window's line fit cancels it.
        let (q, f) = push(500e-6, 0.1e-6, |q| 1.46 * q);
        let noisy: Vec<f64> = f
            .iter()
            .enumerate()
            .map(|(i, f)| f + if i % 2 == 0 { 2e-6 } else { -2e-6 })
            .collect();
        let s = stiffness_index(&q, &noisy, 10).unwrap();
        assert!((s.k_tilde_n_per_m - 1.46).abs() < 0.01 * 1.46, "{s:?}");
    }

    #[test]
    fn the_retraction_after_the_deepest_point_is_left_out() {
        // Load at 1.46 N/m to 500 µm, then unload along a softer curve back to 0.
        let (mut q, mut f) = push(500e-6, 0.1e-6, |q| 1.46 * q);
        let (back_q, back_f): (Vec<f64>, Vec<f64>) = (1..=5000)
            .map(|i| {
                let q = 500e-6 - f64::from(i) * 0.1e-6;
                (q, 0.5 * q)
            })
            .unzip();
        q.extend(back_q);
        f.extend(back_f);
        let s = stiffness_index(&q, &f, 10).unwrap();
        assert!((s.k_tilde_n_per_m - 1.46).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn bad_pushes_are_refused() {
        assert!(matches!(
            stiffness_index(&[0.0, 1.0], &[0.0], 2),
            Err(StiffnessError::Lengths { .. })
        ));
        assert!(matches!(
            stiffness_index(&[0.0, f64::NAN], &[0.0, 0.0], 2),
            Err(StiffnessError::NonFinite {
                index: 1,
                what: "position"
            })
        ));
        assert_eq!(
            stiffness_index(&[0.0, 0.0], &[0.0, 1.0], 2),
            Err(StiffnessError::NoDeformation { max_m: 0.0 })
        );
        assert_eq!(
            stiffness_index(&[0.0, 1e-6], &[0.0, 1.0], 0),
            Err(StiffnessError::NoSections)
        );
        // Three samples cannot fill eleven boundary windows.
        assert!(matches!(
            stiffness_index(&[0.0, 50e-6, 100e-6], &[0.0, 1e-5, 2e-5], 10),
            Err(StiffnessError::Sparse { .. })
        ));
    }
}
