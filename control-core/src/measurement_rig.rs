//! The palpation measurement device's control (thesis §5.2.2 and §5.3.2): the VCM that pushes
//! the probe, under position control with a minimum-order DOB (Table 5.1), and the XYZ stage
//! that carries the specimen between measurement points (Eqs. 5.15–5.24, Table 5.7).
//!
//! # The stage
//!
//! Two linear actuators move X and Y; a rotary actuator turns a lead screw of pitch `l_z`
//! for Z (5.15): `[X Y Z] = [q_L1, q_L2, l_z/(2π) θ_R1]`, so the Jacobian is
//! `J = diag(1, 1, l_z/2π)` (5.18) and its inverse `diag(1, 1, 2π/l_z)` (5.19). Position
//! control runs in work space (Fig. 5-17(a)): `Q̈_ref = K_p (Q_cmd − Q) + K_v (Q̇_cmd − Q̇)`,
//! mapped to the joints by `q̈_ref = J⁻¹ Q̈_ref` and to forces by `f_ref = M q̈_ref` (5.20),
//! with each joint's DOB adding its disturbance estimate.
//!
//! Two values of Table 5.7 are read, not copied:
//! - `J_n` of the DCX22 is printed as 0.75 kg·m², which is ten million times a 22 mm motor's
//!   rotor (the catalogue's are around 1 g·cm²). It is read as 0.75 g·cm², at the motor, so
//!   the joint sees `G_r² J_n` = 3.3·10⁻⁵ kg·m² through the 21:1 gear.
//! - The table gives the DCX22 no torque constant; 15 mN·m/A (a DCX22's order of magnitude) is
//!   assumed. Under acceleration control with a matching plant it only scales the current.

use nalgebra::{Matrix3, Vector3};

use crate::actuator::NominalPlant;
use crate::actuator::{ActuatorKind, ActuatorParams};
use crate::control::{MotionCommand, PdGains, RobustPositionControl};
use crate::error::DesignError;
use crate::observer::{DisturbanceObserver, MinOrderDob};
use crate::period::SamplePeriod;

/// Table 5.1: the VCM's nominal model and the position controller that pushes the probe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeParams {
    /// `M_n` and `K_τn`.
    pub nominal: NominalPlant,
    /// `K_p` = 3600 s⁻², `K_v` = 120 s⁻¹ (critically damped).
    pub gains: PdGains,
    /// DOB cut-off `g_dob` (rad/s).
    pub g_dob_rad_s: f64,
    /// Pseudo-differentiation cut-off `g_pd` (rad/s).
    pub g_pd_rad_s: f64,
}

impl ProbeParams {
    /// Table 5.1.
    pub const TABLE_5_1: Self = Self {
        nominal: NominalPlant {
            inertia_kg: 0.03,
            force_constant_n_per_a: 0.56,
        },
        gains: PdGains {
            kp_per_s2: 3600.0,
            kv_per_s: 120.0,
        },
        g_dob_rad_s: 100.0,
        g_pd_rad_s: 200.0,
    };

    /// The VCM as a simulated plant: its nominal model, frictionless, ideal current loop.
    #[must_use]
    pub fn plant(&self) -> ActuatorParams {
        ActuatorParams::linear(self.nominal.inertia_kg, self.nominal.force_constant_n_per_a)
    }

    /// The probe's position controller at `period`.
    ///
    /// # Errors
    /// Invalid gains or nominal parameters.
    pub fn controller(
        &self,
        period: SamplePeriod,
    ) -> Result<RobustPositionControl<MinOrderDob>, DesignError> {
        let dob = MinOrderDob::new(self.nominal, self.g_dob_rad_s, self.g_pd_rad_s, period)?;
        RobustPositionControl::new(dob, self.gains, self.nominal)
    }
}

/// Table 5.7: the XYZ stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XyzStageParams {
    /// The Z stage's `l_z/2π` (m per rad of the screw).
    pub z_m_per_rad: f64,
    /// The joints' mechanics (L1, L2, R1), nominal = true in simulation.
    pub joints: [ActuatorParams; 3],
    /// Work-space PD gains (X, Y, Z).
    pub gains: [PdGains; 3],
    /// DOB cut-offs (rad/s).
    pub g_dob_rad_s: [f64; 3],
    /// Pseudo-differentiation cut-offs (rad/s).
    pub g_pd_rad_s: [f64; 3],
    /// Z travel `[L⁻_max, L⁺_max]` (m).
    pub z_travel_m: [f64; 2],
}

impl XyzStageParams {
    /// Table 5.7 (module docs for the DCX22's inertia and torque constant).
    #[must_use]
    pub fn table_5_7() -> Self {
        let linear = ActuatorParams::linear(0.4, 3.5);
        let rotary = ActuatorParams {
            kind: ActuatorKind::GearedRotary {
                rotor_inertia_kg_m2: 0.75e-7,
                torque_constant_nm_per_a: 15e-3,
                gear_ratio: 21.0,
            },
            ..linear
        };
        let gains = PdGains {
            kp_per_s2: 2500.0,
            kv_per_s: 100.0,
        };
        Self {
            z_m_per_rad: 0.5e-3 / (2.0 * std::f64::consts::PI),
            joints: [linear, linear, rotary],
            gains: [gains; 3],
            g_dob_rad_s: [100.0; 3],
            g_pd_rad_s: [200.0, 200.0, 100.0],
            z_travel_m: [-6.5e-3, 6.5e-3],
        }
    }

    /// The Jacobian `J` (5.18).
    #[must_use]
    pub fn jacobian(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, self.z_m_per_rad))
    }

    /// Its inverse (5.19).
    #[must_use]
    pub fn jacobian_inverse(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / self.z_m_per_rad))
    }

    /// Work space from joints (5.15): `[q_L1, q_L2, l_z/2π θ_R1]`.
    #[must_use]
    pub fn workspace_m(&self, joints: [f64; 3]) -> [f64; 3] {
        (self.jacobian() * Vector3::from(joints)).into()
    }

    /// Joints from work space: the inverse of 5.15.
    #[must_use]
    pub fn joints_for(&self, workspace_m: [f64; 3]) -> [f64; 3] {
        (self.jacobian_inverse() * Vector3::from(workspace_m)).into()
    }
}

/// The stage's position controller (module docs).
#[derive(Debug, Clone)]
pub struct XyzStageControl {
    params: XyzStageParams,
    dob: [MinOrderDob; 3],
    mass: Matrix3<f64>,
    force_constant: Vector3<f64>,
    current_a: [f64; 3],
}

impl XyzStageControl {
    /// The controller for `params` at `period`.
    ///
    /// # Errors
    /// Invalid gains or joint parameters.
    pub fn new(params: XyzStageParams, period: SamplePeriod) -> Result<Self, DesignError> {
        for i in 0..3 {
            params.joints[i].validate()?;
            params.gains[i].validate()?;
        }
        let [x, y, z] = [0, 1, 2].map(|i| {
            MinOrderDob::new(
                params.joints[i].nominal(),
                params.g_dob_rad_s[i],
                params.g_pd_rad_s[i],
                period,
            )
        });
        let dob = [x?, y?, z?];
        let nominal = params.joints.map(|j| j.nominal());
        Ok(Self {
            params,
            dob,
            // M (5.22).
            mass: Matrix3::from_diagonal(&Vector3::from(nominal.map(|n| n.inertia_kg))),
            force_constant: Vector3::from(nominal.map(|n| n.force_constant_n_per_a)),
            current_a: [0.0; 3],
        })
    }

    /// The parameters.
    #[must_use]
    pub fn params(&self) -> &XyzStageParams {
        &self.params
    }

    /// Starts from rest at the measured `joints` (no observer transient).
    pub fn reset(&mut self, joints: [f64; 3]) {
        for (dob, q) in self.dob.iter_mut().zip(joints) {
            dob.reset(0.0, q);
        }
        self.current_a = [0.0; 3];
    }

    /// One period: the measured joints in, the joint currents out, tracking the work-space
    /// `target_m` moving at `target_m_s` (Z clamped to the stage's travel). Never allocates.
    pub fn step(&mut self, joints: [f64; 3], target_m: [f64; 3], target_m_s: [f64; 3]) -> [f64; 3] {
        let mut joint_velocity = Vector3::zeros();
        let mut disturbance = Vector3::zeros();
        for i in 0..3 {
            let est = self.dob[i].update(self.current_a[i], joints[i]);
            joint_velocity[i] = est.velocity_m_s;
            disturbance[i] = est.disturbance_n;
        }
        let jac = self.params.jacobian();
        let q = jac * Vector3::from(joints);
        let q_dot = jac * joint_velocity;
        let [z_lo, z_hi] = self.params.z_travel_m;
        let target = Vector3::new(target_m[0], target_m[1], target_m[2].clamp(z_lo, z_hi));
        let mut acc_ref = Vector3::zeros();
        for i in 0..3 {
            let command = MotionCommand {
                position_m: target[i],
                velocity_m_s: target_m_s[i],
                acceleration_m_s2: 0.0,
            };
            acc_ref[i] = self.params.gains[i].acceleration_reference(command, q[i], q_dot[i]);
        }
        // 5.19–5.20 and the DOBs' compensation.
        let force = self.mass * (self.params.jacobian_inverse() * acc_ref) + disturbance;
        let current = force.component_div(&self.force_constant);
        self.current_a = current.into();
        self.current_a
    }

    /// Tells the observers the currents actually applied (after the station's clamp).
    pub fn applied(&mut self, current_a: [f64; 3]) {
        self.current_a = current_a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_jacobian_and_its_inverse_are_5_18_and_5_19() {
        let p = XyzStageParams::table_5_7();
        let eye = p.jacobian() * p.jacobian_inverse();
        assert!((eye - Matrix3::identity()).abs().max() < 1e-12);
        // One turn of the screw is 0.5 mm of Z.
        let w = p.workspace_m([1e-3, 2e-3, 2.0 * std::f64::consts::PI]);
        assert!((w[2] - 0.5e-3).abs() < 1e-15 && w[0] == 1e-3 && w[1] == 2e-3);
        let back = p.joints_for(w);
        assert!((back[2] - 2.0 * std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn the_probe_controller_is_table_5_1() {
        let p = ProbeParams::TABLE_5_1;
        assert_eq!(p.gains, PdGains::critically_damped(3600.0).unwrap());
        assert!(p.controller(SamplePeriod::THESIS).is_ok());
    }
}
