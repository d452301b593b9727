//! The device a station controls, behind a trait so a hardware driver can replace the
//! simulated one (the `plant` crate's). The station's control period talks to nothing else.

/// A 1-DoF device: read the position sensor, write the current reference. Called once per
/// control period from the control loop: implementations must not allocate, lock or block.
pub trait Device {
    /// The position sensor now (m).
    fn read_position_m(&mut self) -> f64;
    /// Applies the current reference (A) until the next write.
    fn write_current_a(&mut self, current_a: f64);
    /// `elapsed_s` have passed since the last write, as the loop measured them (a late period
    /// is longer): a simulated device integrates its plant over them with the current written
    /// last, so that live loops sample it as irregularly as they would sample hardware.
    /// Hardware moves on its own: the default does nothing.
    fn elapse(&mut self, elapsed_s: f64) {
        let _ = elapsed_s;
    }
    /// The largest current the amplifier may be commanded (A); the station clamps to it.
    fn max_current_a(&self) -> f64;
    /// What only a simulation knows (true position, true contact force), for recordings and
    /// metrics. Hardware cannot know it and keeps this default: nothing.
    fn simulated_truth(&mut self) -> SimulatedTruth {
        SimulatedTruth::default()
    }
}

/// A simulated device's ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimulatedTruth {
    /// The true position (m), not the quantised sensor reading.
    pub position_m: Option<f64>,
    /// The true force the environment puts on the tip (N), at a slave.
    pub contact_force_n: Option<f64>,
}
