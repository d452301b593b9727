//! What both station binaries do, once: read the scenario (what the trial is) and the station
//! config (where and how this station runs), apply the command-line overrides, open Zenoh and
//! run the station live. `master-station` and `slave-station` only say which role they are.
//!
//! Default endpoints, on loopback: the slave listens on `tcp/127.0.0.1:7447`; the master
//! listens on `tcp/127.0.0.1:7448` and connects to the slave. Any Zenoh client that connects
//! to either sees every station's keys. Other hosts and transports through `--config`.
//!
//! A station that records also serves its recordings directory over Zenoh
//! (`recording::serve`), so a status service on another host can list and fetch them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use control_core::bilateral::Role;
use protocol::keyexpr::TrialName;
use protocol::status::StationStatus;
use protocol::supervision::Supervision;
use protocol::zenoh_link::{ZenohConfig, ZenohLink, ZenohSupervision};
use protocol::{Frame, Hello, LinkError};
use recording::serve::RecordingsServer;
use serde::Deserialize;

use station_runtime::compensation::Compensation;

use palpation_station::{PalpationSummary, PalpationTrial};
use sim::scenario::Scenario;
use sim::simulated_cores;
use station_runtime::handshake::params_digest;
use station_runtime::live::{LiveOptions, LiveSummary, RecordingTarget, run_live};
use station_runtime::periodic::StopRequest;
use station_runtime::rt::RealtimeConfig;

pub use protocol::zenoh_link::{DEFAULT_MASTER_ENDPOINT, DEFAULT_SLAVE_ENDPOINT};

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
    /// Where trial recordings go.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// How samples go on the wire.
    #[serde(default)]
    pub link: LinkConfig,
    /// Who may resume and start this station.
    #[serde(default)]
    pub operator: OperatorConfig,
}

/// Who may resume and start this station (`[operator]`): commands on its `…/command` key
/// signed with its site's operator key ([`protocol::operator`]). An e-stop is taken from
/// anyone.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorConfig {
    /// The site's operator key (64 hex digits, mode 600), created if missing; by default
    /// `$TELEHAPTIC_OPERATOR_KEY`, else `~/.config/telehaptic/operator.key`
    /// ([`protocol::operator::default_key_path`]), which web-status on the same host reads too.
    #[serde(default)]
    pub key_file: Option<PathBuf>,
}

/// How a station's samples go on the wire (`[link]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// The longest a sample waits to be sent (ms): the link thread sends every period's
    /// sample, grouped in one transport message per interval (`live` module docs, "Samples
    /// go in packets"). 0 sends each period's on its own.
    #[serde(default = "default_packet_interval_ms")]
    pub packet_interval_ms: f64,
}

fn default_packet_interval_ms() -> f64 {
    1.0
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            packet_interval_ms: default_packet_interval_ms(),
        }
    }
}

impl LinkConfig {
    /// Samples per packet at `rate_hz`: the interval's periods, at least one.
    ///
    /// # Errors
    /// The interval is not a finite number from 0 up to the most a batch carries.
    pub fn samples_per_packet(&self, rate_hz: f64) -> Result<usize> {
        let periods = self.packet_interval_ms * 1e-3 * rate_hz;
        let max = protocol::MAX_BATCH_FRAMES;
        if !(periods.is_finite() && (0.0..=max as f64 + 0.5).contains(&periods)) {
            bail!(
                "link.packet_interval_ms: {} ms is {periods:.1} periods at {rate_hz} Hz; \
                 0 to {max} periods are allowed",
                self.packet_interval_ms
            );
        }
        Ok((periods.round() as usize).max(1))
    }
}

/// Where and whether a station records (`[recording]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// Record every period of every trial (default on).
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// The directory (created if missing); `recordings` in the working directory by default.
    #[serde(default = "default_record_dir")]
    pub dir: PathBuf,
    /// Bytes a second the station reads from disk at most to answer recordings queries
    /// (`recording::serve`; default 8 MiB/s).
    #[serde(default = "default_serve_bytes_per_s")]
    pub serve_bytes_per_s: f64,
}

fn default_serve_bytes_per_s() -> f64 {
    recording::serve::ServeLimits::default().bytes_per_s
}

fn default_true() -> bool {
    true
}

fn default_record_dir() -> PathBuf {
    PathBuf::from("recordings")
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: default_record_dir(),
            serve_bytes_per_s: default_serve_bytes_per_s(),
        }
    }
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
    /// Overrides the scenario's compensation: none | cdob | tdpa | wave | mmt.
    #[arg(long)]
    pub compensation: Option<String>,
    /// Overrides the scenario's impairment (injected on this station's receiving side).
    #[arg(long)]
    pub impair: Option<String>,
    /// Overrides the scenario's impairment with a named profile of `deploy/profiles/` or a
    /// profile file (injected likewise).
    #[arg(long, conflicts_with = "impair")]
    pub profile: Option<String>,
    /// Overrides the config's recording directory.
    #[arg(long)]
    pub record_dir: Option<PathBuf>,
    /// Records nothing.
    #[arg(long, conflicts_with = "record_dir")]
    pub no_record: bool,
    /// Prints the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Logs as JSON lines (structured `tracing` events on stderr); `RUST_LOG` filters.
    #[arg(long)]
    pub log_json: bool,
}

/// The slave station's command line: a bilateral trial's, or a palpation trial's (thesis ch. 5,
/// the slave's measurement device alone).
#[derive(Debug, Clone, clap::Parser)]
pub struct SlaveArgs {
    /// What both stations take.
    #[command(flatten)]
    pub station: StationArgs,
    /// Runs a palpation trial (TOML, e.g. `deploy/palpation/tubule-live.toml`) instead of a
    /// bilateral one: the slave's measurement device alone, no peer, no Zenoh.
    #[arg(long, conflicts_with_all = ["scenario", "compensation", "impair", "profile", "seconds"])]
    pub palpation: Option<PathBuf>,
    /// With `--palpation`: run in virtual time, as fast as the machine goes (deterministic for
    /// the trial's seed) instead of on the real-time thread.
    #[arg(long = "virtual", requires = "palpation")]
    pub virtual_time: bool,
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
        if s.deadband.is_some() {
            bail!(
                "the scenario's `deadband` runs in virtual-time trials (telehaptic-sim) only: the stations send every period"
            );
        }
        if let Some(c) = &self.compensation {
            s.compensation = Compensation::from_name(c).map_err(anyhow::Error::msg)?;
        }
        if let Some(i) = &self.impair {
            s.impairment.clone_from(i);
            s.profile = None;
        }
        if let Some(p) = &self.profile {
            s.impairment.clear();
            s.profile = Some(p.clone());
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

/// Starts `tracing` on stderr: human-readable, or JSON lines with `--log-json`; the level
/// from `RUST_LOG` (default `info`).
pub fn init_logging(json: bool) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    use std::io::IsTerminal;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    // A second initialisation (tests running several stations in one process) keeps the first.
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}

/// SIGINT and SIGTERM end the trial early but cleanly: the control loop stops at the end of
/// its period, the recording is finished and the summary printed (marked `interrupted`). A
/// second signal of either kind exits at once with status 130 (the first one having failed to
/// stop a hung run).
///
/// # Errors
/// The handlers could not be installed.
pub fn stop_on_signals() -> Result<StopRequest> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let stop = StopRequest::default();
    for signal in [SIGINT, SIGTERM] {
        // Order matters: the conditional exit sees the flag the plain handler set the first
        // time, so only a second signal exits.
        signal_hook::flag::register_conditional_shutdown(signal, 130, stop.flag())
            .context("installing the signal handlers")?;
        signal_hook::flag::register(signal, stop.flag())
            .context("installing the signal handlers")?;
    }
    Ok(stop)
}

/// The parameter digest both stations compare in the handshake: what they must agree on to
/// run one law (instrument, compensation, passivity settings, the law's scaling and gains as
/// this build defines them). The environment and the operator's motion belong to one side each.
fn control_digest(scenario: &Scenario, rig: &plant::rig::RigConfig) -> u64 {
    params_digest(&format!(
        "{:?}|{:?}|{:?}|{:?}",
        scenario.instrument, scenario.compensation, scenario.passivity, rig.gains
    ))
}

/// Wall-clock and monotonic time now (ns), for the recording's clock metadata.
fn clocks_ns() -> (u128, u64) {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mono = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    });
    (wall, mono)
}

/// The recording for this run, if recording: `<dir>/<trial>-<role>-<unix ms>.mcap` with the
/// resolved scenario, config, impairment, versions and clocks as metadata.
fn recording_target(
    role: Role,
    args: &StationArgs,
    scenario: &Scenario,
    config: &StationConfig,
) -> Result<Option<RecordingTarget>> {
    let scenario_file = match &args.scenario {
        Some(p) => std::fs::read_to_string(p).unwrap_or_default(),
        None => String::new(),
    };
    let trial = [
        ("scenario_resolved", format!("{scenario:#?}")),
        ("scenario_file", scenario_file),
        (
            "scenario_path",
            args.scenario
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
        ),
    ];
    let Some(mut target) = new_recording(role, args, config, &trial, "PeriodRecord v1")? else {
        return Ok(None);
    };
    let mut impairment = BTreeMap::from([("profile".to_owned(), scenario.impairment.clone())]);
    if let Some(named) = &scenario.profile {
        impairment.insert("named".to_owned(), named.clone());
    }
    target.metadata.insert("impairment".to_owned(), impairment);
    Ok(Some(target))
}

/// The key the station tags its recordings replies with (its site's operator key, which
/// web-status holds too) and what serving them may cost.
fn recordings_serving(
    config: &StationConfig,
) -> Result<(
    protocol::operator::OperatorKey,
    recording::serve::ServeLimits,
)> {
    let path = config
        .operator
        .key_file
        .clone()
        .unwrap_or_else(protocol::operator::default_key_path);
    let key = protocol::operator::OperatorKey::read_or_create(&path)
        .context("the operator key the recordings replies are tagged with ([operator] key_file)")?;
    let per_s = config.recording.serve_bytes_per_s;
    if !(per_s.is_finite() && per_s >= 65_536.0) {
        anyhow::bail!(
            "[recording] serve_bytes_per_s = {per_s}: must be at least 65536 (one chunk in 4 s)"
        );
    }
    Ok((
        key,
        recording::serve::ServeLimits {
            bytes_per_s: per_s,
            ..recording::serve::ServeLimits::default()
        },
    ))
}

/// Where this run records, with the metadata every recording has (trial name and role plus
/// `trial` entries, resolved config, versions, clocks); `None` when it does not record.
fn new_recording(
    role: Role,
    args: &StationArgs,
    config: &StationConfig,
    trial: &[(&str, String)],
    schema: &str,
) -> Result<Option<RecordingTarget>> {
    if args.no_record || (!config.recording.enabled && args.record_dir.is_none()) {
        return Ok(None);
    }
    let dir = args
        .record_dir
        .clone()
        .unwrap_or(config.recording.dir.clone());
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating the recording directory {}", dir.display()))?;
    let (wall_ns, mono_ns) = clocks_ns();
    let path = dir.join(format!(
        "{}-{}-{}.mcap",
        args.trial,
        role.as_str(),
        wall_ns / 1_000_000
    ));
    let text = |v: &dyn std::fmt::Debug| format!("{v:#?}");
    let entries = |pairs: &[(&str, String)]| -> BTreeMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| ((*k).to_owned(), v.clone()))
            .collect()
    };
    let mut trial_entries = entries(&[
        ("name", args.trial.clone()),
        ("role", role.as_str().to_owned()),
    ]);
    trial_entries.extend(entries(trial));
    let metadata = BTreeMap::from([
        ("trial".to_owned(), trial_entries),
        ("config".to_owned(), entries(&[("resolved", text(config))])),
        (
            "versions".to_owned(),
            entries(&[
                ("telehaptic", env!("CARGO_PKG_VERSION").to_owned()),
                ("recording_schema", schema.to_owned()),
                ("protocol", station_runtime::handshake::PROTOCOL_VERSION.to_string()),
            ]),
        ),
        (
            "clocks".to_owned(),
            entries(&[
                ("unix_ns_at_start", wall_ns.to_string()),
                ("monotonic_ns_at_start", mono_ns.to_string()),
                (
                    "note",
                    "time_ns in the records is CLOCK_MONOTONIC; unix time = time_ns + unix_ns_at_start - monotonic_ns_at_start".to_owned(),
                ),
            ]),
        ),
    ]);
    Ok(Some(RecordingTarget { path, metadata }))
}

/// The station's status and command channel together with the server of its recordings,
/// which lives as long.
#[derive(Debug)]
struct StationServices {
    supervision: ZenohSupervision,
    _recordings: Option<RecordingsServer>,
}

impl Supervision for StationServices {
    fn publish_status(&mut self, status: &StationStatus) -> Result<(), LinkError> {
        self.supervision.publish_status(status)
    }
    fn try_recv_command(&mut self) -> Result<Option<Frame>, LinkError> {
        self.supervision.try_recv_command()
    }
}

/// Runs this process as the `role` station.
///
/// # Errors
/// Refused configuration, a Zenoh session that cannot open, a refused handshake, or a failed
/// thread.
pub fn run_station(role: Role, args: &StationArgs) -> Result<LiveSummary> {
    let scenario = args.scenario()?;
    let config = match &args.config {
        Some(path) => StationConfig::from_file(path)?,
        None => StationConfig::default(),
    };
    let trial = TrialName::new(&args.trial).with_context(|| format!("--trial {:?}", args.trial))?;
    let virtual_trial = scenario.virtual_trial()?;
    let (mut master, mut slave) = simulated_cores(
        &virtual_trial.rig,
        virtual_trial.compensation,
        virtual_trial.passivity,
        virtual_trial.limits,
    )?;
    // A latched e-stop or fault survives a restart (`latch`): the station comes up faulted.
    let state_dir = args
        .record_dir
        .clone()
        .unwrap_or_else(|| config.recording.dir.clone());
    std::fs::create_dir_all(&state_dir)
        .with_context(|| format!("creating {}", state_dir.display()))?;
    let latch_path = station_runtime::latch::path_in(&state_dir, role.as_str());
    if let Some(reason) = station_runtime::latch::load(&latch_path)? {
        tracing::warn!(
            station = role.as_str(),
            reason = reason.as_str(),
            latch = %latch_path.display(),
            "a latched fault persists from an earlier run: starting faulted; the operator's \
             acknowledge and start resume"
        );
        master.supervisor().latch(reason, 0.0);
        slave.supervisor().latch(reason, 0.0);
    }
    let scaling = master.scaling();
    let hello = Hello {
        role,
        dof: 1,
        rate_hz: config.realtime.rate_hz.round() as u32,
        alpha: scaling.alpha,
        beta: scaling.beta,
        params_digest: control_digest(&scenario, &virtual_trial.rig),
        protocol_version: station_runtime::handshake::PROTOCOL_VERSION,
    };
    let recording = recording_target(role, args, &scenario, &config)?;
    let zenoh = config.zenoh_for(role);
    // The directory this run records into is also served to other hosts.
    let served_dir = recording
        .as_ref()
        .and_then(|r| r.path.parent().map(std::path::Path::to_path_buf));
    let (serve_key, serve_limits) = recordings_serving(&config)?;
    let open = move || {
        let link =
            ZenohLink::open(&zenoh, &trial, role).map_err(|e| format!("zenoh session: {e}"))?;
        let recordings = match served_dir {
            Some(dir) => Some(RecordingsServer::start(
                link.session(),
                &trial,
                role,
                &dir,
                serve_key.clone(),
                serve_limits,
            )?),
            None => None,
        };
        let services = StationServices {
            supervision: link.supervision(),
            _recordings: recordings,
        };
        Ok((link, services))
    };
    tracing::info!(
        station = role.as_str(),
        trial = %args.trial,
        compensation = scenario.compensation.name(),
        impairment = %scenario.impairment,
        profile = ?scenario.profile,
        seconds = scenario.seconds,
        recording = ?recording.as_ref().map(|r| r.path.display().to_string()),
        "starting"
    );
    let samples_per_packet = config.link.samples_per_packet(config.realtime.rate_hz)?;
    let options = LiveOptions {
        samples_per_packet,
        realtime: config.realtime,
        seconds: scenario.seconds,
        impairment: virtual_trial.impairment,
        hello,
        trial: args.trial.clone(),
        compensation: scenario.compensation.name(),
        recording,
        stop: stop_on_signals()?,
        safety_state: Some(latch_path),
        operator_key: Some(
            config
                .operator
                .key_file
                .clone()
                .unwrap_or_else(protocol::operator::default_key_path),
        ),
    };
    let summary = match role {
        Role::Master => run_live(role, master, open, &options)?,
        Role::Slave => run_live(role, slave, open, &options)?,
    };
    Ok(summary)
}

/// Runs the palpation trial `--palpation` names, on the slave: live on the real-time thread
/// (the config's `[realtime]`, its rate replaced by the trial's), or in virtual time with
/// `--virtual`; recorded like any trial (same directory, naming and metadata, plus the
/// specimens). Progress goes to the log.
///
/// # Errors
/// A refused trial or config, or a failed run.
pub fn run_palpation(
    args: &StationArgs,
    path: &Path,
    virtual_time: bool,
) -> Result<PalpationSummary> {
    let role = Role::Slave;
    let trial = PalpationTrial::from_file(path)
        .with_context(|| format!("loading the palpation trial {}", path.display()))?;
    let config = match &args.config {
        Some(path) => StationConfig::from_file(path)?,
        None => StationConfig::default(),
    };
    let trial_name =
        TrialName::new(&args.trial).with_context(|| format!("--trial {:?}", args.trial))?;
    let entries = [
        ("mode", "palpation".to_owned()),
        ("palpation_path", path.display().to_string()),
        (
            "palpation_file",
            std::fs::read_to_string(path).unwrap_or_default(),
        ),
    ];
    let recording = new_recording(role, args, &config, &entries, "PalpationRecord v1")?;
    tracing::info!(
        trial = %args.trial,
        palpation = %path.display(),
        clock = if virtual_time { "virtual" } else { "live" },
        recording = ?recording.as_ref().map(|r| r.path.display().to_string()),
        "starting a palpation trial"
    );
    // A live trial serves its recordings directory over Zenoh while it runs, as a bilateral
    // station does, so web-status can list, summarise and fetch them. (A virtual run is over
    // before anyone could ask.)
    let _served = match recording.as_ref().and_then(|r| r.path.parent()) {
        Some(dir) if !virtual_time => {
            let link = ZenohLink::open(&config.zenoh_for(role), &trial_name, role)
                .context("opening Zenoh to serve the recordings")?;
            let (key, limits) = recordings_serving(&config)?;
            let server =
                RecordingsServer::start(link.session(), &trial_name, role, dir, key, limits)
                    .map_err(anyhow::Error::msg)?;
            Some((link, server))
        }
        _ => None,
    };
    let summary = if virtual_time {
        palpation_station::run_virtual(&trial, recording.as_ref(), |now_s, step| {
            tracing::info!(
                trial_s = now_s.round(),
                specimen = step.specimen,
                pushes = step.pushes_done,
                phase = step.phase.name(),
                "palpation progress"
            );
        })?
    } else {
        palpation_station::run_live(
            &trial,
            &config.realtime,
            recording.as_ref(),
            &stop_on_signals()?,
            |r| {
                tracing::info!(
                    specimen = r.specimen,
                    point = r.point,
                    phase = r.phase,
                    force_uN = (r.force_n * 1e6 * 10.0).round() / 10.0,
                    "palpation progress"
                );
            },
        )?
    };
    Ok(summary)
}

/// Prints a palpation trial's summary for a person (or JSON).
pub fn print_palpation_summary(summary: &PalpationSummary, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
        return Ok(());
    }
    println!("palpation trial ({} time)", summary.clock);
    println!(
        "  ended                {}{}",
        summary.phase,
        summary.fault.map(|f| format!(" ({f})")).unwrap_or_default()
    );
    println!(
        "  specimens            {} (last reached: {})",
        summary.specimens, summary.last_specimen
    );
    println!(
        "  time                 {:.1} s of trial in {:.1} s ({} periods)",
        summary.trial_s, summary.wall_s, summary.periods
    );
    println!(
        "  force                peak measured {:.1} µN{}",
        summary.peak_force_n * 1e6,
        summary
            .peak_true_force_n
            .map(|f| format!(", true {:.1} µN", f * 1e6))
            .unwrap_or_default()
    );
    if let Some(t) = &summary.timing {
        println!(
            "  loop                 lateness p50 {:.1} / p99 {:.1} / max {:.1} µs, {:.3} % deadlines missed",
            t.lateness_p50_us,
            t.lateness_p99_us,
            t.lateness_max_us,
            100.0 * t.missed_fraction
        );
    }
    match &summary.recording {
        Some(p) => println!(
            "  recording            {} ({} records; `telehaptic-design stiffness --recording {}`)",
            p.display(),
            summary.records,
            p.display()
        ),
        None => println!("  recording            none"),
    }
    Ok(())
}

/// Prints a summary for a person (or JSON).
pub fn print_summary(summary: &LiveSummary, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
        return Ok(());
    }
    let t = &summary.timing;
    println!(
        "{} station{}",
        summary.role,
        if summary.interrupted {
            " (stopped early by a signal)"
        } else {
            ""
        }
    );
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
    let expected = summary.samples_received + summary.samples_lost;
    println!(
        "  link                 {} samples sent, {} received, {} lost ({:.2} %), {} rejected, {} ring drops, {} commands refused",
        summary.samples_sent,
        summary.samples_received,
        summary.samples_lost,
        100.0 * summary.samples_lost as f64 / expected.max(1) as f64,
        summary.frames_rejected,
        summary.ring_drops,
        summary.commands_refused
    );
    println!(
        "  engaged              {} periods, position error as seen {:.2} µm RMS, peak force estimate {:.3} N{}",
        summary.engaged_periods,
        summary.position_rms_error_seen_m * 1e6,
        summary.peak_force_n,
        summary
            .peak_contact_force_n
            .map(|f| format!(", peak true tip force {f:.3} N"))
            .unwrap_or_default()
    );
    println!(
        "  sessions             {} handshake(s), {} safety transitions, RTT p50 {}",
        summary.sessions,
        summary.transitions,
        summary
            .rtt_p50_us
            .map_or("n/a".to_owned(), |r| format!("{:.1} ms", r / 1e3))
    );
    match &summary.recording {
        Some(path) => println!(
            "  recording            {} ({} periods, {} overflows)",
            path.display(),
            summary.periods_recorded,
            summary.recorder_overflows
        ),
        None => println!("  recording            off"),
    }
    if let Some(e) = &summary.recording_error {
        println!("  recording failed     {e}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deploy(dir: &str) -> Vec<std::path::PathBuf> {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../deploy")
            .join(dir);
        let mut files: Vec<_> = std::fs::read_dir(&root)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        files
    }

    #[test]
    fn every_shipped_scenario_and_station_config_loads() {
        // The evaluation matrices beside them are checked in the evaluation crate.
        let scenarios: Vec<_> = deploy("scenarios")
            .into_iter()
            .filter(|p| {
                !p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("matrix"))
            })
            .collect();
        assert!(scenarios.len() >= 6, "{scenarios:?}");
        for path in scenarios {
            let s =
                Scenario::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            s.virtual_trial()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        }
        // The station configs (web-status's own is checked in its crate).
        let configs: Vec<_> = deploy("configs")
            .into_iter()
            .filter(|p| p.ends_with("master.toml") || p.ends_with("slave.toml"))
            .collect();
        assert_eq!(configs.len(), 2, "{configs:?}");
        for path in configs {
            let c = StationConfig::from_file(&path).unwrap_or_else(|e| panic!("{e:#}"));
            let role = if path.ends_with("master.toml") {
                Role::Master
            } else {
                Role::Slave
            };
            // The shipped configs spell out the built-in defaults.
            assert_eq!(c.zenoh_for(role), default_zenoh(role), "{}", path.display());
            assert_eq!(c.realtime, RealtimeConfig::default(), "{}", path.display());
            assert_eq!(
                c.recording,
                RecordingConfig::default(),
                "{}",
                path.display()
            );
        }
        // The two-site configs: clients of their routers, the samples on their own port.
        let two_site = deploy("configs/two-site");
        let station = |name: &str| {
            let path = two_site.iter().find(|p| p.ends_with(name)).unwrap();
            StationConfig::from_file(path).unwrap_or_else(|e| panic!("{e:#}"))
        };
        let (m, s) = (
            station("master.toml").zenoh_for(Role::Master),
            station("slave.toml").zenoh_for(Role::Slave),
        );
        assert_eq!((m.mode.as_str(), s.mode.as_str()), ("client", "client"));
        assert_eq!(m.samples.peer.as_deref(), Some("slave.lab:7460"));
        assert_eq!(s.samples.listen, Some("0.0.0.0:7460".parse().unwrap()));
    }

    #[test]
    fn a_bad_station_config_names_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, "[recording]\ndirectory = \"x\"\n").unwrap();
        let e = format!("{:#}", StationConfig::from_file(&path).unwrap_err());
        assert!(e.contains("unknown field `directory`"), "{e}");
        std::fs::write(&path, "[realtime]\nrate_hz = \"fast\"\n").unwrap();
        let e = format!("{:#}", StationConfig::from_file(&path).unwrap_err());
        assert!(e.contains("rate_hz"), "{e}");
    }

    #[test]
    fn the_packet_interval_becomes_samples_per_packet_within_a_batch() {
        let link = |ms| LinkConfig {
            packet_interval_ms: ms,
        };
        assert_eq!(
            LinkConfig::default().samples_per_packet(10_000.0).unwrap(),
            10
        );
        assert_eq!(link(0.0).samples_per_packet(10_000.0).unwrap(), 1);
        assert_eq!(link(1.0).samples_per_packet(1_000.0).unwrap(), 1);
        assert_eq!(link(3.2).samples_per_packet(10_000.0).unwrap(), 32);
        for bad in [5.0, -1.0, f64::NAN] {
            let e = link(bad)
                .samples_per_packet(10_000.0)
                .unwrap_err()
                .to_string();
            assert!(e.contains("link.packet_interval_ms"), "{e}");
        }
    }
}
