//! How fast the recorder writes periods, against the 10 kHz a station produces: one thread
//! writes `--periods` records (a moving sample, so zstd sees realistic data) into an MCAP file,
//! flushing a chunk every 1 000 periods as the monitor thread does every 100 ms at 10 kHz.
//! The baseline, in the same run, is the JSON encoding alone into memory (what every period
//! costs before compression and the file). Run:
//! `cargo bench -p recording --bench recorder_throughput [-- --periods N]`.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Instant;

use recording::record::PeriodRecord;
use recording::writer::RecordingWriter;

/// Periods a station produces per second at the thesis's 0.1 ms.
const STATION_RATE_HZ: f64 = 10_000.0;
/// Periods between flushes: the monitor's 100 ms at 10 kHz.
const FLUSH_EVERY: u64 = 1_000;

fn record(period: u64) -> PeriodRecord {
    let t = period as f64 * 1e-4;
    let q = 3e-4 * (1.0 - (2.0 * std::f64::consts::PI * 0.71 * t).cos());
    PeriodRecord {
        time_ns: 1_000_000_000 + period * 100_000 + period % 7 * 1_000,
        period,
        lateness_ns: 2_000 + period % 13 * 300,
        state: "engaged",
        reason: None,
        position_m: q,
        velocity_m_s: q * 4.46,
        force_n: 500.0 * q,
        remote_seq: Some(period as u32),
        remote_age_s: Some(3e-4),
        data_age_s: Some(0.02),
        received_position_m: Some(q * 0.99),
        remote_position_m: q * 0.995,
        remote_velocity_m_s: q * 4.4,
        remote_force_n: -500.0 * q,
        acceleration_ref_m_s2: 12.5 * q * 1e3,
        current_a: 0.1 * q * 1e3,
        rtt_s: Some(3.4e-3),
        cdob_round_trip_ticks: None,
        passivity_observer_j: 1e-6 * t,
        passivity_damping_n_s_m: 0.0,
        channel_observer_j: 1e-6 * t,
        true_position_m: Some(q * 1.001),
        contact_force_n: Some(480.0 * q),
    }
}

fn main() -> anyhow::Result<()> {
    let mut periods: u64 = 200_000;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--periods" {
            periods = args
                .next()
                .ok_or_else(|| anyhow::anyhow!("--periods needs a number"))?
                .parse()?;
        }
        // cargo bench passes `--bench`; anything else is not ours.
    }
    anyhow::ensure!(periods > 0, "--periods must be positive");

    let t = Instant::now();
    let mut buf = Vec::with_capacity(1024);
    let mut bytes = 0usize;
    for k in 0..periods {
        buf.clear();
        serde_json::to_writer(&mut buf, &record(k))?;
        bytes += black_box(buf.len());
    }
    let encode_s = t.elapsed().as_secs_f64();

    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bench.mcap");
    let t = Instant::now();
    let mut writer = RecordingWriter::create(&path, &BTreeMap::new())?;
    for k in 0..periods {
        writer.write_period(&record(k))?;
        if (k + 1) % FLUSH_EVERY == 0 {
            writer.flush()?;
        }
    }
    writer.finish()?;
    let write_s = t.elapsed().as_secs_f64();
    let file_bytes = std::fs::metadata(&path)?.len();

    let rate = |s: f64| periods as f64 / s;
    println!("recorder throughput, {periods} periods (flush every {FLUSH_EVERY}):");
    println!(
        "  JSON encoding only (baseline)  {:>12.0} periods/s  {:>6.2} µs/period  {:.0} B/period",
        rate(encode_s),
        encode_s * 1e6 / periods as f64,
        bytes as f64 / periods as f64
    );
    println!(
        "  MCAP, zstd level 1, to a file  {:>12.0} periods/s  {:>6.2} µs/period  {:.1} B/period on disk",
        rate(write_s),
        write_s * 1e6 / periods as f64,
        file_bytes as f64 / periods as f64
    );
    println!(
        "  headroom over one 10 kHz station: {:.1}× (the writer costs {:.1}× the encoding alone)",
        rate(write_s) / STATION_RATE_HZ,
        write_s / encode_s
    );
    Ok(())
}
