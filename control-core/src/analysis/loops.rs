//! Transfer functions of the observers and the closed loops built on them.
//!
//! Notation: an observer maps the commanded force `F` and the measured position `q` to its
//! outputs over a common denominator `Φ(s)`:
//!
//! ```text
//! d̂ = (d_F F + d_q q) / Φ        v̂ = (v_F F + v_q q) / Φ
//! ```
//!
//! The plant is `M s² q = k F − f_load` with `k = K_t/K_tn` and `M` the true inertia; the
//! controller computes `F = M_n q̈_ref + d̂` (Eq. 2.20–2.23). With `ξ = k M_n / M` (the thesis's
//! `ξ/M`, Eq. 2.34a, made dimensionless) each loop below is derived by eliminating `F`.

use nalgebra::DMatrix;

use super::polynomial::Polynomial;
use crate::control::{ForceGain, PdGains};
use crate::observer::ObserverModel;

/// Relative tolerance for "this coefficient is zero" when removing roots at the origin.
const ZERO_REL_TOL: f64 = 1e-9;

/// An observer as polynomials (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverTransfer {
    /// `Φ(s) = det(sI − A)`.
    pub den: Polynomial,
    /// `d_F`: force to disturbance estimate.
    pub dist_from_force: Polynomial,
    /// `d_q`: position to disturbance estimate.
    pub dist_from_position: Polynomial,
    /// `v_F`: force to velocity estimate.
    pub vel_from_force: Polynomial,
    /// `v_q`: position to velocity estimate.
    pub vel_from_position: Polynomial,
    /// `M_n` of the observer's model.
    pub nominal_inertia_kg: f64,
}

impl ObserverTransfer {
    /// The transfer functions of `model`, by the Faddeev–LeVerrier algorithm:
    /// `C adj(sI − A) B + D det(sI − A)` over `det(sI − A)`.
    #[must_use]
    pub fn from_model<const N: usize>(model: &ObserverModel<N>) -> Self {
        let a = DMatrix::from_fn(N, N, |i, j| model.a[(i, j)]);
        let b = DMatrix::from_fn(N, 2, |i, j| model.b[(i, j)]);
        let c = DMatrix::from_fn(2, N, |i, j| model.c[(i, j)]);
        // det(sI − A) = Σ c_i s^i with c_N = 1; adj(sI − A) = Σ_{k=1..N} M_k s^{N−k}.
        let mut char_coeffs = vec![0.0; N + 1];
        char_coeffs[N] = 1.0;
        let mut m_prev = DMatrix::<f64>::zeros(N, N);
        let mut adj_terms = Vec::with_capacity(N);
        for k in 1..=N {
            let m_k = &a * &m_prev + DMatrix::<f64>::identity(N, N) * char_coeffs[N - k + 1];
            char_coeffs[N - k] = -(&a * &m_k).trace() / k as f64;
            adj_terms.push(c.clone() * &m_k * &b);
            m_prev = m_k;
        }
        let den = Polynomial::new(char_coeffs);
        let entry = |row: usize, col: usize| {
            let mut coeffs = vec![0.0; N + 1];
            for (k, term) in adj_terms.iter().enumerate() {
                coeffs[N - 1 - k] += term[(row, col)];
            }
            &Polynomial::new(coeffs) + &den.scale(model.d[(row, col)])
        };
        Self {
            dist_from_force: entry(0, 0),
            dist_from_position: entry(0, 1),
            vel_from_force: entry(1, 0),
            vel_from_position: entry(1, 1),
            den,
            nominal_inertia_kg: model.nominal_inertia_kg,
        }
    }

    /// The observer's own frequency scale: the geometric mean of its pole magnitudes.
    #[must_use]
    pub fn frequency_scale_rad_s(&self) -> f64 {
        self.den.geometric_root_scale()
    }

    /// `d_q / M_n` (zero for an observer without a disturbance estimate).
    fn dist_from_position_per_inertia(&self) -> Polynomial {
        if self.dist_from_position.is_zero() {
            Polynomial::constant(0.0)
        } else {
            self.dist_from_position.scale(1.0 / self.nominal_inertia_kg)
        }
    }
}

/// How the true plant differs from the nominal one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// `K_t / K_tn`.
    pub force_constant_ratio: f64,
    /// `M / M_n`.
    pub inertia_ratio: f64,
}

impl Mismatch {
    /// No mismatch (`ξ = 1`).
    pub const NONE: Mismatch = Mismatch {
        force_constant_ratio: 1.0,
        inertia_ratio: 1.0,
    };

    /// A torque-constant mismatch giving `ξ = xi` with the true mass equal to the nominal one.
    #[must_use]
    pub fn from_xi(xi: f64) -> Self {
        Self {
            force_constant_ratio: xi,
            inertia_ratio: 1.0,
        }
    }

    /// `ξ = (K_t/K_tn)(M_n/M)` (Eq. 2.34a divided by `M`).
    #[must_use]
    pub fn xi(&self) -> f64 {
        self.force_constant_ratio / self.inertia_ratio
    }
}

impl Default for Mismatch {
    fn default() -> Self {
        Self::NONE
    }
}

/// A closed loop as its characteristic polynomial and the numerators of its co-sensitivity
/// `T = cosensitivity_num / char_poly` and sensitivity `S = sensitivity_num / char_poly`,
/// with `S + T = 1` (Eq. 2.36).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoop {
    /// The characteristic polynomial.
    pub char_poly: Polynomial,
    /// Numerator of the co-sensitivity function.
    pub cosensitivity_num: Polynomial,
    /// Numerator of the sensitivity function.
    pub sensitivity_num: Polynomial,
}

impl ClosedLoop {
    /// The closed loop of an open loop `L = num/den` under unity feedback:
    /// `T = L/(1+L)`, `S = 1/(1+L)`. Common roots at the origin are cancelled first (they are
    /// the integrators of a loop analysed in its acceleration domain, not closed-loop modes);
    /// `omega0_rad_s` is the loop's frequency scale for telling a zero coefficient from a
    /// small one (see [`Polynomial::zero_root_multiplicity`]).
    #[must_use]
    pub fn from_open_loop(num: &Polynomial, den: &Polynomial, omega0_rad_s: f64) -> Self {
        let k = num
            .zero_root_multiplicity(ZERO_REL_TOL, omega0_rad_s)
            .min(den.zero_root_multiplicity(ZERO_REL_TOL, omega0_rad_s));
        let (num, den) = (num.shift_down(k), den.shift_down(k));
        Self {
            char_poly: &den + &num,
            cosensitivity_num: num,
            sensitivity_num: den,
        }
    }
}

/// Relative size (at the observer's frequency scale) below which the two lowest coefficients of
/// a DOB's position path count as rounding residue of an exact `s²` factor.
const ACCELERATION_PATH_REL_TOL: f64 = 1e-6;

/// The analysis could not be carried out accurately.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    /// The observer's gains span so many decades that its transfer function lost the `s²`
    /// factor every DOB has to rounding.
    #[error(
        "the observer's gains span too many decades to analyse accurately in double precision \
         (its position path lost its s² factor to rounding)"
    )]
    IllConditioned,
}

/// Acceleration control with a DOB (Eq. 2.34–2.35, 2.50–2.51):
/// `L^DOB = ξ (−d_q / (M_n s²)) / (Φ − d_F)`. For the minimum-order DOB this is
/// `ξ g_dob g_pd / (s (s + g_pd))`, for the full-order DOB `ξ g l₂ / (s (s² + l₁ s + l₂))`.
///
/// # Errors
/// [`AnalysisError::IllConditioned`] when rounding hides the `s²` factor of the position path
/// (gains spanning roughly ten decades or more).
pub fn dob_loop(
    observer: &ObserverTransfer,
    mismatch: Mismatch,
) -> Result<ClosedLoop, AnalysisError> {
    let dq = observer.dist_from_position_per_inertia();
    let omega0 = observer.frequency_scale_rad_s();
    if dq.zero_root_multiplicity(ACCELERATION_PATH_REL_TOL, omega0) < 2 {
        return Err(AnalysisError::IllConditioned);
    }
    let num = dq.shift_down(2).scale(-mismatch.xi());
    let den = &observer.den - &observer.dist_from_force;
    Ok(ClosedLoop::from_open_loop(&num, &den, omega0))
}

/// PD position control with a DOB (Eq. 2.54–2.57), the loop broken at the encoder:
///
/// ```text
/// L^PC = ξ (K_p Φ + K_v v_q − d_q/M_n) / (s² (Φ − d_F + M_n K_v v_F))
/// ```
///
/// For the minimum-order DOB this is Eq. 2.57 with the velocity taken from the
/// pseudo-differentiator (`K_v g_pd s/(s+g_pd)` where the thesis writes `K_v s`); the two agree
/// as `g_pd → ∞`. With a pseudo-differentiator as observer it is the loop without DOB.
#[must_use]
pub fn position_loop(
    observer: &ObserverTransfer,
    gains: PdGains,
    mismatch: Mismatch,
) -> ClosedLoop {
    let (kp, kv) = (gains.kp_per_s2, gains.kv_per_s);
    let num = (&(&observer.den.scale(kp) + &observer.vel_from_position.scale(kv))
        - &observer.dist_from_position_per_inertia())
        .scale(mismatch.xi());
    let inner = &(&observer.den - &observer.dist_from_force)
        + &observer
            .vel_from_force
            .scale(observer.nominal_inertia_kg * kv);
    let den = Polynomial::monomial(1.0, 2) * inner;
    ClosedLoop::from_open_loop(&num, &den, observer.frequency_scale_rad_s())
}

/// The environment the force loop closes on, as an impedance (Eq. 2.63 with a still surface):
/// `f = K_env q + D_env q̇` in contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvironmentImpedance {
    /// `K_env` (N/m).
    pub stiffness_n_per_m: f64,
    /// `D_env` (N·s/m).
    pub damping_n_s_per_m: f64,
}

/// Force control with a DOB and an RFOB against a Kelvin–Voigt environment in contact
/// (Eq. 2.63–2.65). The control law is `F = K_f (f_cmd − f̂) + d̂` (see
/// [`crate::control::ForceGain`]); the co-sensitivity is the thesis's `T^fc = f̂ / f_cmd`
/// (Eq. 2.64). With `P_e = M s² + D_env s + K_env`:
///
/// ```text
/// E = Φ_o Φ_r + K_f r_F Φ_o − d_F Φ_r        G = d_q Φ_r − K_f r_q Φ_o
/// char = E P_e − k G                          T^fc = K_f Φ_o (r_F P_e + k r_q) / char
/// ```
///
/// With first-order observers (`g_pd → ∞`) and `g_rfob = g_dob = g` this reduces to Eq. 2.65,
/// `L^FC = C_f g M ξ Z_env / (s (M s (s + ξ g) + Z_env))`, with `C_f = K_f / M_n`.
#[must_use]
pub fn force_loop(
    dob: &ObserverTransfer,
    rfob: &ObserverTransfer,
    gain: ForceGain,
    env: &EnvironmentImpedance,
    mismatch: Mismatch,
) -> ClosedLoop {
    let kf = gain.kf;
    let k = mismatch.force_constant_ratio;
    let mass = dob.nominal_inertia_kg * mismatch.inertia_ratio;
    let p_e = Polynomial::new(vec![env.stiffness_n_per_m, env.damping_n_s_per_m, mass]);
    let (phi_o, phi_r) = (&dob.den, &rfob.den);
    let e = &(&(phi_o * phi_r) + &(&rfob.dist_from_force * phi_o).scale(kf))
        - &(&dob.dist_from_force * phi_r);
    let g = &(&dob.dist_from_position * phi_r) - &(&rfob.dist_from_position * phi_o).scale(kf);
    let char_poly = &(&e * &p_e) - &g.scale(k);
    let t_num =
        (phi_o * &(&(&rfob.dist_from_force * &p_e) + &rfob.dist_from_position.scale(k))).scale(kf);
    ClosedLoop {
        sensitivity_num: &char_poly - &t_num,
        cosensitivity_num: t_num,
        char_poly,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observer::FullOrderGains;
    use nalgebra::Complex;

    fn rel_close(a: Complex<f64>, b: Complex<f64>, tol: f64) -> bool {
        (a - b).norm() <= tol * a.norm().max(b.norm())
    }

    #[test]
    fn leverrier_reproduces_the_min_order_filters() {
        let (m, g, p) = (0.5, 289.0, 578.0);
        let tf = ObserverTransfer::from_model(&ObserverModel::min_order(m, g, p));
        for w in [1.0, 100.0, 3000.0] {
            let s = Complex::new(0.0, w);
            let phi = tf.den.eval(s);
            // d̂ = g/(s+g) F − m g p s²/((s+g)(s+p)) q;  v̂ = p s/(s+p) q.
            assert!(rel_close(
                tf.dist_from_force.eval(s) / phi,
                g / (s + g),
                1e-12
            ));
            let dq = -m * g * p * s * s / ((s + g) * (s + p));
            assert!(rel_close(tf.dist_from_position.eval(s) / phi, dq, 1e-12));
            assert!(rel_close(
                tf.vel_from_position.eval(s) / phi,
                p * s / (s + p),
                1e-12
            ));
            assert!(tf.vel_from_force.eval(s).norm() < 1e-9 * phi.norm());
        }
    }

    /// Checks `d̂ = Q(s)·(F − m s² q)` and that `v̂ = s q` along a motion `F = m s² q`.
    fn assert_filtered_force_balance(
        tf: &ObserverTransfer,
        m: f64,
        filter: impl Fn(Complex<f64>) -> Complex<f64>,
    ) {
        for w in [3.0, 300.0, 5000.0] {
            let s = Complex::new(0.0, w);
            let phi = tf.den.eval(s);
            let q = filter(s);
            assert!(rel_close(tf.dist_from_force.eval(s) / phi, q, 1e-10));
            let dq = tf.dist_from_position.eval(s) / phi;
            assert!(rel_close(dq, -q * m * s * s, 1e-10));
            let v = (tf.vel_from_force.eval(s) * m * s * s + tf.vel_from_position.eval(s)) / phi;
            assert!(rel_close(v, s, 1e-10));
        }
    }

    #[test]
    fn full_order_observer_is_q_times_force_minus_inertial_force() {
        // d̂ = Q (F − M_n s² q), Q = g l2 / (s³ + l1 s² + l2 s + g l2).
        let gains = FullOrderGains::from_crossovers(300.0, None, 550.0).unwrap();
        let m = 0.5;
        let tf = ObserverTransfer::from_model(&ObserverModel::full_order(m, gains));
        let (g, l1, l2) = (gains.g_dob_rad_s, gains.l1_per_s, gains.l2_per_s2);
        assert!((tf.den.coeffs()[0] - g * l2).abs() < 1e-6 * g * l2);
        assert_filtered_force_balance(&tf, m, |s| {
            g * l2 / (s * s * s + l1 * s * s + l2 * s + g * l2)
        });
    }

    #[test]
    fn full_order_rfob_is_a_cascade_with_unbiased_velocity() {
        // f̂ = g/(s+g) · l2/(s² + l1 s + l2) · (F − M̂ s² q).
        let gains = FullOrderGains::from_crossovers(300.0, None, 550.0).unwrap();
        let m = 0.5;
        let tf = ObserverTransfer::from_model(&ObserverModel::full_order_rfob(m, gains));
        let (g, l1, l2) = (gains.g_dob_rad_s, gains.l1_per_s, gains.l2_per_s2);
        assert_filtered_force_balance(&tf, m, |s| g / (s + g) * l2 / (s * s + l1 * s + l2));
        // A standing force does not bias the velocity: v_F(0) = 0.
        assert!(tf.vel_from_force.coeffs()[0].abs() < 1e-9);
    }
}
