//! `telehaptic-sim`: a whole master–slave trial in virtual time, running the stations' own
//! control code over the in-memory impaired link. Deterministic per seed.
//!
//! ```sh
//! telehaptic-sim run --scenario deploy/scenarios/forceps-soft.toml --compensation cdob \
//!     --impair "delay=50ms,jitter=5ms,loss=1%" --seconds 10 --json
//! telehaptic-sim live-metrics --master recordings/T-master-….mcap --slave recordings/T-slave-….mcap
//! ```
//!
//! `live-metrics` computes the same tracking metrics from a live trial's two recordings, so
//! virtual-time and live figures can be compared.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use control_core::rig::{Instrument, RigEnvironment};
use station_runtime::core::Compensation;
use station_runtime::scenario::Scenario;
use station_runtime::sim;

#[derive(Parser)]
#[command(version, about = "Virtual-time Telehaptic trials")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs one trial and prints its metrics.
    Run {
        /// The scenario (TOML); without it, forceps against the soft object, no impairment.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Overrides the scenario's compensation: none | cdob.
        #[arg(long)]
        compensation: Option<String>,
        /// Overrides the scenario's impairment, e.g. "delay=50ms,jitter=5ms,loss=1%".
        #[arg(long)]
        impair: Option<String>,
        /// Overrides the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Overrides the scenario's duration (s).
        #[arg(long)]
        seconds: Option<f64>,
        /// Prints JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Tracking metrics of a live trial from its master's and slave's recordings (one host).
    LiveMetrics {
        /// The master's recording.
        #[arg(long)]
        master: PathBuf,
        /// The slave's recording.
        #[arg(long)]
        slave: PathBuf,
        /// Seconds after both engaged that the analysis skips.
        #[arg(long, default_value_t = 1.0)]
        settle_s: f64,
        /// Prints JSON.
        #[arg(long)]
        json: bool,
    },
}

/// The scenario a recording was made with (its `trial.scenario_file` metadata), or the default.
fn recorded_scenario(r: &recording::read::Recording) -> Result<Scenario> {
    let text = r
        .metadata
        .get("trial")
        .and_then(|t| t.get("scenario_file"))
        .filter(|t| !t.trim().is_empty())
        .cloned()
        .unwrap_or_else(|| "instrument = \"forceps\"\nenvironment = \"soft\"\n".to_owned());
    Scenario::from_toml(&text).context("the recording's scenario")
}

fn live_metrics(
    master: &std::path::Path,
    slave: &std::path::Path,
    settle_s: f64,
    json: bool,
) -> Result<()> {
    let m = recording::read::read_recording(master)?;
    let s = recording::read::read_recording(slave)?;
    let scenario = recorded_scenario(&m)?;
    let trial = scenario.virtual_trial()?;
    let (core, _) = station_runtime::core::simulated_cores(
        &trial.rig,
        trial.compensation,
        trial.passivity,
        trial.limits,
    )?;
    let scaling = core.scaling();
    let metrics =
        station_runtime::metrics::from_recordings(&m, &s, scaling.alpha, scaling.beta, settle_s)
            .map_err(anyhow::Error::msg)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&metrics)?);
    } else {
        println!(
            "live trial: position RMS error {:.2} µm, aligned {:.2} µm (lag {:.0} ms) = {:.1} % of the {:.1} µm amplitude; force RMS error {:.4} N; peak tip force {:.4} N",
            metrics.raw_rms_m * 1e6,
            metrics.aligned_rms_m * 1e6,
            metrics.lag_s * 1e3,
            100.0 * metrics.aligned_rms_m / metrics.amplitude_m.max(1e-12),
            metrics.amplitude_m * 1e6,
            metrics.force_rms_n,
            metrics.peak_contact_n
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    let (scenario, compensation, impair, seed, seconds, json) = match Cli::parse().command {
        Command::Run {
            scenario,
            compensation,
            impair,
            seed,
            seconds,
            json,
        } => (scenario, compensation, impair, seed, seconds, json),
        Command::LiveMetrics {
            master,
            slave,
            settle_s,
            json,
        } => return live_metrics(&master, &slave, settle_s, json),
    };
    let mut s = match &scenario {
        Some(path) => Scenario::from_file(path)
            .with_context(|| format!("loading the scenario {}", path.display()))?,
        None => Scenario::from_toml(&format!(
            "instrument = {:?}\nenvironment = {:?}\n",
            "forceps", "soft"
        ))?,
    };
    if let Some(c) = compensation {
        s.compensation = Compensation::from_name(&c).map_err(anyhow::Error::msg)?;
    }
    if let Some(i) = impair {
        s.impairment = i;
    }
    if let Some(seed) = seed {
        s.seed = seed;
    }
    if let Some(seconds) = seconds {
        s.seconds = seconds;
    }
    let trial = s.virtual_trial().context("building the trial")?;
    let m = sim::run(&trial).context("running the trial")?;
    if json {
        println!("{}", serde_json::to_string_pretty(&m)?);
        return Ok(());
    }
    let instrument = match s.instrument {
        Instrument::Forceps => "forceps",
        Instrument::Probe => "probe",
    };
    let environment = match s.environment {
        RigEnvironment::Free => "free",
        RigEnvironment::Soft => "soft",
        RigEnvironment::Hard => "hard",
    };
    println!(
        "{instrument} / {environment}, compensation {}, impairment {:?}, seed {}",
        m.method, s.impairment, s.seed
    );
    println!("  stable                       {}", m.stable);
    println!(
        "  position RMS error           {:.2} µm",
        m.position_rms_error_m * 1e6
    );
    println!(
        "  position RMS error, aligned  {:.2} µm (lag {:.0} ms)",
        m.position_rms_error_aligned_m * 1e6,
        m.alignment_delay_s * 1e3
    );
    println!(
        "  motion amplitude             {:.1} µm",
        m.motion_amplitude_m * 1e6
    );
    println!(
        "  force RMS error |f_m + βf_s| {:.4} N",
        m.force_rms_error_n
    );
    println!("  peak tip force               {:.4} N", m.peak_tip_force_n);
    println!(
        "  final states                 master {}, slave {}",
        m.master_state.as_str(),
        m.slave_state.as_str()
    );
    println!(
        "  simulated {:.1} s in {:.2} s ({:.0}× real time)",
        m.simulated_s,
        m.wall_s,
        m.simulated_s / m.wall_s
    );
    Ok(())
}
