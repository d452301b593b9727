//! Wave variables (the scattering transformation; Anderson & Spong 1989, Niemeyer & Slotine
//! 1991/2004; research note §2): a channel that is passive for any constant delay, at the price
//! of transparency. Not in the thesis, whose bilateral control runs without a network.
//!
//! With wave impedance `b` (N·s/m), velocity `ẋ` and force `F`, the master sends the forward wave
//! `u` and the slave the returning wave `v`:
//!
//! ```text
//!   master (velocity in, force out):   u_m = √(2b) ẋ_m − v_m        F_m = b ẋ_m − √(2b) v_m
//!   slave  (force in, velocity out):   ẋ_sd = (√(2b) u_s − F_s)/b   v_s = u_s − √(2/b) F_s
//!   power:  F ẋ = (u² − v²)/2,  channel u_s(t) = u_m(t − T₁),  v_m(t) = v_s(t − T₂)
//! ```
//!
//! The channel stores `½∫u² + ½∫v² ≥ 0` over its delays, so it generates no energy whatever the
//! constant delays are. Here, on acceleration-controlled devices (DOB, thesis ch. 2):
//! - the **master** renders the wave force through force control: `q̈_ref = K_f (f_m − β F_m)`,
//!   with `f_m` the hand force its RFOB estimates and `ẋ_m/α` the velocity it puts into the
//!   channel (position scaling α: `q_m = α q_s`);
//! - the **slave** servos to the wave's velocity command: `x_sd` integrates `ẋ_sd`, and
//!   `q̈_ref = K_v (ẋ_sd − ẋ_s) + K_p (x_sd − q_s)` (Table 4.3's gains), with `F_s = −f_s`, the
//!   force the environment resists with (the RFOB reports the force on the slave);
//! - a **passive wave filter** on each received wave: the first-order low-pass of the note in
//!   Tustin form, `y_k = [(2 − λT) y_{k−1} + λT (x_k + x_{k−1})]/(2 + λT)`, whose gain is at most 1
//!   at every frequency, so it only removes energy. It damps the reflections a delayed wave
//!   channel rings with and the steps a jittery arrival pattern makes;
//! - **drift correction**: velocity waves integrate errors, so `x_sd` drifts from the master's
//!   position. The slave pulls `x_sd` towards the master's received (delayed) position `q_m/α`
//!   at `drift_rad_s`. This is a bounded, slow correction (AeroTechLab's approach, note §2.4)
//!   that trades strict passivity for no drift; at 0 the channel is the pure wave channel;
//! - a **lost or late wave**: the receiver keeps the newest wave it has, as it keeps the newest
//!   sample (holding a wave can inject energy, note §2.4: the filter and the passivity observer
//!   that runs beside every method see it).
//!
//! What is sent: each station's sample carries its outgoing wave in `Sample::wave`, beside the
//! usual position, velocity and force (the drift correction uses the master's position).

use crate::error::{DesignError, positive};

/// Wave-variable parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveParams {
    /// Wave impedance `b` (N·s/m): at one-way delay `T` a wave channel feels like a spring of
    /// about `b/T` and a mass of about `b·T` (note §2.3).
    pub impedance_n_s_m: f64,
    /// Cut-off `λ` of the passive wave filter (rad/s).
    pub filter_rad_s: f64,
    /// Drift correction bandwidth (rad/s); 0 for none.
    pub drift_rad_s: f64,
}

impl WaveParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// A non-positive impedance or filter cut-off, or a negative drift bandwidth.
    pub fn validate(&self) -> Result<(), DesignError> {
        positive("impedance_n_s_m", self.impedance_n_s_m)?;
        positive("filter_rad_s", self.filter_rad_s)?;
        if !(self.drift_rad_s.is_finite() && self.drift_rad_s >= 0.0) {
            return Err(DesignError::NotPositive {
                field: "drift_rad_s",
                value: self.drift_rad_s,
            });
        }
        Ok(())
    }
}

/// The passive first-order wave filter (module docs), Tustin form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveFilter {
    a: f64,
    c: f64,
    x_prev: f64,
    y: f64,
}

impl WaveFilter {
    /// A filter of cut-off `lambda_rad_s` sampled every `period_s`.
    #[must_use]
    pub fn new(lambda_rad_s: f64, period_s: f64) -> Self {
        let lt = lambda_rad_s * period_s;
        Self {
            a: (2.0 - lt) / (2.0 + lt),
            c: lt / (2.0 + lt),
            x_prev: 0.0,
            y: 0.0,
        }
    }

    /// Filters one sample.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        self.y = self.a * self.y + self.c * (x + self.x_prev);
        self.x_prev = x;
        self.y
    }

    /// Forgets the past.
    pub fn reset(&mut self) {
        self.x_prev = 0.0;
        self.y = 0.0;
    }
}

/// The master's end of a wave channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveMaster {
    params: WaveParams,
    filter: WaveFilter,
}

/// What the master's end computed this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterWave {
    /// The forward wave to send, `u_m`.
    pub forward: f64,
    /// The force the channel puts on the master's motion, in slave units, `F_m` (N).
    pub force_n: f64,
    /// The power entering the channel at this end, `F_m ẋ_m = (u_m² − v_m²)/2` (W).
    pub power_w: f64,
}

impl WaveMaster {
    /// A master end sampled every `period_s`.
    ///
    /// # Errors
    /// Refused parameters.
    pub fn new(params: WaveParams, period_s: f64) -> Result<Self, DesignError> {
        params.validate()?;
        positive("period_s", period_s)?;
        Ok(Self {
            params,
            filter: WaveFilter::new(params.filter_rad_s, period_s),
        })
    }

    /// One period: the master's velocity in slave units (`ẋ_m/α`) and the newest returning
    /// wave received, scaled by `gain` in `[0, 1]` (the re-alignment ramp: a wave scaled down
    /// carries less energy).
    #[inline]
    pub fn step(&mut self, velocity_m_s: f64, returning: f64, gain: f64) -> MasterWave {
        let b = self.params.impedance_n_s_m;
        let v = self.filter.step(returning * gain.clamp(0.0, 1.0));
        let force_n = b * velocity_m_s - (2.0 * b).sqrt() * v;
        MasterWave {
            forward: (2.0 * b).sqrt() * velocity_m_s - v,
            force_n,
            power_w: force_n * velocity_m_s,
        }
    }

    /// Forgets the received waves (a new session or a re-alignment).
    pub fn reset(&mut self) {
        self.filter.reset();
    }
}

/// The slave's end of a wave channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveSlave {
    params: WaveParams,
    filter: WaveFilter,
    period_s: f64,
    desired_position_m: Option<f64>,
}

/// What the slave's end computed this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveWave {
    /// The returning wave to send, `v_s`.
    pub returning: f64,
    /// The commanded velocity `ẋ_sd` (m/s).
    pub velocity_m_s: f64,
    /// The commanded position `x_sd`, its integral with drift correction (m).
    pub position_m: f64,
    /// The power entering the channel at this end, `−F_s ẋ_sd = (v_s² − u_s²)/2` (W): the drift
    /// correction moves `x_sd` outside it.
    pub power_w: f64,
}

impl WaveSlave {
    /// A slave end sampled every `period_s`.
    ///
    /// # Errors
    /// Refused parameters.
    pub fn new(params: WaveParams, period_s: f64) -> Result<Self, DesignError> {
        params.validate()?;
        positive("period_s", period_s)?;
        Ok(Self {
            params,
            filter: WaveFilter::new(params.filter_rad_s, period_s),
            period_s,
            desired_position_m: None,
        })
    }

    /// One period: the newest forward wave and the force the environment resists with `F_s`
    /// (N), both scaled by `gain` in `[0, 1]`, the slave's own position (where `x_sd` starts)
    /// and the master's received position in slave units (the drift correction's target).
    ///
    /// `gain` is the re-alignment ramp. Scaling the wave alone would leave `ẋ_sd = −F_s/b` at
    /// `gain = 0`: a slave grasping an object when the channel restarts would back off it at
    /// `F_s/b` (46 mm/s for 0.92 N at b = 20 N·s/m) until the force is gone. Scaled together,
    /// at 0 the slave end commands no motion and returns no force: the slave's servo holds it
    /// where the hold left it while the channel re-engages, and the channel sees `g F_s`, the
    /// rest of the force being borne by that servo.
    #[inline]
    pub fn step(
        &mut self,
        forward: f64,
        gain: f64,
        resisting_force_n: f64,
        position_m: f64,
        master_position_m: f64,
    ) -> SlaveWave {
        let b = self.params.impedance_n_s_m;
        let gain = gain.clamp(0.0, 1.0);
        let u = self.filter.step(forward * gain);
        let resisting_force_n = resisting_force_n * gain;
        let velocity = ((2.0 * b).sqrt() * u - resisting_force_n) / b;
        let x = self.desired_position_m.get_or_insert(position_m);
        let drift = (self.params.drift_rad_s * self.period_s).min(1.0);
        *x += self.period_s * velocity + drift * (master_position_m - *x);
        SlaveWave {
            returning: u - (2.0 / b).sqrt() * resisting_force_n,
            velocity_m_s: velocity,
            position_m: *x,
            power_w: -resisting_force_n * velocity,
        }
    }

    /// Forgets the received waves and the commanded position (it restarts where the slave is).
    pub fn reset(&mut self) {
        self.filter.reset();
        self.desired_position_m = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 1e-4;

    fn params(drift_rad_s: f64) -> WaveParams {
        WaveParams {
            impedance_n_s_m: 20.0,
            filter_rad_s: 2_000.0,
            drift_rad_s,
        }
    }

    #[test]
    fn the_wave_filter_passes_dc_and_never_amplifies() {
        let mut f = WaveFilter::new(2_000.0, T);
        let mut y = 0.0;
        for _ in 0..20_000 {
            y = f.step(1.0);
        }
        assert!((y - 1.0).abs() < 1e-9, "unit DC gain: {y}");
        // Gain ≤ 1 at every frequency: the steady sinusoid's amplitude never exceeds the input's.
        for hz in [1.0, 100.0, 1_000.0, 4_999.0] {
            let mut f = WaveFilter::new(2_000.0, T);
            let mut peak = 0.0_f64;
            for k in 0..200_000 {
                let x = (2.0 * std::f64::consts::PI * hz * k as f64 * T).sin();
                let y = f.step(x);
                if k > 100_000 {
                    peak = peak.max(y.abs());
                }
            }
            assert!(peak <= 1.0 + 1e-9, "{hz} Hz: gain {peak}");
        }
    }

    #[test]
    fn a_slave_end_restarting_at_zero_gain_holds_whatever_the_force() {
        // Grasping with 0.92 N when the channel restarts: at gain 0 no motion is commanded and
        // no force is returned; at gain 1 the force drives the commanded velocity, −F_s/b with
        // no incoming wave (Eq. of the module docs).
        let mut s = WaveSlave::new(params(0.0), T).unwrap();
        let held = s.step(0.3, 0.0, 0.92, 387e-6, 387e-6);
        assert_eq!(
            (held.velocity_m_s, held.returning, held.position_m),
            (0.0, 0.0, 387e-6)
        );
        let mut s = WaveSlave::new(params(0.0), T).unwrap();
        let engaged = s.step(0.0, 1.0, 0.92, 387e-6, 387e-6);
        assert!(
            (engaged.velocity_m_s + 0.92 / 20.0).abs() < 1e-12,
            "{engaged:?}"
        );
    }

    /// A master and a slave joined by a channel of `delay` periods each way, the master moved
    /// at `velocity(k)`, the slave an ideal velocity servo against a Kelvin–Voigt object of
    /// `k_e` N/m and `c_e` N·s/m from `x = 0`; every `lose`-th forward wave is lost (the slave
    /// holds the one before). Returns the channel's energy balance after each period, the
    /// forces at both ends, and the commanded slave position with the master's.
    fn channel(
        delay: usize,
        (k_e, c_e): (f64, f64),
        drift: f64,
        lose: usize,
        steps: usize,
        velocity: impl Fn(usize) -> f64,
    ) -> (Vec<f64>, (f64, f64), (f64, f64)) {
        let mut m = WaveMaster::new(params(drift), T).unwrap();
        let mut s = WaveSlave::new(params(drift), T).unwrap();
        let n = delay + 1;
        let (mut forward, mut back, mut positions) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let (mut x_m, mut x_s, mut v_s, mut held) = (0.0, 0.0, 0.0, 0.0);
        let mut energy = Vec::with_capacity(steps);
        let (mut e, mut ends) = (0.0, (0.0, 0.0));
        for k in 0..steps {
            let v_m = velocity(k);
            x_m += v_m * T;
            let i = k % n;
            let mw = m.step(v_m, back[i], 1.0);
            if lose == 0 || k % lose != 0 {
                held = forward[i];
            }
            let f_s = if x_s > 0.0 {
                k_e * x_s + c_e * v_s
            } else {
                c_e * v_s
            };
            let sw = s.step(held, 1.0, f_s, x_s, positions[i]);
            forward[i] = mw.forward;
            back[i] = sw.returning;
            positions[i] = x_m;
            (x_s, v_s) = (sw.position_m, sw.velocity_m_s);
            // Energy into the channel at the master, minus what it delivered at the slave.
            e += T * (mw.force_n * v_m - f_s * sw.velocity_m_s);
            energy.push(e);
            ends = (mw.force_n, f_s);
        }
        (energy, ends, (x_s, x_m))
    }

    #[test]
    fn at_rest_in_contact_the_master_feels_the_slaves_force() {
        // Push 1 mm into a 500 N/m object (damped at half the wave impedance, so that the
        // waves do not ring for long), then hold: the channel settles with F_m = F_s.
        let (_, (f_m, f_s), _) = channel(500, (500.0, 10.0), 0.0, 0, 100_000, |k| {
            if k < 10_000 { 1e-1 } else { 0.0 }
        });
        assert!(f_s > 0.1, "in contact: {f_s}");
        assert!(
            (f_m - f_s).abs() < 1e-3 * f_s,
            "F_m {f_m} against F_s {f_s}"
        );
    }

    #[test]
    fn a_delayed_wave_channel_generates_no_energy() {
        // 0, 10 and 50 ms each way, a master oscillating in and out of contact with a stiff
        // spring: the energy the channel delivered never exceeds what went in (with the
        // filters, the channel can only store or dissipate).
        for delay in [0, 100, 500] {
            let (energy, _, _) = channel(delay, (5_000.0, 0.0), 0.0, 0, 100_000, |k| {
                5e-3 * (2.0 * std::f64::consts::PI * 2.0 * k as f64 * T).cos()
            });
            let min = energy.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(min > -1e-9, "delay {delay}: channel energy fell to {min} J");
        }
    }

    #[test]
    fn drift_correction_pulls_the_slave_onto_the_master() {
        // A velocity channel keeps any offset it starts with: a slave that re-aligns 1 mm away
        // from the master stays 1 mm away without the correction, and comes onto the master
        // (at the correction's bandwidth) with it.
        let run = |drift| {
            let mut s = WaveSlave::new(params(drift), T).unwrap();
            let mut x = 0.0;
            for _ in 0..20_000 {
                x = s.step(0.0, 1.0, 0.0, 0.0, 1e-3).position_m;
            }
            x
        };
        assert_eq!(run(0.0), 0.0, "no correction: the offset stays");
        let corrected = run(5.0);
        // 2 s at 5 rad/s: e^-10 of the offset is left.
        assert!(
            (corrected - 1e-3).abs() < 1e-3 * 1e-4,
            "corrected to {corrected} m"
        );
    }
}
