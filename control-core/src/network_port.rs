//! The network two-port between the stations and its energy, one end per station: the
//! channel the time-domain passivity literature watches (Ryu, Artigas, Preusche & Hirzinger
//! 2010, "Time domain passivity control-based telepresence with time delay", IEEE T-RO 26(2);
//! Artigas et al. 2011's time-delay power network), where [`crate::passivity`] watches the
//! devices' ports.
//!
//! At each end the channel meets a *termination* (the station's device, its controllers and
//! what holds it) through a pair of power variables, an effort and a flow whose product is
//! the power entering the channel there. Each method says what its pair is
//! (`station_runtime::compensation`): a 4-channel method's channel carries the master's
//! velocity forward against the slave's force, and the master's force forward against the
//! slave's velocity (two power flows, Rebelo & Schiele 2015); a wave channel's pair are its
//! waves (`½u² − ½v²`); `tdpa`'s the master's velocity forward and the slave coupling's force
//! back. The channel is passive when
//!
//! ```text
//!   E_in,m(k) − E_out,m(k) + E_in,s(k) − E_out,s(k) ≥ 0   for all k,
//! ```
//!
//! and each end observes the flow towards itself with the peer's delayed input (the flow
//! split; Ryu et al. 2010, Eq. 9):
//!
//! ```text
//!   W(k) = E_in,peer(k − d) − E_out(k)
//! ```
//!
//! `W ≥ 0` at both ends is sufficient for passivity (the two brackets of the sum above are each
//! one end's `W` with no delay, and delay only lowers `E_in,peer`). `E_in` only grows, so a
//! late, lost or reordered packet leaves `W` conservative. Energies are sampled: a period's
//! energy is the effort and flow at its start times its length, the same sum everywhere.

/// One station's end of the network two-port.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NetworkPort {
    energy_in_j: f64,
    energy_out_j: f64,
    peer_energy_in_j: f64,
}

impl NetworkPort {
    /// An end that has seen no energy.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Energy that entered the channel at this end (J): what the sample carries to the peer.
    #[must_use]
    pub fn energy_in_j(&self) -> f64 {
        self.energy_in_j
    }

    /// Energy the channel delivered at this end (J).
    #[must_use]
    pub fn energy_out_j(&self) -> f64 {
        self.energy_out_j
    }

    /// The peer's newest `E_in` (J), if one arrived: the largest finite one seen is kept, so a
    /// reordered or non-finite value never raises the observer.
    pub fn observe_peer(&mut self, peer_energy_in_j: Option<f64>) {
        if let Some(e) = peer_energy_in_j.filter(|e| e.is_finite()) {
            self.peer_energy_in_j = self.peer_energy_in_j.max(e);
        }
    }

    /// The observer `W = E_in,peer − E_out` (J): what the channel may still deliver here
    /// without having generated energy.
    #[must_use]
    pub fn observer_j(&self) -> f64 {
        self.peer_energy_in_j - self.energy_out_j
    }

    /// Counts `energy_j` entering the channel at this end this period (negative: delivered
    /// here). A non-finite amount is not counted (the supervisor faults on non-finite state).
    pub fn add(&mut self, energy_j: f64) {
        if energy_j.is_finite() {
            if energy_j >= 0.0 {
                self.energy_in_j += energy_j;
            } else {
                self.energy_out_j -= energy_j;
            }
        }
    }

    /// Forgets both ends' energies (a new session with a restarted peer, whose counters start
    /// from zero).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// The passivity controller's rule for one end: the `output` the channel gives its
/// termination this period (a force at an impedance end, a velocity at an admittance end),
/// against the termination's `input`, such that the period's energy `input · output · dt`
/// entering the channel is at least `−available_j` (the observer `W` before this period;
/// negative values count as 0). An output that would deliver more is scaled towards 0 to
/// deliver exactly `available_j`: the same sign, never a larger magnitude, so the controller
/// only ever removes (Ryu et al. 2010, Eqs. 12–13, in the form that needs no damping bound).
#[must_use]
#[inline]
pub fn passive_output(available_j: f64, input: f64, output: f64, dt: f64) -> f64 {
    let delivered_j = -input * output * dt;
    let available_j = available_j.max(0.0);
    if delivered_j.is_nan() || delivered_j <= available_j {
        return output;
    }
    // delivered_j > available_j ≥ 0, so input · output · dt ≠ 0 and the ratio is in [0, 1).
    output * (available_j / delivered_j)
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 1e-4;

    #[test]
    fn the_flow_split_keeps_in_and_out_apart() {
        let mut p = NetworkPort::new();
        p.add(0.5);
        p.add(-0.2);
        p.add(f64::NAN);
        assert_eq!((p.energy_in_j(), p.energy_out_j()), (0.5, 0.2));
        assert!((p.observer_j() + 0.2).abs() < 1e-15, "no peer input yet");
        p.observe_peer(Some(1.0));
        p.observe_peer(Some(0.3));
        p.observe_peer(Some(f64::INFINITY));
        assert!(
            (p.observer_j() - 0.8).abs() < 1e-15,
            "the largest finite peer E_in"
        );
        p.reset();
        assert_eq!(p, NetworkPort::new());
    }

    #[test]
    fn a_pure_delay_of_a_lossless_channel_observes_minus_what_is_in_flight() {
        // The master's end takes 0.01 W in; the slave's end delivers it out, received d
        // periods late: W at the slave = E_in,m(k − d) − E_out,s(k) = −d·T·P.
        let (mut m, mut s) = (NetworkPort::new(), NetworkPort::new());
        let d = 50;
        let mut sent = std::collections::VecDeque::new();
        for _ in 0..1_000 {
            m.add(0.01 * T);
            sent.push_back(m.energy_in_j());
            s.observe_peer((sent.len() > d).then(|| sent.pop_front().unwrap()));
            s.add(-0.01 * T);
        }
        assert!((s.observer_j() + d as f64 * T * 0.01).abs() < 1e-12);
    }

    #[test]
    fn the_passive_output_delivers_at_most_what_is_available() {
        // Passes what is affordable unchanged, in either direction.
        assert_eq!(passive_output(1.0, 2.0, 3.0, T), 3.0);
        assert_eq!(
            passive_output(0.0, 2.0, 3.0, T),
            3.0,
            "energy entering is free"
        );
        // Delivering 2·3·T = 6e-4 J with 1e-4 available: scaled to deliver exactly 1e-4.
        let out = passive_output(1e-4, -2.0, 3.0, T);
        assert!((-(-2.0) * out * T - 1e-4).abs() < 1e-18, "{out}");
        assert!(out > 0.0 && out < 3.0);
        // Nothing available: nothing delivered; a negative observer counts as nothing.
        assert_eq!(passive_output(0.0, -2.0, 3.0, T), 0.0);
        assert_eq!(passive_output(-5.0, 2.0, -3.0, T), 0.0);
        // Never NaN from a zero input or output.
        assert_eq!(passive_output(0.0, 0.0, 3.0, T), 3.0);
        assert_eq!(passive_output(0.0, 2.0, 0.0, T), 0.0);
    }

    #[test]
    fn an_end_that_only_delivers_through_the_rule_keeps_its_observer_non_negative() {
        // A random termination pulling on the channel with whatever the peer put in: the
        // observer never goes below zero, to rounding.
        let (mut m, mut s) = (NetworkPort::new(), NetworkPort::new());
        let mut state = 0x2545_f491_u64;
        let mut rand = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % 2001) as f64 / 1000.0 - 1.0
        };
        let mut in_flight = std::collections::VecDeque::new();
        let mut min_w = f64::INFINITY;
        for _ in 0..100_000 {
            m.add(rand().max(0.0) * T);
            in_flight.push_back(m.energy_in_j());
            if in_flight.len() > 37 {
                s.observe_peer(in_flight.pop_front());
            }
            let (input, wanted) = (rand(), rand());
            let out = passive_output(s.observer_j(), input, wanted, T);
            s.add(input * out * T);
            min_w = min_w.min(s.observer_j());
        }
        assert!(min_w >= -1e-15, "W fell to {min_w}");
        assert!(s.energy_out_j() > 0.0, "the end did deliver energy");
    }
}
