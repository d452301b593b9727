//! The real-time control thread: a body run at a fixed rate on absolute deadlines of
//! `CLOCK_MONOTONIC`, with the measured period handed to the body and timing kept in
//! allocation-free histograms.
//!
//! ## Waiting
//! - [`WaitStrategy::Sleep`]: `clock_nanosleep(TIMER_ABSTIME)` to the deadline — leaves the
//!   CPU to others, lateness is the kernel's wake-up latency;
//! - [`WaitStrategy::SleepThenSpin`]: sleep to `spin_us` before the deadline, then spin — the
//!   default: most of the period free, the wake-up latency absorbed by the spin;
//! - [`WaitStrategy::Spin`]: spin all the time — the lowest lateness, but on two cores two
//!   spinning loops starve the transport threads, and under `SCHED_FIFO` the kernel's RT
//!   throttling stalls a spinner for ~50 ms each second (research note, `tech-baseline.md`).
//!
//! The thread's timer slack is set to 1 ns (the default 50 µs would be added to every sleep).
//! CPU affinity, `SCHED_FIFO` and `mlockall` are applied when configured and permitted; each
//! refusal is reported with the reason and what would allow it, and the loop runs anyway.
//!
//! A period that starts more than one period late is counted as missed and the schedule is
//! re-anchored to now (no burst of catch-up periods).

use std::sync::atomic::{AtomicBool, Ordering};

use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};
use serde::{Deserialize, Serialize};

use crate::histogram::DurationHistogram;

/// How the loop waits for its next deadline (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum WaitStrategy {
    /// Absolute-deadline sleep.
    Sleep,
    /// Sleep to `spin_us` before the deadline, then spin.
    SleepThenSpin {
        /// How long before the deadline to stop sleeping (µs).
        spin_us: u32,
    },
    /// Busy-wait.
    Spin,
}

/// The default: sleep to 20 µs before each deadline, then spin. A longer spin keeps better
/// time but starves Zenoh's thread on a machine with as many cores as loops, and a lost link
/// is a safety event while a late period is not (`docs/performance.md`, "Spin before the
/// deadline", has the measurements).
impl Default for WaitStrategy {
    fn default() -> Self {
        Self::SleepThenSpin { spin_us: 20 }
    }
}

/// How the control thread runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// Control rate (Hz).
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// How to wait for each deadline.
    #[serde(default)]
    pub wait: WaitStrategy,
    /// Pin the control thread to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Run the control thread under `SCHED_FIFO` at this priority (1–99; 0: ordinary
    /// scheduling). Default 80, applied when permitted (root, `CAP_SYS_NICE` or an `rtprio`
    /// limit); refused, the station warns and runs on. Measured here with both stations on 2
    /// cores: 0.26–0.37 % missed deadlines and p99 lateness 53–64 µs with it, 2.4–5.8 % and
    /// > 100 µs without (docs/performance.md).
    #[serde(default = "default_fifo_priority")]
    pub fifo_priority: u8,
    /// Lock the process's memory (`mlockall`), so page faults cannot stall the loop.
    #[serde(default)]
    pub lock_memory: bool,
    /// `SCHED_FIFO` priority of the link thread and of the Zenoh threads it starts (which
    /// inherit it), below the control thread's (default 40; 0: ordinary scheduling): with the
    /// control thread under `SCHED_FIFO`, ordinary-priority transport threads were starved
    /// for tens of milliseconds and tripped the peer's watchdog.
    #[serde(default = "default_io_fifo_priority")]
    pub io_fifo_priority: u8,
    /// `SCHED_FIFO` priority of the monitor thread, which records, logs and builds the status
    /// (default 20, below the link's; 0: ordinary scheduling). A recorder that falls behind
    /// holds periods in its ring that a `kill -9` loses: at ordinary priority, with both
    /// stations impairing in-process on 2 cores, it lost 0.3–5.3 s.
    #[serde(default = "default_monitor_fifo_priority")]
    pub monitor_fifo_priority: u8,
}

fn default_rate_hz() -> f64 {
    10_000.0
}

fn default_fifo_priority() -> u8 {
    80
}

fn default_io_fifo_priority() -> u8 {
    40
}

fn default_monitor_fifo_priority() -> u8 {
    20
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            rate_hz: default_rate_hz(),
            wait: WaitStrategy::default(),
            cpu: None,
            fifo_priority: default_fifo_priority(),
            lock_memory: false,
            io_fifo_priority: default_io_fifo_priority(),
            monitor_fifo_priority: default_monitor_fifo_priority(),
        }
    }
}

/// What applying a real-time setting did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SettingOutcome {
    /// The setting.
    pub setting: &'static str,
    /// `Ok(())`, or why it was refused and what would allow it.
    pub result: Result<(), String>,
}

/// Applies the thread-level settings to the calling thread (call it on the control thread,
/// before the loop). Never fails: refusals are returned for the caller to report.
#[must_use]
pub fn prepare_current_thread(config: &RealtimeConfig) -> Vec<SettingOutcome> {
    let mut out = vec![SettingOutcome {
        setting: "timer_slack_1ns",
        result: nix::sys::prctl::set_timerslack(1).map_err(|e| e.to_string()),
    }];
    if let Some(cpu) = config.cpu {
        let mut set = nix::sched::CpuSet::new();
        let result = set
            .set(cpu)
            .and_then(|()| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set))
            .map_err(|e| format!("CPU {cpu}: {e}"));
        out.push(SettingOutcome {
            setting: "cpu_affinity",
            result,
        });
    }
    if config.fifo_priority > 0 {
        out.push(SettingOutcome {
            setting: "sched_fifo",
            result: set_current_thread_fifo(config.fifo_priority),
        });
    }
    if config.lock_memory {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        out.push(SettingOutcome {
            setting: "mlockall",
            result: mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(|e| {
                format!("{e} (needs CAP_IPC_LOCK or a `memlock` limit, e.g. LimitMEMLOCK=infinity)")
            }),
        });
    }
    out
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1–99); threads it starts later
/// inherit the policy.
///
/// # Errors
/// Why the kernel refused, and what would allow it.
pub fn set_current_thread_fifo(priority: u8) -> Result<(), String> {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let value = ThreadPriority::Crossplatform(
        priority
            .try_into()
            .map_err(|e| format!("SCHED_FIFO priority {priority}: {e:?}"))?,
    );
    set_thread_priority_and_policy(
        thread_native_id(),
        value,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| {
        format!(
            "SCHED_FIFO {priority}: {e:?} (needs CAP_SYS_NICE or an `rtprio` limit ≥ {priority}, e.g. LimitRTPRIO= in the systemd unit)"
        )
    })
}

/// The loop's timing, kept allocation-free.
#[derive(Debug, Clone, Default)]
pub struct LoopTiming {
    /// Time between the starts of consecutive periods.
    pub period: DurationHistogram,
    /// How late each period started after its deadline.
    pub lateness: DurationHistogram,
    /// How long the body took.
    pub step: DurationHistogram,
    /// Periods whose body ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped because a period started more than one period late.
    pub missed: u64,
}

/// What the body is told each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodClock {
    /// Period index since the loop started.
    pub index: u64,
    /// Monotonic time now (s since the loop started).
    pub now_s: f64,
    /// The period actually measured since the last start (s); the nominal one at first.
    pub measured_period_s: f64,
    /// `CLOCK_MONOTONIC` at the period's start (ns), comparable across processes on a host.
    pub monotonic_ns: u64,
    /// How late the period started against its deadline (ns).
    pub lateness_ns: u64,
}

/// Where the control loop's time comes from: `CLOCK_MONOTONIC` in production
/// ([`MonotonicLoopClock`]), a hand-driven clock in tests ([`ManualLoopClock`]), so the loop's
/// deadline and accounting logic runs the same either way.
pub trait LoopClock {
    /// Now (ns on a monotonic time line).
    fn now_ns(&self) -> u64;
    /// Returns no earlier than `deadline_ns`, waiting with `strategy`.
    fn wait_until_ns(&self, strategy: WaitStrategy, deadline_ns: u64);
}

/// `CLOCK_MONOTONIC`, comparable across processes on a host; waits with `clock_nanosleep` on
/// absolute deadlines and/or a spin.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicLoopClock;

impl LoopClock for MonotonicLoopClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn wait_until_ns(&self, strategy: WaitStrategy, deadline_ns: u64) {
        wait_until_ns(strategy, deadline_ns);
    }
}

/// A clock that moves only when told: waiting jumps to the deadline, and the body can
/// [`advance`](Self::advance_ns) it to take time. Clones share the time.
#[derive(Debug, Clone, Default)]
pub struct ManualLoopClock(std::sync::Arc<std::sync::atomic::AtomicU64>);

impl ManualLoopClock {
    /// Lets `ns` pass.
    pub fn advance_ns(&self, ns: u64) {
        self.0.fetch_add(ns, Ordering::Relaxed);
    }
}

impl LoopClock for ManualLoopClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    fn wait_until_ns(&self, _strategy: WaitStrategy, deadline_ns: u64) {
        self.0.fetch_max(deadline_ns, Ordering::Relaxed);
    }
}

/// `CLOCK_MONOTONIC` now (ns).
#[must_use]
pub fn monotonic_ns() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(nix::sys::time::TimeSpec::new(0, 0));
    (t.tv_sec() as u64) * 1_000_000_000 + t.tv_nsec() as u64
}

fn sleep_until_ns(t_ns: u64) {
    let ts =
        nix::sys::time::TimeSpec::new((t_ns / 1_000_000_000) as i64, (t_ns % 1_000_000_000) as i64);
    // EINTR: the caller re-checks the clock.
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &ts,
    );
}

fn wait_until_ns(strategy: WaitStrategy, deadline_ns: u64) {
    match strategy {
        WaitStrategy::Sleep => {
            while monotonic_ns() < deadline_ns {
                sleep_until_ns(deadline_ns);
            }
        }
        WaitStrategy::SleepThenSpin { spin_us } => {
            let wake = deadline_ns.saturating_sub(u64::from(spin_us) * 1_000);
            if monotonic_ns() < wake {
                sleep_until_ns(wake);
            }
            while monotonic_ns() < deadline_ns {
                std::hint::spin_loop();
            }
        }
        WaitStrategy::Spin => {
            while monotonic_ns() < deadline_ns {
                std::hint::spin_loop();
            }
        }
    }
}

/// Runs `body` every `1/rate_hz` until `stop` is set (checked every period) or `periods`
/// have run. Call it on the control thread after [`prepare_current_thread`]. Nothing here
/// allocates; `body` must not either.
pub fn run_periodic(
    config: &RealtimeConfig,
    stop: &AtomicBool,
    periods: Option<u64>,
    timing: &mut LoopTiming,
    body: impl FnMut(PeriodClock),
) {
    run_periodic_on(&MonotonicLoopClock, config, stop, periods, timing, body);
}

/// [`run_periodic`] on `clock`.
pub fn run_periodic_on(
    clock: &impl LoopClock,
    config: &RealtimeConfig,
    stop: &AtomicBool,
    periods: Option<u64>,
    timing: &mut LoopTiming,
    mut body: impl FnMut(PeriodClock),
) {
    let period_ns = (1e9 / config.rate_hz).round().max(1.0) as u64;
    let t0 = clock.now_ns();
    let mut deadline = t0;
    let mut last_start: Option<u64> = None;
    let mut index = 0_u64;
    while !stop.load(Ordering::Relaxed) && periods.is_none_or(|n| index < n) {
        clock.wait_until_ns(config.wait, deadline);
        let start = clock.now_ns();
        let late = start.saturating_sub(deadline);
        timing.lateness.record(late);
        let measured = last_start.map_or(period_ns, |s| start - s);
        if last_start.is_some() {
            timing.period.record(measured);
        }
        last_start = Some(start);
        body(PeriodClock {
            index,
            now_s: (start - t0) as f64 * 1e-9,
            measured_period_s: measured as f64 * 1e-9,
            monotonic_ns: start,
            lateness_ns: late,
        });
        let end = clock.now_ns();
        timing.step.record(end - start);
        deadline += period_ns;
        if end > deadline {
            timing.overruns += 1;
        }
        if end > deadline + period_ns {
            // Re-anchor rather than run a burst of late periods.
            let behind = (end - deadline) / period_ns;
            timing.missed += behind;
            deadline += behind * period_ns;
        }
        index += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_runs_the_requested_periods_and_accounts_for_each() {
        let config = RealtimeConfig {
            rate_hz: 2_000.0,
            ..RealtimeConfig::default()
        };
        let outcomes = prepare_current_thread(&config);
        assert_eq!(outcomes[0].setting, "timer_slack_1ns");
        let stop = AtomicBool::new(false);
        let mut timing = LoopTiming::default();
        let mut seen = Vec::with_capacity(400);
        run_periodic(&config, &stop, Some(400), &mut timing, |c| {
            seen.push((c.index, c.now_s));
        });
        assert_eq!(seen.len(), 400);
        assert_eq!(timing.lateness.count(), 400);
        assert_eq!(timing.period.count(), 399);
        assert_eq!(timing.step.count(), 400);
        // Absolute deadlines: period k starts no earlier than k / rate.
        for (k, t) in &seen {
            assert!(
                *t >= *k as f64 / 2_000.0 - 1e-6,
                "period {k} started early at {t}"
            );
        }
        // Every period is accounted for: the measured periods add up to the elapsed time.
        let elapsed = seen.last().unwrap().1 - seen[0].1;
        let summed = timing.period.mean_ns() * 399.0 * 1e-9;
        assert!((elapsed - summed).abs() < 1e-6, "{elapsed} vs {summed}");
    }

    #[test]
    fn stop_ends_the_loop_and_a_slow_body_counts_overruns_and_misses() {
        // On a hand-driven clock: every body takes 10 µs of a 100 µs period, the sixth takes
        // 350 µs (three and a half periods), the eleventh sets stop.
        let config = RealtimeConfig {
            rate_hz: 10_000.0,
            ..RealtimeConfig::default()
        };
        let clock = ManualLoopClock::default();
        let stop = AtomicBool::new(false);
        let mut timing = LoopTiming::default();
        let mut starts = Vec::new();
        run_periodic_on(&clock, &config, &stop, Some(20), &mut timing, |c| {
            starts.push((c.index, c.monotonic_ns, c.lateness_ns));
            clock.advance_ns(if c.index == 5 { 350_000 } else { 10_000 });
            if c.index == 10 {
                stop.store(true, Ordering::Relaxed);
            }
        });
        assert_eq!(timing.step.count(), 11, "stopped after the 11th period");
        // Period 5 ran from 500 to 850 µs: it overran the 600 µs deadline and missed the ones
        // at 600 and 700 µs. The loop re-anchors on the last deadline it passed (800 µs), not
        // a burst of catch-up periods: period 6 starts at once, 50 µs late, and period 7 is
        // back on the grid at 900 µs.
        assert_eq!((timing.overruns, timing.missed), (1, 2));
        assert_eq!(starts[5], (5, 500_000, 0));
        assert_eq!(starts[6], (6, 850_000, 50_000));
        assert_eq!(starts[7], (7, 900_000, 0));
        // The measured periods include the long one: 100 µs each, 350 µs once.
        assert_eq!(timing.period.count(), 10);
        assert_eq!(timing.period.max_ns(), 350_000);
    }
}
