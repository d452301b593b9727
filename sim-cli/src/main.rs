//! `telehaptic-sim`: a whole master–slave trial in virtual time, running the stations' own
//! control code over the in-memory impaired link. Deterministic per seed.
//!
//! ```sh
//! telehaptic-sim run --scenario deploy/scenarios/forceps-soft.toml --compensation cdob \
//!     --impair "delay=50ms,jitter=5ms,loss=1%" --seconds 10 --json
//! telehaptic-sim live-metrics --master recordings/T-master-….mcap --slave recordings/T-slave-….mcap
//! telehaptic-sim eval --matrix deploy/scenarios/matrix-small.toml --out target/eval-small
//! ```
//!
//! `eval` runs an evaluation matrix ([`evaluation::matrix`]) and writes its report.
//! `live-metrics` computes the same tracking metrics from a live trial's two recordings, so
//! virtual-time and live figures can be compared.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use control_core::pipeline::Instrument;
use plant::rig::RigEnvironment;
use sim::scenario::Scenario;
use station_runtime::compensation::Compensation;

#[derive(Parser)]
#[command(version, about = "Virtual-time Telehaptic trials")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `telehaptic-sim run`'s options.
#[derive(clap::Args)]
struct RunArgs {
    /// The scenario (TOML); without it, forceps against the soft object, no impairment.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Overrides the scenario's compensation: none | cdob | tdpa | wave | mmt.
    #[arg(long)]
    compensation: Option<String>,
    /// Overrides the scenario's impairment, e.g. "delay=50ms,jitter=5ms,loss=1%".
    #[arg(long)]
    impair: Option<String>,
    /// Overrides the scenario's impairment with a named profile of `deploy/profiles/`
    /// (`toumai-satellite`, `analog-1`, `C50`, …) or a profile file.
    #[arg(long, conflicts_with = "impair")]
    profile: Option<String>,
    /// Adds a perceptual deadband of this Weber fraction in percent (e.g. 10) to both
    /// stations' samples.
    #[arg(long)]
    deadband_percent: Option<f64>,
    /// Overrides the scenario's operator: a preset (table-4.3, grip-firm, grip-relaxed) or
    /// `mass=…,stiffness=…,damping=…[,release=…]` (kg, N/m, N·s/m, s), or a preset with some of
    /// those changed (`grip-relaxed,release=3.5`).
    #[arg(long)]
    operator: Option<plant::environment::OperatorHand>,
    /// Overrides the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Overrides the scenario's duration (s).
    #[arg(long)]
    seconds: Option<f64>,
    /// Prints JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Writes the trial's 1 kHz trace to this CSV file: positions, forces, tip force, the
    /// channel observer at each end, and the safety states.
    #[arg(long)]
    trace: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Runs one trial and prints its metrics.
    Run(RunArgs),
    /// Runs an evaluation matrix (methods × network profiles × tasks × seeds) in virtual time
    /// and writes DIR/report.md, DIR/cells.csv and DIR/plots/.
    Eval {
        /// The matrix (TOML), e.g. deploy/scenarios/matrix-small.toml.
        #[arg(long)]
        matrix: PathBuf,
        /// Where the report goes (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Threads (default: the machine's cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Prints one cell of an evaluation matrix as a station scenario (TOML), to run it live
    /// (deploy/live-confirm.sh does).
    CellScenario {
        /// The matrix (TOML).
        #[arg(long)]
        matrix: PathBuf,
        /// The cell: task/profile/method/seed, e.g. forceps-soft/C50/cdob/1.
        #[arg(long)]
        cell: String,
        /// For stations behind the impairment relay (`deploy/netem/up.sh --profile FILE`):
        /// writes the cell's impairment to this profile file, and prints the scenario without
        /// one (with the cell's safety limits).
        #[arg(long)]
        relay_profile: Option<PathBuf>,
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
    let (core, _) = sim::simulated_cores(
        &trial.rig,
        trial.compensation,
        trial.passivity,
        trial.limits,
    )?;
    let scaling = core.scaling();
    let metrics = sim::metrics::from_recordings(
        &m,
        &s,
        scaling.alpha,
        scaling.beta,
        settle_s,
        1.0 / trial.rig.frequency_hz,
    )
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

/// Runs `trial`, writing every tenth pair period (1 kHz) to the CSV file `path`.
fn run_traced(
    trial: &sim::trial::VirtualTrial,
    path: &std::path::Path,
) -> Result<sim::trial::TrialMetrics> {
    use std::io::Write;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    writeln!(
        out,
        "time_s,master_position_m,slave_position_m,master_force_n,slave_force_n,contact_force_n,master_channel_j,slave_channel_j,master_state,slave_state"
    )?;
    let mut written: std::io::Result<()> = Ok(());
    let mut period = 0_u64;
    let metrics = sim::trial::run_traced(trial, &sim::trial::Schedule::Nominal, &mut |p| {
        period += 1;
        if period % 10 == 1 && written.is_ok() {
            written = writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{}",
                p.time_s,
                p.master_position_m,
                p.slave_position_m,
                p.master_force_n,
                p.slave_force_n,
                p.contact_force_n,
                p.master_channel_j,
                p.slave_channel_j,
                p.master_state.as_str(),
                p.slave_state.as_str()
            );
        }
    })
    .context("running the trial")?;
    written
        .and_then(|()| out.flush())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(metrics)
}

fn read_matrix(path: &std::path::Path) -> Result<evaluation::matrix::Matrix> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the matrix {}", path.display()))?;
    evaluation::matrix::Matrix::from_toml(&text)
        .with_context(|| format!("the matrix {}", path.display()))
}

fn eval(
    matrix_path: &std::path::Path,
    out: &std::path::Path,
    threads: Option<usize>,
) -> Result<()> {
    let matrix = read_matrix(matrix_path)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let threads = threads
        .or_else(|| std::thread::available_parallelism().ok().map(usize::from))
        .unwrap_or(1);
    let cells = matrix.cells().len();
    let bar = indicatif::ProgressBar::new(cells as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} cells, {eta} left  {msg}",
        )
        .context("the progress bar's template")?
        .progress_chars("=> "),
    );
    eprintln!(
        "{cells} cells of {} s on {threads} threads -> {}",
        matrix.seconds,
        out.display()
    );
    let start = std::time::Instant::now();
    let results = matrix.run(threads, |cell| {
        bar.set_message(matrix.cell_name(cell));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let wall_s = start.elapsed().as_secs_f64();
    evaluation::report::write_csv(&matrix, &results, &out.join("cells.csv"))?;
    let command = format!(
        "telehaptic-sim eval --matrix {} --out {}",
        matrix_path.display(),
        out.display()
    );
    evaluation::report::write_report(&matrix, &results, out, &command, wall_s)?;
    eprintln!(
        "{cells} cells in {wall_s:.1} s: {} and {}",
        out.join("report.md").display(),
        out.join("cells.csv").display()
    );
    Ok(())
}

fn main() -> Result<()> {
    let RunArgs {
        scenario,
        compensation,
        impair,
        profile,
        deadband_percent,
        operator,
        seed,
        seconds,
        json,
        trace,
    } = match Cli::parse().command {
        Command::Run(args) => args,
        Command::LiveMetrics {
            master,
            slave,
            settle_s,
            json,
        } => return live_metrics(&master, &slave, settle_s, json),
        Command::Eval {
            matrix,
            out,
            threads,
        } => return eval(&matrix, &out, threads),
        Command::CellScenario {
            matrix,
            cell,
            relay_profile,
        } => {
            let m = read_matrix(&matrix)?;
            let c = m.cell_named(&cell)?;
            match relay_profile {
                None => print!("{}", m.scenario_toml(&c)?),
                Some(path) => {
                    let (scenario, profile) = m.relay_scenario_toml(&c)?;
                    std::fs::write(&path, profile)
                        .with_context(|| format!("writing {}", path.display()))?;
                    print!("{scenario}");
                }
            }
            return Ok(());
        }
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
        s.profile = None;
    }
    if let Some(p) = profile {
        s.impairment.clear();
        s.profile = Some(p);
    }
    if let Some(k) = deadband_percent {
        s.deadband = Some(sim::trial::SampleDeadband::with_weber_fraction(k / 100.0));
    }
    if let Some(hand) = operator {
        s.operator = hand;
    }
    if let Some(seed) = seed {
        s.seed = seed;
    }
    if let Some(seconds) = seconds {
        s.seconds = seconds;
    }
    let trial = s.virtual_trial().context("building the trial")?;
    let m = match &trace {
        None => sim::trial::run(&trial).context("running the trial")?,
        Some(path) => run_traced(&trial, path)?,
    };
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
    let network = match &s.profile {
        Some(p) => format!("profile {p}"),
        None => format!("impairment {:?}", s.impairment),
    };
    println!(
        "{instrument} / {environment}, compensation {}, {network}, seed {}",
        m.method, s.seed
    );
    println!("  operator                     {}", s.operator);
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
        "  force RMS error, aligned     {:.4} N ({:.2} of the slave's force)",
        m.force_rms_error_aligned_n, m.force_rms_error_normalised
    );
    println!(
        "  peak operator force          {:.4} N",
        m.peak_operator_force_n
    );
    if let Some(swing) = m.release_excursion_m {
        println!(
            "  swing after the release      {:.1} µm ({:.2}× the commanded travel)",
            swing * 1e6,
            swing / trial.rig.travel_m
        );
    }
    if let (Some(t), Some(e)) = (
        m.transmitted_stiffness_n_per_m,
        m.environment_stiffness_n_per_m,
    ) {
        println!(
            "  stiffness felt / met         {t:.0} / {e:.0} N/m (ratio {:.2} of transparent)",
            m.stiffness_ratio.unwrap_or(f64::NAN)
        );
    }
    println!(
        "  device-port observer         min {:.2e} J, below zero {:.3} s; controller dissipated {:.2e} J (peak {:.1} N·s/m)",
        m.passivity_min_j, m.passivity_below_zero_s, m.damping_energy_j, m.peak_damping_n_s_m
    );
    println!(
        "  channel observer             min {:.2e} J (the network two-port)",
        m.channel_energy_min_j
    );
    println!(
        "  packets                      {:.0}/s per direction ({:.1} % saved)",
        m.packets_per_s,
        100.0 * m.packet_reduction
    );
    println!(
        "  simulated {:.1} s in {:.2} s ({:.0}× real time)",
        m.simulated_s,
        m.wall_s,
        m.simulated_s / m.wall_s
    );
    Ok(())
}
