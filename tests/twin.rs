//! A live trial's virtual-time twin: the periods the two live loops ran, replayed in the
//! simulator ([`sim::trial::run_on`]), and the tracking both give, so that a test compares the
//! live system against its model on the same timing rather than against an idle machine.

use recording::read::Recording;
use sim::metrics::TrackingMetrics;
use sim::trial::{Schedule, VirtualTrial};

/// The periods the two live loops ran, as a virtual trial's schedule: each station's recorded
/// period starts (`time_ns`, `CLOCK_MONOTONIC`, one time line for both processes) from the
/// first instant both ran. A late, long or missed period is replayed as it happened.
///
/// # Panics
/// If a period has no `time_ns`.
#[must_use]
pub fn replayed_periods(master: &Recording, slave: &Recording) -> Schedule {
    let times = |r: &Recording| -> Vec<u64> {
        r.periods
            .iter()
            .map(|p| p["time_ns"].as_u64().expect("a period's time_ns"))
            .collect()
    };
    let (tm, ts) = (times(master), times(slave));
    let t0 = tm[0].max(ts[0]);
    let from = |t: &[u64]| -> Vec<f64> {
        t.iter()
            .filter(|&&t| t >= t0)
            .map(|&t| (t - t0) as f64 * 1e-9)
            .collect()
    };
    Schedule::Replayed {
        master_s: from(&tm),
        slave_s: from(&ts),
    }
}

/// The live trial's tracking from its two recordings, with the scaling `trial` runs at.
///
/// # Panics
/// If the trial's cores cannot be built or the recordings hold no engaged tracking.
#[must_use]
pub fn live_tracking(
    trial: &VirtualTrial,
    master: &Recording,
    slave: &Recording,
) -> TrackingMetrics {
    let scaling = sim::simulated_cores(
        &trial.rig,
        trial.compensation,
        trial.passivity,
        trial.limits,
    )
    .expect("the trial's cores")
    .0
    .scaling();
    sim::metrics::from_recordings(
        master,
        slave,
        scaling.alpha,
        scaling.beta,
        1.0,
        1.0 / trial.rig.frequency_hz,
    )
    .expect("tracking from the recordings")
}
