//! Disturbance observers (DOB) and reaction-force observers (RFOB), thesis §2.3.
//!
//! Both DOB orders estimate the disturbance of Eq. 2.22 as a low-pass filtered
//! `K_tn·I_ref − M_n·q̈` (Eq. 2.23). They differ in how they get the acceleration:
//!
//! - the **minimum-order** DOB (Eq. 2.48–2.49) pseudo-differentiates the encoder position
//!   (cut-off `g_pd`) and filters with `g_dob`; its co-sensitivity is
//!   `g_dob·g_pd / (s² + g_pd·s + g_dob·g_pd)` (Eq. 2.51–2.52);
//! - the **full-order** DOB (Eq. 2.24–2.33) is a state observer of position, velocity and
//!   disturbance with gains `l₁`, `l₂` and the disturbance integrator gain `g_dob`; its loop is
//!   `L = g_dob·l₂ / (s(s² + l₁s + l₂))` (Eq. 2.34d), a second-order roll-off of sensor noise.
//!
//! Each is written once as a continuous-time linear model with inputs `[F, q]` (commanded force
//! in N and measured position) and outputs `[d̂, v̂]` (disturbance estimate, velocity estimate).
//! That single model is both discretised exactly for the control loop (zero-order hold on the
//! force, which *is* held by the current amplifier, first-order hold on the sampled position) and
//! turned into transfer-function polynomials for the analysis in [`crate::analysis`], so the
//! code that runs and the code that is analysed cannot drift apart.
//!
//! The step functions allocate nothing: the discrete matrices are fixed-size and computed once.

use nalgebra::{DMatrix, SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::actuator::{FrictionModel, NominalPlant};
use crate::error::{DesignError, positive};
use crate::period::SamplePeriod;

/// The longest gap between two samples an observer integrates over, in control periods: a
/// longer stall of the loop is integrated as this long (the simulated plants cap their gap at
/// the same figure, so the two agree about how far a device moved).
pub const MAX_GAP_PERIODS: f64 = 100.0;

/// The observer gains of a full-order DOB (Eq. 2.32f) with its filter cut-off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FullOrderGains {
    /// Disturbance filter cut-off `g_dob` (rad/s); also the gain-crossover frequency ω_gc.
    pub g_dob_rad_s: f64,
    /// Observer gain `l₁` (1/s).
    pub l1_per_s: f64,
    /// Observer gain `l₂` (1/s²).
    pub l2_per_s2: f64,
}

impl FullOrderGains {
    /// Gains from the crossover frequencies: `l₂ = ω_pc²` (Eq. 2.41) and `l₁ = √(2ω_pc² − ω_gc²)`,
    /// which puts the gain crossover of `L^DOB` exactly at `ω_gc` (|L(jω_gc)| = 1 follows from
    /// Eq. 2.34d by substitution). `omega_gc_rad_s = None` uses `ω_gc = g_dob`, the rule Table 4.3
    /// follows (l₁ = 383.1 for g = 100, ω_pc = 280).
    ///
    /// Stability needs `ω_gc < ω_pc` (Eq. 2.42); a design that violates it is still returned so it
    /// can be analysed and reported unstable, as Table 2.1 case 2 is.
    ///
    /// # Errors
    /// Non-positive inputs, or `2ω_pc² < ω_gc²` (no real `l₁`).
    pub fn from_crossovers(
        g_dob_rad_s: f64,
        omega_gc_rad_s: Option<f64>,
        omega_pc_rad_s: f64,
    ) -> Result<Self, DesignError> {
        positive("g_dob_rad_s", g_dob_rad_s)?;
        let omega_gc = positive("omega_gc_rad_s", omega_gc_rad_s.unwrap_or(g_dob_rad_s))?;
        positive("omega_pc_rad_s", omega_pc_rad_s)?;
        let radicand = 2.0 * omega_pc_rad_s * omega_pc_rad_s - omega_gc * omega_gc;
        if radicand < 0.0 {
            return Err(DesignError::NoRealObserverGain {
                omega_pc_rad_s,
                omega_gc_rad_s: omega_gc,
            });
        }
        Ok(Self {
            g_dob_rad_s,
            l1_per_s: radicand.sqrt(),
            l2_per_s2: omega_pc_rad_s * omega_pc_rad_s,
        })
    }

    /// The phase-crossover frequency `ω_pc = √l₂` (Eq. 2.41).
    #[must_use]
    pub fn omega_pc_rad_s(&self) -> f64 {
        self.l2_per_s2.sqrt()
    }

    /// Validates the gains (all positive and finite).
    ///
    /// # Errors
    /// [`DesignError`] naming the offending gain.
    pub fn validate(&self) -> Result<(), DesignError> {
        positive("g_dob_rad_s", self.g_dob_rad_s)?;
        positive("l1_per_s", self.l1_per_s)?;
        positive("l2_per_s2", self.l2_per_s2)?;
        Ok(())
    }
}

/// Which disturbance observer a controller runs, as written in a configuration file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "order", rename_all = "snake_case", deny_unknown_fields)]
pub enum DobDesign {
    /// Minimum-order DOB (Eq. 2.48–2.49).
    Minimum {
        /// Disturbance filter cut-off `g_dob` (rad/s).
        g_dob_rad_s: f64,
        /// Pseudo-differentiation cut-off `g_pd` (rad/s).
        g_pd_rad_s: f64,
    },
    /// Full-order DOB (Eq. 2.24–2.33).
    Full(FullOrderGains),
}

impl DobDesign {
    /// Validates the design's gains.
    ///
    /// # Errors
    /// [`DesignError`] naming the offending gain.
    pub fn validate(&self) -> Result<(), DesignError> {
        match self {
            DobDesign::Minimum {
                g_dob_rad_s,
                g_pd_rad_s,
            } => {
                positive("g_dob_rad_s", *g_dob_rad_s)?;
                positive("g_pd_rad_s", *g_pd_rad_s)?;
                Ok(())
            }
            DobDesign::Full(g) => g.validate(),
        }
    }
}

/// A continuous-time linear observer `ẋ = A x + B u`, `y = C x + D u` with inputs
/// `u = [F (N), q (m)]` and outputs `y = [d̂ (N), v̂ (m/s)]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverModel<const N: usize> {
    /// State matrix.
    pub a: SMatrix<f64, N, N>,
    /// Input matrix (columns: force, position).
    pub b: SMatrix<f64, N, 2>,
    /// Output matrix (rows: disturbance, velocity).
    pub c: SMatrix<f64, 2, N>,
    /// Feed-through matrix.
    pub d: SMatrix<f64, 2, 2>,
    /// The nominal inertia `M_n` the observer was built with.
    pub nominal_inertia_kg: f64,
}

impl ObserverModel<1> {
    /// A pseudo-differentiator `v̂ = g_pd·s/(s + g_pd)·q` with no disturbance estimate: the
    /// velocity source of a controller that runs *without* a DOB (the baseline of §2.3.6).
    #[must_use]
    pub fn pseudo_differentiator(g_pd: f64) -> Self {
        // z' = g_pd (q − z), v = g_pd (q − z)
        Self {
            a: SMatrix::<f64, 1, 1>::new(-g_pd),
            b: SMatrix::<f64, 1, 2>::new(0.0, g_pd),
            c: SMatrix::<f64, 2, 1>::new(0.0, -g_pd),
            d: SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, g_pd),
            nominal_inertia_kg: 0.0,
        }
    }
}

impl ObserverModel<2> {
    /// The minimum-order DOB (Eq. 2.48–2.49):
    /// `d̂ = g/(s+g)·(F + M_n g v̂) − M_n g v̂` with `v̂ = g_pd s/(s+g_pd)·q`, which is
    /// `g/(s+g)·(F − M_n s v̂)`: the filtered difference of input and output force (Eq. 2.23)
    /// written without a second derivative.
    #[must_use]
    pub fn min_order(nominal_inertia_kg: f64, g_dob: f64, g_pd: f64) -> Self {
        let (m, g, p) = (nominal_inertia_kg, g_dob, g_pd);
        // States: z (pseudo-differentiator), w (disturbance filter).
        // v = p(q − z);  z' = v;  w' = g(F + m g v − w);  d = w − m g v.
        Self {
            a: SMatrix::<f64, 2, 2>::new(-p, 0.0, -m * g * g * p, -g),
            b: SMatrix::<f64, 2, 2>::new(0.0, p, g, m * g * g * p),
            c: SMatrix::<f64, 2, 2>::new(m * g * p, 1.0, -p, 0.0),
            d: SMatrix::<f64, 2, 2>::new(0.0, -m * g * p, 0.0, p),
            nominal_inertia_kg,
        }
    }
}

impl ObserverModel<3> {
    /// The full-order DOB (Eq. 2.24–2.33) as a state observer of `[q̂, v̂, d̂]`:
    ///
    /// ```text
    /// q̂' = v̂ + l₁ e
    /// v̂' = (F − d̂)/M_n + l₂ e          e = q − q̂
    /// d̂' = −g_dob M_n l₂ e
    /// ```
    ///
    /// Eliminating the states gives `d̂ = Q(s)·(F − M_n s² q)` with
    /// `Q = g l₂ / (s³ + l₁s² + l₂s + g l₂)`, and in the acceleration loop exactly the thesis's
    /// `L^DOB = ξ g l₂ / (M s (s² + l₁ s + l₂))` (Eq. 2.34d): the correction `M_n l₂ e` is
    /// `B#_ob L C_ob x_e` of Eq. 2.32 and its integral through `g_dob` is the LPF of Eq. 2.33.
    #[must_use]
    pub fn full_order(nominal_inertia_kg: f64, gains: FullOrderGains) -> Self {
        let m = nominal_inertia_kg;
        let (g, l1, l2) = (gains.g_dob_rad_s, gains.l1_per_s, gains.l2_per_s2);
        Self {
            a: SMatrix::<f64, 3, 3>::new(-l1, 1.0, 0.0, -l2, 0.0, -1.0 / m, g * m * l2, 0.0, 0.0),
            b: SMatrix::<f64, 3, 2>::new(0.0, l1, 1.0 / m, l2, 0.0, -g * m * l2),
            c: SMatrix::<f64, 2, 3>::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0),
            d: SMatrix::<f64, 2, 2>::zeros(),
            nominal_inertia_kg,
        }
    }
    /// The full-order RFOB of Eq. 2.60–2.61: a state observer of `[q̂, v̂]` with gains `l₁`,
    /// `l₂` whose raw estimate `M̂ l₂ e` is low-pass filtered at `g_rfob` *outside* the
    /// observer, so the estimate does not feed back into the observer's model:
    /// `f̂ = g_rfob/(s + g_rfob) · l₂/(s² + l₁s + l₂) · (F − M̂ s² q)`.
    ///
    /// (The full-order DOB instead feeds its estimate back into its model, Eq. 2.34; both
    /// structures appear in the thesis's force-control loop, Eq. 2.64a, as `sA + l₂g` and
    /// `A²(s + g_rfob)`.)
    #[must_use]
    pub fn full_order_rfob(identified_inertia_kg: f64, gains: FullOrderGains) -> Self {
        let m = identified_inertia_kg;
        let (g, l1, l2) = (gains.g_dob_rad_s, gains.l1_per_s, gains.l2_per_s2);
        // States: q̂, v̂, f̂.   e = q − q̂
        // q̂' = v̂ + l₁ e;   v̂' = F/m + l₂ e;   f̂' = g (−m l₂ e − f̂)
        // Without a disturbance state, v̂ is biased by l₁ f/(m l₂) under a standing force f;
        // the velocity output is therefore dq̂/dt = v̂ + l₁ e, which is not.
        Self {
            a: SMatrix::<f64, 3, 3>::new(-l1, 1.0, 0.0, -l2, 0.0, 0.0, g * m * l2, 0.0, -g),
            b: SMatrix::<f64, 3, 2>::new(0.0, l1, 1.0 / m, l2, 0.0, -g * m * l2),
            c: SMatrix::<f64, 2, 3>::new(0.0, 0.0, 1.0, -l1, 1.0, 0.0),
            d: SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, l1),
            nominal_inertia_kg: identified_inertia_kg,
        }
    }
}

impl<const N: usize> ObserverModel<N> {
    /// Discretises the model for `period`: zero-order hold on the force input, first-order hold
    /// (linear interpolation between samples) on the position input, both exact for inputs of
    /// that shape. Computed once, with a matrix exponential of the augmented system, for the
    /// nominal period and for a table of periods from `period/4` to `16·period` (eight per
    /// octave) that [`DiscreteObserver::update_over`] interpolates for a measured period.
    #[must_use]
    pub fn discretize(&self, period: SamplePeriod) -> DiscreteObserver<N> {
        let t = period.as_secs();
        let table = (0..PERIOD_TABLE_LEN)
            .map(|k| self.discretization(t * period_table_ratio(k)))
            .collect();
        DiscreteObserver {
            nominal: self.discretization(t),
            nominal_period_s: t,
            table,
            c: self.c,
            d: self.d,
            x: SVector::zeros(),
            u_prev: SVector::zeros(),
            y: SVector::zeros(),
        }
    }

    /// The exact discretisation for a period of `t` seconds.
    fn discretization(&self, t: f64) -> Discretization<N> {
        let n = N + 4;
        // [[A T, B T, 0], [0, 0, I], [0, 0, 0]]: its exponential holds Φ, Γ₀ and Γ₁.
        let mut m = DMatrix::<f64>::zeros(n, n);
        for i in 0..N {
            for j in 0..N {
                m[(i, j)] = self.a[(i, j)] * t;
            }
            for j in 0..2 {
                m[(i, N + j)] = self.b[(i, j)] * t;
            }
        }
        m[(N, N + 2)] = 1.0;
        m[(N + 1, N + 3)] = 1.0;
        let e = balanced_expm(&m);
        let phi = SMatrix::<f64, N, N>::from_fn(|i, j| e[(i, j)]);
        let gamma0 = SMatrix::<f64, N, 2>::from_fn(|i, j| e[(i, N + j)]);
        let mut gamma1 = SMatrix::<f64, N, 2>::from_fn(|i, j| e[(i, N + 2 + j)]);
        // The force is held, not interpolated: its ramp term is zero.
        gamma1.column_mut(0).fill(0.0);
        Discretization {
            phi,
            gamma0,
            gamma1,
        }
    }

    /// The steady state for constant inputs `u`: `x = −A⁻¹ B u`. `None` if `A` is singular.
    fn steady_state(&self, u: SVector<f64, 2>) -> Option<SVector<f64, N>> {
        self.a.try_inverse().map(|inv| -(inv * self.b * u))
    }
}

/// The matrix exponential after a diagonal similarity that balances row and column norms
/// (Osborne's iteration). Observer matrices mix units (m, m/s, N), so their entries span ten
/// decades; balancing keeps the Padé approximant accurate. `exp(D⁻¹ M D) = D⁻¹ exp(M) D`.
fn balanced_expm(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    let mut scale = vec![1.0_f64; n];
    let mut b = m.clone();
    for _ in 0..20 {
        let mut changed = false;
        for i in 0..n {
            let col: f64 = (0..n).filter(|&k| k != i).map(|k| b[(k, i)].abs()).sum();
            let row: f64 = (0..n).filter(|&k| k != i).map(|k| b[(i, k)].abs()).sum();
            if col == 0.0 || row == 0.0 {
                continue;
            }
            let f = (row / col).sqrt();
            if !(0.5..=2.0).contains(&f) {
                changed = true;
                scale[i] *= f;
                for k in 0..n {
                    b[(k, i)] *= f;
                    b[(i, k)] /= f;
                }
            }
        }
        if !changed {
            break;
        }
    }
    let eb = b.exp();
    DMatrix::from_fn(n, n, |i, j| scale[i] * eb[(i, j)] / scale[j])
}

/// Entries of the period table: `period/4 … 16·period`, eight per octave.
const PERIOD_TABLE_LEN: usize = 49;
/// The table entry of the nominal period.
const PERIOD_TABLE_NOMINAL: usize = 16;
/// Entries per octave.
const PERIOD_TABLE_PER_OCTAVE: f64 = 8.0;

/// Period of table entry `k` relative to the nominal period.
fn period_table_ratio(k: usize) -> f64 {
    ((k as f64 - PERIOD_TABLE_NOMINAL as f64) / PERIOD_TABLE_PER_OCTAVE).exp2()
}

/// One period's discretisation: `x ← Φ x + Γ₀ u₋ + Γ₁ (u − u₋)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Discretization<const N: usize> {
    phi: SMatrix<f64, N, N>,
    gamma0: SMatrix<f64, N, 2>,
    gamma1: SMatrix<f64, N, 2>,
}

impl<const N: usize> Discretization<N> {
    /// `(1 − w)·self + w·other`.
    #[inline]
    fn lerp(&self, other: &Self, w: f64) -> Self {
        Self {
            phi: self.phi * (1.0 - w) + other.phi * w,
            gamma0: self.gamma0 * (1.0 - w) + other.gamma0 * w,
            gamma1: self.gamma1 * (1.0 - w) + other.gamma1 * w,
        }
    }
}

/// An observer discretised for its nominal period (and a table around it); `update` runs once
/// per control period.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteObserver<const N: usize> {
    nominal: Discretization<N>,
    nominal_period_s: f64,
    /// Exact discretisations at [`period_table_ratio`]`(k)` × the nominal period.
    table: Box<[Discretization<N>]>,
    c: SMatrix<f64, 2, N>,
    d: SMatrix<f64, 2, 2>,
    x: SVector<f64, N>,
    u_prev: SVector<f64, 2>,
    y: SVector<f64, 2>,
}

impl<const N: usize> DiscreteObserver<N> {
    /// Advances one period. `force_n` is the force commanded over the period that just ended;
    /// `position_m` is the position measured now. Returns `[d̂, v̂]` for now.
    #[inline]
    pub fn update(&mut self, force_n: f64, position_m: f64) -> ObserverEstimate {
        let step = self.nominal;
        self.advance(&step, force_n, position_m)
    }

    /// [`DiscreteObserver::update`] over a measured period of `period_s` (a late sample is
    /// further from the last one): the discretisation is interpolated between the two nearest
    /// exact ones of the table (for Table 4.3's observers the state lands within 5·10⁻⁵ of the
    /// exact step up to 4 periods, 10⁻³ up to 16; exact at the nominal period). A period longer
    /// than the table's `16·nominal` is covered in equal sub-steps within the table, the
    /// position interpolated linearly between the two samples (which is what the first-order
    /// hold assumes, so sub-stepping changes nothing but the interpolation error) and the force
    /// held, up to [`MAX_GAP_PERIODS`] periods (a simulated plant integrates no longer a gap
    /// either). Periods below `nominal/4` use that end of the table; a
    /// non-finite or non-positive one, the nominal period. No allocation.
    ///
    /// Before the sub-steps, a 4.2 ms stall of a live master (42 periods) was integrated as
    /// 16 periods while its device had moved for 42: the velocity estimate jumped to
    /// `42/16` of the true speed and faulted the master on its velocity limit.
    #[inline]
    pub fn update_over(
        &mut self,
        force_n: f64,
        position_m: f64,
        period_s: f64,
    ) -> ObserverEstimate {
        let ratio = period_s / self.nominal_period_s;
        // A virtual clock's period differs from the nominal one by rounding only.
        if !(ratio.is_finite() && ratio > 0.0) || (ratio - 1.0).abs() <= 1e-9 {
            return self.update(force_n, position_m);
        }
        let ratio = ratio.min(MAX_GAP_PERIODS);
        let top = period_table_ratio(PERIOD_TABLE_LEN - 1);
        let substeps = (ratio / top).ceil().max(1.0);
        let step = self.interpolated(ratio / substeps);
        let from_m = self.u_prev[1];
        let n = substeps as u32;
        for k in 1..n {
            let w = f64::from(k) / substeps;
            self.advance(&step, force_n, from_m + w * (position_m - from_m));
        }
        self.advance(&step, force_n, position_m)
    }

    /// The discretisation for `ratio` nominal periods (`nominal/4 … 16·nominal`), linear in
    /// the period between the two nearest table entries.
    #[inline]
    fn interpolated(&self, ratio: f64) -> Discretization<N> {
        let last = (PERIOD_TABLE_LEN - 1) as f64;
        let x =
            (PERIOD_TABLE_PER_OCTAVE * ratio.log2() + PERIOD_TABLE_NOMINAL as f64).clamp(0.0, last);
        let i = (x.floor() as usize).min(PERIOD_TABLE_LEN - 2);
        let (t0, t1) = (period_table_ratio(i), period_table_ratio(i + 1));
        let w = ((ratio.clamp(t0, period_table_ratio(PERIOD_TABLE_LEN - 1)) - t0) / (t1 - t0))
            .clamp(0.0, 1.0);
        self.table[i].lerp(&self.table[i + 1], w)
    }

    #[inline]
    fn advance(
        &mut self,
        step: &Discretization<N>,
        force_n: f64,
        position_m: f64,
    ) -> ObserverEstimate {
        let u = SVector::<f64, 2>::new(force_n, position_m);
        let u_prev = SVector::<f64, 2>::new(force_n, self.u_prev[1]);
        self.x = step.phi * self.x + step.gamma0 * u_prev + step.gamma1 * (u - u_prev);
        self.y = self.c * self.x + self.d * u;
        self.u_prev = u;
        self.estimate()
    }

    /// The latest estimate.
    #[inline]
    #[must_use]
    pub fn estimate(&self) -> ObserverEstimate {
        ObserverEstimate {
            disturbance_n: self.y[0],
            velocity_m_s: self.y[1],
        }
    }
}

/// What an observer reports each period.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ObserverEstimate {
    /// Estimated disturbance (DOB) or reaction force (RFOB), N.
    pub disturbance_n: f64,
    /// Estimated velocity, m/s.
    pub velocity_m_s: f64,
}

/// The interface every disturbance observer gives a controller, so a controller can use a
/// minimum-order or a full-order DOB (or none) without knowing which.
pub trait DisturbanceObserver {
    /// Advances one period with the current reference applied over the period that just ended
    /// and the position measured now; returns the new estimate.
    fn update(&mut self, current_ref_a: f64, position_m: f64) -> ObserverEstimate;
    /// [`DisturbanceObserver::update`] over a measured period of `period_s` instead of the
    /// nominal one ([`DiscreteObserver::update_over`]).
    fn update_over(
        &mut self,
        current_ref_a: f64,
        position_m: f64,
        period_s: f64,
    ) -> ObserverEstimate;
    /// The latest estimate.
    fn estimate(&self) -> ObserverEstimate;
    /// Re-initialises to the steady state of an actuator at rest at `position_m` holding
    /// `current_a` (so starting away from zero causes no velocity or disturbance transient).
    fn reset(&mut self, current_a: f64, position_m: f64);
}

/// A linear observer of order `N` running on an actuator's nominal model.
#[derive(Debug, Clone, PartialEq)]
pub struct Observer<const N: usize> {
    model: ObserverModel<N>,
    discrete: DiscreteObserver<N>,
    force_constant_n_per_a: f64,
}

/// The minimum-order DOB of Eq. 2.48–2.49.
pub type MinOrderDob = Observer<2>;
/// The full-order DOB of Eq. 2.24–2.33.
pub type FullOrderDob = Observer<3>;
/// A velocity source without disturbance estimation: the "without DOB" baseline.
pub type PseudoDifferentiator = Observer<1>;

impl<const N: usize> Observer<N> {
    fn from_model(
        model: ObserverModel<N>,
        force_constant_n_per_a: f64,
        period: SamplePeriod,
    ) -> Self {
        Self {
            discrete: model.discretize(period),
            model,
            force_constant_n_per_a,
        }
    }

    /// The continuous-time model this observer discretises (for analysis).
    #[must_use]
    pub fn model(&self) -> &ObserverModel<N> {
        &self.model
    }

    /// Advances with a force input directly (the RFOB feeds `K̂_τ I − f̂_fric − f̂_int`).
    #[inline]
    pub fn update_with_force(&mut self, force_n: f64, position_m: f64) -> ObserverEstimate {
        self.discrete.update(force_n, position_m)
    }

    fn reset_with_force(&mut self, force_n: f64, position_m: f64) {
        let u = SVector::<f64, 2>::new(force_n, position_m);
        let x = self.model.steady_state(u).unwrap_or_else(SVector::zeros);
        self.discrete.x = x;
        self.discrete.u_prev = u;
        self.discrete.y = self.model.c * x + self.model.d * u;
    }
}

impl MinOrderDob {
    /// A minimum-order DOB for `nominal` with cut-offs `g_dob` and `g_pd` (rad/s).
    ///
    /// # Errors
    /// Non-positive gains or nominal parameters.
    pub fn new(
        nominal: NominalPlant,
        g_dob_rad_s: f64,
        g_pd_rad_s: f64,
        period: SamplePeriod,
    ) -> Result<Self, DesignError> {
        nominal.validate()?;
        positive("g_dob_rad_s", g_dob_rad_s)?;
        positive("g_pd_rad_s", g_pd_rad_s)?;
        Ok(Self::from_model(
            ObserverModel::min_order(nominal.inertia_kg, g_dob_rad_s, g_pd_rad_s),
            nominal.force_constant_n_per_a,
            period,
        ))
    }
}

impl FullOrderDob {
    /// A full-order DOB for `nominal` with `gains`.
    ///
    /// # Errors
    /// Non-positive gains or nominal parameters.
    pub fn new(
        nominal: NominalPlant,
        gains: FullOrderGains,
        period: SamplePeriod,
    ) -> Result<Self, DesignError> {
        nominal.validate()?;
        gains.validate()?;
        Ok(Self::from_model(
            ObserverModel::full_order(nominal.inertia_kg, gains),
            nominal.force_constant_n_per_a,
            period,
        ))
    }
}

impl PseudoDifferentiator {
    /// A pseudo-differentiator with cut-off `g_pd` (rad/s) and no disturbance estimate.
    ///
    /// # Errors
    /// A non-positive cut-off.
    pub fn new(g_pd_rad_s: f64, period: SamplePeriod) -> Result<Self, DesignError> {
        positive("g_pd_rad_s", g_pd_rad_s)?;
        Ok(Self::from_model(
            ObserverModel::pseudo_differentiator(g_pd_rad_s),
            0.0,
            period,
        ))
    }
}

impl<const N: usize> DisturbanceObserver for Observer<N> {
    #[inline]
    fn update(&mut self, current_ref_a: f64, position_m: f64) -> ObserverEstimate {
        self.discrete
            .update(self.force_constant_n_per_a * current_ref_a, position_m)
    }

    #[inline]
    fn update_over(
        &mut self,
        current_ref_a: f64,
        position_m: f64,
        period_s: f64,
    ) -> ObserverEstimate {
        self.discrete.update_over(
            self.force_constant_n_per_a * current_ref_a,
            position_m,
            period_s,
        )
    }

    #[inline]
    fn estimate(&self) -> ObserverEstimate {
        self.discrete.estimate()
    }

    fn reset(&mut self, current_a: f64, position_m: f64) {
        self.reset_with_force(self.force_constant_n_per_a * current_a, position_m);
    }
}

/// A DOB chosen at run time from a [`DobDesign`] (e.g. a station's configuration).
#[derive(Debug, Clone, PartialEq)]
pub enum AnyDob {
    /// Minimum order.
    Minimum(MinOrderDob),
    /// Full order.
    Full(FullOrderDob),
}

impl AnyDob {
    /// Builds the observer `design` describes.
    ///
    /// # Errors
    /// Invalid gains or nominal parameters.
    pub fn new(
        nominal: NominalPlant,
        design: DobDesign,
        period: SamplePeriod,
    ) -> Result<Self, DesignError> {
        match design {
            DobDesign::Minimum {
                g_dob_rad_s,
                g_pd_rad_s,
            } => MinOrderDob::new(nominal, g_dob_rad_s, g_pd_rad_s, period).map(AnyDob::Minimum),
            DobDesign::Full(gains) => FullOrderDob::new(nominal, gains, period).map(AnyDob::Full),
        }
    }
}

impl DisturbanceObserver for AnyDob {
    #[inline]
    fn update(&mut self, current_ref_a: f64, position_m: f64) -> ObserverEstimate {
        match self {
            AnyDob::Minimum(o) => o.update(current_ref_a, position_m),
            AnyDob::Full(o) => o.update(current_ref_a, position_m),
        }
    }

    #[inline]
    fn update_over(
        &mut self,
        current_ref_a: f64,
        position_m: f64,
        period_s: f64,
    ) -> ObserverEstimate {
        match self {
            AnyDob::Minimum(o) => o.update_over(current_ref_a, position_m, period_s),
            AnyDob::Full(o) => o.update_over(current_ref_a, position_m, period_s),
        }
    }

    #[inline]
    fn estimate(&self) -> ObserverEstimate {
        match self {
            AnyDob::Minimum(o) => o.estimate(),
            AnyDob::Full(o) => o.estimate(),
        }
    }

    fn reset(&mut self, current_a: f64, position_m: f64) {
        match self {
            AnyDob::Minimum(o) => o.reset(current_a, position_m),
            AnyDob::Full(o) => o.reset(current_a, position_m),
        }
    }
}

/// Velocity band (m/s) over which compensators ramp the Coulomb term of an identified friction
/// model in, so that velocity-estimate noise at rest does not toggle it
/// ([`FrictionModel::compensation_force_n`]).
pub const COULOMB_COMPENSATION_BAND_M_S: f64 = 1.0e-4;

/// A reaction-force observer (Eq. 2.60–2.62): a disturbance observer run on the *identified*
/// plant (`K̂_τ`, `M̂`, Eq. 2.60a–c) whose force input has the identified friction `f̂_fric` and
/// internal force `f̂_int` removed before filtering, so what remains is the environment's
/// reaction force. Works with either observer order.
#[derive(Debug, Clone, PartialEq)]
pub struct ReactionForceObserver<const N: usize> {
    observer: Observer<N>,
    identified_force_constant_n_per_a: f64,
    friction: FrictionModel,
    internal_force_n: f64,
}

impl<const N: usize> ReactionForceObserver<N> {
    fn from_observer(observer: Observer<N>, friction: FrictionModel) -> Self {
        Self {
            identified_force_constant_n_per_a: observer.force_constant_n_per_a,
            observer,
            friction,
            internal_force_n: 0.0,
        }
    }

    /// Sets the internal force `f̂_int` (Coriolis, centrifugal, gravity, inter-axis coupling)
    /// a multi-DoF model computes for this axis; it is subtracted until changed.
    pub fn set_internal_force(&mut self, internal_force_n: f64) {
        self.internal_force_n = internal_force_n;
    }

    /// The wrapped observer.
    #[must_use]
    pub fn observer(&self) -> &Observer<N> {
        &self.observer
    }
}

impl ReactionForceObserver<2> {
    /// The minimum-order RFOB (Eq. 2.62 then 2.61): `LPF_g_rfob(K̂_τ I − M̂ q̈ − f̂_fric − f̂_int)`
    /// with `q̈` from the pseudo-differentiator. `identified` holds `M̂` and `K̂_τ` (Eq. 2.60a–c);
    /// `friction` is the identified friction model ([`FrictionModel::NONE`] for none).
    ///
    /// # Errors
    /// Non-positive gains or identified parameters, or an invalid friction model.
    pub fn min_order(
        identified: NominalPlant,
        g_rfob_rad_s: f64,
        g_pd_rad_s: f64,
        friction: FrictionModel,
        period: SamplePeriod,
    ) -> Result<Self, DesignError> {
        friction.validate()?;
        let observer = MinOrderDob::new(identified, g_rfob_rad_s, g_pd_rad_s, period)?;
        Ok(Self::from_observer(observer, friction))
    }
}

impl ReactionForceObserver<3> {
    /// The full-order RFOB (Eq. 2.60–2.61), a `[q̂, v̂]` state observer whose raw estimate is
    /// filtered at `gains.g_dob_rad_s` (here `g_rfob`), see [`ObserverModel::full_order_rfob`].
    ///
    /// # Errors
    /// Non-positive gains or identified parameters, or an invalid friction model.
    pub fn full_order(
        identified: NominalPlant,
        gains: FullOrderGains,
        friction: FrictionModel,
        period: SamplePeriod,
    ) -> Result<Self, DesignError> {
        identified.validate()?;
        gains.validate()?;
        friction.validate()?;
        let observer = Observer::from_model(
            ObserverModel::full_order_rfob(identified.inertia_kg, gains),
            identified.force_constant_n_per_a,
            period,
        );
        Ok(Self::from_observer(observer, friction))
    }
}

impl<const N: usize> ReactionForceObserver<N> {
    /// The observer's force input: the drive less the identified friction and internal force.
    #[inline]
    fn input_force_n(&self, current_ref_a: f64) -> f64 {
        let velocity = self.observer.estimate().velocity_m_s;
        self.identified_force_constant_n_per_a * current_ref_a
            - self
                .friction
                .compensation_force_n(velocity, COULOMB_COMPENSATION_BAND_M_S)
            - self.internal_force_n
    }
}

impl<const N: usize> DisturbanceObserver for ReactionForceObserver<N> {
    #[inline]
    fn update(&mut self, current_ref_a: f64, position_m: f64) -> ObserverEstimate {
        let force = self.input_force_n(current_ref_a);
        self.observer.discrete.update(force, position_m)
    }

    #[inline]
    fn update_over(
        &mut self,
        current_ref_a: f64,
        position_m: f64,
        period_s: f64,
    ) -> ObserverEstimate {
        let force = self.input_force_n(current_ref_a);
        self.observer
            .discrete
            .update_over(force, position_m, period_s)
    }

    #[inline]
    fn estimate(&self) -> ObserverEstimate {
        self.observer.estimate()
    }

    fn reset(&mut self, current_a: f64, position_m: f64) {
        let force = self.identified_force_constant_n_per_a * current_a - self.internal_force_n;
        self.observer.reset_with_force(force, position_m);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table_4_3_gains(g: f64, omega_pc: f64) -> FullOrderGains {
        FullOrderGains::from_crossovers(g, None, omega_pc).unwrap()
    }

    /// Table 4.3's bilateral full-order DOB on the slave VCM's nominal mass (0.03 kg).
    fn slave_dob_model() -> ObserverModel<3> {
        ObserverModel::full_order(0.03, table_4_3_gains(600.0, 1800.0))
    }

    #[test]
    fn a_measured_period_uses_the_interpolated_exact_discretisation() {
        // From one state and input, a step over an off-grid period lands within 1e-4
        // (relative) of the exact discretisation for that period up to 4 T (5e-5 measured),
        // within 1e-3 beyond (8.4e-4 at 7.3 T); the nominal period is the nominal step exactly.
        let model = slave_dob_model();
        let t = SamplePeriod::THESIS.as_secs();
        let mut start = model.discretize(SamplePeriod::THESIS);
        for k in 0..50 {
            let q = 1e-4 * (f64::from(k) * 0.05).sin();
            start.update(0.02, q);
        }
        for ratio in [1.37, 0.6, 3.1, 7.3] {
            let mut interpolated = start.clone();
            let mut exact = start.clone();
            exact.nominal = model.discretization(ratio * t);
            let a = interpolated.update_over(0.02, 1.2e-4, ratio * t);
            let b = exact.update(0.02, 1.2e-4);
            for (x, y) in interpolated.x.iter().zip(exact.x.iter()) {
                let tolerance = if ratio < 4.0 { 1e-4 } else { 1e-3 };
                assert!(
                    (x - y).abs() <= tolerance * y.abs().max(1e-12),
                    "ratio {ratio}: {x} vs {y}"
                );
            }
            assert!((a.velocity_m_s - b.velocity_m_s).abs() <= 1e-3 * b.velocity_m_s.abs());
        }
        let (mut nominal, mut over) = (start.clone(), start.clone());
        assert_eq!(
            nominal.update(0.02, 1.2e-4),
            over.update_over(0.02, 1.2e-4, t)
        );
        assert_eq!(
            nominal.update(0.02, 1.3e-4),
            over.update_over(0.02, 1.3e-4, f64::NAN),
            "no measurement: nominal"
        );
    }

    #[test]
    fn a_stall_longer_than_the_table_is_integrated_in_sub_steps() {
        // The nominal plant moving at a constant 20 mm/s, observed every period, then one
        // period of 42 T (a 4.2 ms stall of a live loop): the velocity estimate stays on the
        // true speed (before the sub-steps, the stall was integrated as 16 T and the estimate
        // jumped to 42/16 of it), and lands on the exact 42 T discretisation's.
        let model = slave_dob_model();
        let t = SamplePeriod::THESIS.as_secs();
        let v = 0.02;
        let mut o = model.discretize(SamplePeriod::THESIS);
        for k in 1..=20_000 {
            o.update(0.0, v * f64::from(k) * t);
        }
        let mut exact = o.clone();
        exact.nominal = model.discretization(42.0 * t);
        let q = v * (20_000.0 + 42.0) * t;
        let a = o.update_over(0.0, q, 42.0 * t);
        let b = exact.update(0.0, q);
        assert!((a.velocity_m_s - v).abs() < 1e-2 * v, "{a:?}");
        // Against the exact 42 T step: the velocity within 2·10⁻³ of it (1.1·10⁻³ measured), and
        // a disturbance estimate that the interpolated 14 T entries leave under 1 mN (0.35 mN
        // measured).
        assert!(
            (a.velocity_m_s - b.velocity_m_s).abs() < 2e-3 * v,
            "{a:?} {b:?}"
        );
        assert!(
            (a.disturbance_n - b.disturbance_n).abs() < 1e-3,
            "{a:?} {b:?}"
        );
    }

    #[test]
    fn irregular_sampling_is_tracked_when_the_observer_knows_the_periods() {
        // The nominal plant (0.03 kg, no disturbance) moving as q = A sin ωt, sampled by a loop
        // whose wake-ups are up to 60 % of a period late (as a loaded 10 kHz loop's p99.9): the
        // DOB told the measured periods tracks the true velocity far better than the one that
        // assumes every period was nominal, and its disturbance estimate stays near zero.
        let model = slave_dob_model();
        let t = SamplePeriod::THESIS.as_secs();
        let (amp, w, m) = (1e-3, 2.0 * std::f64::consts::PI * 1.0, 0.03);
        let mut rng = 0x2545_f491_4f6c_dd1d_u64;
        let mut lateness = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            0.6 * t * (rng % 1000) as f64 / 1000.0
        };
        let (mut told, mut untold) = (
            model.discretize(SamplePeriod::THESIS),
            model.discretize(SamplePeriod::THESIS),
        );
        let (mut prev_t, mut err_told, mut err_untold, mut d_told) = (0.0, 0.0, 0.0, 0.0_f64);
        let n = 20_000;
        for k in 1..=n {
            let now = f64::from(k) * t + lateness();
            // The force held over the last interval: what produced the motion at its midpoint.
            let mid = 0.5 * (now + prev_t);
            let force = -m * amp * w * w * (w * mid).sin();
            let q = amp * (w * now).sin();
            let v = amp * w * (w * now).cos();
            let a = told.update_over(force, q, now - prev_t);
            let b = untold.update(force, q);
            prev_t = now;
            if k > n / 2 {
                err_told += (a.velocity_m_s - v).powi(2);
                err_untold += (b.velocity_m_s - v).powi(2);
                d_told = d_told.max(a.disturbance_n.abs());
            }
        }
        let rms = |e: f64| (e / f64::from(n / 2)).sqrt();
        let (told_rms, untold_rms) = (rms(err_told), rms(err_untold));
        assert!(
            told_rms * 10.0 < untold_rms,
            "velocity RMS error: told {told_rms:.3e}, nominal {untold_rms:.3e} m/s"
        );
        assert!(told_rms < 1e-3 * amp * w, "told {told_rms:.3e} m/s");
        assert!(d_told < 1e-3, "disturbance estimate {d_told} N");
    }

    #[test]
    fn table_4_3_observer_gains() {
        let a = table_4_3_gains(100.0, 280.0);
        assert!((a.l1_per_s - 383.1).abs() < 0.05, "l1 = {}", a.l1_per_s);
        assert!((a.l2_per_s2 - 78_400.0).abs() < 1e-9);
        let b = table_4_3_gains(600.0, 1800.0);
        assert!((b.l1_per_s - 2473.9).abs() < 0.05, "l1 = {}", b.l1_per_s);
        assert!((b.omega_pc_rad_s() - 1800.0).abs() < 1e-9);
    }

    #[test]
    fn crossover_design_rejects_impossible_gains() {
        assert!(matches!(
            FullOrderGains::from_crossovers(300.0, Some(800.0), 500.0),
            Err(DesignError::NoRealObserverGain { .. })
        ));
        assert!(matches!(
            FullOrderGains::from_crossovers(-1.0, None, 500.0),
            Err(DesignError::NotPositive {
                field: "g_dob_rad_s",
                ..
            })
        ));
    }

    /// Integrates the continuous model with many RK4 steps and compares with one exact
    /// discrete step: the discretisation is exact for held force and ramped position.
    #[test]
    fn discretisation_matches_fine_integration() {
        let model = ObserverModel::full_order(0.5, table_4_3_gains(300.0, 1200.0));
        let period = SamplePeriod::THESIS;
        let mut discrete = model.discretize(period);
        let (f, q0, q1) = (2.0, 1.0e-3, 1.2e-3);
        discrete.u_prev = SVector::<f64, 2>::new(f, q0);
        let x0 = SVector::<f64, 3>::new(0.9e-3, 0.01, 0.5);
        discrete.x = x0;
        discrete.update(f, q1);

        let steps = 10_000;
        let h = period.as_secs() / steps as f64;
        let deriv = |x: SVector<f64, 3>, t: f64| {
            let q = q0 + (q1 - q0) * t / period.as_secs();
            model.a * x + model.b * SVector::<f64, 2>::new(f, q)
        };
        let mut x = x0;
        for k in 0..steps {
            let t = k as f64 * h;
            let k1 = deriv(x, t);
            let k2 = deriv(x + k1 * (h / 2.0), t + h / 2.0);
            let k3 = deriv(x + k2 * (h / 2.0), t + h / 2.0);
            let k4 = deriv(x + k3 * h, t + h);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        for i in 0..3 {
            let scale = x[i].abs().max(1e-9);
            assert!(
                (discrete.x[i] - x[i]).abs() < 1e-8 * scale,
                "state {i}: {} vs {}",
                discrete.x[i],
                x[i]
            );
        }
    }

    #[test]
    fn reset_puts_observer_at_rest() {
        let nominal = NominalPlant::TABLE_2_1;
        let period = SamplePeriod::THESIS;
        let mut min = MinOrderDob::new(nominal, 289.0, 578.0, period).unwrap();
        let mut full = FullOrderDob::new(nominal, table_4_3_gains(300.0, 550.0), period).unwrap();
        for obs in [&mut min as &mut dyn DisturbanceObserver, &mut full] {
            obs.reset(0.1, 2.0e-3);
            for _ in 0..100 {
                let e = obs.update(0.1, 2.0e-3);
                // At rest the disturbance balances the applied force K_tn·I.
                assert!((e.disturbance_n - 3.3).abs() < 1e-9, "{e:?}");
                assert!(e.velocity_m_s.abs() < 1e-9, "{e:?}");
            }
        }
    }

    #[test]
    fn dob_design_parses_from_toml_and_rejects_unknown_fields() {
        let d: DobDesign = toml::from_str(
            "order = \"full\"\ng_dob_rad_s = 100.0\nl1_per_s = 383.1\nl2_per_s2 = 78400.0\n",
        )
        .unwrap();
        assert!(matches!(d, DobDesign::Full(_)));
        let err = toml::from_str::<DobDesign>(
            "order = \"minimum\"\ng_dob_rad_s = 100.0\ng_pd_rad_s = 578.0\ng_typo = 1.0\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("g_typo"), "{err}");
    }
}
