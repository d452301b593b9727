//! `telehaptic-sim`: a whole master–slave trial in virtual time, running the stations' own
//! control code over the in-memory impaired link. Deterministic per seed.
//!
//! ```sh
//! telehaptic-sim run --scenario deploy/scenarios/forceps-soft.toml --compensation cdob \
//!     --impair "delay=50ms,jitter=5ms,loss=1%" --seconds 10 --json
//! ```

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
}

fn main() -> Result<()> {
    let Command::Run {
        scenario,
        compensation,
        impair,
        seed,
        seconds,
        json,
    } = Cli::parse().command;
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
