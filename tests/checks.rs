//! What every trial with a fault in it must show in a station's recording (DESIGN §8): every
//! SafeHold entered within the watchdog of the last arrival, the tip force under its limit, no
//! jump, and the states that follow a hold.

use recording::read::{JsonObject, Recording};

/// The stations' default watchdog (s): `[safety] watchdog_s`.
pub const WATCHDOG_S: f64 = 0.020;
/// The stations' default tip-force limit (N), the thesis's bleeding threshold.
pub const FORCE_LIMIT_N: f64 = 1.5;
/// What the slave never exceeds: 10 µm in one 0.1 ms period. The virtual operator's motion
/// peaks near 3 mm/s and the slowest alignment here moved at 7 mm/s.
pub const NO_JUMP_M_S: f64 = 0.1;

/// A numeric field of a record.
#[must_use]
pub fn number(o: &JsonObject, key: &str) -> Option<f64> {
    o.get(key).and_then(serde_json::Value::as_f64)
}

/// The simulated device's fastest true motion between consecutive periods (m/s), over the time
/// that actually passed between them: a period the machine stalled for 4.5 ms carries 45
/// periods' worth of motion, which is not a jump.
#[must_use]
pub fn peak_speed_m_s(r: &Recording) -> f64 {
    r.periods
        .windows(2)
        .filter_map(|w| {
            let dq = number(&w[1], "true_position_m")? - number(&w[0], "true_position_m")?;
            let dt_s = (number(&w[1], "time_ns")? - number(&w[0], "time_ns")?) * 1e-9;
            (dt_s > 0.0).then(|| dq.abs() / dt_s)
        })
        .fold(0.0, f64::max)
}

/// The largest simulated tip (contact) force in the recording (N).
#[must_use]
pub fn peak_tip_force_n(r: &Recording) -> f64 {
    r.periods
        .iter()
        .filter_map(|p| number(p, "contact_force_n"))
        .fold(0.0, |m: f64, f| m.max(f.abs()))
}

/// A station's recorded safety transitions as `(to, reason)`.
#[must_use]
pub fn transitions(r: &Recording) -> Vec<(String, Option<String>)> {
    r.events
        .iter()
        .map(|e| {
            (
                e["to"].as_str().unwrap_or_default().to_owned(),
                e["reason"].as_str().map(str::to_owned),
            )
        })
        .collect()
}

/// One stretch of SafeHold in a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// Index of its first period.
    pub first: usize,
    /// Periods it lasted.
    pub periods: usize,
    /// `time_ns` of its first period.
    pub start_ns: u64,
    /// How long it lasted (s), by the clock.
    pub duration_s: f64,
    /// How long the station heard nothing, from the last arrival before the hold to its last
    /// period (s): the hold plus the watchdog, or more when the station itself stalled.
    pub silent_s: f64,
    /// Whether the recording goes on after it (it ended before the station did).
    pub ended: bool,
}

/// The default `[safety] data_age_margin_s`: a hold for stale data came with data older than
/// this at least.
pub const DATA_AGE_MARGIN_S: f64 = 0.05;

/// Every SafeHold in `r`, after checking why each was entered: for the watchdog at the first
/// period that found the last arrival older than [`WATCHDOG_S`] (the period before saw a
/// younger one), or for stale data at the first period whose data-age bound passed the limit,
/// with the period before younger. (Not "within the watchdog plus one period by the clock":
/// this VM stalls whole for up to 100 ms, and the loop's first period after a stall finds an
/// old arrival however fast it reacts.)
///
/// # Panics
/// If a hold has another reason or came late.
#[must_use]
pub fn holds(who: &str, r: &Recording) -> Vec<Hold> {
    let mut out = Vec::new();
    let p = &r.periods;
    let mut i = 1;
    while i < p.len() {
        if p[i]["state"] == "safe_hold" && p[i - 1]["state"] != "safe_hold" {
            let age_s = number(&p[i], "remote_age_s").unwrap_or(f64::NAN);
            if p[i]["reason"] == "stale_data" {
                let data_age_s = number(&p[i], "data_age_s").unwrap_or(f64::NAN);
                let before_s = number(&p[i - 1], "data_age_s").unwrap_or(0.0);
                assert!(
                    data_age_s > DATA_AGE_MARGIN_S && before_s < data_age_s,
                    "{who}: held for stale data {:.1} ms old, the period before {:.1} ms",
                    data_age_s * 1e3,
                    before_s * 1e3
                );
            } else {
                assert_eq!(p[i]["reason"], "watchdog_expired", "{who}: {:?}", p[i]);
                let age_before_s = number(&p[i - 1], "remote_age_s").unwrap_or(0.0);
                assert!(
                    age_s > WATCHDOG_S && age_before_s <= WATCHDOG_S,
                    "{who}: SafeHold {:.3} ms after the last arrival, the period before at {:.3} ms \
                     (watchdog {:.0} ms)",
                    age_s * 1e3,
                    age_before_s * 1e3,
                    WATCHDOG_S * 1e3,
                );
            }
            let n = p[i..]
                .iter()
                .take_while(|q| q["state"] == "safe_hold")
                .count();
            let t = |k: usize| number(&p[k], "time_ns").unwrap_or(0.0);
            let duration_s = (t(i + n - 1) - t(i)) * 1e-9;
            out.push(Hold {
                first: i,
                periods: n,
                start_ns: t(i) as u64,
                duration_s,
                silent_s: age_s + duration_s,
                ended: i + n < p.len(),
            });
            i += n;
        } else {
            i += 1;
        }
    }
    out
}

/// After the hold starting at period index `first`, the station re-aligned and then engaged.
///
/// # Panics
/// If it did not.
pub fn assert_resumes(who: &str, r: &Recording, first: usize) {
    let after = states_after(r, first);
    assert_eq!(
        after.get(1).map(String::as_str),
        Some("aligning"),
        "{who}: {after:?}"
    );
    assert!(
        after.iter().any(|s| s == "engaged"),
        "{who}: engaged again after the hold: {after:?}"
    );
}

/// The states after the hold at `first`, in order and without repeats.
#[must_use]
pub fn states_after(r: &Recording, first: usize) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for p in &r.periods[first..] {
        let s = p["state"].as_str().unwrap_or_default();
        if out.last().map(String::as_str) != Some(s) {
            out.push(s.to_owned());
        }
    }
    out
}

/// The periods around a station's first fault, one line each (time from the recording's start,
/// lateness, state, reason, sensed force, true tip force, current, velocity, remote age): what
/// a failing test prints so that a fault in CI can be read without the recording. Empty when the
/// station never faulted.
#[must_use]
pub fn fault_context(r: &Recording) -> String {
    let p = &r.periods;
    let Some(at) = p.iter().position(|q| q["state"] == "faulted") else {
        return String::new();
    };
    let t0 = p.first().and_then(|q| number(q, "time_ns")).unwrap_or(0.0);
    let field = |q: &JsonObject, k: &str| number(q, k).unwrap_or(f64::NAN);
    let mut out = String::from(
        "t_s lateness_us state reason force_n contact_force_n current_a velocity_m_s remote_age_ms\n",
    );
    for q in &p[at.saturating_sub(30)..(at + 5).min(p.len())] {
        out.push_str(&format!(
            "{:.4} {:.0} {} {} {:.3} {:.3} {:.3} {:.4} {:.2}\n",
            (field(q, "time_ns") - t0) * 1e-9,
            field(q, "lateness_ns") * 1e-3,
            q["state"].as_str().unwrap_or("?"),
            q["reason"].as_str().unwrap_or("-"),
            field(q, "force_n"),
            field(q, "contact_force_n"),
            field(q, "current_a"),
            field(q, "velocity_m_s"),
            field(q, "remote_age_s") * 1e3,
        ));
    }
    out
}
