//! An EHTS instrument (thesis §4.2, `control_core::ehts`) with an environment at its tip, as
//! the slave actuator driving its input syringe feels it: the tip's reaction scaled by `γ`
//! (Eq. 4.7, 4.19) plus the velocity head (Eq. 4.1). The losses go into the actuator's friction
//! ([`control_core::ehts::EhtsTransmission::losses`]), so static friction sticks exactly.

use control_core::ehts::EhtsTransmission;

use crate::environment::Environment;

/// An EHTS with an environment at its tip, seen from the input actuator.
#[derive(Debug, Clone, PartialEq)]
pub struct EhtsLoad<E> {
    transmission: EhtsTransmission,
    tip: E,
}

impl<E> EhtsLoad<E> {
    /// What the input actuator of `transmission` feels when its tip touches `tip`. Use it as
    /// the actuator's environment and put [`EhtsTransmission::losses`] into its friction.
    #[must_use]
    pub fn new(transmission: EhtsTransmission, tip: E) -> Self {
        Self { transmission, tip }
    }

    /// The environment at the tip.
    pub fn tip(&mut self) -> &mut E {
        &mut self.tip
    }
}

impl<E: Environment> Environment for EhtsLoad<E> {
    fn reaction_force(&mut self, position: f64, velocity: f64) -> f64 {
        let g = self.transmission.geometry.gamma();
        let tip_force = self.tip.reaction_force(g * position, g * velocity);
        g * tip_force + self.transmission.velocity_head_force_n(velocity)
    }
}
