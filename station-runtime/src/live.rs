//! A live station: the [`StationCore`] on the real-time thread, the link on an I/O thread,
//! and lock-free single-producer/single-consumer rings between them (`../shared/DESIGN.md` §3).
//!
//! ```text
//!   RT thread (run_periodic)                    link thread
//!   ┌──────────────────────────┐  outgoing   ┌─────────────────────────────┐
//!   │ newest ← incoming ring   │ ──ring────► │ encode → link.send_sample   │
//!   │ core.step(now, newest)   │             │ link.try_recv_sample →      │
//!   │ sample → outgoing ring   │ ◄──ring──── │   decode_into → incoming    │
//!   └──────────────────────────┘  incoming   └─────────────────────────────┘
//! ```
//!
//! The control thread never touches the network, a lock or the allocator: it pops decoded
//! samples and pushes its own (full rings drop and count, they never block). The link thread
//! owns the transport (and an [`Impaired`] wrapper when the trial injects a network profile)
//! and polls it every [`LINK_POLL_US`] µs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use control_core::bilateral::Role;
use protocol::clock::MonotonicClock;
use protocol::impair::{Impaired, ImpairmentProfile};
use protocol::{Expect, Frame, Heartbeat, Link, Message, Sample, decode_into};
use serde::Serialize;

use crate::core::StationCore;
use crate::device::Device;
use crate::rt::{LoopTiming, RealtimeConfig, prepare_current_thread, run_periodic};
use crate::supervisor::{FaultReason, SafetyState};

/// How often the link thread polls its transport (µs).
pub const LINK_POLL_US: u64 = 50;
/// Samples buffered in each direction between the threads.
const RING_CAPACITY: usize = 1024;

/// A live run.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// The control thread.
    pub realtime: RealtimeConfig,
    /// How long to run (s).
    pub seconds: f64,
    /// Injected on this station's receiving side (none when default).
    pub impairment: ImpairmentProfile,
}

/// Lateness and step-time figures (µs) of the control loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingSummary {
    /// Periods run.
    pub periods: u64,
    /// Median start lateness.
    pub lateness_p50_us: f64,
    /// 99th percentile lateness.
    pub lateness_p99_us: f64,
    /// 99.9th percentile lateness.
    pub lateness_p999_us: f64,
    /// Largest lateness.
    pub lateness_max_us: f64,
    /// 99th percentile of the body's duration.
    pub step_p99_us: f64,
    /// Bodies that ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped.
    pub missed: u64,
    /// Fraction of deadlines missed or overrun.
    pub missed_fraction: f64,
}

impl TimingSummary {
    fn from(t: &LoopTiming) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        let periods = t.step.count();
        Self {
            periods,
            lateness_p50_us: us(t.lateness.quantile_ns(0.5)),
            lateness_p99_us: us(t.lateness.quantile_ns(0.99)),
            lateness_p999_us: us(t.lateness.quantile_ns(0.999)),
            lateness_max_us: us(t.lateness.max_ns()),
            step_p99_us: us(t.step.quantile_ns(0.99)),
            overruns: t.overruns,
            missed: t.missed,
            missed_fraction: (t.overruns + t.missed) as f64 / (periods + t.missed).max(1) as f64,
        }
    }
}

/// What a live run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveSummary {
    /// `master` or `slave`.
    pub role: &'static str,
    /// Control-loop timing.
    pub timing: TimingSummary,
    /// Final supervisor state.
    pub state: SafetyState,
    /// Its reason, if not running normally.
    pub reason: Option<FaultReason>,
    /// Periods spent engaged.
    pub engaged_periods: u64,
    /// RMS of `q_m − α q_s` as this station saw it while engaged (m): local position against the
    /// remote state the law used.
    pub position_rms_error_seen_m: f64,
    /// Samples sent to and received from the link.
    pub samples_sent: u64,
    /// Samples received (after impairment) and decoded.
    pub samples_received: u64,
    /// Frames that did not decode as samples.
    pub frames_rejected: u64,
    /// Samples dropped because a ring between the threads was full.
    pub ring_drops: u64,
}

#[derive(Default)]
struct LinkCounters {
    sent: AtomicU64,
    received: AtomicU64,
    rejected: AtomicU64,
    ring_drops: AtomicU64,
}

/// A live run failed before it could start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The link could not be opened.
    #[error("opening the link: {0}")]
    Link(String),
    /// The impairment profile was refused.
    #[error("impairment: {0}")]
    Impairment(#[from] protocol::impair::ProfileError),
    /// A thread could not be started or died.
    #[error("{0}")]
    Thread(String),
}

/// The link thread's loop: until `stop`, forward outgoing samples and decode incoming ones.
fn pump<L: Link>(
    mut link: L,
    mut outgoing: rtrb::Consumer<Sample>,
    mut incoming: rtrb::Producer<Sample>,
    stop: &AtomicBool,
    counters: &LinkCounters,
) {
    let mut received = Message::Heartbeat(Heartbeat {
        seq: 0,
        sender_time_ns: 0,
    });
    while !stop.load(Ordering::Relaxed) {
        while let Ok(sample) = outgoing.pop() {
            if let Ok(frame) = Frame::encode(1, &Message::Sample(sample))
                && link.send_sample(&frame).is_ok()
            {
                counters.sent.fetch_add(1, Ordering::Relaxed);
            }
        }
        while let Ok(Some(frame)) = link.try_recv_sample() {
            match decode_into(frame.as_slice(), &Expect::ANY, &mut received) {
                Ok(_) => {
                    if let Message::Sample(s) = &received {
                        counters.received.fetch_add(1, Ordering::Relaxed);
                        if incoming.push(*s).is_err() {
                            counters.ring_drops.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
                Err(_) => {
                    counters.rejected.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        std::thread::sleep(Duration::from_micros(LINK_POLL_US));
    }
}

/// Runs `core` live for `options.seconds` over the link `open_link` creates (on the link
/// thread, so the transport need not be `Send`).
///
/// # Errors
/// [`LiveError`] when the link cannot be opened or a thread fails.
pub fn run_live<D, L, F>(
    role: Role,
    mut core: StationCore<D>,
    open_link: F,
    options: &LiveOptions,
) -> Result<LiveSummary, LiveError>
where
    D: Device + Send + 'static,
    L: Link,
    F: FnOnce() -> Result<L, String> + Send + 'static,
{
    let (out_tx, out_rx) = rtrb::RingBuffer::<Sample>::new(RING_CAPACITY);
    let (in_tx, mut in_rx) = rtrb::RingBuffer::<Sample>::new(RING_CAPACITY);
    let stop_link = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(LinkCounters::default());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let impairment = options.impairment.clone();
    impairment.validate()?;
    let link_thread = {
        let (stop, counters) = (stop_link.clone(), counters.clone());
        std::thread::Builder::new()
            .name(format!("{}-link", role_name(role)))
            .spawn(move || match open_link() {
                Ok(link) => {
                    let _ = ready_tx.send(Ok(()));
                    if impairment == ImpairmentProfile::default() {
                        pump(link, out_rx, in_tx, &stop, &counters);
                    } else {
                        match Impaired::new(link, MonotonicClock::new(), impairment) {
                            Ok(impaired) => pump(impaired, out_rx, in_tx, &stop, &counters),
                            Err(e) => {
                                let _ = ready_tx.send(Err(e.to_string()));
                            }
                        }
                    }
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .map_err(|e| LiveError::Thread(format!("starting the link thread: {e}")))?
    };
    ready_rx
        .recv()
        .map_err(|_| LiveError::Thread("the link thread died while opening".into()))?
        .map_err(LiveError::Link)?;

    let realtime = options.realtime.clone();
    let seconds = options.seconds;
    let counters_rt = counters.clone();
    let rt_thread = std::thread::Builder::new()
        .name(format!("{}-control", role_name(role)))
        .spawn(move || {
            let outcomes = prepare_current_thread(&realtime);
            let stop = AtomicBool::new(false);
            let mut timing = LoopTiming::default();
            let periods = (seconds * realtime.rate_hz).round() as u64;
            let mut out_tx = out_tx;
            let (mut engaged, mut err_sq) = (0_u64, 0.0_f64);
            core.supervisor().start();
            let mut last = None;
            run_periodic(&realtime, &stop, Some(periods), &mut timing, |c| {
                let mut newest = None;
                while let Ok(s) = in_rx.pop() {
                    newest = Some(s);
                }
                let out = core.step(c.now_s, newest.as_ref(), false);
                if out_tx.push(out.sample).is_err() {
                    counters_rt.ring_drops.fetch_add(1, Ordering::Relaxed);
                }
                if out.state == SafetyState::Engaged {
                    let e = match role {
                        Role::Master => out.local.position_m[0] - out.remote_used.position_m[0],
                        Role::Slave => out.remote_used.position_m[0] - out.local.position_m[0],
                    };
                    engaged += 1;
                    err_sq += e * e;
                }
                last = Some((out.state, core.supervisor().reason()));
            });
            (outcomes, timing, engaged, err_sq, last)
        })
        .map_err(|e| LiveError::Thread(format!("starting the control thread: {e}")))?;
    let (outcomes, timing, engaged, err_sq, last) = rt_thread
        .join()
        .map_err(|_| LiveError::Thread("the control thread panicked".into()))?;
    stop_link.store(true, Ordering::Relaxed);
    link_thread
        .join()
        .map_err(|_| LiveError::Thread("the link thread panicked".into()))?;
    for o in &outcomes {
        if let Err(why) = &o.result {
            eprintln!(
                "{}: real-time setting {} not applied: {why}",
                role_name(role),
                o.setting
            );
        }
    }
    let (state, reason) = last.unwrap_or((SafetyState::Idle, None));
    Ok(LiveSummary {
        role: role_name(role),
        timing: TimingSummary::from(&timing),
        state,
        reason,
        engaged_periods: engaged,
        position_rms_error_seen_m: if engaged == 0 {
            0.0
        } else {
            (err_sq / engaged as f64).sqrt()
        },
        samples_sent: counters.sent.load(Ordering::Relaxed),
        samples_received: counters.received.load(Ordering::Relaxed),
        frames_rejected: counters.rejected.load(Ordering::Relaxed),
        ring_drops: counters.ring_drops.load(Ordering::Relaxed),
    })
}

fn role_name(role: Role) -> &'static str {
    match role {
        Role::Master => "master",
        Role::Slave => "slave",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::{Compensation, simulated_cores};
    use crate::supervisor::SafetyLimits;
    use control_core::rig::{Instrument, RigConfig, RigEnvironment};
    use protocol::memory::MemoryLink;

    #[test]
    fn two_live_stations_engage_over_an_in_memory_link() {
        let (master, slave) = simulated_cores(
            &RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft),
            Compensation::None,
            SafetyLimits::default(),
        )
        .unwrap();
        let (a, b) = MemoryLink::pair(4096);
        let options = LiveOptions {
            realtime: RealtimeConfig::default(),
            seconds: 0.5,
            impairment: "delay=5ms".parse().unwrap(),
        };
        let slave_options = options.clone();
        let slave_run =
            std::thread::spawn(move || run_live(Role::Slave, slave, move || Ok(b), &slave_options));
        let m = run_live(Role::Master, master, move || Ok(a), &options).unwrap();
        let s = slave_run.join().unwrap().unwrap();
        for summary in [&m, &s] {
            assert_eq!(summary.timing.periods, 5_000);
            assert!(summary.samples_sent > 4_900, "{summary:?}");
            assert!(summary.samples_received > 4_000, "{summary:?}");
            assert!(summary.engaged_periods > 0, "{summary:?}");
            assert_eq!(summary.frames_rejected, 0);
        }
        assert_eq!(s.reason, None, "{s:?}");
    }
}
