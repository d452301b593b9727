//! The EHTS as a fluid line with dynamics of its own (thesis §4.2.2, §4.4.5): what makes the
//! measured position and force transmission roll off at about 2 Hz (Fig. 4-22), which the
//! rigid transmission of [`crate::ehts_load`] cannot show.
//!
//! The line is lumped into two compliant chambers joined by the tube:
//!
//! ```text
//!  motor ─ syringe 1 ─[C/2]══ tube: R(μ, bend), K_sin, inertance I ══[C/2]─ syringe 2 ─ tip piston ─ environment
//!                       p₁                                             p₂  └ seal leak G·p₂
//! ```
//!
//! - `C₁ ṗ₁ = A₁ q̇₁ − Q` and `C₂ ṗ₂ = Q − A₂ ẋ₂ − G p₂`: each chamber holds half the oil's
//!   volume at the line's effective bulk modulus `β_e` (oil and rubber tube wall together,
//!   `C = V/β_e`);
//! - `I Q̇ = p₁ − p₂ − R Q − (K_sin/A₁³ + ρ/2 (1/A₂² − 1/A₁²)) Q|Q|`: the tube's laminar loss
//!   `R = K_lin/A₁²` (Table 4.2's identified `K_lin`, Eq. 4.8's fourth term as a pressure), the
//!   singular loss and the velocity head of Eq. 4.8, and the oil column's inertance
//!   `I = ρ L/A_tube`;
//! - `m₂ ẍ₂ = A₂ p₂ − f_env − f_fric,2`: the tip piston (Table 4.1's syringe mass) with its
//!   share of the syringes' friction (Eq. 4.5–4.6);
//! - the motor feels `A₁ p₁` plus syringe 1's friction (Eq. 4.4).
//!
//! In steady sliding this reduces to Eq. 4.8 term by term (a test checks it), so Table 4.2's
//! identification still describes it; what it adds is the line's compliance, leakage and the
//! viscosity's temperature dependence. See `docs/ehts-dynamics.md` for every parameter's
//! source and the identification of the two the thesis does not give.

use control_core::actuator::FrictionModel;
use control_core::ehts::EhtsTransmission;
use control_core::error::{DesignError, finite, non_negative, positive};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::environment::Environment;

/// The universal gas constant (J/(mol·K)).
const GAS_CONSTANT_J_PER_MOL_K: f64 = 8.314_462_618;
/// 0 °C in kelvin.
const KELVIN_AT_0C: f64 = 273.15;

/// The line's parameters beyond Table 4.1/4.2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LineDynamics {
    /// Effective bulk modulus of the oil in its rubber tube `β_e` (Pa). Not in the thesis:
    /// identified so that the probe's position transmission in Fig. 4-22's experiment rolls
    /// off at 2.0 Hz (see [`LineDynamics::IDENTIFIED`]).
    pub effective_bulk_modulus_pa: f64,
    /// Leak conductance past the tip syringe's seal `G` (m³/(Pa·s)).
    pub leak_conductance_m3_per_pa_s: f64,
    /// Mass of the tip piston and what moves with it (kg).
    pub tip_mass_kg: f64,
    /// Oil temperature (°C); viscous losses scale with the viscosity at it.
    pub oil_temperature_c: f64,
    /// Activation energy of the oil's viscosity (J/mol), Arrhenius: `μ ∝ exp(E_a/(R T))`.
    pub viscosity_activation_energy_j_per_mol: f64,
    /// Temperature at which Table 4.2's losses were identified (°C).
    pub identification_temperature_c: f64,
    /// Total bend of the tube (rad).
    pub bend_rad: f64,
    /// Radius of curvature of the bent stretch (m).
    pub bend_radius_m: f64,
}

impl LineDynamics {
    /// The line every simulated trial uses:
    /// - `β_e` = 57.5 MPa, identified (57.51 MPa by bisection):
    ///   [`crate::frequency_response::TransmissionSweep`] on the probe at this value gives
    ///   Fig. 4-22's 2.0 Hz position cut-off (`telehaptic-design ehts --frequency-response
    ///   --identify 2.0`). Olive oil alone has about 1.6–1.8 GPa; a rubber
    ///   tube's wall makes the line an order of magnitude softer, which is the physics behind
    ///   the number but not a source for it.
    /// - `G` = 2·10⁻¹⁶ m³/(Pa·s): the largest leak §4.4.3 allows. A 1 N tip force held for
    ///   the experiments' 2 s would lose 40 µm of tip travel at it, the steady-state error of
    ///   Fig. 4-15/4-16; a larger leak would show.
    /// - `m₂` = 0.0837 kg: Table 4.1's "mass of syringe".
    /// - `E_a` = 25.5 kJ/mol, the middle of 21–30 kJ/mol that Diamante and Lan (J. Food
    ///   Processing 2014, 234583) measured for vegetable oils: μ(40 °C)/μ(20 °C) ≈ 0.51.
    /// - identified at 20 °C (the thesis does not say; its room).
    /// - straight tube; a bend is taken to have a 50 mm radius.
    pub const IDENTIFIED: LineDynamics = LineDynamics {
        effective_bulk_modulus_pa: 57.5e6,
        leak_conductance_m3_per_pa_s: 2.0e-16,
        tip_mass_kg: 0.0837,
        oil_temperature_c: 20.0,
        viscosity_activation_energy_j_per_mol: 25.5e3,
        identification_temperature_c: 20.0,
        bend_rad: 0.0,
        bend_radius_m: 0.05,
    };

    /// Validates every field, naming the first that is wrong.
    ///
    /// # Errors
    /// A non-positive modulus, mass or radius, a negative leak or bend, or a temperature at or
    /// below absolute zero.
    pub fn validate(&self) -> Result<(), DesignError> {
        positive("effective_bulk_modulus_pa", self.effective_bulk_modulus_pa)?;
        non_negative(
            "leak_conductance_m3_per_pa_s",
            self.leak_conductance_m3_per_pa_s,
        )?;
        positive("tip_mass_kg", self.tip_mass_kg)?;
        positive(
            "oil_temperature_c (above −273.15)",
            self.oil_temperature_c + KELVIN_AT_0C,
        )?;
        positive(
            "identification_temperature_c (above −273.15)",
            self.identification_temperature_c + KELVIN_AT_0C,
        )?;
        non_negative(
            "viscosity_activation_energy_j_per_mol",
            self.viscosity_activation_energy_j_per_mol,
        )?;
        non_negative("bend_rad", self.bend_rad)?;
        positive("bend_radius_m", self.bend_radius_m)?;
        Ok(())
    }

    /// The oil's viscosity at [`Self::oil_temperature_c`] over its viscosity at
    /// [`Self::identification_temperature_c`] (Arrhenius).
    #[must_use]
    pub fn viscosity_ratio(&self) -> f64 {
        let t = self.oil_temperature_c + KELVIN_AT_0C;
        let t0 = self.identification_temperature_c + KELVIN_AT_0C;
        (self.viscosity_activation_energy_j_per_mol / GAS_CONSTANT_J_PER_MOL_K
            * (1.0 / t - 1.0 / t0))
            .exp()
    }
}

impl Default for LineDynamics {
    fn default() -> Self {
        Self::IDENTIFIED
    }
}

/// Which EHTS a simulated slave drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum EhtsModel {
    /// The rigid transmission of Eq. 4.7–4.10 ([`crate::ehts_load::EhtsLoad`]): for
    /// comparison and the closed-form chapter-4 checks.
    Ideal,
    /// The fluid line of this module.
    Dynamic(LineDynamics),
}

impl Default for EhtsModel {
    fn default() -> Self {
        Self::Dynamic(LineDynamics::IDENTIFIED)
    }
}

impl EhtsModel {
    /// The friction the input actuator itself feels: all of Table 4.2's losses on the rigid
    /// model; on the line only syringe 1's share of the Coulomb and viscous friction, the head
    /// losses and syringe 2 living in the line.
    #[must_use]
    pub fn input_friction(&self, transmission: &EhtsTransmission) -> FrictionModel {
        match self {
            Self::Ideal => transmission.losses,
            Self::Dynamic(_) => {
                let (input_share, _) = friction_shares(transmission);
                scaled_seal_friction(&transmission.losses, input_share)
            }
        }
    }
}

impl EhtsModel {
    /// What a slave controller designed for this model compensates (Eq. 4.21): on the rigid
    /// transmission all of Table 4.2's identified losses, which act at the motor; on the line
    /// only the static friction
    /// ([`control_core::ehts::EhtsTransmission::collocated_losses`]), since the viscous
    /// losses act along the line and cancelling them at the motor diverges.
    #[must_use]
    pub fn compensable_losses(&self, transmission: &EhtsTransmission) -> FrictionModel {
        match self {
            Self::Ideal => transmission.losses,
            Self::Dynamic(_) => transmission.collocated_losses(),
        }
    }
}

/// How Table 4.2's lumped syringe friction `f = f₁ + γ f₂` (Eq. 4.8) splits between the
/// syringes: in proportion to the seals' circumferences (same material, same 3.5 mm length,
/// Table 4.1), `f₁ : f₂ = D₁ : D₂`. Returns `(f₁/f, f₂/f)`.
fn friction_shares(transmission: &EhtsTransmission) -> (f64, f64) {
    let g = transmission.geometry;
    let gamma = g.gamma();
    let total = g.input_syringe_diameter_m + gamma * g.tip_syringe_diameter_m;
    (
        g.input_syringe_diameter_m / total,
        g.tip_syringe_diameter_m / total,
    )
}

fn scaled_seal_friction(losses: &FrictionModel, share: f64) -> FrictionModel {
    FrictionModel {
        coulomb_positive_n: losses.coulomb_positive_n * share,
        coulomb_negative_n: losses.coulomb_negative_n * share,
        viscous_positive_n_s_per_m: losses.viscous_positive_n_s_per_m * share,
        viscous_negative_n_s_per_m: losses.viscous_negative_n_s_per_m * share,
        linear_head_loss_n_s_per_m: 0.0,
        singular_head_loss_n_s2_per_m2: 0.0,
    }
}

/// Syringe 2's friction at its own velocity: Table 4.2's σ is per unit of input velocity, and
/// the tip moves γ times as fast (Eq. 4.7), so its viscous coefficient is `share · σ / γ`.
fn tip_seal_friction(losses: &FrictionModel, share: f64, gamma: f64) -> FrictionModel {
    let mut f = scaled_seal_friction(losses, share);
    f.viscous_positive_n_s_per_m /= gamma;
    f.viscous_negative_n_s_per_m /= gamma;
    f
}

/// The line's state: chamber pressures (Pa, gauge), tube flow (m³/s), tip piston position
/// (m, in the tip coordinate `γ q` of the rigid model) and velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LineState {
    /// Pressure in the input chamber (Pa).
    pub input_pressure_pa: f64,
    /// Pressure in the tip chamber (Pa).
    pub tip_pressure_pa: f64,
    /// Flow through the tube, input to tip (m³/s).
    pub flow_m3_s: f64,
    /// Tip piston position (m).
    pub tip_position_m: f64,
    /// Tip piston velocity (m/s).
    pub tip_velocity_m_s: f64,
    /// Oil lost through the seal so far (m³).
    pub leaked_m3: f64,
}

/// An EHTS fluid line with an environment at its tip, as the input actuator feels it (its
/// [`Environment::advance`] integrates the line).
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicEhts<E> {
    tip: E,
    state: LineState,
    input_area_m2: f64,
    tip_area_m2: f64,
    chamber_compliance_m3_per_pa: f64,
    resistance_pa_s_per_m3: f64,
    quadratic_pa_s2_per_m6: f64,
    inertance_kg_per_m4: f64,
    leak: f64,
    tip_mass_kg: f64,
    tip_friction: FrictionModel,
    last_contact_n: f64,
    bend: Option<Bend>,
    viscosity_pa_s: f64,
    density_kg_m3: f64,
    tube_radius_m: f64,
}

/// The bent stretch of the tube, for Dean's curvature correction.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bend {
    /// Share of the tube's length that is bent.
    share: f64,
    /// Tube radius over the bend's radius of curvature.
    curvature_ratio: f64,
}

impl<E: Environment> DynamicEhts<E> {
    /// `transmission`'s line with `dynamics`, at rest and unpressurised with the input at
    /// `input_position_m` and the tip at `γ` times it, the tip touching `tip`.
    ///
    /// # Errors
    /// Invalid geometry or dynamics, naming the field.
    pub fn new(
        transmission: EhtsTransmission,
        dynamics: LineDynamics,
        tip: E,
        input_position_m: f64,
    ) -> Result<Self, DesignError> {
        transmission.geometry.validate()?;
        dynamics.validate()?;
        finite("input_position_m", input_position_m)?;
        let g = transmission.geometry;
        let area = |d: f64| PI * d * d / 4.0;
        let (a1, a2, a_tube) = (
            area(g.input_syringe_diameter_m),
            area(g.tip_syringe_diameter_m),
            area(g.tube_diameter_m),
        );
        let volume = a_tube * g.tube_length_m + (a1 + a2) * g.syringe_length_m;
        let mu_ratio = dynamics.viscosity_ratio();
        let rho = transmission.fluid.density_kg_m3;
        let losses = transmission.losses;
        let (_, tip_share) = friction_shares(&transmission);
        let bent_length = dynamics.bend_rad * dynamics.bend_radius_m;
        let bend = (dynamics.bend_rad > 0.0).then(|| Bend {
            share: (bent_length / g.tube_length_m).min(1.0),
            curvature_ratio: g.tube_diameter_m / 2.0 / dynamics.bend_radius_m,
        });
        Ok(Self {
            tip,
            state: LineState {
                tip_position_m: g.gamma() * input_position_m,
                ..LineState::default()
            },
            input_area_m2: a1,
            tip_area_m2: a2,
            chamber_compliance_m3_per_pa: volume / 2.0 / dynamics.effective_bulk_modulus_pa,
            resistance_pa_s_per_m3: losses.linear_head_loss_n_s_per_m * mu_ratio / (a1 * a1),
            quadratic_pa_s2_per_m6: losses.singular_head_loss_n_s2_per_m2 / (a1 * a1 * a1)
                + rho / 2.0 * (1.0 / (a2 * a2) - 1.0 / (a1 * a1)),
            inertance_kg_per_m4: rho * g.tube_length_m / a_tube,
            leak: dynamics.leak_conductance_m3_per_pa_s,
            tip_mass_kg: dynamics.tip_mass_kg,
            tip_friction: tip_seal_friction(&losses, tip_share, g.gamma()),
            last_contact_n: 0.0,
            bend,
            viscosity_pa_s: transmission.fluid.dynamic_viscosity_pa_s * mu_ratio,
            density_kg_m3: rho,
            tube_radius_m: g.tube_diameter_m / 2.0,
        })
    }

    /// The environment at the tip.
    pub fn tip(&mut self) -> &mut E {
        &mut self.tip
    }

    /// The line's state.
    #[must_use]
    pub fn state(&self) -> LineState {
        self.state
    }

    /// The force the environment put on the tip at the end of the last sub-step (N).
    #[must_use]
    pub fn contact_force_n(&self) -> f64 {
        self.last_contact_n
    }

    /// The tube's laminar resistance at flow `q` (Pa·s/m³): Table 4.2's, with Dean's (1928)
    /// curvature correction on the bent stretch. Dean's series for the flux through a curved
    /// pipe, `1 − 0.03058 (K/576)² − 0.01195 (K/576)⁴` with `K = 2 (a/R) Re²` (Re on the tube
    /// radius), holds for K up to about 600; at the Reynolds numbers of this line (Re < 1 at
    /// 100 mm/s of input) it changes the resistance by less than 10⁻⁶: physics says laminar
    /// oil in a bent tube loses what it loses straight, as §4.4.5 measures.
    fn resistance_at(&self, q: f64) -> f64 {
        let Some(bend) = self.bend else {
            return self.resistance_pa_s_per_m3;
        };
        let a = self.tube_radius_m;
        let velocity = q.abs() / (PI * a * a);
        let re = self.density_kg_m3 * velocity * a / self.viscosity_pa_s;
        let k = (2.0 * bend.curvature_ratio * re * re / 576.0).min(1.0);
        let flux_ratio = 1.0 - 0.03058 * k * k - 0.01195 * k.powi(4);
        self.resistance_pa_s_per_m3 * (1.0 - bend.share + bend.share / flux_ratio)
    }

    /// Time derivatives of `[p₁, p₂, Q, x₂, v₂]` with the input moving at `v1` and the tip
    /// piston sliding in `direction` (0 when it sticks).
    fn derivatives(&mut self, y: [f64; 5], v1: f64, direction: f64) -> [f64; 5] {
        let [p1, p2, q, x2, v2] = y;
        let c = self.chamber_compliance_m3_per_pa;
        let dp1 = (self.input_area_m2 * v1 - q) / c;
        let dp2 = (q - self.tip_area_m2 * v2 - self.leak * p2) / c;
        let dq = (p1 - p2 - self.resistance_at(q) * q - self.quadratic_pa_s2_per_m6 * q * q.abs())
            / self.inertance_kg_per_m4;
        let (dx2, dv2) = if direction == 0.0 {
            (0.0, 0.0)
        } else {
            let net = self.tip_area_m2 * p2
                - self.tip.reaction_force(x2, v2)
                - self.tip_friction.sliding_force_n(v2, direction);
            (v2, net / self.tip_mass_kg)
        };
        [dp1, dp2, dq, dx2, dv2]
    }

    /// The net force on a still tip piston, and whether static friction holds it.
    fn still_tip(&mut self, p2: f64, x2: f64) -> (f64, bool) {
        let net = self.tip_area_m2 * p2 - self.tip.reaction_force(x2, 0.0);
        (
            net,
            net.abs() <= self.tip_friction.static_limit_n(net.signum()),
        )
    }
}

impl<E: Environment> Environment for DynamicEhts<E> {
    fn reaction_force(&mut self, _position: f64, _velocity: f64) -> f64 {
        self.input_area_m2 * self.state.input_pressure_pa
    }

    /// One RK4 step of the line with the input's velocity held, with the tip piston's
    /// stick–slip resolved as the actuator's is.
    fn advance(&mut self, _position: f64, velocity: f64, dt_s: f64) {
        let s = self.state;
        let y = [
            s.input_pressure_pa,
            s.tip_pressure_pa,
            s.flow_m3_s,
            s.tip_position_m,
            s.tip_velocity_m_s,
        ];
        let direction = if s.tip_velocity_m_s != 0.0 {
            s.tip_velocity_m_s.signum()
        } else {
            let (net, holds) = self.still_tip(s.tip_pressure_pa, s.tip_position_m);
            if holds { 0.0 } else { net.signum() }
        };
        let add = |y: [f64; 5], k: [f64; 5], h: f64| std::array::from_fn(|i| y[i] + h * k[i]);
        let k1 = self.derivatives(y, velocity, direction);
        let k2 = self.derivatives(add(y, k1, dt_s / 2.0), velocity, direction);
        let k3 = self.derivatives(add(y, k2, dt_s / 2.0), velocity, direction);
        let k4 = self.derivatives(add(y, k3, dt_s), velocity, direction);
        let next: [f64; 5] = std::array::from_fn(|i| {
            y[i] + dt_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        });
        let [p1, p2, q, x2, mut v2] = next;
        if direction != 0.0 && v2 * direction < 0.0 && self.still_tip(p2, x2).1 {
            v2 = 0.0;
        }
        self.state = LineState {
            input_pressure_pa: p1,
            tip_pressure_pa: p2,
            flow_m3_s: q,
            tip_position_m: x2,
            tip_velocity_m_s: v2,
            leaked_m3: s.leaked_m3 + self.leak * 0.5 * (s.tip_pressure_pa + p2) * dt_s,
        };
        self.last_contact_n = self.tip.reaction_force(x2, v2);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::environment::FreeSpace;

    fn line(transmission: EhtsTransmission, dynamics: LineDynamics) -> DynamicEhts<FreeSpace> {
        DynamicEhts::new(transmission, dynamics, FreeSpace, 0.0).unwrap()
    }

    /// Drives the input at `v` for `seconds` in 10 µs steps; returns the force the input
    /// needs (the line's reaction plus syringe 1's friction) and the tip velocity.
    fn slide(
        l: &mut DynamicEhts<FreeSpace>,
        friction: &FrictionModel,
        v: f64,
        seconds: f64,
    ) -> (f64, f64) {
        let h = 1e-5;
        let steps = (seconds / h) as usize;
        for k in 0..steps {
            l.advance(v * k as f64 * h, v, h);
        }
        (
            l.reaction_force(0.0, v) + friction.force_n(v),
            l.state().tip_velocity_m_s,
        )
    }

    #[test]
    fn steady_sliding_reduces_to_eq_4_8_with_table_4_2s_losses() {
        // Pushing and pulling both instruments at 5 and 50 mm/s: once the line has settled,
        // the input force is Eq. 4.8's loss (velocity head, friction of both syringes, K_lin,
        // K_sin) within 1 %, and the tip moves γ times as fast.
        for transmission in [EhtsTransmission::PALPATION_PROBE, EhtsTransmission::FORCEPS] {
            let model = EhtsModel::default();
            let friction = model.input_friction(&transmission);
            for v in [5e-3, 50e-3, -5e-3, -50e-3] {
                let mut l = line(transmission, LineDynamics::IDENTIFIED);
                let (force, tip_v) = slide(&mut l, &friction, v, 1.5);
                let expected = transmission.loss_force_n(v);
                assert!(
                    (force - expected).abs() < 0.01 * expected.abs(),
                    "{v} m/s: {force} N vs Eq. 4.8's {expected} N"
                );
                let g = transmission.geometry.gamma();
                assert!(
                    (tip_v - g * v).abs() < 1e-3 * (g * v).abs(),
                    "{tip_v} vs {}",
                    g * v
                );
            }
        }
    }

    #[test]
    fn the_line_is_compliant_and_the_rigid_model_is_not() {
        // A push of 1 mm in 0.1 s against a free tip: the tip lags the input while the line's
        // pressure builds (about 55 kPa of seal friction over the line's compliance), and
        // settles short of γ times the input by what static friction holds compressed.
        let t = EhtsTransmission::PALPATION_PROBE;
        let mut l = line(t, LineDynamics::IDENTIFIED);
        let h = 1e-5;
        let v = 10e-3;
        let mut lag_at_end_of_push = 0.0;
        for k in 0..200_000 {
            let time = k as f64 * h;
            let (q, qd) = if time < 0.1 {
                (v * time, v)
            } else {
                (1e-3, 0.0)
            };
            l.advance(q, qd, h);
            if k == 9_999 {
                lag_at_end_of_push = t.geometry.gamma() * 1e-3 - l.state().tip_position_m;
            }
        }
        let short = t.geometry.gamma() * 1e-3 - l.state().tip_position_m;
        assert!(lag_at_end_of_push > 50e-6, "{lag_at_end_of_push}");
        assert!(
            short > 0.0 && short < lag_at_end_of_push,
            "{short} vs {lag_at_end_of_push}"
        );
    }

    #[test]
    fn warm_oil_is_thinner_and_a_bend_changes_laminar_loss_by_nothing_measurable() {
        let warm = LineDynamics {
            oil_temperature_c: 40.0,
            ..LineDynamics::IDENTIFIED
        };
        // Arrhenius at 25.5 kJ/mol: μ(40 °C)/μ(20 °C) = exp(−E_a/R (1/293.15 − 1/313.15)).
        assert!(
            (warm.viscosity_ratio() - 0.5126).abs() < 1e-3,
            "{}",
            warm.viscosity_ratio()
        );
        assert!((LineDynamics::IDENTIFIED.viscosity_ratio() - 1.0).abs() < 1e-15);
        let t = EhtsTransmission::PALPATION_PROBE;
        let straight = line(t, LineDynamics::IDENTIFIED);
        let bent = line(
            t,
            LineDynamics {
                bend_rad: std::f64::consts::PI,
                ..LineDynamics::IDENTIFIED
            },
        );
        // 100 mm/s at the input is the fastest of §4.2.4's tests.
        let q = straight.input_area_m2 * 0.1;
        let ratio = bent.resistance_at(q) / straight.resistance_at(q);
        assert!(ratio > 1.0 && ratio - 1.0 < 1e-6, "{ratio}");
    }

    /// The fastest rate of the slave's linearised plant: the VCM's mass on the line, the line
    /// and the tip piston on a spring and damper, with the laminar loss only (the quadratic
    /// loss and friction vanish at the linearisation point, the leak is negligible).
    fn fastest_rate_per_s(line: &DynamicEhts<FreeSpace>, k_n_per_m: f64, b_n_s_per_m: f64) -> f64 {
        let m1 = control_core::pipeline::SLAVE.inertia_kg;
        let (a1, a2, c) = (
            line.input_area_m2,
            line.tip_area_m2,
            line.chamber_compliance_m3_per_pa,
        );
        let (r, i, m2) = (
            line.resistance_pa_s_per_m3,
            line.inertance_kg_per_m4,
            line.tip_mass_kg,
        );
        // [q₁, v₁, p₁, p₂, Q, x₂, v₂]
        #[rustfmt::skip]
        let a = nalgebra::SMatrix::<f64, 7, 7>::from_row_slice(&[
            0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, -a1 / m1, 0.0, 0.0, 0.0, 0.0,
            0.0, a1 / c, 0.0, 0.0, -1.0 / c, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 1.0 / c, 0.0, -a2 / c,
            0.0, 0.0, 1.0 / i, -1.0 / i, -r / i, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            0.0, 0.0, 0.0, a2 / m2, 0.0, -k_n_per_m / m2, -b_n_s_per_m / m2,
        ]);
        a.complex_eigenvalues()
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn one_rk4_step_a_period_resolves_the_fastest_mode_of_the_slaves_plant() {
        // `crate::simulated_actuator::PLANT_SUBSTEPS`'s rationale: |λ h| small where RK4 is accurate, for
        // both instruments, free and on the hard block, at the identification temperature and
        // in oil at 0 °C (twice as viscous: the tube's flow is the fastest mode).
        let h = control_core::SamplePeriod::THESIS.as_secs()
            / f64::from(crate::simulated_actuator::PLANT_SUBSTEPS);
        let hard = crate::environment::KelvinVoigt::hard_block(0.0);
        for transmission in [EhtsTransmission::PALPATION_PROBE, EhtsTransmission::FORCEPS] {
            for (celsius, bound) in [(20.0, 0.15), (0.0, 0.3)] {
                let dynamics = LineDynamics {
                    oil_temperature_c: celsius,
                    ..LineDynamics::IDENTIFIED
                };
                let l = line(transmission, dynamics);
                for (k, b) in [(0.0, 0.0), (hard.stiffness_n_per_m, hard.damping_n_s_per_m)] {
                    let lh = fastest_rate_per_s(&l, k, b) * h;
                    assert!(lh < bound, "{celsius} °C, k = {k}: |λh| = {lh}");
                }
                // …and the fastest mode is the tube's flow, R/I, within 10 %.
                let flow = l.resistance_pa_s_per_m3 / l.inertance_kg_per_m4;
                let fastest = fastest_rate_per_s(&l, 0.0, 0.0);
                assert!(
                    (fastest / flow - 1.0).abs() < 0.1,
                    "{fastest} vs R/I = {flow}"
                );
            }
        }
    }

    #[test]
    fn bad_dynamics_name_the_field() {
        let bad = LineDynamics {
            effective_bulk_modulus_pa: 0.0,
            ..LineDynamics::IDENTIFIED
        };
        let err = DynamicEhts::new(EhtsTransmission::FORCEPS, bad, FreeSpace, 0.0).unwrap_err();
        assert!(
            err.to_string().contains("effective_bulk_modulus_pa"),
            "{err}"
        );
        let cold = LineDynamics {
            oil_temperature_c: -300.0,
            ..LineDynamics::IDENTIFIED
        };
        assert!(
            cold.validate()
                .unwrap_err()
                .to_string()
                .contains("oil_temperature_c")
        );
    }
}
