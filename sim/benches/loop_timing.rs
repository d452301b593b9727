//! `loop-timing`: one station's control period (the slave's `StationCore::step` on its
//! simulated device, samples looped back from a master core) run by the real-time loop at
//! 10 kHz for each waiting strategy, printing lateness quantiles, overruns and missed
//! deadlines. Run: `cargo bench -p station-runtime --bench loop_timing [-- --seconds 10]
//! [--fifo 50] [--cpu 1]`. Compare the strategies in the same run; the figures move with
//! whatever else the machine is doing.

use std::sync::atomic::AtomicBool;

use plant::rig::{RigConfig, RigEnvironment};

use control_core::pipeline::Instrument;
use sim::simulated_cores;
use station_runtime::compensation::Compensation;
use station_runtime::core::PassivityConfig;
use station_runtime::rt::{
    LoopTiming, RealtimeConfig, WaitStrategy, prepare_current_thread, run_periodic,
};
use station_runtime::supervisor::SafetyLimits;

fn arg(args: &[String], flag: &str) -> Option<String> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = arg(&args, "--seconds").map_or(5.0, |s| s.parse().expect("seconds"));
    // Ordinary scheduling unless asked: the bench compares the waiting strategies alone.
    let fifo: u8 = arg(&args, "--fifo").map_or(0, |s| s.parse().expect("priority 1-99"));
    let cpu = arg(&args, "--cpu").map(|s| s.parse().expect("cpu index"));
    println!(
        "{:<20} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "wait",
        "periods",
        "late_p50",
        "late_p99",
        "late_p999",
        "late_max",
        "step_p99",
        "overrun",
        "missed%"
    );
    for wait in [
        WaitStrategy::Sleep,
        WaitStrategy::SleepThenSpin { spin_us: 20 },
        WaitStrategy::SleepThenSpin { spin_us: 60 },
        WaitStrategy::Spin,
    ] {
        let config = RealtimeConfig {
            wait,
            fifo_priority: fifo,
            cpu,
            ..RealtimeConfig::default()
        };
        let handle = std::thread::spawn(move || {
            let outcomes = prepare_current_thread(&config);
            let (mut master, mut slave) = simulated_cores(
                &RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft),
                Compensation::None(Default::default()),
                PassivityConfig::default(),
                SafetyLimits::default(),
            )
            .expect("station cores");
            master.supervisor().start();
            slave.supervisor().start();
            let stop = AtomicBool::new(false);
            let mut timing = LoopTiming::default();
            let periods = (seconds * config.rate_hz) as u64;
            let (mut from_master, mut from_slave) = (None, None);
            run_periodic(&config, &stop, Some(periods), &mut timing, |c| {
                let m = master.step(c.now_s, from_slave.as_ref(), false);
                let s = slave.step(c.now_s, from_master.as_ref(), false);
                (from_master, from_slave) = (Some(m.sample), Some(s.sample));
            });
            (outcomes, timing)
        });
        let (outcomes, t) = handle.join().expect("loop thread");
        for o in outcomes.iter().filter(|o| o.result.is_err()) {
            eprintln!("  {}: {}", o.setting, o.result.as_ref().unwrap_err());
        }
        let us = |ns: u64| ns as f64 / 1e3;
        let name = match wait {
            WaitStrategy::Sleep => "sleep".to_owned(),
            WaitStrategy::SleepThenSpin { spin_us } => format!("sleep+spin {spin_us}us"),
            WaitStrategy::Spin => "spin".to_owned(),
        };
        println!(
            "{:<20} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>8.3}",
            name,
            t.step.count(),
            us(t.lateness.quantile_ns(0.5)),
            us(t.lateness.quantile_ns(0.99)),
            us(t.lateness.quantile_ns(0.999)),
            us(t.lateness.max_ns()),
            us(t.step.quantile_ns(0.99)),
            t.overruns,
            100.0 * t.missed as f64 / (t.step.count() + t.missed) as f64
        );
    }
    println!("(µs; both stations' cores in one thread: master + slave step per period)");
}
