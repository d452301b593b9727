//! A recording's summary: figures over its engaged periods and one SVG with three panels —
//! position (this station's and the remote's as the law used it), force (likewise) and delay
//! (half the round trip, and the age of the newest remote sample) against time.
//!
//! The SVG is written here rather than with `plotters`: plotters lays text out with a font
//! backend (`ttf`, i.e. fontconfig and FreeType) even for SVG, and these are three polyline
//! panels whose text the browser renders anyway.

use std::fmt::Write as _;

use recording::read::{JsonObject, Recording};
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
    let rows = &recording.periods;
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
        peak_contact_force_n: peak("contact_force_n"),
        rtt_p50_ms: quantile(&rtt_ms, 0.5),
        rtt_p99_ms: quantile(&rtt_ms, 0.99),
        lateness_p50_us: quantile(&lateness_us, 0.5).unwrap_or(0.0),
        lateness_p99_us: quantile(&lateness_us, 0.99).unwrap_or(0.0),
        lateness_max_us: lateness_us.last().copied().unwrap_or(0.0),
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
    let (x0, x1) = (MARGIN_LEFT, WIDTH - MARGIN_RIGHT);
    let (y0, y1) = (top + MARGIN_TOP, top + PANEL_HEIGHT - MARGIN_BOTTOM);
    let all = panel.series.iter().flat_map(|s| s.points.iter());
    let (mut tmin, mut tmax, mut vmin, mut vmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (t, v) in all {
        tmin = tmin.min(*t);
        tmax = tmax.max(*t);
        vmin = vmin.min(*v);
        vmax = vmax.max(*v);
    }
    let _ = writeln!(
        svg,
        "<text x=\"{x0}\" y=\"{}\" font-weight=\"bold\">{} ({})</text>",
        y0 - 8.0,
        panel.title,
        panel.unit
    );
    let _ = writeln!(
        svg,
        "<rect x=\"{x0}\" y=\"{y0}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>",
        x1 - x0,
        y1 - y0
    );
    if tmin > tmax {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" fill=\"#999\">no data</text>",
            x0 + 10.0,
            (y0 + y1) / 2.0
        );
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
    for (v, y) in [(vmax, y0 + 4.0), (vmin, y1)] {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{y}\" text-anchor=\"end\">{}</text>",
            x0 - 6.0,
            tick(v)
        );
    }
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
}
