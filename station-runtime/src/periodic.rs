//! One periodic runner for every station: a [`PeriodicTask`] on the real-time thread, its
//! records through a lock-free ring to a [`RecordSink`] on a recorder thread, flushed by a
//! [`FlushPolicy`]. The runner owns both threads (`<name>-control` and `<name>-monitor`); the tele-operation station
//! ([`crate::live`]) and the palpation station run on it.
//!
//! The task runs in the control period and must not allocate, lock or block: it pushes records
//! into a [`RecordRing`] (a full ring drops the record and counts it, the period goes on). The
//! sink does everything slow — writing, flushing, status — off the control thread, and may stop
//! the task through the run's [`StopRequest`] (a recording that fails).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::rt::{LoopTiming, PeriodClock, RealtimeConfig, SettingOutcome, prepare_current_thread};

/// Whether the task goes on after this period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Run the next period.
    Continue,
    /// End the run after this period.
    Stop,
}

/// What runs every period on the real-time thread.
pub trait PeriodicTask: Send + 'static {
    /// What each period hands the sink.
    type Record: Send + 'static;
    /// One period at `clock`, recording into `records`.
    fn period(&mut self, clock: &PeriodClock, records: &mut RecordRing<Self::Record>) -> Flow;
}

/// The control thread's end of the record ring.
#[derive(Debug)]
pub struct RecordRing<R> {
    tx: rtrb::Producer<R>,
    overflows: u64,
}

impl<R> RecordRing<R> {
    /// Hands `record` to the sink; a full ring drops it, counts it and says so (`false`).
    pub fn push(&mut self, record: R) -> bool {
        let taken = self.tx.push(record).is_ok();
        if !taken {
            self.overflows += 1;
        }
        taken
    }

    /// Records dropped so far because the ring was full.
    #[must_use]
    pub fn overflows(&self) -> u64 {
        self.overflows
    }
}

/// What takes the records, on the recorder thread.
pub trait RecordSink<R>: Send + 'static {
    /// One record, in the order the task pushed them.
    fn write(&mut self, record: R);
    /// The policy says it is time to make what was written durable.
    fn flush(&mut self);
    /// Called after every drain (about every [`RunSpec::poll`]) with the records still in the
    /// ring: other work off the control thread (status, commands).
    fn idle(&mut self, backlog: usize) {
        let _ = backlog;
    }
}

/// How often the sink flushes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlushPolicy {
    /// At least this often while the run lasts, and once at its end.
    pub every: Duration,
}

/// How a run is set up.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Threads are named `<name>-control` and `<name>-monitor`.
    pub name: String,
    /// The control thread's rate and real-time settings.
    pub realtime: RealtimeConfig,
    /// The most periods to run (`None`: until the task or the stop request ends it).
    pub max_periods: Option<u64>,
    /// Records the ring holds.
    pub ring_capacity: usize,
    /// When the sink flushes.
    pub flush: FlushPolicy,
    /// How long the recorder sleeps between drains.
    pub poll: Duration,
    /// `SCHED_FIFO` priority of the recorder thread (0: ordinary scheduling).
    pub recorder_fifo_priority: u8,
    /// Ends the run at the end of the period it is seen in.
    pub stop: StopRequest,
}

/// A finished run: the task and the sink back, and how the loop kept time.
#[derive(Debug)]
pub struct Finished<T, S> {
    /// The task as the last period left it.
    pub task: T,
    /// The sink, every record written and flushed.
    pub sink: S,
    /// The real-time settings and whether each was applied.
    pub outcomes: Vec<SettingOutcome>,
    /// The loop's timing.
    pub timing: LoopTiming,
    /// Periods run.
    pub periods: u64,
    /// Records dropped because the ring was full.
    pub overflows: u64,
}

/// A run could not start or a thread panicked.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A thread would not start.
    #[error("starting the {0} thread: {1}")]
    Spawn(&'static str, std::io::Error),
    /// A thread panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
}

/// Runs `task` every period of `spec.realtime` on a control thread and `sink` on a recorder
/// thread until the task stops, `spec.max_periods` have run or `spec.stop` is requested; waits
/// for both and gives them back.
///
/// # Errors
/// [`RunError`] when a thread does not start or panics.
pub fn run<T, S>(spec: RunSpec, mut task: T, mut sink: S) -> Result<Finished<T, S>, RunError>
where
    T: PeriodicTask,
    S: RecordSink<T::Record>,
{
    let (tx, mut rx) = rtrb::RingBuffer::<T::Record>::new(spec.ring_capacity);
    let done = Arc::new(AtomicBool::new(false));
    let recorder = {
        let done = done.clone();
        let (flush, poll, fifo) = (spec.flush, spec.poll, spec.recorder_fifo_priority);
        let name = spec.name.clone();
        std::thread::Builder::new()
            .name(format!("{}-monitor", spec.name))
            .spawn(move || {
                if fifo > 0
                    && let Err(why) = crate::rt::set_current_thread_fifo(fifo)
                {
                    tracing::warn!(station = %name, why = %why,
                        "recorder thread: real-time setting not applied");
                }
                let mut last_flush = Instant::now();
                loop {
                    let finished = done.load(Ordering::Acquire);
                    while let Ok(r) = rx.pop() {
                        sink.write(r);
                    }
                    sink.idle(rx.slots());
                    if last_flush.elapsed() >= flush.every {
                        sink.flush();
                        last_flush = Instant::now();
                    }
                    if finished && rx.is_empty() {
                        sink.flush();
                        return sink;
                    }
                    std::thread::sleep(poll);
                }
            })
            .map_err(|e| RunError::Spawn("recorder", e))?
    };
    let control = {
        let done = done.clone();
        let (realtime, max_periods, stop) = (spec.realtime.clone(), spec.max_periods, spec.stop);
        std::thread::Builder::new()
            .name(format!("{}-control", spec.name))
            .spawn(move || {
                let outcomes = prepare_current_thread(&realtime);
                let end = AtomicBool::new(false);
                let mut timing = LoopTiming::default();
                let mut records = RecordRing { tx, overflows: 0 };
                let mut periods = 0;
                crate::rt::run_periodic(&realtime, &end, max_periods, &mut timing, |c| {
                    periods += 1;
                    if task.period(&c, &mut records) == Flow::Stop || stop.requested() {
                        end.store(true, Ordering::Relaxed);
                    }
                });
                done.store(true, Ordering::Release);
                (task, outcomes, timing, periods, records.overflows)
            })
    };
    let control = match control {
        Ok(c) => c,
        Err(e) => {
            done.store(true, Ordering::Release);
            let _ = recorder.join();
            return Err(RunError::Spawn("control", e));
        }
    };
    let control = control.join();
    done.store(true, Ordering::Release);
    let sink = recorder
        .join()
        .map_err(|_| RunError::Panicked("recorder"))?;
    let (task, outcomes, timing, periods, overflows) =
        control.map_err(|_| RunError::Panicked("control"))?;
    Ok(Finished {
        task,
        sink,
        outcomes,
        timing,
        periods,
        overflows,
    })
}

/// A request to end a live run before its time: the control loop reads it once per period
/// (one relaxed load) and, when set, stops at the end of that period; the recording is then
/// finished and the summary written as for a run that ran its course. Stations set it from
/// SIGINT/SIGTERM (the `station` crate's `stop_on_signals`).
#[derive(Debug, Clone, Default)]
pub struct StopRequest(Arc<AtomicBool>);

impl StopRequest {
    /// The flag, for `signal_hook::flag::register`.
    #[must_use]
    pub fn flag(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }

    /// Asks the run to stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether a stop was asked for.
    #[must_use]
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Two requests are the same when they share their flag.
impl PartialEq for StopRequest {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts to `until` and stops, recording each period's index.
    struct Counter {
        until: u64,
    }

    impl PeriodicTask for Counter {
        type Record = u64;
        fn period(&mut self, clock: &PeriodClock, records: &mut RecordRing<u64>) -> Flow {
            assert!(records.push(clock.index), "the ring has room");
            if clock.index + 1 == self.until {
                Flow::Stop
            } else {
                Flow::Continue
            }
        }
    }

    #[derive(Default)]
    struct Collect {
        seen: Vec<u64>,
        flushed_through: usize,
        idles: u64,
    }

    impl RecordSink<u64> for Collect {
        fn write(&mut self, record: u64) {
            self.seen.push(record);
        }
        fn flush(&mut self) {
            self.flushed_through = self.seen.len();
        }
        fn idle(&mut self, _backlog: usize) {
            self.idles += 1;
        }
    }

    fn spec(max_periods: Option<u64>, stop: StopRequest) -> RunSpec {
        RunSpec {
            name: "test".into(),
            realtime: RealtimeConfig {
                rate_hz: 2_000.0,
                ..RealtimeConfig::default()
            },
            max_periods,
            ring_capacity: 64,
            flush: FlushPolicy {
                every: Duration::from_millis(10),
            },
            poll: Duration::from_millis(1),
            recorder_fifo_priority: 0,
            stop,
        }
    }

    #[test]
    fn the_sink_gets_every_record_in_order_flushed_at_the_end() {
        let f = run(
            spec(None, StopRequest::default()),
            Counter { until: 500 },
            Collect::default(),
        )
        .unwrap();
        assert_eq!(f.periods, 500);
        assert_eq!(f.sink.seen, (0..500).collect::<Vec<_>>());
        assert_eq!(f.sink.flushed_through, 500, "flushed once more at the end");
        assert!(f.sink.idles > 0);
        assert_eq!(f.timing.step.count(), 500);
        assert_eq!(f.overflows, 0);
    }

    #[test]
    fn max_periods_and_a_stop_request_end_the_run() {
        let f = run(
            spec(Some(20), StopRequest::default()),
            Counter { until: u64::MAX },
            Collect::default(),
        )
        .unwrap();
        assert_eq!((f.periods, f.sink.seen.len()), (20, 20));
        let stop = StopRequest::default();
        stop.request();
        let f = run(
            spec(None, stop),
            Counter { until: u64::MAX },
            Collect::default(),
        )
        .unwrap();
        assert_eq!(f.periods, 1, "seen in the first period");
    }
}
