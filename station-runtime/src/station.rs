//! What both station binaries do, once: read the scenario (what the trial is) and the station
//! config (where and how this station runs), apply the command-line overrides, open Zenoh and
//! run the station live. `master-station` and `slave-station` only say which role they are.
//!
//! Default endpoints, on loopback: the slave listens on `tcp/127.0.0.1:7447`; the master
//! listens on `tcp/127.0.0.1:7448` and connects to the slave. Any Zenoh client that connects
//! to either sees every station's keys. Other hosts and transports through `--config`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use control_core::bilateral::Role;
use protocol::keyexpr::TrialName;
use protocol::zenoh_link::{ZenohConfig, ZenohLink};
use serde::Deserialize;

use crate::core::{Compensation, simulated_cores};
use crate::live::{LiveOptions, LiveSummary, run_live};
use crate::rt::RealtimeConfig;
use crate::scenario::Scenario;

/// Where the slave listens by default.
pub const DEFAULT_SLAVE_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// Where the master listens by default.
pub const DEFAULT_MASTER_ENDPOINT: &str = "tcp/127.0.0.1:7448";

/// Where and how a station runs (TOML, `--config`).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// The Zenoh session; the role's loopback defaults when absent.
    #[serde(default)]
    pub zenoh: Option<ZenohConfig>,
    /// The control thread.
    #[serde(default)]
    pub realtime: RealtimeConfig,
}

impl StationConfig {
    /// Reads a file.
    ///
    /// # Errors
    /// Unreadable, malformed, or an unknown field (named).
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the station config {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("station config {}", path.display()))
    }

    /// The Zenoh session for `role`.
    #[must_use]
    pub fn zenoh_for(&self, role: Role) -> ZenohConfig {
        self.zenoh.clone().unwrap_or_else(|| default_zenoh(role))
    }
}

/// The loopback default for `role` (module docs).
#[must_use]
pub fn default_zenoh(role: Role) -> ZenohConfig {
    match role {
        Role::Slave => ZenohConfig {
            listen: vec![DEFAULT_SLAVE_ENDPOINT.into()],
            ..ZenohConfig::default()
        },
        Role::Master => ZenohConfig {
            listen: vec![DEFAULT_MASTER_ENDPOINT.into()],
            connect: vec![DEFAULT_SLAVE_ENDPOINT.into()],
            ..ZenohConfig::default()
        },
    }
}

/// The command line both stations take.
#[derive(Debug, Clone, clap::Parser)]
pub struct StationArgs {
    /// What the trial is (TOML, e.g. `deploy/scenarios/forceps-soft.toml`); forceps on the soft
    /// object without impairment when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Where and how this station runs (TOML: `[zenoh]`, `[realtime]`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The trial's name in the key expressions.
    #[arg(long, default_value = "default")]
    pub trial: String,
    /// Overrides the scenario's duration (s).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Overrides the scenario's compensation: none | cdob.
    #[arg(long)]
    pub compensation: Option<String>,
    /// Overrides the scenario's impairment (injected on this station's receiving side).
    #[arg(long)]
    pub impair: Option<String>,
    /// Prints the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

impl StationArgs {
    /// The scenario with the overrides applied.
    ///
    /// # Errors
    /// An unreadable scenario or a refused override.
    pub fn scenario(&self) -> Result<Scenario> {
        let mut s = match &self.scenario {
            Some(path) => Scenario::from_file(path)
                .with_context(|| format!("loading the scenario {}", path.display()))?,
            None => Scenario::from_toml("instrument = \"forceps\"\nenvironment = \"soft\"\n")?,
        };
        if let Some(c) = &self.compensation {
            s.compensation = Compensation::from_name(c).map_err(anyhow::Error::msg)?;
        }
        if let Some(i) = &self.impair {
            s.impairment.clone_from(i);
        }
        if let Some(seconds) = self.seconds {
            if !(seconds.is_finite() && seconds > 0.0) {
                bail!("--seconds must be positive, got {seconds}");
            }
            s.seconds = seconds;
        }
        Ok(s)
    }
}

/// The wire protocol's name for a control role (the two crates cannot see each other).
fn wire_role(role: Role) -> protocol::Role {
    match role {
        Role::Master => protocol::Role::Master,
        Role::Slave => protocol::Role::Slave,
    }
}

/// Runs this process as the `role` station.
///
/// # Errors
/// Refused configuration, a Zenoh session that cannot open, or a failed thread.
pub fn run_station(role: Role, args: &StationArgs) -> Result<LiveSummary> {
    let scenario = args.scenario()?;
    let config = match &args.config {
        Some(path) => StationConfig::from_file(path)?,
        None => StationConfig::default(),
    };
    let trial = TrialName::new(&args.trial).with_context(|| format!("--trial {:?}", args.trial))?;
    let virtual_trial = scenario.virtual_trial()?;
    let (master, slave) = simulated_cores(
        &virtual_trial.rig,
        virtual_trial.compensation,
        virtual_trial.limits,
    )?;
    let zenoh = config.zenoh_for(role);
    let open = move || {
        ZenohLink::open(&zenoh, &trial, wire_role(role)).map_err(|e| format!("zenoh session: {e}"))
    };
    let options = LiveOptions {
        realtime: config.realtime,
        seconds: scenario.seconds,
        impairment: virtual_trial.impairment,
    };
    let summary = match role {
        Role::Master => run_live(role, master, open, &options)?,
        Role::Slave => run_live(role, slave, open, &options)?,
    };
    Ok(summary)
}

/// Prints a summary for a person (or JSON).
pub fn print_summary(summary: &LiveSummary, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
        return Ok(());
    }
    let t = &summary.timing;
    println!("{} station", summary.role);
    println!(
        "  final state          {}{}",
        summary.state.as_str(),
        summary
            .reason
            .map(|r| format!(" ({})", r.as_str()))
            .unwrap_or_default()
    );
    println!(
        "  loop                 {} periods, lateness p50 {:.1} / p99 {:.1} / p99.9 {:.1} / max {:.1} µs, step p99 {:.1} µs",
        t.periods,
        t.lateness_p50_us,
        t.lateness_p99_us,
        t.lateness_p999_us,
        t.lateness_max_us,
        t.step_p99_us
    );
    println!(
        "  deadlines            {} overruns, {} missed ({:.3} %)",
        t.overruns,
        t.missed,
        100.0 * t.missed_fraction
    );
    println!(
        "  link                 {} samples sent, {} received, {} rejected, {} ring drops",
        summary.samples_sent, summary.samples_received, summary.frames_rejected, summary.ring_drops
    );
    println!(
        "  engaged              {} periods, position error as seen {:.2} µm RMS",
        summary.engaged_periods,
        summary.position_rms_error_seen_m * 1e6
    );
    Ok(())
}
