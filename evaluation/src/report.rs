//! What a matrix run writes: `cells.csv` (one row per cell, deterministic for the matrix and
//! its seeds), `report.md` (the headline answers computed from the cells, then a table per
//! task) and SVG plots of tracking against one-way delay.
//!
//! The headline answers are computed, not written: each states what the cells show and, where
//! the literature leads one to expect something else, says that it differs. Why it differs is
//! for the reader of the numbers (`docs/evaluation.md` discusses the default matrix's).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use control_core::pipeline::Instrument;
use plant::environment::OperatorHand;
use plant::rig::RigEnvironment;
use protocol::impair::Loss;
use sim::trial::TrialMetrics;
use station_runtime::supervisor::SafetyState;

use crate::matrix::{CellResult, Matrix, MatrixError};

/// Writing the report failed.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The CSV could not be written.
    #[error("cells.csv: {0}")]
    Csv(#[from] csv::Error),
    /// A plot could not be drawn.
    #[error("plot {path}: {reason}")]
    Plot {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The matrix itself.
    #[error(transparent)]
    Matrix(#[from] MatrixError),
}

/// The columns of `cells.csv`, in order.
pub const CSV_HEADER: [&str; 27] = [
    "method",
    "profile",
    "task",
    "seed",
    "stable",
    "verdict",
    "first_fault_s",
    "position_rms_error_m",
    "position_rms_error_aligned_m",
    "alignment_delay_s",
    "motion_amplitude_m",
    "force_rms_error_n",
    "force_rms_error_aligned_n",
    "force_rms_error_normalised",
    "peak_operator_force_n",
    "peak_tip_force_n",
    "passivity_min_j",
    "passivity_below_zero_s",
    "damping_energy_j",
    "peak_damping_n_s_m",
    "packets_per_s",
    "packet_reduction",
    "transmitted_stiffness_n_per_m",
    "environment_stiffness_n_per_m",
    "stiffness_ratio",
    "slave_safe_hold_s",
    "channel_energy_min_j",
];

/// `stable`, or what ended the trial: which station faulted and why, a sustained oscillation
/// of the master, or a growing error.
#[must_use]
pub fn verdict(m: &TrialMetrics) -> String {
    if m.stable {
        return "stable".into();
    }
    // A fault at one station latches the other as `peer_fault`: name the one it started at.
    let faulted = [
        ("master", m.master_state, m.master_reason),
        ("slave", m.slave_state, m.slave_reason),
    ]
    .into_iter()
    .filter(|(_, state, _)| *state == SafetyState::Faulted);
    let origin = faulted
        .clone()
        .find(|(_, _, reason)| !reason.is_some_and(|r| r.from_peer()))
        .or_else(|| faulted.clone().next());
    if let Some((who, _, reason)) = origin {
        return format!("{who} {}", reason.map_or("fault", |r| r.as_str()));
    }
    if m.oscillating {
        return "oscillating".into();
    }
    "diverging".into()
}

fn opt(v: Option<f64>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

/// Writes `cells.csv` to `out`.
///
/// # Errors
/// [`ReportError`].
pub fn write_csv(matrix: &Matrix, results: &[CellResult], out: &Path) -> Result<(), ReportError> {
    let mut w = csv::Writer::from_path(out)?;
    w.write_record(CSV_HEADER)?;
    for r in results {
        let m = &r.metrics;
        w.write_record([
            matrix.methods[r.cell.method].name.clone(),
            matrix.profiles[r.cell.profile].id.clone(),
            matrix.tasks[r.cell.task].id.clone(),
            r.cell.seed.to_string(),
            m.stable.to_string(),
            verdict(m),
            opt(m.first_fault_s),
            m.position_rms_error_m.to_string(),
            m.position_rms_error_aligned_m.to_string(),
            m.alignment_delay_s.to_string(),
            m.motion_amplitude_m.to_string(),
            m.force_rms_error_n.to_string(),
            m.force_rms_error_aligned_n.to_string(),
            m.force_rms_error_normalised.to_string(),
            m.peak_operator_force_n.to_string(),
            m.peak_tip_force_n.to_string(),
            m.passivity_min_j.to_string(),
            m.passivity_below_zero_s.to_string(),
            m.damping_energy_j.to_string(),
            m.peak_damping_n_s_m.to_string(),
            m.packets_per_s.to_string(),
            m.packet_reduction.to_string(),
            opt(m.transmitted_stiffness_n_per_m),
            opt(m.environment_stiffness_n_per_m),
            opt(m.stiffness_ratio),
            m.slave_safe_hold_s.to_string(),
            m.channel_energy_min_j.to_string(),
        ])?;
    }
    w.flush().map_err(|source| ReportError::Io {
        path: out.display().to_string(),
        source,
    })?;
    Ok(())
}

/// Mean over the seeds of one (task, profile, method).
#[derive(Debug, Clone, Copy, Default)]
struct Summary {
    runs: usize,
    stable: usize,
    position_pct: f64,
    force_normalised: f64,
    force_aligned_n: f64,
    packet_reduction: f64,
    packets_per_s: f64,
    below_zero_s: f64,
    stiffness_ratio: Option<f64>,
    /// The worst over the seeds.
    peak_tip_n: f64,
    channel_min_j: f64,
}

impl Summary {
    fn all_stable(&self) -> bool {
        self.runs > 0 && self.stable == self.runs
    }
}

/// The summaries by (task, profile, method) index.
fn summaries(results: &[CellResult]) -> BTreeMap<(usize, usize, usize), Summary> {
    let mut out: BTreeMap<(usize, usize, usize), Summary> = BTreeMap::new();
    for r in results {
        let m = &r.metrics;
        let s = out
            .entry((r.cell.task, r.cell.profile, r.cell.method))
            .or_default();
        if s.runs == 0 {
            s.channel_min_j = f64::INFINITY;
        }
        s.runs += 1;
        s.stable += usize::from(m.stable);
        s.position_pct += 100.0 * m.position_rms_error_aligned_m / m.motion_amplitude_m.max(1e-12);
        s.force_normalised += m.force_rms_error_normalised;
        s.force_aligned_n += m.force_rms_error_aligned_n;
        s.packet_reduction += m.packet_reduction;
        s.packets_per_s += m.packets_per_s;
        s.below_zero_s += m.passivity_below_zero_s;
        s.peak_tip_n = s.peak_tip_n.max(m.peak_tip_force_n);
        s.channel_min_j = s.channel_min_j.min(m.channel_energy_min_j);
        s.stiffness_ratio = match (s.stiffness_ratio, m.stiffness_ratio) {
            (Some(a), Some(b)) => Some(a + b),
            (None, b) => b,
            (a, None) => a,
        };
    }
    for s in out.values_mut() {
        let n = s.runs as f64;
        s.position_pct /= n;
        s.force_normalised /= n;
        s.force_aligned_n /= n;
        s.packet_reduction /= n;
        s.packets_per_s /= n;
        s.below_zero_s /= n;
        s.stiffness_ratio = s.stiffness_ratio.map(|r| r / n);
    }
    out
}

/// Writes `report.md` and the plots to `dir`; `command` is how the run was started and
/// `wall_s` how long it took (the report's only figures that differ from run to run).
///
/// # Errors
/// [`ReportError`].
pub fn write_report(
    matrix: &Matrix,
    results: &[CellResult],
    dir: &Path,
    command: &str,
    wall_s: f64,
) -> Result<(), ReportError> {
    let sums = summaries(results);
    let mut md = String::new();
    let _ = writeln!(md, "# Delay compensation: the evaluation matrix\n");
    let _ = writeln!(
        md,
        "`{command}`: {} cells ({} tasks × {} profiles × {} methods × {} seeds), {} s of \
         virtual time each, metrics after {} s; {:.0} s of wall time. Every cell is a \
         virtual-time trial of the stations' own cores (`sim::trial`); the per-cell \
         figures are in `cells.csv`.\n",
        results.len(),
        matrix.tasks.len(),
        matrix.profiles.len(),
        matrix.methods.len(),
        matrix.seeds.len(),
        matrix.seconds,
        matrix.settle_s,
        wall_s
    );
    md.push_str("## What the matrix answers\n\n");
    answers(matrix, &sums, &mut md)?;
    recommendation(matrix, &sums, &mut md);
    stability_by_method(matrix, results, &mut md);
    channel_answer(matrix, &sums, &mut md);
    md.push_str("\n## Per task\n\n");
    md.push_str(
        "Each entry: the aligned position error as % of the motion amplitude / the normalised \
         aligned force error, mean over the seeds; `✗ n/m` when only n of m seeds were \
         stable.\n\n",
    );
    for (t, task) in matrix.tasks.iter().enumerate() {
        let _ = writeln!(md, "### {}\n", task.id);
        let _ = write!(md, "| method |");
        for p in &matrix.profiles {
            let _ = write!(md, " {} |", p.id);
        }
        md.push('\n');
        md.push_str(&"|---".repeat(matrix.profiles.len() + 1));
        md.push_str("|\n");
        for (mi, method) in matrix.methods.iter().enumerate() {
            let _ = write!(md, "| {} |", method.name);
            for p in 0..matrix.profiles.len() {
                let s = sums.get(&(t, p, mi)).copied().unwrap_or_default();
                let mark = if s.all_stable() {
                    String::new()
                } else {
                    format!(" ✗ {}/{}", s.stable, s.runs)
                };
                let _ = write!(
                    md,
                    " {:.1} % / {:.2}{mark} |",
                    s.position_pct, s.force_normalised
                );
            }
            md.push('\n');
        }
        md.push('\n');
        if let Some(plot) = plot_delay_sweep(matrix, &sums, t, dir)? {
            let _ = writeln!(md, "![{} against one-way delay]({plot})\n", task.id);
        }
    }
    let path = dir.join("report.md");
    std::fs::write(&path, md).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// A method's figures over a set of tasks on one profile.
struct Ranked {
    position_pct: f64,
    force_normalised: f64,
    peak_tip_n: f64,
    method: usize,
}

impl Ranked {
    /// The worse of the mean aligned position error (% of the motion) and the mean normalised
    /// aligned force error (as %).
    fn transparency_pct(&self) -> f64 {
        self.position_pct.max(100.0 * self.force_normalised)
    }
}

/// The methods without a deadband stable in every cell of `tasks` on profile `p`, best first,
/// with their mean errors and worst tip force. Best is the lowest [`Ranked::transparency_pct`]:
/// transparency is the master's position *and* force matching the slave's (Lawrence 1993), so a
/// method is as transparent as the worse of its two errors. Ranked by position alone, `mmt`,
/// whose slave servos to the master's position by construction, comes first at force errors
/// many times the 4-channel law's (`docs/model-mediated.md`).
fn ranked_methods(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    tasks: &[usize],
    p: usize,
) -> Vec<Ranked> {
    let mut ranked: Vec<Ranked> = plain_methods(matrix)
        .into_iter()
        .filter_map(|m| {
            let s: Vec<Summary> = tasks
                .iter()
                .filter_map(|&t| sums.get(&(t, p, m)).copied())
                .collect();
            (!s.is_empty() && s.iter().all(Summary::all_stable)).then(|| {
                let n = s.len() as f64;
                Ranked {
                    position_pct: s.iter().map(|s| s.position_pct).sum::<f64>() / n,
                    force_normalised: s.iter().map(|s| s.force_normalised).sum::<f64>() / n,
                    peak_tip_n: s.iter().map(|s| s.peak_tip_n).fold(0.0, f64::max),
                    method: m,
                }
            })
        })
        .collect();
    ranked.sort_by(|a, b| a.transparency_pct().total_cmp(&b.transparency_pct()));
    ranked
}

/// The recommendation table: for each profile and operator hand, the method to use, the one
/// with the lowest of the worse of its mean aligned position and force errors over the hand's
/// contact tasks ([`ranked_methods`]) among the methods
/// (without a deadband) stable in every one of their cells, with its normalised force error
/// and the worst tip force of those cells.
fn recommendation(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    md: &mut String,
) {
    let hands = hands(matrix);
    md.push_str(
        "\n## The recommendation\n\nFor each profile and operator hand: the method with the \
         lowest of the worse of its two mean errors (aligned position, % of the motion; \
         normalised aligned force, as %) over the hand's contact tasks, among the methods \
         stable in every one of their cells; its aligned position error (% of the motion), \
         normalised force error, and worst tip force (N). `—` when no method is stable in all \
         of them.\n\n| profile |",
    );
    for hand in &hands {
        let _ = write!(md, " {} |", hand.preset_name().unwrap_or("custom hand"));
    }
    md.push('\n');
    md.push_str(&"|---".repeat(hands.len() + 1));
    md.push_str("|\n");
    for (p, profile) in matrix.profiles.iter().enumerate() {
        let _ = write!(md, "| {} |", profile.id);
        for hand in &hands {
            let tasks: Vec<usize> = (0..matrix.tasks.len())
                .filter(|&t| {
                    let task = &matrix.tasks[t];
                    task.operator == *hand
                        && task.environment != RigEnvironment::Free
                        && task.extra_impairment.is_empty()
                })
                .collect();
            let _ = match ranked_methods(matrix, sums, &tasks, p).first() {
                Some(r) => write!(
                    md,
                    " `{}` {:.1} % / {:.2} / {:.2} N |",
                    matrix.methods[r.method].name, r.position_pct, r.force_normalised, r.peak_tip_n
                ),
                None => write!(md, " — |"),
            };
        }
        md.push('\n');
    }
}

/// Per method (without a deadband): in how many of the task × profile cells every seed was
/// stable, and where not, with what ended those trials (the [`verdict`]s, counted).
fn stability_by_method(matrix: &Matrix, results: &[CellResult], md: &mut String) {
    /// Cells listed per method before the rest are only counted.
    const LISTED: usize = 12;
    md.push_str(
        "\n**Stability by method**: the task × profile cells in which every seed was stable, \
         and the others with their verdicts (`diverging`: a growing error; `oscillating`: a \
         sustained oscillation of the master; otherwise the station that faulted and why).\n\n",
    );
    for m in plain_methods(matrix) {
        let mut unstable: BTreeMap<(usize, usize), Vec<String>> = BTreeMap::new();
        let mut cells = std::collections::BTreeSet::new();
        for r in results.iter().filter(|r| r.cell.method == m) {
            cells.insert((r.cell.task, r.cell.profile));
            if !r.metrics.stable {
                unstable
                    .entry((r.cell.task, r.cell.profile))
                    .or_default()
                    .push(verdict(&r.metrics));
            }
        }
        let mut verdicts: BTreeMap<&str, usize> = BTreeMap::new();
        for v in unstable.values().flatten() {
            *verdicts.entry(v.as_str()).or_default() += 1;
        }
        let _ = write!(
            md,
            "- `{}`: {} of {}",
            matrix.methods[m].name,
            cells.len() - unstable.len(),
            cells.len()
        );
        if unstable.is_empty() {
            md.push('\n');
            continue;
        }
        let counted: Vec<String> = verdicts.iter().map(|(v, n)| format!("{v} ×{n}")).collect();
        let _ = write!(md, "; unstable runs: {}", counted.join(", "));
        let listed: Vec<String> = unstable
            .iter()
            .take(LISTED)
            .map(|((t, p), v)| {
                format!(
                    "{} at {} ({})",
                    matrix.tasks[*t].id,
                    matrix.profiles[*p].id,
                    v.join(", ")
                )
            })
            .collect();
        let more = unstable.len().saturating_sub(LISTED);
        let _ = writeln!(
            md,
            "; in {}{}",
            listed.join("; "),
            if more > 0 {
                format!("; and {more} more")
            } else {
                String::new()
            }
        );
    }
}

/// The network two-port's observer, per method: its lowest value over every cell.
fn channel_answer(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    md: &mut String,
) {
    md.push_str(
        "\n**The network two-port** (`docs/network-passivity.md`): the lowest channel observer \
         `W` over every cell, per method (J; below zero, the channel delivered energy the peer \
         had not put in, or had not yet: energy in flight counts as a deficit).\n\n",
    );
    for (m, method) in matrix.methods.iter().enumerate() {
        let min = sums
            .iter()
            .filter(|((_, _, mi), _)| *mi == m)
            .map(|(_, s)| s.channel_min_j)
            .fold(f64::INFINITY, f64::min);
        let _ = writeln!(md, "- `{}`: {min:.3e} J", method.name);
    }
}

/// The constant-delay profiles, by delay: `(delay_ms, profile index)`.
fn delay_sweep(matrix: &Matrix) -> Result<Vec<(f64, usize)>, MatrixError> {
    let mut out = Vec::new();
    for (i, p) in matrix.profiles.iter().enumerate() {
        if let Some(d) = p.constant_delay_ms()? {
            out.push((d, i));
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// The methods without a deadband.
fn plain_methods(matrix: &Matrix) -> Vec<usize> {
    (0..matrix.methods.len())
        .filter(|&m| matrix.methods[m].deadband.is_none())
        .collect()
}

/// The operator hands of the matrix's tasks, in the order they first appear.
fn hands(matrix: &Matrix) -> Vec<OperatorHand> {
    let mut out: Vec<OperatorHand> = Vec::new();
    for t in &matrix.tasks {
        if !out.contains(&t.operator) {
            out.push(t.operator);
        }
    }
    out
}

/// `table-4.3 (0.5 kg, 5000 N/m, 100 N·s/m)`, a preset's name and numbers, or the numbers.
fn hand_label(hand: &OperatorHand) -> String {
    hand.to_string()
}

/// The headline answers. Whether the law holds depends on who holds the master (a stiff hand
/// absorbs what a delayed force channel feeds back, a relaxed one does not), so the stability,
/// transparency and 400 ms answers, and their comparison with the literature, are given once
/// per operator hand, over that hand's tasks; the deadband's over every task.
fn answers(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    md: &mut String,
) -> Result<(), MatrixError> {
    let hands = hands(matrix);
    for hand in &hands {
        let tasks: Vec<usize> = (0..matrix.tasks.len())
            .filter(|&t| matrix.tasks[t].operator == *hand)
            .collect();
        if hands.len() > 1 {
            let _ = writeln!(md, "### With {}\n", hand_label(hand));
        }
        answers_for_hand(matrix, sums, &tasks, md)?;
        md.push('\n');
    }
    if hands.len() > 1 {
        md.push_str("### The deadband, over every hand\n\n");
    }
    deadband_answer(matrix, sums, md);
    Ok(())
}

/// Answers 1–3 and their comparison with the literature, over `tasks`.
fn answers_for_hand(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    tasks: &[usize],
    md: &mut String,
) -> Result<(), MatrixError> {
    let sweep = delay_sweep(matrix)?;
    let method = |name: &str| matrix.methods.iter().position(|m| m.name == name);
    // 1. Where `none` loses stability on the forceps.
    md.push_str("**Where `none` loses stability on the forceps** (constant one-way delay):\n\n");
    let forceps: Vec<usize> = tasks
        .iter()
        .copied()
        .filter(|&t| {
            matrix.tasks[t].instrument == Instrument::Forceps
                && matrix.tasks[t].environment != RigEnvironment::Free
                && matrix.tasks[t].extra_impairment.is_empty()
        })
        .collect();
    match method("none") {
        Some(none) if !sweep.is_empty() && !forceps.is_empty() => {
            for &t in &forceps {
                let first_unstable = sweep.iter().find(|(_, p)| {
                    sums.get(&(t, *p, none))
                        .is_some_and(|s| !s.all_stable())
                });
                let stable_below = sweep
                    .iter()
                    .take_while(|(_, p)| sums.get(&(t, *p, none)).is_some_and(Summary::all_stable))
                    .last();
                let _ = match (first_unstable, stable_below) {
                    (Some((d, _)), Some((s, _))) if *s <= 0.0 => writeln!(
                        md,
                        "- {}: stable only without delay, unstable from {d} ms.",
                        matrix.tasks[t].id
                    ),
                    (Some((d, _)), Some((s, _))) => writeln!(
                        md,
                        "- {}: stable up to {s} ms, unstable from {d} ms.",
                        matrix.tasks[t].id
                    ),
                    (Some((d, _)), None) => writeln!(
                        md,
                        "- {}: unstable already at {d} ms, the smallest delay tested.",
                        matrix.tasks[t].id
                    ),
                    (None, _) => writeln!(
                        md,
                        "- {}: stable at every delay tested (up to {} ms).",
                        matrix.tasks[t].id,
                        sweep.last().map_or(0.0, |d| d.0)
                    ),
                };
            }
        }
        _ => md.push_str("- not answered: the matrix needs `none`, constant-delay profiles and a forceps contact task.\n"),
    }
    // 2. The most transparent method at 10, 50 and 100 ms.
    md.push_str(
        "\n**Most transparent** (the lowest of the worse of the mean aligned position error, % of \
         the motion, and the normalised aligned force error, as %, over the contact tasks, \
         among methods stable in every cell there; both errors given):\n\n",
    );
    let contact: Vec<usize> = tasks
        .iter()
        .copied()
        .filter(|&t| {
            matrix.tasks[t].environment != RigEnvironment::Free
                && matrix.tasks[t].extra_impairment.is_empty()
        })
        .collect();
    let mut best_at = BTreeMap::new();
    for want in [10.0, 50.0, 100.0] {
        let Some(&(_, p)) = sweep.iter().find(|(d, _)| (*d - want).abs() < 1e-9) else {
            let _ = writeln!(md, "- {want} ms: not in the matrix.");
            continue;
        };
        let ranked = ranked_methods(matrix, sums, &contact, p);
        let list = ranked
            .iter()
            .map(|r| {
                format!(
                    "`{}` {:.1} % / {:.2}",
                    matrix.methods[r.method].name, r.position_pct, r.force_normalised
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        let _ = writeln!(
            md,
            "- {want} ms: {}",
            if list.is_empty() {
                "no method stable".into()
            } else {
                list
            }
        );
        if let Some(r) = ranked.first() {
            best_at.insert(want as u32, matrix.methods[r.method].base_name().to_owned());
        }
    }
    // 3. Stable at 400 ms one way with 5 % loss.
    md.push_str("\n**Stable at 400 ms one way with 5 % loss**:\n\n");
    let s400: Vec<usize> = matrix
        .profiles
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            p.parsed().is_ok_and(|i| {
                (i.delay_ms - 400.0).abs() < 1e-9
                    && matches!(i.loss, Loss::Bernoulli { probability } if (probability - 0.05).abs() < 1e-9)
            })
        })
        .map(|(i, _)| i)
        .collect();
    let mut passive_at_400 = Vec::new();
    if s400.is_empty() {
        md.push_str("- not answered: no profile with delay=400ms,loss=5% in the matrix.\n");
    }
    for &p in &s400 {
        for m in plain_methods(matrix) {
            let cells: Vec<Summary> = tasks
                .iter()
                .filter_map(|&t| sums.get(&(t, p, m)).copied())
                .collect();
            let stable = cells.iter().filter(|s| s.all_stable()).count();
            let below: f64 =
                cells.iter().map(|s| s.below_zero_s).sum::<f64>() / cells.len().max(1) as f64;
            let _ = writeln!(
                md,
                "- `{}` on {}: stable on {stable} of {} tasks; passivity observer below zero {below:.2} s on average.",
                matrix.methods[m].name,
                matrix.profiles[p].id,
                cells.len()
            );
            if stable == cells.len() && !cells.is_empty() {
                passive_at_400.push(matrix.methods[m].base_name().to_owned());
            }
        }
    }
    // 5. Against the literature.
    md.push_str("\n**Against the literature** (research note: CDOB most transparent at small and moderate delay; TDPA and wave variables passive at large delay):\n\n");
    for want in [10_u32, 50] {
        match best_at.get(&want) {
            Some(best) if best == "cdob" => {
                let _ = writeln!(md, "- at {want} ms `cdob` is the most transparent: agrees.");
            }
            Some(best) => {
                let _ = writeln!(
                    md,
                    "- at {want} ms `{best}` is the most transparent, not `cdob`: **differs**."
                );
            }
            None => {}
        }
    }
    if !s400.is_empty() {
        let tdpa = passive_at_400.iter().any(|m| m == "tdpa");
        let _ = writeln!(
            md,
            "- at 400 ms with 5 % loss `tdpa` {}: {}.",
            if tdpa {
                "is stable on every task"
            } else {
                "is not stable on every task"
            },
            if tdpa { "agrees" } else { "**differs**" }
        );
    }
    Ok(())
}

/// What the deadband at k = 10 % saves in packets and costs in force error, against the same
/// method without it, over every task and profile.
fn deadband_answer(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    md: &mut String,
) {
    let method = |name: &str| matrix.methods.iter().position(|m| m.name == name);
    md.push_str(
        "**Perceptual deadband, k = 10 %** (against the same method without it, over every \
         task and profile where both are stable in every seed: a force error beside an \
         unstable trial's measures the instability, not the deadband):\n\n",
    );
    let mut any_db = false;
    for (mi, m) in matrix.methods.iter().enumerate() {
        if (m.weber_fraction() - 0.1).abs() > 1e-9 {
            continue;
        }
        let Some(base) = method(m.base_name()) else {
            continue;
        };
        any_db = true;
        let (mut reduction, mut ratio, mut n, mut pairs) = (0.0, 0.0, 0_u32, 0_u32);
        for t in 0..matrix.tasks.len() {
            for p in 0..matrix.profiles.len() {
                if let (Some(d), Some(b)) = (sums.get(&(t, p, mi)), sums.get(&(t, p, base))) {
                    pairs += 1;
                    if d.all_stable() && b.all_stable() {
                        reduction += d.packet_reduction;
                        ratio += d.force_aligned_n / b.force_aligned_n.max(1e-9);
                        n += 1;
                    }
                }
            }
        }
        let _ = if n > 0 {
            let (reduction, ratio) = (100.0 * reduction / f64::from(n), ratio / f64::from(n));
            writeln!(
                md,
                "- `{}`: {reduction:.1} % fewer packets (goal ≥ 85 %: {}), aligned force error {ratio:.2}× that of `{}` (goal ≤ 2×: {}); {n} of {pairs} task–profile pairs.",
                m.name,
                if reduction >= 85.0 { "met" } else { "missed" },
                m.base_name(),
                if ratio <= 2.0 { "met" } else { "missed" }
            )
        } else {
            writeln!(
                md,
                "- `{}`: not answered: no task–profile pair where it and `{}` are both stable.",
                m.name,
                m.base_name()
            )
        };
    }
    if !any_db {
        md.push_str("- not answered: no method with `+db10` and its base method in the matrix.\n");
    }
}

/// Colours of the plot lines, one per method.
const COLOURS: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];

/// The aligned position error against one-way delay for task `t`, one line per method, over
/// the constant-delay profiles; `plots/<task>-delay.svg` relative to `dir`, or `None` with fewer
/// than two such profiles.
fn plot_delay_sweep(
    matrix: &Matrix,
    sums: &BTreeMap<(usize, usize, usize), Summary>,
    t: usize,
    dir: &Path,
) -> Result<Option<String>, ReportError> {
    use plotters::prelude::*;
    let sweep = delay_sweep(matrix)?;
    if sweep.len() < 2 {
        return Ok(None);
    }
    let relative = format!("plots/{}-delay.svg", matrix.tasks[t].id);
    let path = dir.join(&relative);
    let plot_err = |e: &dyn std::fmt::Display| ReportError::Plot {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|source| ReportError::Io {
            path: parent.display().to_string(),
            source,
        })?;
    }
    let lines: Vec<(String, Vec<(f64, f64)>)> = (0..matrix.methods.len())
        .map(|m| {
            let points = sweep
                .iter()
                .filter_map(|&(d, p)| sums.get(&(t, p, m)).map(|s| (d, s.position_pct)))
                .filter(|(_, y)| y.is_finite())
                .collect();
            (matrix.methods[m].name.clone(), points)
        })
        .collect();
    let x_max = sweep.last().map_or(1.0, |d| d.0).max(1.0);
    let y_max = lines
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .fold(1.0_f64, f64::max)
        * 1.1;
    let root = SVGBackend::new(&path, (760, 440)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: aligned position error", matrix.tasks[t].id),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(|e| plot_err(&e))?;
    chart
        .configure_mesh()
        .x_desc("one-way delay (ms)")
        .y_desc("% of the motion amplitude")
        .draw()
        .map_err(|e| plot_err(&e))?;
    for (i, (name, points)) in lines.into_iter().enumerate() {
        let (r, g, b) = COLOURS[i % COLOURS.len()];
        let colour = RGBColor(r, g, b);
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
            .map_err(|e| plot_err(&e))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(
                points
                    .into_iter()
                    .map(|p| Circle::new(p, 3, colour.filled())),
            )
            .map_err(|e| plot_err(&e))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| plot_err(&e))?;
    root.present().map_err(|e| plot_err(&e))?;
    Ok(Some(relative))
}
