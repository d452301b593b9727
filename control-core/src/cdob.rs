//! Delay compensation: the communication disturbance observer (CDOB) with echo re-basing.
//!
//! The network maps what the master sends, `u(t)`, to `u(t − T)`. The CDOB (Natori & Ohnishi)
//! treats the difference as a disturbance on the returning signal and estimates it against a
//! nominal model of the remote side, which the remote DOB makes true: with robust acceleration
//! control the slave behaves as `1/s²` from its acceleration reference (thesis Eq. 2.7,
//! 2.20–2.23). The CDOB: Natori, Tsuji, Ohnishi, Hace and Jezernik, "Time-delay compensation
//! by communication disturbance observer for bilateral teleoperation under time-varying
//! delay", *IEEE TIE* 57(3):1050–1062, 2010.
//!
//! ## What runs where
//! - **Master** computes both acceleration references with the bilateral law, runs the nominal
//!   slave model on the slave reference it sends, and feeds the law the *compensated* slave
//!   state from [`Cdob::estimate`] instead of the delayed one. It sends `ẍ_s^ref` with its
//!   sequence number ([`Cdob::push_reference`] returns it).
//! - **Slave** applies each reference through its DOB, held to the model state the master
//!   sends with it ([`Cdob::nominal`] before [`Cdob::push_reference`]) by a local servo, which
//!   is what makes it the nominal plant (`station_runtime::core` documents and measures why),
//!   and sends its position, velocity and force estimate with the **echo** of the sequence
//!   number of the reference it last applied.
//!
//! ## The estimate
//! Per master tick `k` (period `T_s`), with the nominal model
//! `v_n += T_s a;  x_n += T_s v_n` (semi-implicit Euler) on the references sent, and the newest
//! received slave state `(x_r, v_r)` echoing reference `e`:
//!
//! ```text
//! δv     = v_r − v_n[e]                                    (velocity offset at the echo)
//! x̃      = x_r + (x_n[k] − x_n[e]) + δv·(k − e)·T_s        (re-based prediction)
//! ṽ      = v_n[k] + δv
//! ex_f  += λ_c·((x̃ − x_r) − ex_f);   ev_f += λ_c·((ṽ − v_r) − ev_f),   λ_c = g_c T_s/(1 + g_c T_s)
//! x̂_s    = x_r + ex_f;               v̂_s = v_r + ev_f
//! ```
//!
//! The classic position-domain CDOB low-passes `x_n − x_r` (the note's §1.3); at low
//! frequency it therefore returns the *model*, so a constant offset between model and slave
//! (a different start pose, a saturation, a DOB fault) is never corrected (§1.6, "DC blind
//! spot"). Re-basing on the echoed sequence number replays the model from the slave's real
//! state at `e`: because the nominal model is linear, replaying it from `(x_r, v_r)` differs
//! from the stored trajectory by exactly `(x_r − x_n[e]) + δv·(k − e)T_s` in position and `δv`
//! in velocity, so the replay costs O(1), not O(delay). The correction `x̃ − x_r` is then only
//! the model's motion since the echoed reference, which vanishes when motion stops: no offset
//! persists. With `g_c → ∞` this is the Smith predictor with the delay measured in sequence
//! numbers; a finite `g_c` filters what jitter and loss add to the correction. No clock sync and
//! no delay value are needed.
//!
//! The force channel is not predicted: `f̂_s` still arrives one trip late, which is why a
//! passivity monitor runs beside it.

use nalgebra::SVector;

use crate::error::{DesignError, positive};
use crate::period::SamplePeriod;

/// The nominal state after one reference was applied.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ModelPoint<const N: usize> {
    seq: u32,
    position_m: SVector<f64, N>,
    velocity_m_s: SVector<f64, N>,
}

/// The newest slave state the master has received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EchoedState<const N: usize> {
    /// Slave position when it sent (m).
    pub position_m: SVector<f64, N>,
    /// Slave velocity when it sent (m/s).
    pub velocity_m_s: SVector<f64, N>,
    /// Sequence number of the last reference the slave had applied.
    pub echo_seq: u32,
}

/// The compensated slave state, and how far back the echo was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CdobEstimate<const N: usize> {
    /// Compensated slave position `x̂_s` (m).
    pub position_m: SVector<f64, N>,
    /// Compensated slave velocity `v̂_s` (m/s).
    pub velocity_m_s: SVector<f64, N>,
    /// References sent since the echoed one (the round trip in ticks), if the echo was still in
    /// the history.
    pub round_trip_ticks: Option<u32>,
}

/// A communication disturbance observer with echo re-basing for `N` axes (see the module
/// docs). The reference history is allocated once, by [`Cdob::new`]; nothing else allocates.
#[derive(Debug, Clone, PartialEq)]
pub struct Cdob<const N: usize> {
    period_s: f64,
    lambda: f64,
    position_m: SVector<f64, N>,
    velocity_m_s: SVector<f64, N>,
    next_seq: u32,
    history: Box<[ModelPoint<N>]>,
    lambda_rebase: f64,
    correction_m: SVector<f64, N>,
    correction_m_s: SVector<f64, N>,
    /// The slave's offset from the model at the echoed reference (filtered by `g_r`).
    model_offset_m: SVector<f64, N>,
    model_offset_m_s: SVector<f64, N>,
    /// How many references old the newest usable echo is.
    behind: u32,
}

impl<const N: usize> Cdob<N> {
    /// A CDOB with correction filter cut-off `cutoff_rad_s` (`g_c`) and re-basing bandwidth
    /// `rebase_rad_s` (`g_r`; either may be `f64::INFINITY`: both infinite is the pure
    /// re-based predictor), for a loop of period `period`, remembering `history_ticks`
    /// references (the longest round trip it can re-base, e.g. 8192 ticks = 0.82 s at 10 kHz).
    /// The nominal model starts at `start` (the slave's pose when known, else the master's).
    ///
    /// # Errors
    /// A non-positive bandwidth or an empty history.
    pub fn new(
        cutoff_rad_s: f64,
        rebase_rad_s: f64,
        period: SamplePeriod,
        history_ticks: usize,
        start_position_m: SVector<f64, N>,
    ) -> Result<Self, DesignError> {
        positive("history_ticks", history_ticks as f64)?;
        let ts = period.as_secs();
        let lambda = |field, g: f64| -> Result<f64, DesignError> {
            if g == f64::INFINITY {
                Ok(1.0)
            } else {
                let g = positive(field, g)?;
                Ok(g * ts / (1.0 + g * ts))
            }
        };
        let (lambda, lambda_rebase) = (
            lambda("cutoff_rad_s", cutoff_rad_s)?,
            lambda("rebase_rad_s", rebase_rad_s)?,
        );
        let empty = ModelPoint {
            seq: u32::MAX,
            position_m: start_position_m,
            velocity_m_s: SVector::zeros(),
        };
        Ok(Self {
            period_s: ts,
            lambda,
            position_m: start_position_m,
            velocity_m_s: SVector::zeros(),
            next_seq: 0,
            history: vec![empty; history_ticks].into_boxed_slice(),
            lambda_rebase,
            correction_m: SVector::zeros(),
            correction_m_s: SVector::zeros(),
            model_offset_m: SVector::zeros(),
            model_offset_m_s: SVector::zeros(),
            behind: 0,
        })
    }

    /// Advances the nominal slave model by the reference `acceleration_ref_m_s2` sent this tick
    /// and returns the sequence number to send it with.
    #[inline]
    pub fn push_reference(&mut self, acceleration_ref_m_s2: &SVector<f64, N>) -> u32 {
        self.velocity_m_s += acceleration_ref_m_s2 * self.period_s;
        self.position_m += self.velocity_m_s * self.period_s;
        let seq = self.next_seq;
        let slot = seq as usize % self.history.len();
        self.history[slot] = ModelPoint {
            seq,
            position_m: self.position_m,
            velocity_m_s: self.velocity_m_s,
        };
        self.next_seq = seq.wrapping_add(1);
        seq
    }

    /// The compensated slave state from the newest received one (module docs' equations).
    /// An echo of a reference not (or no longer) in the history leaves the re-basing offset
    /// as it was and reports `round_trip_ticks: None`.
    #[inline]
    pub fn estimate(&mut self, received: &EchoedState<N>) -> CdobEstimate<N> {
        let slot = received.echo_seq as usize % self.history.len();
        let point = self.history[slot];
        let behind = self
            .next_seq
            .wrapping_sub(1)
            .wrapping_sub(received.echo_seq);
        let in_history = point.seq == received.echo_seq && (behind as usize) < self.history.len();
        if in_history {
            self.behind = behind;
            let dx = received.position_m - point.position_m;
            let dv = received.velocity_m_s - point.velocity_m_s;
            self.model_offset_m += (dx - self.model_offset_m) * self.lambda_rebase;
            self.model_offset_m_s += (dv - self.model_offset_m_s) * self.lambda_rebase;
        }
        // The nominal model replayed from the (filtered) slave state at the echo.
        let rebased_m = self.position_m
            + self.model_offset_m
            + self.model_offset_m_s * (f64::from(self.behind) * self.period_s);
        let rebased_m_s = self.velocity_m_s + self.model_offset_m_s;
        let target_m = rebased_m - received.position_m;
        let target_m_s = rebased_m_s - received.velocity_m_s;
        self.correction_m += (target_m - self.correction_m) * self.lambda;
        self.correction_m_s += (target_m_s - self.correction_m_s) * self.lambda;
        CdobEstimate {
            position_m: received.position_m + self.correction_m,
            velocity_m_s: received.velocity_m_s + self.correction_m_s,
            round_trip_ticks: in_history.then_some(behind),
        }
    }

    /// The nominal (undelayed) slave model's current state.
    #[must_use]
    pub fn nominal(&self) -> (SVector<f64, N>, SVector<f64, N>) {
        (self.position_m, self.velocity_m_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    type V1 = SVector<f64, 1>;

    /// An ideal slave (what its DOB makes it): the nominal double integrator, applying each
    /// reference `forward` ticks after it was sent and answering `back` ticks later.
    struct DelayedNominalSlave {
        x: f64,
        v: f64,
        inbox: VecDeque<(u32, f64)>,
        outbox: VecDeque<EchoedState<1>>,
        applied: u32,
        forward: usize,
        back: usize,
    }

    impl DelayedNominalSlave {
        fn new(x0: f64, forward: usize, back: usize) -> Self {
            Self {
                x: x0,
                v: 0.0,
                inbox: VecDeque::new(),
                outbox: VecDeque::new(),
                applied: u32::MAX,
                forward,
                back,
            }
        }

        /// One tick: receives (after `forward`), applies, sends (arrives after `back`).
        fn tick(&mut self, sent: (u32, f64), ts: f64) -> Option<EchoedState<1>> {
            self.inbox.push_back(sent);
            let mut a = 0.0;
            if self.inbox.len() > self.forward {
                let (seq, acc) = self.inbox.pop_front().unwrap();
                self.applied = seq;
                a = acc;
            }
            if self.applied != u32::MAX {
                self.v += a * ts;
                self.x += self.v * ts;
                self.outbox.push_back(EchoedState {
                    position_m: V1::new(self.x),
                    velocity_m_s: V1::new(self.v),
                    echo_seq: self.applied,
                });
            }
            if self.outbox.len() > self.back {
                self.outbox.pop_front()
            } else {
                None
            }
        }
    }

    /// Peak acceleration of the test motion: 0.3 mm at 0.71 Hz (research note §1.6b).
    const A_PEAK_M_S2: f64 =
        0.3e-3 * (2.0 * std::f64::consts::PI * 0.71) * (2.0 * std::f64::consts::PI * 0.71);

    fn reference(k: usize) -> f64 {
        let t = k as f64 * 1e-4;
        A_PEAK_M_S2 * (2.0 * std::f64::consts::PI * 0.71 * t).sin()
    }

    /// Runs `ticks` ticks; returns the worst |x̂ − x_n| over the last half.
    fn worst_prediction_error(
        cutoff: f64,
        rebase: f64,
        slave_x0: f64,
        forward: usize,
        back: usize,
    ) -> f64 {
        let period = SamplePeriod::THESIS;
        let mut cdob = Cdob::<1>::new(cutoff, rebase, period, 8192, V1::zeros()).unwrap();
        let mut slave = DelayedNominalSlave::new(slave_x0, forward, back);
        let mut latest = None;
        let mut worst: f64 = 0.0;
        let ticks = 20_000;
        for k in 0..ticks {
            if let Some(r) = latest {
                let est = cdob.estimate(&r);
                // What the master wants: where the slave would be without delay, i.e. the
                // nominal model shifted by the slave's real start offset.
                let truth = cdob.nominal().0[0] + slave_x0;
                if k > ticks / 2 {
                    worst = worst.max((est.position_m[0] - truth).abs());
                }
            }
            let a = reference(k);
            let seq = cdob.push_reference(&V1::new(a));
            if let Some(r) = slave.tick((seq, a), period.as_secs()) {
                latest = Some(r);
            }
        }
        worst
    }

    #[test]
    fn without_delay_the_estimate_is_the_received_state() {
        let period = SamplePeriod::THESIS;
        let mut cdob = Cdob::<1>::new(200.0, f64::INFINITY, period, 64, V1::zeros()).unwrap();
        let mut slave = DelayedNominalSlave::new(0.0, 0, 0);
        for k in 0..1000 {
            let a = reference(k);
            let seq = cdob.push_reference(&V1::new(a));
            let r = slave.tick((seq, a), period.as_secs()).unwrap();
            let est = cdob.estimate(&r);
            assert_eq!(est.round_trip_ticks, Some(0));
            assert!((est.position_m[0] - r.position_m[0]).abs() < 1e-15);
            assert!((est.velocity_m_s[0] - r.velocity_m_s[0]).abs() < 1e-15);
        }
    }

    #[test]
    fn the_pure_predictor_recovers_the_undelayed_slave_exactly() {
        // 50 ms each way at 10 kHz; the slave starts 1 mm away from the model.
        let err = worst_prediction_error(f64::INFINITY, f64::INFINITY, 1e-3, 500, 500);
        assert!(err < 1e-12, "prediction error {err:e} m");
    }

    #[test]
    fn re_basing_removes_the_model_offset_the_classic_cdob_keeps() {
        let (forward, back) = (500, 500);
        // With re-basing, the filtered estimate's error is only the first-order filter's lag
        // on the correction c = model motion over the round trip: |ċ|/g_c ≤ a_peak·RTT/g_c
        // (0.6 µm here), even with a 1 mm start offset.
        let gc = 1000.0;
        let lag_bound = A_PEAK_M_S2 * 0.1 / gc;
        let rebased = worst_prediction_error(gc, f64::INFINITY, 1e-3, forward, back);
        assert!(
            rebased < 1.5 * lag_bound,
            "re-based CDOB error {rebased:e} m, bound {lag_bound:e} m"
        );
        // Re-basing slowly (g_r = 5 rad/s, a 0.2 s time constant) removes the same offset too:
        // it starts with the first echo (0.1 s), so at 1 s, where the error is first measured,
        // e^(−5·0.9) of it can be left.
        let slow = worst_prediction_error(gc, 5.0, 1e-3, forward, back);
        let residual = 1e-3 * (-5.0_f64 * 0.9).exp();
        assert!(
            slow < residual + 2.0 * lag_bound,
            "slow re-basing {slow:e} m"
        );
        // The same filter on the classic difference x_n − x_r converges to the model, so the
        // 1 mm offset persists in full.
        let period = SamplePeriod::THESIS;
        let lambda = 1000.0 * period.as_secs() / (1.0 + 1000.0 * period.as_secs());
        let mut model = (0.0_f64, 0.0_f64);
        let mut slave = DelayedNominalSlave::new(1e-3, forward, back);
        let (mut ex, mut latest) = (0.0, None::<EchoedState<1>>);
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            if let Some(r) = latest {
                ex += lambda * ((model.0 - r.position_m[0]) - ex);
                if k > 10_000 {
                    worst = worst.max((r.position_m[0] + ex - (model.0 + 1e-3)).abs());
                }
            }
            let a = reference(k);
            model.1 += a * period.as_secs();
            model.0 += model.1 * period.as_secs();
            if let Some(r) = slave.tick((k as u32, a), period.as_secs()) {
                latest = Some(r);
            }
        }
        assert!(worst > 0.9e-3, "classic CDOB error {worst:e} m");
    }

    #[test]
    fn the_correction_filter_is_first_order_with_cut_off_gc() {
        // The model coasts at v0 and every echo is L ticks old with the slave at v0 too, so the
        // re-based offset is the constant L·T_s·v0 from the first estimate on: the correction
        // must follow O·(1 − (1 − λ_c)^n), ≈ 1 − e⁻¹ of O after n = 1/(g_c T_s) ticks.
        let period = SamplePeriod::THESIS;
        let (gc, v0, lag) = (200.0, 0.01, 30_u32);
        let ts = period.as_secs();
        let mut cdob = Cdob::<1>::new(gc, f64::INFINITY, period, 64, V1::zeros()).unwrap();
        cdob.push_reference(&V1::new(v0 / ts));
        for _ in 0..lag {
            cdob.push_reference(&V1::zeros());
        }
        let offset = f64::from(lag) * ts * v0;
        let lambda = gc * ts / (1.0 + gc * ts);
        let n_tau = (1.0 / (gc * ts)).round() as i32;
        for n in 1..=n_tau {
            let (x_n, _) = cdob.nominal();
            let received = x_n[0] - offset;
            let est = cdob.estimate(&EchoedState {
                position_m: V1::new(received),
                velocity_m_s: V1::new(v0),
                echo_seq: cdob.next_seq - 1 - lag,
            });
            assert_eq!(est.round_trip_ticks, Some(lag));
            let expected = offset * (1.0 - (1.0 - lambda).powi(n));
            assert!(
                (est.position_m[0] - received - expected).abs() < 1e-15,
                "tick {n}: correction {} vs {expected}",
                est.position_m[0] - received
            );
            if n == n_tau {
                let fraction = (est.position_m[0] - received) / offset;
                assert!(
                    (fraction - (1.0 - (-1.0_f64).exp())).abs() < 0.02,
                    "{fraction}"
                );
            }
            cdob.push_reference(&V1::zeros());
        }
    }

    #[test]
    fn without_a_usable_echo_the_estimate_is_the_nominal_model() {
        let period = SamplePeriod::THESIS;
        let mut cdob =
            Cdob::<1>::new(f64::INFINITY, f64::INFINITY, period, 8, V1::zeros()).unwrap();
        for _ in 0..20 {
            cdob.push_reference(&V1::new(1.0));
        }
        let est = cdob.estimate(&EchoedState {
            position_m: V1::new(0.5),
            velocity_m_s: V1::zeros(),
            echo_seq: 2,
        });
        assert_eq!(est.round_trip_ticks, None);
        // No usable echo yet: the classic CDOB's answer, the nominal model itself.
        assert!((est.position_m[0] - cdob.nominal().0[0]).abs() < 1e-12);
        assert!(Cdob::<1>::new(0.0, 1.0, period, 8, V1::zeros()).is_err());
        assert!(Cdob::<1>::new(1.0, -1.0, period, 8, V1::zeros()).is_err());
        assert!(Cdob::<1>::new(100.0, 1.0, period, 0, V1::zeros()).is_err());
    }
}
