//! A recording's summary: figures over its engaged periods and one SVG with three panels —
//! position (this station's and the remote's as the law used it), force (likewise) and delay
//! (half the round trip, and the age of the newest remote sample) against time.
//!
//! A palpation trial's recording (thesis ch. 5) is summarised by its analysis instead
//! ([`palpation::trial_analysis`]: every push's stiffness index, each specimen against its model, the
//! groups compared, the viscosity check), and plotted as its position–force curves and a
//! box-plus-swarm plot of the specimens' `K̃` per group, the figures of Figs. 5-9 and 5-10.
//!
//! The SVG is written here rather than with `plotters`: plotters lays text out with a font
//! backend (`ttf`, i.e. fontconfig and FreeType) even for SVG, and these are polyline and
//! marker panels whose text the browser renders anyway.

use std::fmt::Write as _;

use palpation::trial_analysis::{TrialAnalysis, analyse_recorded};
use recording::read::{JsonObject, Recording};
use recording::record::PALPATION_METADATA;
use serde::Serialize;

/// Most points drawn per series (the periods are decimated evenly beyond that).
pub const MAX_PLOT_POINTS: usize = 1500;

/// A recording's figures.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RecordingSummary {
    /// Periods recorded.
    pub periods: u64,
    /// First to last period (s).
    pub duration_s: f64,
    /// Whether the station finished the file.
    pub finished: bool,
    /// Safety transitions recorded.
    pub transitions: u64,
    /// Periods in `engaged`.
    pub engaged_periods: u64,
    /// RMS of position minus the remote position the law used, while engaged (m); the remote
    /// is delayed (or compensated), so this is tracking as the station saw it.
    pub position_difference_rms_m: Option<f64>,
    /// Largest |force estimate| (N).
    pub peak_force_n: f64,
    /// Largest true tip force, for a simulated slave (N).
    pub peak_contact_force_n: Option<f64>,
    /// The network two-port observer's lowest value (J), for recordings that carry it.
    pub channel_energy_min_j: Option<f64>,
    /// Round trip, median and 99th percentile (ms).
    pub rtt_p50_ms: Option<f64>,
    /// See `rtt_p50_ms`.
    pub rtt_p99_ms: Option<f64>,
    /// Period start lateness, median, 99th percentile and largest (µs).
    pub lateness_p50_us: f64,
    /// See `lateness_p50_us`.
    pub lateness_p99_us: f64,
    /// See `lateness_p50_us`.
    pub lateness_max_us: f64,
    /// A palpation trial's analysis (its `pushes`, `specimens`, `groups`, `test`,
    /// `k_j_slope_test`, `points_test`, `viscosity`, as `telehaptic-design stiffness --recording --json`
    /// prints it), or `{"error": …}` when it cannot be analysed; null for other trials.
    #[schema(value_type = Option<Object>)]
    pub palpation: Option<serde_json::Value>,
}

/// Minor stiffnesses per push in the summary's analysis (the thesis's figures use 10).
const SECTIONS: usize = 10;
/// Points per position–force curve in the plot.
const CURVE_POINTS: usize = 200;
/// Most pushes drawn in the position–force panel.
const MAX_CURVES: usize = 60;

fn palpation_analysis(
    recording: &Recording,
    curve_points: usize,
) -> Option<Result<TrialAnalysis, String>> {
    (!recording.palpation.is_empty()).then(|| {
        analyse_recorded(
            &recording.palpation,
            recording.metadata.get(PALPATION_METADATA),
            SECTIONS,
            curve_points,
        )
        .map_err(|e| e.to_string())
    })
}

fn num(row: &JsonObject, field: &str) -> Option<f64> {
    row.get(field).and_then(serde_json::Value::as_f64)
}

fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    Some(sorted[i.min(sorted.len() - 1)])
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The figures of `recording`.
#[must_use]
pub fn summarise(recording: &Recording) -> RecordingSummary {
    // A palpation trial records its own channel; its time, lateness and force are there.
    let rows = if recording.periods.is_empty() {
        &recording.palpation
    } else {
        &recording.periods
    };
    let time = |r: &JsonObject| num(r, "time_ns").unwrap_or(0.0) * 1e-9;
    let duration_s = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => time(b) - time(a),
        _ => 0.0,
    };
    let engaged: Vec<&JsonObject> = rows
        .iter()
        .filter(|r| r.get("state").and_then(serde_json::Value::as_str) == Some("engaged"))
        .collect();
    let diffs: Vec<f64> = engaged
        .iter()
        .filter_map(|r| Some(num(r, "position_m")? - num(r, "remote_position_m")?))
        .collect();
    let peak = |field| {
        rows.iter()
            .filter_map(|r| num(r, field))
            .map(f64::abs)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))))
    };
    let rtt_ms = sorted(
        rows.iter()
            .filter_map(|r| num(r, "rtt_s"))
            .map(|s| s * 1e3)
            .collect(),
    );
    let lateness_us = sorted(
        rows.iter()
            .filter_map(|r| num(r, "lateness_ns"))
            .map(|ns| ns * 1e-3)
            .collect(),
    );
    RecordingSummary {
        periods: rows.len() as u64,
        duration_s,
        finished: recording.finished,
        transitions: recording.events.len() as u64,
        engaged_periods: engaged.len() as u64,
        position_difference_rms_m: (!diffs.is_empty())
            .then(|| (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt()),
        peak_force_n: peak("force_n").unwrap_or(0.0),
        peak_contact_force_n: peak("contact_force_n").or_else(|| peak("true_force_n")),
        channel_energy_min_j: rows
            .iter()
            .filter_map(|r| num(r, "channel_observer_j"))
            .reduce(f64::min),
        rtt_p50_ms: quantile(&rtt_ms, 0.5),
        rtt_p99_ms: quantile(&rtt_ms, 0.99),
        lateness_p50_us: quantile(&lateness_us, 0.5).unwrap_or(0.0),
        lateness_p99_us: quantile(&lateness_us, 0.99).unwrap_or(0.0),
        lateness_max_us: lateness_us.last().copied().unwrap_or(0.0),
        palpation: palpation_analysis(recording, 0).map(|a| match a {
            Ok(a) => serde_json::to_value(a)
                .unwrap_or_else(|e| serde_json::json!({"error": e.to_string()})),
            Err(e) => serde_json::json!({ "error": e }),
        }),
    }
}

/// One line of a panel.
struct Series {
    label: &'static str,
    colour: &'static str,
    points: Vec<(f64, f64)>,
}

/// A panel: title, unit, lines.
struct Panel {
    title: &'static str,
    unit: &'static str,
    series: Vec<Series>,
}

const WIDTH: f64 = 900.0;
const PANEL_HEIGHT: f64 = 220.0;
const MARGIN_LEFT: f64 = 80.0;
const MARGIN_RIGHT: f64 = 20.0;
const MARGIN_TOP: f64 = 30.0;
const MARGIN_BOTTOM: f64 = 30.0;

/// Three panels (position in mm, force in N, delay in ms) of `recording` as one SVG document;
/// `title` goes on top (escaped).
#[must_use]
pub fn plot_svg(recording: &Recording, title: &str) -> String {
    if let Some(analysis) = palpation_analysis(recording, CURVE_POINTS) {
        return palpation_svg(analysis, title);
    }
    let rows = &recording.periods;
    let stride = rows.len().div_ceil(MAX_PLOT_POINTS).max(1);
    let t0 = rows.first().and_then(|r| num(r, "time_ns")).unwrap_or(0.0);
    let series = |label, colour, field: &'static str, scale: f64| Series {
        label,
        colour,
        points: rows
            .iter()
            .step_by(stride)
            .filter_map(|r| Some(((num(r, "time_ns")? - t0) * 1e-9, num(r, field)? * scale)))
            .collect(),
    };
    let panels = [
        Panel {
            title: "position",
            unit: "mm",
            series: vec![
                series("local", "#1f77b4", "position_m", 1e3),
                series("remote (as used)", "#ff7f0e", "remote_position_m", 1e3),
            ],
        },
        Panel {
            title: "force",
            unit: "N",
            series: vec![
                series("local estimate", "#1f77b4", "force_n", 1.0),
                series("remote (as used)", "#ff7f0e", "remote_force_n", 1.0),
            ],
        },
        Panel {
            title: "delay",
            unit: "ms",
            series: vec![
                series("RTT / 2", "#2ca02c", "rtt_s", 0.5e3),
                series("remote sample age", "#9467bd", "remote_age_s", 1e3),
            ],
        },
    ];
    let height = 40.0 + PANEL_HEIGHT * panels.len() as f64;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{height}\" viewBox=\"0 0 {WIDTH} {height}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{}\" y=\"24\" font-size=\"16\">{}</text>\n",
        MARGIN_LEFT,
        escape(title)
    );
    for (i, panel) in panels.iter().enumerate() {
        draw_panel(&mut svg, panel, 40.0 + PANEL_HEIGHT * i as f64);
    }
    svg.push_str("</svg>\n");
    svg
}

fn draw_panel(svg: &mut String, panel: &Panel, top: f64) {
    let all = panel.series.iter().flat_map(|s| s.points.iter());
    let (mut tmin, mut tmax, mut vmin, mut vmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (t, v) in all {
        tmin = tmin.min(*t);
        tmax = tmax.max(*t);
        vmin = vmin.min(*v);
        vmax = vmax.max(*v);
    }
    let (x0, x1, y0, y1) = frame(
        svg,
        &format!("{} ({})", panel.title, panel.unit),
        top,
        PANEL_HEIGHT,
    );
    if tmin > tmax {
        no_data(svg, x0, y0, y1);
        return;
    }
    if vmax - vmin < 1e-12 {
        (vmin, vmax) = (vmin - 0.5, vmax + 0.5);
    }
    if tmax - tmin < 1e-12 {
        tmax = tmin + 1.0;
    }
    let px = |t: f64| x0 + (t - tmin) / (tmax - tmin) * (x1 - x0);
    let py = |v: f64| y1 - (v - vmin) / (vmax - vmin) * (y1 - y0);
    value_labels(svg, x0, (vmax, y0), (vmin, y1));
    for (t, anchor) in [(tmin, "start"), (tmax, "end")] {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"{anchor}\">{} s</text>",
            px(t),
            y1 + 16.0,
            tick(t)
        );
    }
    for (k, s) in panel.series.iter().enumerate() {
        let mut d = String::with_capacity(s.points.len() * 16);
        for (t, v) in &s.points {
            let _ = write!(d, "{:.1},{:.1} ", px(*t), py(*v));
        }
        let _ = writeln!(
            svg,
            "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.2\" points=\"{}\"/>",
            s.colour,
            d.trim_end()
        );
        let lx = x1 - 170.0;
        let ly = y0 + 14.0 + 14.0 * k as f64;
        let _ = writeln!(
            svg,
            "<line x1=\"{lx}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\" stroke-width=\"2\"/><text x=\"{}\" y=\"{ly}\">{}</text>",
            ly - 4.0,
            lx + 16.0,
            ly - 4.0,
            s.colour,
            lx + 20.0,
            s.label
        );
    }
}

/// Group colours, in first-seen order.
const GROUP_COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
];

/// A palpation trial's plot: position–force curves (Fig. 5-9) and the specimens' `K̃` per group
/// as box plots with their swarm, mean and SD (Fig. 5-10).
fn palpation_svg(analysis: Result<TrialAnalysis, String>, title: &str) -> String {
    let height = 40.0 + 2.0 * PANEL_HEIGHT + 60.0;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{height}\" viewBox=\"0 0 {WIDTH} {height}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{MARGIN_LEFT}\" y=\"24\" font-size=\"16\">{}</text>\n",
        escape(title)
    );
    match analysis {
        Ok(a) => {
            let groups: Vec<&str> = a.groups.iter().map(|g| g.name.as_str()).collect();
            let colour = |specimen: u32| {
                let g = a
                    .specimens
                    .iter()
                    .find(|s| s.specimen == specimen)
                    .map(|s| s.group.as_str());
                let i = groups.iter().position(|n| Some(*n) == g).unwrap_or(0);
                GROUP_COLOURS[i % GROUP_COLOURS.len()]
            };
            let stride = a.pushes.len().div_ceil(MAX_CURVES).max(1);
            let curves: Vec<(&'static str, Vec<(f64, f64)>)> = a
                .pushes
                .iter()
                .step_by(stride)
                .map(|p| {
                    (
                        colour(p.specimen),
                        p.curve.iter().map(|[q, f]| (q * 1e6, f * 1e6)).collect(),
                    )
                })
                .collect();
            curve_panel(&mut svg, &curves, a.pushes.len(), 40.0);
            box_swarm_panel(&mut svg, &a, 40.0 + PANEL_HEIGHT + 30.0);
        }
        Err(why) => {
            let _ = writeln!(
                svg,
                "<text x=\"{MARGIN_LEFT}\" y=\"80\" fill=\"#999\">no analysis: {}</text>",
                escape(&why)
            );
        }
    }
    svg.push_str("</svg>\n");
    svg
}

/// Plot-area bounds of a panel starting at `top`.
fn area(top: f64, height: f64) -> (f64, f64, f64, f64) {
    (
        MARGIN_LEFT,
        WIDTH - MARGIN_RIGHT,
        top + MARGIN_TOP,
        top + height - MARGIN_BOTTOM,
    )
}

/// The value axis's top and bottom labels, left of `x0`.
fn value_labels(svg: &mut String, x0: f64, (top, y0): (f64, f64), (bottom, y1): (f64, f64)) {
    for (v, y) in [(top, y0 + 4.0), (bottom, y1)] {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{y}\" text-anchor=\"end\">{}</text>",
            x0 - 6.0,
            tick(v)
        );
    }
}

/// Marks an empty plot area.
fn no_data(svg: &mut String, x0: f64, y0: f64, y1: f64) {
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"{}\" fill=\"#999\">no data</text>",
        x0 + 10.0,
        (y0 + y1) / 2.0
    );
}

/// A panel's bold title and frame at `top`; its plot area.
fn frame(svg: &mut String, title: &str, top: f64, height: f64) -> (f64, f64, f64, f64) {
    let (x0, x1, y0, y1) = area(top, height);
    let _ = writeln!(
        svg,
        "<text x=\"{x0}\" y=\"{}\" font-weight=\"bold\">{}</text>",
        y0 - 8.0,
        escape(title)
    );
    let _ = writeln!(
        svg,
        "<rect x=\"{x0}\" y=\"{y0}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>",
        x1 - x0,
        y1 - y0
    );
    (x0, x1, y0, y1)
}

fn curve_panel(svg: &mut String, curves: &[(&str, Vec<(f64, f64)>)], pushes: usize, top: f64) {
    let title = if curves.len() < pushes {
        format!(
            "force (µN) against deformation from first contact (µm): {} of {pushes} pushes",
            curves.len()
        )
    } else {
        format!("force (µN) against deformation from first contact (µm): {pushes} pushes")
    };
    let (x0, x1, y0, y1) = frame(svg, &title, top, PANEL_HEIGHT);
    let points = curves.iter().flat_map(|(_, c)| c.iter());
    let (qmax, fmin, fmax) = points.fold((0.0_f64, 0.0_f64, 0.0_f64), |(q, lo, hi), (x, y)| {
        (q.max(*x), lo.min(*y), hi.max(*y))
    });
    if qmax <= 0.0 || fmax <= fmin {
        no_data(svg, x0, y0, y1);
        return;
    }
    let px = |q: f64| x0 + q / qmax * (x1 - x0);
    let py = |f: f64| y1 - (f - fmin) / (fmax - fmin) * (y1 - y0);
    value_labels(svg, x0, (fmax, y0), (fmin, y1));
    for (q, anchor) in [(0.0, "start"), (qmax, "end")] {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"{anchor}\">{}</text>",
            px(q),
            y1 + 16.0,
            tick(q)
        );
    }
    for (colour, c) in curves {
        let mut d = String::with_capacity(c.len() * 14);
        for (q, f) in c {
            let _ = write!(d, "{:.1},{:.1} ", px(*q), py(*f));
        }
        let _ = writeln!(
            svg,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-opacity=\"0.6\" stroke-width=\"1\" points=\"{}\"/>",
            d.trim_end()
        );
    }
}

/// The `q`-quantile of sorted `v` by linear interpolation.
fn quantile_lerp(v: &[f64], q: f64) -> f64 {
    let x = (v.len() - 1) as f64 * q;
    let (i, frac) = (x.floor() as usize, x - x.floor());
    v[i] + (v[(i + 1).min(v.len() - 1)] - v[i]) * frac
}

fn box_swarm_panel(svg: &mut String, a: &TrialAnalysis, top: f64) {
    let title = match &a.test {
        Some(t) => format!(
            "stiffness index K̃ (N/m) per specimen and group: {:?} p = {:.2e}",
            t.test, t.p_value
        ),
        None => "stiffness index K̃ (N/m) per specimen and group".to_owned(),
    };
    let (x0, x1, y0, y1) = frame(svg, &title, top, PANEL_HEIGHT);
    let values: Vec<f64> = a.specimens.iter().map(|s| s.k_tilde_n_per_m).collect();
    let (lo, hi) = values
        .iter()
        .fold((0.0_f64, f64::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
    if a.groups.is_empty() || hi <= lo {
        no_data(svg, x0, y0, y1);
        return;
    }
    let hi = hi * 1.05;
    let py = |v: f64| y1 - (v - lo) / (hi - lo) * (y1 - y0);
    value_labels(svg, x0, (hi, y0), (lo, y1));
    let slot = (x1 - x0) / a.groups.len() as f64;
    for (i, g) in a.groups.iter().enumerate() {
        let colour = GROUP_COLOURS[i % GROUP_COLOURS.len()];
        let cx = x0 + slot * (i as f64 + 0.5);
        let half = (slot * 0.18).min(60.0);
        let mut v: Vec<f64> = a
            .specimens
            .iter()
            .filter(|s| s.group == g.name)
            .map(|s| s.k_tilde_n_per_m)
            .collect();
        v.sort_by(f64::total_cmp);
        let (q1, med, q3) = (
            quantile_lerp(&v, 0.25),
            quantile_lerp(&v, 0.5),
            quantile_lerp(&v, 0.75),
        );
        let (min, max) = (v[0], v[v.len() - 1]);
        let _ = writeln!(
            svg,
            "<line x1=\"{cx}\" y1=\"{:.1}\" x2=\"{cx}\" y2=\"{:.1}\" stroke=\"#555\"/>\n<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"white\" stroke=\"#555\"/>\n<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#555\" stroke-width=\"2\"/>",
            py(max),
            py(min),
            cx - half,
            py(q3),
            2.0 * half,
            (py(q1) - py(q3)).max(0.5),
            cx - half,
            py(med),
            cx + half,
            py(med)
        );
        // The swarm: each specimen a dot, spread sideways by rank so equal values do not hide.
        for (k, value) in v.iter().enumerate() {
            let spread = if v.len() > 1 {
                (k as f64 / (v.len() - 1) as f64 - 0.5) * 1.6 * half
            } else {
                0.0
            };
            let dx = if k % 2 == 0 { spread } else { -spread };
            let _ = writeln!(
                svg,
                "<circle class=\"swarm\" cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\" fill-opacity=\"0.8\"/>",
                cx + dx,
                py(*value)
            );
        }
        // Mean (diamond) and SD (arrow), as in Fig. 5-10.
        let (m, sd) = (g.mean, if g.sd.is_finite() { g.sd } else { 0.0 });
        let mx = cx + half + 14.0;
        let _ = writeln!(
            svg,
            "<line x1=\"{mx}\" y1=\"{:.1}\" x2=\"{mx}\" y2=\"{:.1}\" stroke=\"#d62728\" stroke-width=\"1.5\"/>\n<path class=\"mean\" d=\"M {mx} {:.1} l 5 5 l -5 5 l -5 -5 z\" fill=\"#d62728\"/>",
            py(m + sd),
            py(m - sd),
            py(m) - 5.0
        );
        let _ = writeln!(
            svg,
            "<text x=\"{cx}\" y=\"{}\" text-anchor=\"middle\" fill=\"{colour}\">{} (n = {}): {:.3} ± {:.3}</text>",
            y1 + 16.0,
            escape(&g.name),
            g.n,
            m,
            sd
        );
    }
}

fn tick(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e4) {
        format!("{v:.2e}")
    } else {
        format!("{v:.3}")
    }
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn row(i: u64, state: &str, q: f64, remote: f64, rtt: Option<f64>) -> JsonObject {
        json!({
            "time_ns": i * 100_000, "lateness_ns": i * 1_000, "state": state,
            "position_m": q, "remote_position_m": remote, "force_n": -(i as f64),
            "remote_force_n": 0.0, "rtt_s": rtt, "remote_age_s": 0.001,
        })
        .as_object()
        .unwrap()
        .clone()
    }

    #[test]
    fn figures_follow_from_the_periods() {
        let recording = Recording {
            periods: vec![
                row(0, "aligning", 0.0, 1.0, None),
                row(1, "engaged", 3e-3, 0.0, Some(0.010)),
                row(2, "engaged", 0.0, 4e-3, Some(0.020)),
                row(3, "engaged", 1e-3, 1e-3, Some(0.030)),
            ],
            finished: true,
            ..Recording::default()
        };
        let s = summarise(&recording);
        assert_eq!((s.periods, s.engaged_periods), (4, 3));
        assert!((s.duration_s - 3e-4).abs() < 1e-12);
        // RMS of (3, −4, 0) mm over the engaged periods only.
        let expected = ((9e-6 + 16e-6) / 3.0_f64).sqrt();
        assert!((s.position_difference_rms_m.unwrap() - expected).abs() < 1e-12);
        assert_eq!(s.peak_force_n, 3.0);
        assert_eq!((s.rtt_p50_ms, s.rtt_p99_ms), (Some(20.0), Some(30.0)));
        assert_eq!((s.lateness_max_us, s.lateness_p50_us), (3.0, 2.0));
        assert_eq!(s.peak_contact_force_n, None);
    }

    #[test]
    fn the_plot_is_one_svg_with_three_panels_and_an_escaped_title() {
        let periods = (0..5000)
            .map(|i| {
                row(
                    i,
                    "engaged",
                    (i as f64 * 1e-3).sin() * 1e-3,
                    0.0,
                    Some(0.01),
                )
            })
            .collect();
        let recording = Recording {
            periods,
            ..Recording::default()
        };
        let svg = plot_svg(&recording, "t<1> & co");
        assert!(svg.starts_with("<svg "), "{}", &svg[..80]);
        assert!(svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 6);
        assert!(svg.contains("t&lt;1&gt; &amp; co"));
        // Decimated to at most MAX_PLOT_POINTS per line.
        let first = svg
            .split("points=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap();
        assert!(
            first.split(' ').count() <= MAX_PLOT_POINTS,
            "{}",
            first.split(' ').count()
        );
        let empty = plot_svg(&Recording::default(), "empty");
        assert_eq!(empty.matches("no data").count(), 3);
    }

    /// A synthetic palpation recording: `groups` of specimens with their indexes, each pushed
    /// once at 10 µm/s into a linear tissue, recorded at 100 Hz.
    fn palpation_recording(groups: &[(&str, &[f64])]) -> Recording {
        let mut rows = Vec::new();
        let mut specimens = Vec::new();
        for (g, ks) in groups {
            for k in *ks {
                let s = specimens.len();
                specimens.push(json!({"group": g, "index_n_per_m": k, "k_j_slope_10": 0.0}));
                for i in 0..=6000_u32 {
                    let q = 80e-6 + f64::from(i) * 0.1e-6;
                    rows.push(
                        json!({"time_ns": u64::from(i) * 10_000_000, "lateness_ns": 0, "specimen": s, "point": 0,
                               "push": 0, "phase": "push", "push_velocity_m_s": 10e-6,
                               "probe_position_m": q, "force_n": k * (q - 100e-6).max(0.0),
                               "true_force_n": k * (q - 100e-6).max(0.0)})
                        .as_object()
                        .unwrap()
                        .clone(),
                    );
                }
            }
        }
        let meta = [
            (
                "specimens".to_owned(),
                serde_json::to_string(&specimens).unwrap(),
            ),
            (
                "trial".to_owned(),
                r#"{"protocol":{"max_deformation_m":0.0005}}"#.to_owned(),
            ),
            ("contact_threshold_n".to_owned(), "5e-6".to_owned()),
        ];
        Recording {
            palpation: rows,
            metadata: [(PALPATION_METADATA.to_owned(), meta.into_iter().collect())]
                .into_iter()
                .collect(),
            finished: true,
            ..Recording::default()
        }
    }

    #[test]
    fn a_palpation_recording_is_summarised_by_its_analysis_and_plotted_as_curves_and_box_swarms() {
        let control = [1.2, 1.46, 1.7, 1.5];
        let crypt = [0.3, 0.4, 0.45, 0.5, 0.35];
        let recording = palpation_recording(&[("control", &control), ("crypt", &crypt)]);
        let s = summarise(&recording);
        let p = s.palpation.as_ref().unwrap();
        let specimens = p["specimens"].as_array().unwrap();
        assert_eq!(specimens.len(), 9);
        for (got, want) in specimens.iter().zip(control.iter().chain(&crypt)) {
            let k = got["k_tilde_n_per_m"].as_f64().unwrap();
            assert!((k / want - 1.0).abs() < 1e-3, "{got} against {want}");
        }
        assert_eq!(p["test"]["test"], "welch");
        assert!(p["test"]["p_value"].as_f64().unwrap() < 0.01);
        assert!(
            p["pushes"][0].get("curve").is_none(),
            "curves are for the plot only"
        );
        assert!((s.peak_contact_force_n.unwrap() - 1.7 * 580e-6).abs() < 1e-9);
        let svg = plot_svg(&recording, "palpation");
        assert_eq!(svg.matches("<polyline").count(), 9, "one curve per push");
        assert_eq!(
            svg.matches("class=\"swarm\"").count(),
            9,
            "one dot per specimen"
        );
        assert_eq!(svg.matches("class=\"mean\"").count(), 2, "a mean per group");
        assert!(svg.contains("control (n = 4)") && svg.contains("crypt (n = 5)"));
        // Without its metadata it says why rather than guessing.
        let bare = Recording {
            metadata: Default::default(),
            ..recording
        };
        assert!(
            summarise(&bare).palpation.unwrap()["error"]
                .as_str()
                .unwrap()
                .contains("metadata")
        );
        assert!(plot_svg(&bare, "bare").contains("no analysis"));
    }
}
