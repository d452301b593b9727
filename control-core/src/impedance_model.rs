//! What the slave touches, identified online and rendered locally: the two halves of
//! model-mediated teleoperation (Mitra & Niemeyer, "Model-mediated telemanipulation", IJRR
//! 27(2), 2008; Passenberg, Peer & Buss's survey, Mechatronics 20(7), 2010). The slave fits a
//! linear impedance, `f = c + K q + D q̇` (the Kelvin–Voigt law of Eq. 2.63 with its surface in
//! `c`), to the force its reaction-force observer sees against where it is and how fast it
//! moves; the master renders that model at its own position, with no delay in the loop the hand
//! closes.
//!
//! **Why everything the observer sees, not a unilateral contact.** On the EHTS instruments the
//! slave's force estimate out of contact (the fluid line's dynamics) is larger than the contact
//! forces (`docs/model-mediated.md` has the figures), so a force threshold cannot tell contact
//! from motion. The fit takes every period instead, and forgets (time constant `memory_s`), so
//! it follows the instrument in free motion (mostly damping) and the object in contact (mostly
//! stiffness), and the master feels what a 4-channel master would feel, late but passive.
//!
//! **Identification** is recursive least squares with exponential forgetting (Ljung &
//! Söderström 1983, §2.6) on the scaled regressor `φ = [q/L, q̇/V, 1]` (L = 1 mm, V = 10 mm/s,
//! so the covariance is well conditioned), with the covariance's trace bounded (Salgado,
//! Goodwin & Middleton 1988): with forgetting and a still slave `P` would otherwise grow without
//! bound and the next motion would jolt the estimate. The model offered is made passive about
//! where the device is ([`ImpedanceModel::passive_about`]).
//!
//! ```
//! use control_core::impedance_model::{IdentifierParams, ImpedanceIdentifier};
//! let mut id = ImpedanceIdentifier::new(&IdentifierParams::default(), 1e-4).unwrap();
//! // A 500 N/m, 5 N·s/m spring whose rest is at 1 mm, pressed at 1 Hz.
//! for i in 0..20_000 {
//!     let t = f64::from(i) * 1e-4;
//!     let (q, v) = (0.002 * (6.283 * t).sin(), 0.002 * 6.283 * (6.283 * t).cos());
//!     id.update(q, v, 500.0 * (q - 0.001) + 5.0 * v);
//! }
//! let m = id.model();
//! assert!((m.stiffness_n_per_m - 500.0).abs() < 0.5);
//! assert!((m.force_n(0.001, 0.0)).abs() < 1e-3);
//! ```

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{DesignError, positive};

/// Position scale of the regressor (m).
const POSITION_SCALE_M: f64 = 1e-3;
/// Speed scale of the regressor (m/s).
const SPEED_SCALE_M_S: f64 = 1e-2;
/// Initial covariance per (scaled) parameter: the prior is no impedance, with a standard
/// deviation of 10 N per scale (10 kN/m, 1 kN·s/m, 10 N), twice the stiffest object the
/// matrix holds. A much weaker prior lets the first, unexciting periods (a still slave sees
/// only noise in `q` and `q̇`) fit that noise with stiffnesses of MN/m.
const P0: f64 = 100.0;
/// The covariance's trace bound.
const P_MAX_TRACE: f64 = 3.0 * P0;

/// A linear impedance on one axis: `f = c + K q + D q̇`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedanceModel {
    /// Stiffness `K` (N/m).
    pub stiffness_n_per_m: f64,
    /// Damping `D` (N·s/m).
    pub damping_n_s_per_m: f64,
    /// The force at position 0 and rest, `c` (N).
    pub force_at_origin_n: f64,
}

impl ImpedanceModel {
    /// Nothing: no force anywhere.
    pub const NONE: ImpedanceModel = ImpedanceModel {
        stiffness_n_per_m: 0.0,
        damping_n_s_per_m: 0.0,
        force_at_origin_n: 0.0,
    };

    /// The force it exerts on a device at `position_m` moving with `velocity_m_s` (N, positive
    /// against positive motion, as `plant::environment::Environment` returns it).
    #[must_use]
    pub fn force_n(&self, position_m: f64, velocity_m_s: f64) -> f64 {
        self.force_at_origin_n
            + self.stiffness_n_per_m * position_m
            + self.damping_n_s_per_m * velocity_m_s
    }
    /// The nearest passive model with stiffness and damping at most `max_stiffness_n_per_m`
    /// and `max_damping_n_s_per_m` that exerts the same force at `position_m` and
    /// `velocity_m_s`: `K` and `D` clamped, `c` moved so the force where the device is does not
    /// change. Clamping `K` alone would move the force everywhere but at 0: a fit of `−500 N/m`
    /// at 2 mm clamped to 0 renders a constant 1 N that pushes an unheld master away.
    #[must_use]
    pub fn passive_about(
        &self,
        position_m: f64,
        velocity_m_s: f64,
        max_stiffness_n_per_m: f64,
        max_damping_n_s_per_m: f64,
    ) -> ImpedanceModel {
        let stiffness_n_per_m = self.stiffness_n_per_m.clamp(0.0, max_stiffness_n_per_m);
        let damping_n_s_per_m = self.damping_n_s_per_m.clamp(0.0, max_damping_n_s_per_m);
        ImpedanceModel {
            stiffness_n_per_m,
            damping_n_s_per_m,
            force_at_origin_n: self.force_n(position_m, velocity_m_s)
                - stiffness_n_per_m * position_m
                - damping_n_s_per_m * velocity_m_s,
        }
    }
}

/// A changing model rendered passively at a device: the energy-tank layer of Franken et al.'s
/// two-layer teleoperation (IEEE T-RO 27(4), 2011), applied to the model's conservative part.
///
/// A fixed spring returns what was pushed into it. A model that keeps changing does not: each
/// update moves the spring's rest (`c`) or changes `K`, and the force where the device is can
/// then push it with energy nobody put in. Mitra & Niemeyer (2008, §4) name this as
/// model-mediated teleoperation's hazard. It is what an unheld `mmt` master over a satellite
/// link showed: a model still adapting out of contact pushed it several millimetres
/// (`docs/model-mediated.md`).
///
/// The tank holds the energy the device has put into the model's spring part,
/// `∫ (c + K q) q̇ dt`. The tank is never negative and never more than the current spring
/// stores where the device is, `(c + K q)²/(2K)`. Where a period's spring force would take more
/// than the tank holds, the force is scaled down so that the tank empties exactly. The damping
/// part, `D q̇` with `D ≥ 0`, only takes energy and is rendered as it is. For a fixed model the
/// tank follows the spring's own energy and nothing is scaled. A constant force (`K = 0`) can
/// push the device back to where it first pushed against it, and no further.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PassiveRendering {
    stored_j: f64,
}

impl PassiveRendering {
    /// The force to render at `position_m` moving at `velocity_m_s` for the next `period_s`
    /// (N, positive against positive motion, as [`ImpedanceModel::force_n`]), the tank's
    /// energy accounted for it.
    pub fn force_n(
        &mut self,
        model: &ImpedanceModel,
        position_m: f64,
        velocity_m_s: f64,
        period_s: f64,
    ) -> f64 {
        let spring_n = model.force_at_origin_n + model.stiffness_n_per_m * position_m;
        let damping_n = model.damping_n_s_per_m * velocity_m_s;
        let taken_j = spring_n * velocity_m_s * period_s;
        let (spring_n, stored_j) = if self.stored_j + taken_j >= 0.0 {
            (spring_n, self.stored_j + taken_j)
        } else {
            // The spring would give more than the tank holds: it gives exactly that.
            (spring_n * (self.stored_j / -taken_j), 0.0)
        };
        let ceiling_j = if model.stiffness_n_per_m > 0.0 {
            let at_device_n = model.force_at_origin_n + model.stiffness_n_per_m * position_m;
            at_device_n * at_device_n / (2.0 * model.stiffness_n_per_m)
        } else {
            f64::INFINITY
        };
        self.stored_j = if stored_j.is_finite() {
            stored_j.clamp(0.0, ceiling_j)
        } else {
            0.0
        };
        spring_n + damping_n
    }

    /// The energy in the tank (J).
    #[must_use]
    pub fn stored_j(&self) -> f64 {
        self.stored_j
    }

    /// Empties the tank: a new session or alignment starts with nothing stored.
    pub fn reset(&mut self) {
        self.stored_j = 0.0;
    }
}

/// The identifier's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifierParams {
    /// The forgetting's time constant (s): data this old weighs `1/e`.
    #[serde(default = "default_memory")]
    pub memory_s: f64,
}

/// 0.5 s: half a period of the thesis's operator motions (1–1.4 Hz), so a press and a release
/// are told apart, and thousands of samples at 10 kHz average the observer's noise.
fn default_memory() -> f64 {
    0.5
}

impl Default for IdentifierParams {
    fn default() -> Self {
        Self {
            memory_s: default_memory(),
        }
    }
}

/// Recursive least squares on one axis's impedance (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedanceIdentifier {
    forgetting: f64,
    /// Scaled parameters `[K·L, D·V, c]`.
    theta: Vector3<f64>,
    p: Matrix3<f64>,
}

impl ImpedanceIdentifier {
    /// An identifier updated every `period_s`.
    ///
    /// # Errors
    /// A non-positive memory or period.
    pub fn new(params: &IdentifierParams, period_s: f64) -> Result<Self, DesignError> {
        positive("memory_s", params.memory_s)?;
        positive("period_s", period_s)?;
        Ok(Self {
            forgetting: (-period_s / params.memory_s).exp(),
            theta: Vector3::zeros(),
            p: Matrix3::from_diagonal_element(P0),
        })
    }

    /// Forgets everything identified.
    pub fn reset(&mut self) {
        self.theta = Vector3::zeros();
        self.p = Matrix3::from_diagonal_element(P0);
    }

    /// One period: the device at `position_m` with `velocity_m_s` feels `force_n` (N, positive
    /// against positive motion). Non-finite inputs are ignored.
    pub fn update(&mut self, position_m: f64, velocity_m_s: f64, force_n: f64) {
        if !(position_m.is_finite() && velocity_m_s.is_finite() && force_n.is_finite()) {
            return;
        }
        let phi = Vector3::new(
            position_m / POSITION_SCALE_M,
            velocity_m_s / SPEED_SCALE_M_S,
            1.0,
        );
        let p_phi = self.p * phi;
        let gain = p_phi / (self.forgetting + phi.dot(&p_phi));
        self.theta += gain * (force_n - phi.dot(&self.theta));
        self.p -= gain * p_phi.transpose();
        if self.p.trace() < P_MAX_TRACE {
            self.p /= self.forgetting;
        }
    }

    /// The impedance identified so far, as fitted (its stiffness or damping may be negative:
    /// [`ImpedanceModel::passive_about`] makes it passive).
    #[must_use]
    pub fn model(&self) -> ImpedanceModel {
        ImpedanceModel {
            stiffness_n_per_m: self.theta[0] / POSITION_SCALE_M,
            damping_n_s_per_m: self.theta[1] / SPEED_SCALE_M_S,
            force_at_origin_n: self.theta[2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1 Hz presses 2 mm deep for `seconds`, at 10 kHz, into `f(q, v)`.
    fn press(
        id: &mut ImpedanceIdentifier,
        seconds: f64,
        mut f: impl FnMut(f64, f64) -> f64,
    ) -> (f64, f64) {
        let (mut q, mut v) = (0.0, 0.0);
        for i in 0..(seconds * 1e4) as u32 {
            let w = std::f64::consts::TAU;
            let t = f64::from(i) * 1e-4;
            q = 0.001 * (1.0 - (w * t).cos());
            v = 0.001 * w * (w * t).sin();
            id.update(q, v, f(q, v));
        }
        (q, v)
    }

    #[test]
    fn recovers_a_kelvin_voigt_object() {
        let mut id = ImpedanceIdentifier::new(&IdentifierParams::default(), 1e-4).unwrap();
        press(&mut id, 3.0, |q, v| 5_000.0 * (q - 0.0005) + 20.0 * v);
        let m = id.model();
        assert!((m.stiffness_n_per_m - 5_000.0).abs() < 1.0, "{m:?}");
        assert!((m.damping_n_s_per_m - 20.0).abs() < 0.05, "{m:?}");
        assert!((m.force_n(0.0005, 0.0)).abs() < 1e-3, "{m:?}");
    }

    #[test]
    fn noise_leaves_the_fit_close() {
        // ±20 mN of uniform noise, a deterministic sequence.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut noise = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state as f64 / u64::MAX as f64 - 0.5) * 0.04
        };
        let mut id = ImpedanceIdentifier::new(&IdentifierParams::default(), 1e-4).unwrap();
        press(&mut id, 3.0, |q, v| 500.0 * q + 5.0 * v + noise());
        let m = id.model();
        assert!((m.stiffness_n_per_m / 500.0 - 1.0).abs() < 0.05, "{m:?}");
    }

    #[test]
    fn a_unilateral_contact_is_followed_in_and_out() {
        // Half of each press inside a 500 N/m object above 1 mm: the fit with a 0.5 s memory
        // sits between the object and free space, and renders a push inside it.
        let mut id = ImpedanceIdentifier::new(&IdentifierParams::default(), 1e-4).unwrap();
        let object = |q: f64, v: f64| {
            if q > 0.001 {
                (500.0 * (q - 0.001) + 5.0 * v).max(0.0)
            } else {
                0.0
            }
        };
        press(&mut id, 3.0, object);
        let m = id.model();
        assert!(
            m.stiffness_n_per_m > 100.0 && m.stiffness_n_per_m < 600.0,
            "{m:?}"
        );
        assert!(m.force_n(0.002, 0.0) > 0.2, "{m:?}");
    }

    /// An unheld master (0.5 kg, Table 4.3's limp damping of 10 N·s/m) on a rendered model,
    /// from `q0` at rest, semi-implicit Euler at 10 kHz; the model may change each period.
    /// Returns the farthest it got from `q0` and the energy the rendering gave it (J).
    fn released_on(
        q0: f64,
        seconds: f64,
        mut model_at: impl FnMut(f64) -> ImpedanceModel,
    ) -> (f64, f64) {
        let (dt, mass_kg, damping) = (1e-4, 0.5, 10.0);
        let (mut q, mut v, mut far, mut given) = (q0, 0.0_f64, 0.0_f64, 0.0);
        let mut rendering = PassiveRendering::default();
        for i in 0..(seconds / dt) as u32 {
            let f = rendering.force_n(&model_at(f64::from(i) * dt), q, v, dt);
            v -= (f + damping * v) / mass_kg * dt;
            given -= f * v * dt;
            q += v * dt;
            far = far.max((q - q0).abs());
        }
        (far, given)
    }

    #[test]
    fn a_fixed_spring_is_rendered_as_it_is_and_a_constant_push_is_not() {
        // Pressed 1 mm into a fixed 500 N/m spring and let go: the tank was empty, so the
        // spring cannot push (its energy was never put in through this rendering).
        let spring = ImpedanceModel {
            stiffness_n_per_m: 500.0,
            damping_n_s_per_m: 0.0,
            force_at_origin_n: -0.5, // rest at 1 mm, the device at 2 mm
        };
        // What it gains is the one period of force from rest before the tank sees it move
        // (f²T²/2m, 2.5 nJ here), which its damping takes: a few µm.
        let (far, given) = released_on(0.002, 1.0, |_| spring);
        assert!(far < 1e-5 && given < 1e-8, "{far} m, {given} J");
        // A device that reaches the spring's rest moving at 20 mm/s oscillates about it as on
        // the spring itself (amplitude v/ω = 0.63 mm), for 3 s (15 periods): the rendering
        // changes nothing of a fixed model but the discretisation's crumbs.
        let mut rendering = PassiveRendering::default();
        let (mut q, mut v) = (0.001_f64, 0.02_f64);
        let amplitude = 0.02 / (500.0_f64 / 0.5).sqrt();
        let (mut q_min, mut q_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..30_000 {
            let f = rendering.force_n(&spring, q, v, 1e-4);
            v -= f / 0.5 * 1e-4;
            q += v * 1e-4;
            if i >= 25_000 {
                q_min = q_min.min(q);
                q_max = q_max.max(q);
            }
        }
        for swing in [q_max - 0.001, 0.001 - q_min] {
            assert!(
                (swing / amplitude - 1.0).abs() < 0.02,
                "{swing} vs {amplitude}"
            );
        }
        // A constant 50 mN push on an unheld 0.5 kg device (a model out of contact with
        // `K = 0` and `c` its fit's residual): without the tank it would run 5 cm in 1 s.
        let constant = ImpedanceModel {
            force_at_origin_n: -0.05,
            ..ImpedanceModel::NONE
        };
        let (far, given) = released_on(0.0, 1.0, |_| constant);
        assert!(far < 1e-6 && given < 1e-10, "{far} m, {given} J");
    }

    #[test]
    fn a_spring_whose_rest_moves_cannot_push_the_device_along() {
        // The rest point moves away at 5 mm/s with 2 kN/m, dragging a naive rendering's
        // device: with the tank it stays where it was let go.
        let (far, given) = released_on(0.0, 1.0, |t| ImpedanceModel {
            stiffness_n_per_m: 2_000.0,
            damping_n_s_per_m: 0.0,
            force_at_origin_n: 2_000.0 * 0.005 * t,
        });
        assert!(far < 1e-5 && given < 1e-9, "{far} m, {given} J");
    }

    #[test]
    fn passive_and_finite_whatever_it_is_fed() {
        let mut id = ImpedanceIdentifier::new(&IdentifierParams::default(), 1e-4).unwrap();
        // An active "object" (negative stiffness and damping) is fitted as one, and made
        // passive about where the device is: no stiffness or damping, the same force there.
        press(&mut id, 2.0, |q, v| -500.0 * q - 5.0 * v);
        let m = id.model();
        assert!(
            m.stiffness_n_per_m < -499.0 && m.damping_n_s_per_m < -4.9,
            "{m:?}"
        );
        let p = m.passive_about(0.002, 0.01, 1e4, 100.0);
        assert_eq!((p.stiffness_n_per_m, p.damping_n_s_per_m), (0.0, 0.0));
        assert!((p.force_n(0.002, 0.01) - m.force_n(0.002, 0.01)).abs() < 1e-12);
        // Too stiff: clamped to the maximum, with the force kept.
        let stiff = ImpedanceModel {
            stiffness_n_per_m: 5e4,
            damping_n_s_per_m: 1.0,
            force_at_origin_n: -10.0,
        };
        let p = stiff.passive_about(0.001, 0.0, 2e4, 100.0);
        assert_eq!(p.stiffness_n_per_m, 2e4);
        assert!((p.force_n(0.001, 0.0) - stiff.force_n(0.001, 0.0)).abs() < 1e-12);
        for _ in 0..1000 {
            id.update(f64::NAN, 0.0, 1.0);
            id.update(0.001, 0.0, f64::INFINITY);
        }
        assert_eq!(id.model(), m);
        assert_eq!(ImpedanceModel::NONE.force_n(1.0, 1.0), 0.0);
        assert!(ImpedanceIdentifier::new(&IdentifierParams::default(), 0.0).is_err());
    }

    #[test]
    fn a_still_slave_keeps_the_covariance_bounded() {
        let mut id = ImpedanceIdentifier::new(&IdentifierParams::default(), 1e-4).unwrap();
        press(&mut id, 2.0, |q, v| 500.0 * q + 5.0 * v);
        // 10 s held still: no excitation, forgetting on.
        for _ in 0..100_000 {
            id.update(0.001, 0.0, 0.5);
        }
        assert!(id.p.trace() <= P_MAX_TRACE * 1.01, "{}", id.p.trace());
        assert!((id.model().force_n(0.001, 0.0) - 0.5).abs() < 1e-3);
    }
}
