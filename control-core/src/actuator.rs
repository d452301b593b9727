//! Actuator parameters, thesis §2.1: the linear actuator (Eq. 2.1–2.8) and the geared rotary
//! actuator (Eq. 2.9–2.10), the current minor loop's time constant (Eq. 2.2–2.3), Coulomb and
//! viscous friction (and the oil-pressure head losses of Eq. 2.58 / 4.1), gravity, and parameter
//! variation against the nominal model (Eq. 2.18–2.21). What a controller is designed for and
//! what a simulation (the `plant` crate) integrates: the types, not the integration.

use serde::{Deserialize, Serialize};

use crate::error::{DesignError, finite, non_negative, positive};

/// Friction and transmission losses as a function of velocity, with separate parameters for
/// the two directions as the EHTS identification of Table 4.2 has them:
///
/// `f(v) = f_s± sgn(v) + (σ± + K_lin) v + K_sin v|v|` (Eq. 2.8, 2.58, 4.6, 4.10).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrictionModel {
    /// Coulomb (static) friction for positive velocity, `f_s⁺ ≥ 0` (N).
    pub coulomb_positive_n: f64,
    /// Coulomb friction magnitude for negative velocity, `|f_s⁻| ≥ 0` (N). Table 4.2 lists
    /// `f_s⁻` as a signed value (−0.24 N); this field is its magnitude.
    pub coulomb_negative_n: f64,
    /// Viscous coefficient for positive velocity, `σ⁺` (N·s/m).
    pub viscous_positive_n_s_per_m: f64,
    /// Viscous coefficient for negative velocity, `σ⁻` (N·s/m).
    pub viscous_negative_n_s_per_m: f64,
    /// Frictional head loss of the hydraulic line, `K_lin` (N·s/m, both directions).
    pub linear_head_loss_n_s_per_m: f64,
    /// Singular (flow-path shape) head loss, `K_sin` (N·s²/m², both directions).
    pub singular_head_loss_n_s2_per_m2: f64,
}

impl FrictionModel {
    /// No friction at all.
    pub const NONE: FrictionModel = FrictionModel {
        coulomb_positive_n: 0.0,
        coulomb_negative_n: 0.0,
        viscous_positive_n_s_per_m: 0.0,
        viscous_negative_n_s_per_m: 0.0,
        linear_head_loss_n_s_per_m: 0.0,
        singular_head_loss_n_s2_per_m2: 0.0,
    };

    /// Symmetric Coulomb + viscous friction, `f_c sgn(v) + D v` (Eq. 2.8).
    #[must_use]
    pub fn coulomb_viscous(coulomb_n: f64, viscous_n_s_per_m: f64) -> Self {
        Self {
            coulomb_positive_n: coulomb_n,
            coulomb_negative_n: coulomb_n,
            viscous_positive_n_s_per_m: viscous_n_s_per_m,
            viscous_negative_n_s_per_m: viscous_n_s_per_m,
            ..Self::NONE
        }
    }

    /// Validates that every coefficient is finite and non-negative.
    ///
    /// # Errors
    /// The first field that is negative or not finite.
    pub fn validate(&self) -> Result<(), DesignError> {
        non_negative("coulomb_positive_n", self.coulomb_positive_n)?;
        non_negative("coulomb_negative_n", self.coulomb_negative_n)?;
        non_negative(
            "viscous_positive_n_s_per_m",
            self.viscous_positive_n_s_per_m,
        )?;
        non_negative(
            "viscous_negative_n_s_per_m",
            self.viscous_negative_n_s_per_m,
        )?;
        non_negative(
            "linear_head_loss_n_s_per_m",
            self.linear_head_loss_n_s_per_m,
        )?;
        non_negative(
            "singular_head_loss_n_s2_per_m2",
            self.singular_head_loss_n_s2_per_m2,
        )?;
        Ok(())
    }

    /// The friction force at `velocity` (zero at rest: static friction is resolved by the
    /// integrator against the net applied force).
    #[inline]
    #[must_use]
    pub fn force_n(&self, velocity: f64) -> f64 {
        if velocity > 0.0 {
            self.sliding_force_n(velocity, 1.0)
        } else if velocity < 0.0 {
            self.sliding_force_n(velocity, -1.0)
        } else {
            0.0
        }
    }

    /// The friction a *compensator* should cancel at an *estimated* velocity: as
    /// [`Self::force_n`], but with the Coulomb term ramped linearly through
    /// `±band_m_s` so that estimation noise around zero velocity does not toggle a full
    /// Coulomb force on and off.
    #[inline]
    #[must_use]
    pub fn compensation_force_n(&self, velocity_estimate: f64, band_m_s: f64) -> f64 {
        let direction = if velocity_estimate >= 0.0 { 1.0 } else { -1.0 };
        let ramp = (velocity_estimate.abs() / band_m_s).min(1.0);
        let sliding = self.sliding_force_n(velocity_estimate, direction);
        let coulomb = direction * self.static_limit_n(direction);
        sliding - coulomb * (1.0 - ramp)
    }

    /// The friction while sliding in `direction` (±1) at `velocity`; continuous in `velocity`
    /// for a fixed direction so the integrator can evaluate it across a sub-step.
    #[inline]
    #[must_use]
    pub fn sliding_force_n(&self, velocity: f64, direction: f64) -> f64 {
        let (coulomb, viscous) = if direction > 0.0 {
            (self.coulomb_positive_n, self.viscous_positive_n_s_per_m)
        } else {
            (self.coulomb_negative_n, self.viscous_negative_n_s_per_m)
        };
        direction * coulomb
            + (viscous + self.linear_head_loss_n_s_per_m) * velocity
            + self.singular_head_loss_n_s2_per_m2 * velocity * velocity.abs()
    }

    /// The static friction limit against motion in `direction` (±1).
    #[inline]
    #[must_use]
    pub fn static_limit_n(&self, direction: f64) -> f64 {
        if direction > 0.0 {
            self.coulomb_positive_n
        } else {
            self.coulomb_negative_n
        }
    }
}

impl Default for FrictionModel {
    fn default() -> Self {
        Self::NONE
    }
}

/// The actuator's mechanics (Eq. 2.7 and 2.10), in the joint's own coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ActuatorKind {
    /// A linear actuator: `M q̈ = K_t I_a − f_load` (Eq. 2.7); position in m.
    Linear {
        /// Moving mass `M` (kg).
        mass_kg: f64,
        /// Force constant `K_t` (N/A).
        force_constant_n_per_a: f64,
    },
    /// A geared rotary actuator: `G_r J G_r θ̈ = G_r K_t I_a − τ_load` (Eq. 2.10); angle in rad
    /// at the output shaft.
    GearedRotary {
        /// Rotor inertia `J` (kg·m²).
        rotor_inertia_kg_m2: f64,
        /// Motor torque constant `K_t` (N·m/A).
        torque_constant_nm_per_a: f64,
        /// Gear ratio `G_r` (motor turns per output turn).
        gear_ratio: f64,
    },
}

impl ActuatorKind {
    /// The inertia seen at the joint: `M`, or `G_r² J` (Eq. 2.10).
    #[must_use]
    pub fn joint_inertia(&self) -> f64 {
        match *self {
            ActuatorKind::Linear { mass_kg, .. } => mass_kg,
            ActuatorKind::GearedRotary {
                rotor_inertia_kg_m2,
                gear_ratio,
                ..
            } => gear_ratio * rotor_inertia_kg_m2 * gear_ratio,
        }
    }

    /// The force (torque) per ampere at the joint: `K_t`, or `G_r K_t` (Eq. 2.10).
    #[must_use]
    pub fn joint_force_constant(&self) -> f64 {
        match *self {
            ActuatorKind::Linear {
                force_constant_n_per_a,
                ..
            } => force_constant_n_per_a,
            ActuatorKind::GearedRotary {
                torque_constant_nm_per_a,
                gear_ratio,
                ..
            } => gear_ratio * torque_constant_nm_per_a,
        }
    }

    fn validate(&self) -> Result<(), DesignError> {
        match *self {
            ActuatorKind::Linear {
                mass_kg,
                force_constant_n_per_a,
            } => {
                positive("mass_kg", mass_kg)?;
                positive("force_constant_n_per_a", force_constant_n_per_a)?;
            }
            ActuatorKind::GearedRotary {
                rotor_inertia_kg_m2,
                torque_constant_nm_per_a,
                gear_ratio,
            } => {
                positive("rotor_inertia_kg_m2", rotor_inertia_kg_m2)?;
                positive("torque_constant_nm_per_a", torque_constant_nm_per_a)?;
                positive("gear_ratio", gear_ratio)?;
            }
        }
        Ok(())
    }
}

/// Gravity acting on the joint (`f_g` of Eq. 2.8, `τ_g` of Eq. 2.10).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GravityLoad {
    /// A constant load, e.g. a vertical linear axis carrying `m·g`.
    Constant {
        /// The load against positive motion (N or N·m).
        load: f64,
    },
    /// A pendulum link: `τ_g = m g l · sin(θ)` with θ from the hanging position.
    Pendulum {
        /// `m g l` (N·m).
        peak_torque_nm: f64,
    },
}

impl GravityLoad {
    /// The gravity force on the load at `position` (N, or N·m for a rotary joint).
    #[inline]
    #[must_use]
    pub fn load(&self, position: f64) -> f64 {
        match *self {
            GravityLoad::Constant { load } => load,
            GravityLoad::Pendulum { peak_torque_nm } => peak_torque_nm * position.sin(),
        }
    }
}

impl Default for GravityLoad {
    fn default() -> Self {
        GravityLoad::Constant { load: 0.0 }
    }
}

/// How the true plant differs from the nominal model (Eq. 2.18–2.19): `M = M_n + ΔM`,
/// `K_t = K_tn + ΔK_t`. The resulting fluctuation force (Eq. 2.21) is part of the disturbance.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParameterVariation {
    /// `ΔM` at the joint (kg or kg·m²).
    pub inertia_delta: f64,
    /// `ΔK_t` at the joint (N/A or N·m/A).
    pub force_constant_delta: f64,
}

/// Everything that defines a simulated actuator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    /// The nominal mechanics, as a controller knows them.
    pub kind: ActuatorKind,
    /// How the true plant deviates from `kind`.
    #[serde(default)]
    pub variation: ParameterVariation,
    /// Current-loop total time constant `T_e'` (Eq. 2.2–2.3), s; 0 for an ideal current loop
    /// (Eq. 2.4).
    #[serde(default)]
    pub current_time_constant_s: f64,
    /// Friction and transmission losses.
    #[serde(default)]
    pub friction: FrictionModel,
    /// Gravity.
    #[serde(default)]
    pub gravity: GravityLoad,
}

impl ActuatorParams {
    /// A frictionless linear actuator with ideal current loop and no parameter variation.
    #[must_use]
    pub fn linear(mass_kg: f64, force_constant_n_per_a: f64) -> Self {
        Self {
            kind: ActuatorKind::Linear {
                mass_kg,
                force_constant_n_per_a,
            },
            variation: ParameterVariation::default(),
            current_time_constant_s: 0.0,
            friction: FrictionModel::NONE,
            gravity: GravityLoad::default(),
        }
    }

    /// The nominal plant a controller should be built with.
    #[must_use]
    pub fn nominal(&self) -> NominalPlant {
        NominalPlant {
            inertia_kg: self.kind.joint_inertia(),
            force_constant_n_per_a: self.kind.joint_force_constant(),
        }
    }

    /// The true joint inertia `M = M_n + ΔM`.
    #[must_use]
    pub fn actual_inertia(&self) -> f64 {
        self.kind.joint_inertia() + self.variation.inertia_delta
    }

    /// The true force constant `K_t = K_tn + ΔK_t`.
    #[must_use]
    pub fn actual_force_constant(&self) -> f64 {
        self.kind.joint_force_constant() + self.variation.force_constant_delta
    }

    /// Validates every field, naming the first one at fault.
    ///
    /// # Errors
    /// [`DesignError`] for a non-physical value, including a variation that makes the true
    /// inertia or force constant non-positive.
    pub fn validate(&self) -> Result<(), DesignError> {
        self.kind.validate()?;
        finite("variation.inertia_delta", self.variation.inertia_delta)?;
        finite(
            "variation.force_constant_delta",
            self.variation.force_constant_delta,
        )?;
        positive(
            "variation.inertia_delta (true inertia)",
            self.actual_inertia(),
        )?;
        positive(
            "variation.force_constant_delta (true force constant)",
            self.actual_force_constant(),
        )?;
        non_negative("current_time_constant_s", self.current_time_constant_s)?;
        self.friction.validate()?;
        match self.gravity {
            GravityLoad::Constant { load } => finite("gravity.load", load)?,
            GravityLoad::Pendulum { peak_torque_nm } => {
                finite("gravity.peak_torque_nm", peak_torque_nm)?
            }
        };
        Ok(())
    }
}

/// What the controller believes about the actuator: nominal inertia `M_n` and force (torque)
/// constant `K_tn` (Eq. 2.18–2.19).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalPlant {
    /// Nominal mass `M_n` (kg, or kg·m² for a rotary joint).
    pub inertia_kg: f64,
    /// Nominal force constant `K_tn` (N/A, or N·m/A for a rotary joint).
    pub force_constant_n_per_a: f64,
}

impl NominalPlant {
    /// The actuator of Table 2.1 and Table 4.3 (upper half): `M_n = 0.5 kg`, `K_tn = 33 N/A`.
    pub const TABLE_2_1: NominalPlant = NominalPlant {
        inertia_kg: 0.5,
        force_constant_n_per_a: 33.0,
    };

    /// Validates both values.
    ///
    /// # Errors
    /// [`DesignError`] naming the first non-positive or non-finite field.
    pub fn validate(&self) -> Result<(), DesignError> {
        positive("inertia_kg", self.inertia_kg)?;
        positive("force_constant_n_per_a", self.force_constant_n_per_a)?;
        Ok(())
    }
}
