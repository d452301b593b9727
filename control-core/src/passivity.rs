//! The time-domain passivity approach (TDPA) on a networked teleoperator, one port per station
//! (Ryu, Kwon & Hannaford 2004; Artigas et al. 2010 for its distributed network form; research
//! note §1.2). Not in the thesis, whose bilateral control runs without a network.
//!
//! The two-port watched is everything between the operator's hand and the environment: master
//! device, law, network, slave device. Its port power at each station is `P = f̂ · v` with the
//! RFOB's external force estimate `f̂` and the DOB velocity `v`: positive when the hand (or the
//! environment) pushes energy in. Each port splits its energy into what entered and what left,
//!
//! ```text
//!   E_in(k)  = Σ T·max(P, 0)        E_out(k) = Σ T·max(−P, 0)
//! ```
//!
//! sends `E_in` in every sample (`energy_j`), and observes the energy balance of the flow
//! towards itself with the peer's newest `E_in`:
//!
//! ```text
//!   W(k) = E_in,peer(k − d) − E_out(k) + E_pc(k)
//! ```
//!
//! `W < 0` means the channel has delivered more energy at this port than the peer ever put in:
//! it is generating energy, the signature of delay-induced instability. The passivity
//! controller, when switched on, dissipates exactly that deficit this period with a damping
//! force `f_pc = −α v`, `α = −W / (T v²)` (bounded by `max_damping_n_s_m`), and counts what it
//! dissipated in `E_pc`. Because `E_in` only grows, a delayed, lost or reordered energy packet
//! only makes `W` smaller (conservative): the observer keeps the largest `E_in,peer` seen.
//!
//! The observed two-port contains the devices' kinetic energy and the local controllers, which
//! may store energy: the observer is conservative, never optimistic.

use crate::error::{DesignError, positive};

/// One station's port of the TDPA.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdpaPort {
    period_s: f64,
    max_damping_n_s_m: f64,
    controller_on: bool,
    energy_in_j: f64,
    energy_out_j: f64,
    dissipated_j: f64,
    peer_energy_in_j: f64,
}

/// One period's TDPA result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdpaOutput {
    /// The observer `W` after this period's control (J).
    pub observer_j: f64,
    /// The damping the controller applies this period (N·s/m; 0 when off or passive).
    pub damping_n_s_m: f64,
    /// The damping force to add to the actuation (N).
    pub force_n: f64,
}

impl TdpaPort {
    /// A port sampled nominally every `period_s`, with the passivity controller on or off and its damping
    /// bounded by `max_damping_n_s_m` (a bound keeps a near-zero velocity from demanding an
    /// unbounded force).
    ///
    /// # Errors
    /// A non-positive period or bound.
    pub fn new(
        period_s: f64,
        controller_on: bool,
        max_damping_n_s_m: f64,
    ) -> Result<Self, DesignError> {
        Ok(Self {
            period_s: positive("period_s", period_s)?,
            max_damping_n_s_m: positive("max_damping_n_s_m", max_damping_n_s_m)?,
            controller_on,
            energy_in_j: 0.0,
            energy_out_j: 0.0,
            dissipated_j: 0.0,
            peer_energy_in_j: 0.0,
        })
    }

    /// Bounds the controller's damping for a device of nominal inertia `inertia_kg`: a damping
    /// `b` applied over a period `T` scales the velocity by `1 − bT/M`, which overshoots past
    /// zero (and for `bT/M > 2` grows) once `b > M/T`. The bound becomes `min(b_max, M/T)`:
    /// 300 N·s/m for Table 4.3's 0.03 kg slave VCM at 10 kHz.
    pub fn bound_damping_for_inertia(&mut self, inertia_kg: f64) {
        if inertia_kg.is_finite() && inertia_kg > 0.0 {
            self.max_damping_n_s_m = self.max_damping_n_s_m.min(inertia_kg / self.period_s);
        }
    }

    /// The largest damping the controller may apply (N·s/m).
    #[must_use]
    pub fn max_damping_n_s_m(&self) -> f64 {
        self.max_damping_n_s_m
    }

    /// Energy that entered at this port so far (J): what the sample carries to the peer.
    #[must_use]
    pub fn energy_in_j(&self) -> f64 {
        self.energy_in_j
    }

    /// The nominal sampling period (s).
    #[must_use]
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Whether the passivity controller acts.
    #[must_use]
    pub fn controller_on(&self) -> bool {
        self.controller_on
    }

    /// Forgets the peer's energy (a new session with a restarted peer, whose counters start
    /// again from zero) and this port's, so both count from the same moment.
    pub fn reset(&mut self) {
        self.energy_in_j = 0.0;
        self.energy_out_j = 0.0;
        self.dissipated_j = 0.0;
        self.peer_energy_in_j = 0.0;
    }

    /// One period of `period_s` — the *measured* period in a live loop, whose late periods
    /// carry more energy; a non-positive or non-finite value falls back to the nominal period —
    /// with the port's force estimate and velocity, and the newest `E_in` received from the
    /// peer (if any arrived). Non-finite inputs are ignored (the supervisor faults on them).
    #[inline]
    pub fn step(
        &mut self,
        force_n: f64,
        velocity_m_s: f64,
        peer_energy_in_j: Option<f64>,
        period_s: f64,
    ) -> TdpaOutput {
        let dt = if period_s.is_finite() && period_s > 0.0 {
            period_s
        } else {
            self.period_s
        };
        if let Some(e) = peer_energy_in_j.filter(|e| e.is_finite()) {
            self.peer_energy_in_j = self.peer_energy_in_j.max(e);
        }
        let power_w = force_n * velocity_m_s;
        if power_w.is_finite() {
            if power_w >= 0.0 {
                self.energy_in_j += power_w * dt;
            } else {
                self.energy_out_j -= power_w * dt;
            }
        }
        let mut observer_j = self.peer_energy_in_j - self.energy_out_j + self.dissipated_j;
        let v2 = velocity_m_s * velocity_m_s;
        let mut damping = 0.0;
        if self.controller_on && observer_j < 0.0 && v2 > 0.0 && v2.is_finite() {
            damping = (-observer_j / (dt * v2)).min(self.max_damping_n_s_m);
            let dissipated = damping * v2 * dt;
            self.dissipated_j += dissipated;
            observer_j += dissipated;
        }
        TdpaOutput {
            observer_j,
            damping_n_s_m: damping,
            force_n: -damping * velocity_m_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 1e-4;

    #[test]
    fn the_damping_bound_keeps_the_damped_velocity_from_overshooting() {
        // 500 N·s/m on a 0.03 kg device at 10 kHz would scale its velocity by 1 − 1.67 per
        // period; the bound is M/T = 300 N·s/m (velocity to zero in one period, no further).
        let mut port = TdpaPort::new(1e-4, true, 500.0).unwrap();
        port.bound_damping_for_inertia(0.03);
        assert!((port.max_damping_n_s_m() - 300.0).abs() < 1e-9);
        let mut heavy = TdpaPort::new(1e-4, true, 50.0).unwrap();
        heavy.bound_damping_for_inertia(0.5);
        assert_eq!(heavy.max_damping_n_s_m(), 50.0, "a smaller bound stays");
        heavy.bound_damping_for_inertia(f64::NAN);
        assert_eq!(heavy.max_damping_n_s_m(), 50.0, "no inertia, no change");
    }

    #[test]
    fn energy_in_integrates_positive_power_exactly() {
        let mut p = TdpaPort::new(T, false, 100.0).unwrap();
        for _ in 0..10_000 {
            p.step(2.0, 0.01, None, T);
        }
        // 1 s of 0.02 W.
        assert!(
            (p.energy_in_j() - 0.02).abs() < 1e-12,
            "{}",
            p.energy_in_j()
        );
        let out = p.step(-1.0, 0.01, None, T);
        assert!(
            (p.energy_in_j() - 0.02).abs() < 1e-12,
            "output power is not input"
        );
        assert!(
            (out.observer_j + 1e-6).abs() < 1e-15,
            "W = 0 − 1e-6 J: {out:?}"
        );
    }

    #[test]
    fn a_lossless_channel_observes_zero_and_delay_only_lowers_it() {
        // The master puts power in; the slave port delivers the same power out, received
        // `d` periods late: W at the slave = E_in,m(k−d) − E_out,s(k) ≤ 0, equal to −d·T·P.
        let (mut m, mut s) = (
            TdpaPort::new(T, false, 100.0).unwrap(),
            TdpaPort::new(T, false, 100.0).unwrap(),
        );
        let d = 50;
        let mut sent = std::collections::VecDeque::new();
        let mut w = 0.0;
        for _ in 0..1_000 {
            m.step(1.0, 0.01, None, T);
            sent.push_back(m.energy_in_j());
            let received = (sent.len() > d).then(|| sent.pop_front().unwrap());
            w = s.step(-1.0, 0.01, received, T).observer_j;
        }
        assert!((w + d as f64 * T * 0.01).abs() < 1e-12, "W = {w}");
    }

    #[test]
    fn the_controller_dissipates_exactly_the_deficit_within_its_bound() {
        let mut p = TdpaPort::new(T, true, 1e6).unwrap();
        // The port delivers 1 W with no peer input: the deficit T·1 W is dissipated each period.
        let out = p.step(-100.0, 0.01, Some(0.0), T);
        assert!(out.observer_j.abs() < 1e-15, "{out:?}");
        // α = −W/(T v²) = 1e-4 / (1e-4 · 1e-4) = 1e4 N·s/m; f = −α v = −100 N.
        assert!((out.damping_n_s_m - 1e4).abs() < 1e-6, "{out:?}");
        assert!((out.force_n + 100.0).abs() < 1e-9, "{out:?}");
        // Bounded: with a 10 N·s/m bound the deficit is only partly removed.
        let mut bounded = TdpaPort::new(T, true, 10.0).unwrap();
        let out = bounded.step(-100.0, 0.01, Some(0.0), T);
        assert_eq!(out.damping_n_s_m, 10.0);
        assert!(out.observer_j < 0.0);
        // Off: observes, never acts.
        let mut off = TdpaPort::new(T, false, 10.0).unwrap();
        let out = off.step(-100.0, 0.01, Some(0.0), T);
        assert_eq!((out.damping_n_s_m, out.force_n), (0.0, -0.0));
        assert!(out.observer_j < 0.0);
    }

    #[test]
    fn reordered_and_non_finite_energy_never_raises_the_observer() {
        let mut p = TdpaPort::new(T, false, 10.0).unwrap();
        p.step(-1.0, 0.01, Some(5.0), T);
        let w1 = p.step(0.0, 0.0, Some(1.0), T).observer_j;
        let w2 = p.step(0.0, 0.0, Some(f64::NAN), T).observer_j;
        assert_eq!(w1, w2);
        assert!((w1 - (5.0 - 1e-6)).abs() < 1e-12, "{w1}");
        assert!(TdpaPort::new(0.0, true, 1.0).is_err());
        // A late period (3 T) carries three periods' energy; a bad measurement falls back to T.
        let mut late = TdpaPort::new(T, false, 10.0).unwrap();
        late.step(2.0, 0.01, None, 3.0 * T);
        assert!((late.energy_in_j() - 0.02 * 3.0 * T).abs() < 1e-15);
        late.step(2.0, 0.01, None, f64::NAN);
        assert!((late.energy_in_j() - 0.02 * 4.0 * T).abs() < 1e-15);
        assert!(TdpaPort::new(T, true, f64::INFINITY).is_err());
    }
}
