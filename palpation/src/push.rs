//! From a recorded push to what the stiffness analysis needs: the deformation from first
//! contact ([`deformation_from_contact`]), and the viscosity check of §5.2.2 over pushes at
//! several velocities ([`viscosity_check`], Eq. 5.9).
//!
//! # Where first contact is
//!
//! The loop detects contact when the low-passed force crosses a threshold, by which time the
//! probe is already into the tissue: `threshold/k` deep, 3.4 µm for a control testis but 36 µm
//! for the softest crypt one (0.14 N/m against a 5 µN threshold), 7 % of its push. Counting
//! deformation from there would add the threshold's force to every section and bias the index
//! by as much. So the push is recorded from before contact (the protocol backs off first), and
//! first contact is where the force's rise extrapolates to zero: a least-squares line through
//! the samples whose smoothed force lies between one and four thresholds, crossed with `f = 0`.
//! On a tissue whose stiffness rises with depth that line is slightly steeper than the contact
//! stiffness, which moves the origin by a fraction of the threshold depth.
//!
//! The damper makes the force jump by `d v` at contact, so the line crosses zero `d v/k` short
//! of the surface (0.4 µm for a control testis at 10 µm/s). That takes the viscous step out of
//! the index (`K̃` measures the spring, as Eq. 5.6 means it to), but it would take it out of the
//! mechanical impedance too: [`viscosity_check`]'s impedances count the deformation from one
//! reference contact per point, that of its slowest push.

use serde::Serialize;

use crate::stiffness::line;

/// A push that cannot be aligned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PushError {
    /// The columns differ in length.
    #[error("{positions} positions against {forces} forces")]
    Lengths {
        /// Positions given.
        positions: usize,
        /// Forces given.
        forces: usize,
    },
    /// A value is NaN or infinite.
    #[error("sample {0} is not finite")]
    NonFinite(usize),
    /// The force never rose above the threshold.
    #[error("the force never rose above the contact threshold {threshold_n} N (largest {max_n} N)")]
    NoContact {
        /// The threshold.
        threshold_n: f64,
        /// The largest smoothed force.
        max_n: f64,
    },
    /// The force's rise does not slope upwards.
    #[error("the force does not rise with depth near contact (slope {slope_n_per_m} N/m)")]
    NoRise {
        /// The fitted slope.
        slope_n_per_m: f64,
    },
}

/// A push with its deformation counted from first contact.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AlignedPush {
    /// Probe position of first contact (m, in the recording's frame).
    pub contact_m: f64,
    /// Deformation of each sample from first contact (m), from first contact on.
    pub deformation_m: Vec<f64>,
    /// Its force (N).
    pub force_n: Vec<f64>,
}

/// Moving average over `2h + 1` samples (fewer at the ends).
fn smoothed(x: &[f64], h: usize) -> Vec<f64> {
    let mut prefix = Vec::with_capacity(x.len() + 1);
    prefix.push(0.0);
    for v in x {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + v);
    }
    (0..x.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(h), (i + h + 1).min(x.len()));
            (prefix[b] - prefix[a]) / (b - a) as f64
        })
        .collect()
}

/// The push `position_m`, `force_n` (probe position from home and measured force, in time
/// order, from before first contact) counted from first contact (module docs), with
/// `threshold_n` the loop's contact threshold.
///
/// # Errors
/// [`PushError`].
pub fn deformation_from_contact(
    position_m: &[f64],
    force_n: &[f64],
    threshold_n: f64,
) -> Result<AlignedPush, PushError> {
    if position_m.len() != force_n.len() {
        return Err(PushError::Lengths {
            positions: position_m.len(),
            forces: force_n.len(),
        });
    }
    if let Some(i) =
        (0..position_m.len()).find(|i| !(position_m[*i].is_finite() && force_n[*i].is_finite()))
    {
        return Err(PushError::NonFinite(i));
    }
    // Half a percent of the push either side, so the noise of one recorded sample does not
    // decide the crossings.
    let smooth = smoothed(force_n, (force_n.len() / 200).max(2));
    let max_n = smooth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let first = smooth
        .iter()
        .position(|f| *f >= threshold_n)
        .ok_or(PushError::NoContact {
            threshold_n,
            max_n: max_n.max(0.0),
        })?;
    let upper = (4.0 * threshold_n).min(0.5 * (threshold_n + max_n));
    let last = smooth[first..]
        .iter()
        .position(|f| *f >= upper)
        .map_or(smooth.len(), |i| first + i + 1);
    let rise = (first..last).map(|i| (position_m[i], force_n[i]));
    let (a, b) = line(rise).ok_or(PushError::NoRise { slope_n_per_m: 0.0 })?;
    if b.is_nan() || b <= 0.0 {
        return Err(PushError::NoRise { slope_n_per_m: b });
    }
    let contact_m = -a / b;
    let from = position_m
        .iter()
        .position(|q| *q >= contact_m)
        .unwrap_or(position_m.len());
    Ok(AlignedPush {
        contact_m,
        deformation_m: position_m[from..].iter().map(|q| q - contact_m).collect(),
        force_n: force_n[from..].to_vec(),
    })
}

/// Eq. 5.9 at several push velocities: the mechanical impedance `G = f(q_max)/q_max` of each
/// push, and a line `G = K + (d/q_max) v` through them, whose slope gives the viscosity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViscosityCheck {
    /// The push velocities (m/s), ascending.
    pub velocities_m_s: Vec<f64>,
    /// The impedance at each (N/m).
    pub impedance_n_per_m: Vec<f64>,
    /// Whether the impedance rises with every step in velocity, as in Fig. 5-8(a).
    pub rises_with_velocity: bool,
    /// The line's intercept: the impedance of an infinitely slow push (N/m).
    pub elastic_n_per_m: f64,
    /// The viscosity the line's slope implies, `slope · q_max` (N·s/m).
    pub damping_n_s_per_m: f64,
}

/// The viscosity check over `(velocity_m_s, impedance_n_per_m)` pairs measured at
/// `depth_m`; `None` with fewer than two distinct velocities.
#[must_use]
pub fn viscosity_check(pairs: &[(f64, f64)], depth_m: f64) -> Option<ViscosityCheck> {
    let mut pairs = pairs.to_vec();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (intercept, slope) = line(pairs.iter().copied())?;
    Some(ViscosityCheck {
        rises_with_velocity: pairs.windows(2).all(|w| w[1].1 > w[0].1),
        velocities_m_s: pairs.iter().map(|p| p.0).collect(),
        impedance_n_per_m: pairs.iter().map(|p| p.1).collect(),
        elastic_n_per_m: intercept,
        damping_n_s_per_m: slope * depth_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tissue::Specimen;

    /// A push of `s` at `v` starting 20 µm short of a surface 300 µm from home, sampled every
    /// 0.1 µm, with a deterministic ±`noise` alternation.
    fn push(s: &Specimen, v: f64, noise: f64) -> (Vec<f64>, Vec<f64>) {
        (0..=5400)
            .map(|i| {
                let q = 280e-6 + f64::from(i) * 0.1e-6;
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                (q, s.force_n(q - 300e-6, v) + sign * noise)
            })
            .unzip()
    }

    #[test]
    fn first_contact_is_found_under_the_threshold_depth() {
        // The softest crypt testis the cohort draws: 0.14 N/m reaches 5 µN 36 µm deep.
        let s = Specimen::with_index(0.14, 0.097, 500e-6, 0.05).unwrap();
        let (q, f) = push(&s, 10e-6, 2e-6);
        let a = deformation_from_contact(&q, &f, 5e-6).unwrap();
        // The damper's 0.5 µN step at contact puts the origin d v/k_0 = 3.7 µm early.
        let early = 0.05 * 10e-6 / s.contact_stiffness_n_per_m;
        assert!(
            (a.contact_m - (300e-6 - early)).abs() < 1.5e-6,
            "{}",
            a.contact_m
        );
        let k = crate::stiffness::stiffness_index(&a.deformation_m, &a.force_n, 10).unwrap();
        let truth = s.stiffness_index_n_per_m();
        assert!(
            (k.k_tilde_n_per_m / truth - 1.0).abs() < 0.01,
            "{k:?} against {truth}"
        );
        // Where the noiseless force crosses the threshold: counting from there would have
        // left out more than 30 µm of the push.
        let crossing = (0..)
            .map(|i| f64::from(i) * 0.1e-6)
            .find(|x| s.force_n(*x, 10e-6) >= 5e-6);
        assert!(crossing.unwrap() > 30e-6, "{crossing:?}");
    }

    #[test]
    fn pushes_without_contact_or_with_bad_samples_are_refused() {
        assert!(matches!(
            deformation_from_contact(&[0.0, 1e-6, 2e-6], &[0.0, 0.0, 0.0], 1e-6),
            Err(PushError::NoContact { .. })
        ));
        assert_eq!(
            deformation_from_contact(&[0.0, f64::NAN], &[0.0, 0.0], 1e-6),
            Err(PushError::NonFinite(1))
        );
        assert!(matches!(
            deformation_from_contact(&[0.0], &[0.0, 1.0], 1e-6),
            Err(PushError::Lengths { .. })
        ));
    }

    #[test]
    fn the_viscosity_check_recovers_the_damper() {
        // Fig. 5-8(a)'s four velocities on a 1.46 N/m testis with 0.05 N·s/m.
        let s = Specimen::with_index(1.46, 0.43, 500e-6, 0.05).unwrap();
        let pairs: Vec<(f64, f64)> = [500e-6, 10e-6, 100e-6, 50e-6]
            .iter()
            .map(|v| (*v, s.mechanical_impedance_n_per_m(500e-6, *v)))
            .collect();
        let c = viscosity_check(&pairs, 500e-6).unwrap();
        assert!(c.rises_with_velocity);
        assert_eq!(c.velocities_m_s, [10e-6, 50e-6, 100e-6, 500e-6]);
        assert!((c.damping_n_s_per_m - 0.05).abs() < 1e-9, "{c:?}");
        assert!((c.elastic_n_per_m - 1.46).abs() < 1e-9, "{c:?}");
        assert!(viscosity_check(&pairs[..1], 500e-6).is_none());
    }
}
