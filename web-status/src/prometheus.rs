//! The Prometheus text exposition format (version 0.0.4) for `/metrics`: every station's loop
//! timing, link, safety state, tracking and recorder, and the service's own HTTP traffic.
//!
//! Written directly rather than through a metrics registry crate: the station series are a
//! snapshot of the last status each station published (gauges and the stations' own
//! counters), re-rendered per scrape with per-station labels, which is what the format is and
//! what registry crates make awkward. The output is checked by a real parser in `tests/`
//! (`prometheus_client` from PyPI).

use std::fmt::Write;

use crate::registry::StationView;
use crate::state::{DURATION_BUCKETS_S, HttpMetrics};

/// One metric family being written.
struct Family<'a> {
    out: &'a mut String,
}

impl Family<'_> {
    fn sample(&mut self, name: &str, labels: &[(&str, &str)], value: f64) {
        self.out.push_str(name);
        if !labels.is_empty() {
            self.out.push('{');
            for (i, (k, v)) in labels.iter().enumerate() {
                if i > 0 {
                    self.out.push(',');
                }
                let _ = write!(self.out, "{k}=\"{}\"", escape(v));
            }
            self.out.push('}');
        }
        let _ = writeln!(self.out, " {}", number(value));
    }
}

/// A label value with `\`, `"` and newlines escaped.
fn escape(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// A sample value: Prometheus spells the non-finite ones `NaN`, `+Inf`, `-Inf`.
fn number(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v == f64::INFINITY {
        "+Inf".into()
    } else if v == f64::NEG_INFINITY {
        "-Inf".into()
    } else {
        format!("{v}")
    }
}

fn family<'a>(out: &'a mut String, name: &str, kind: &str, help: &str) -> Family<'a> {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
    Family { out }
}

/// The safety states a station reports, one-hot in `telehaptic_station_state`.
const STATES: [&str; 5] = ["idle", "aligning", "engaged", "safe_hold", "faulted"];

type StationValue = fn(&StationView) -> Option<f64>;

/// Per-station families from the last status: name, type, help, value (absent: no sample).
const STATION_FAMILIES: &[(&str, &str, &str, StationValue)] = &[
    (
        "telehaptic_station_up",
        "gauge",
        "1 while the station's liveliness token is present and its status fresh.",
        |s| Some(f64::from(u8::from(s.alive && !s.stale))),
    ),
    (
        "telehaptic_station_last_seen_age_seconds",
        "gauge",
        "Time since anything was heard from the station.",
        |s| Some(s.last_seen_age_s),
    ),
    (
        "telehaptic_station_fault",
        "gauge",
        "1 while a fault is latched.",
        |s| {
            s.status
                .as_ref()
                .map(|st| f64::from(u8::from(st.fault.is_some())))
        },
    ),
    (
        "telehaptic_station_sessions",
        "gauge",
        "Handshakes with a peer so far.",
        |s| s.status.as_ref().map(|st| f64::from(st.sessions)),
    ),
    (
        "telehaptic_loop_rate_hz",
        "gauge",
        "Measured control rate.",
        |s| s.status.as_ref().map(|st| st.timing.rate_hz),
    ),
    (
        "telehaptic_loop_periods_total",
        "counter",
        "Control periods run.",
        |s| s.status.as_ref().map(|st| st.timing.periods as f64),
    ),
    (
        "telehaptic_loop_late_periods_total",
        "counter",
        "Periods that started a whole period late or later (overruns and misses).",
        |s| s.status.as_ref().map(|st| st.timing.late_periods as f64),
    ),
    (
        "telehaptic_link_rtt_seconds",
        "gauge",
        "Round trip to the peer, from the echoes.",
        |s| {
            s.status
                .as_ref()
                .and_then(|st| st.link.rtt_us)
                .map(|us| us * 1e-6)
        },
    ),
    (
        "telehaptic_link_one_way_delay_seconds",
        "gauge",
        "One-way delay estimate (half the round trip).",
        |s| {
            s.status
                .as_ref()
                .and_then(|st| st.link.one_way_delay_us)
                .map(|us| us * 1e-6)
        },
    ),
    (
        "telehaptic_link_remote_age_seconds",
        "gauge",
        "Age of the newest remote sample when last used.",
        |s| {
            s.status
                .as_ref()
                .and_then(|st| st.link.remote_age_us)
                .map(|us| us * 1e-6)
        },
    ),
    (
        "telehaptic_link_samples_sent_total",
        "counter",
        "Samples sent to the peer.",
        |s| s.status.as_ref().map(|st| st.link.samples_sent as f64),
    ),
    (
        "telehaptic_link_samples_received_total",
        "counter",
        "Samples received from the peer.",
        |s| s.status.as_ref().map(|st| st.link.samples_received as f64),
    ),
    (
        "telehaptic_link_samples_lost_total",
        "counter",
        "Remote samples lost: expected from the highest sequence number minus received (RFC 3550; late ones are received).",
        |s| s.status.as_ref().map(|st| st.link.samples_lost as f64),
    ),
    (
        "telehaptic_link_frames_rejected_total",
        "counter",
        "Frames refused: undecodable or oversized, on any of the station's keys.",
        |s| s.status.as_ref().map(|st| st.link.frames_rejected as f64),
    ),
    (
        "telehaptic_link_commands_refused_total",
        "counter",
        "Commands refused: a peer's acknowledge or start, or an operator command without valid proof of the operator's identity.",
        |s| s.status.as_ref().map(|st| st.link.commands_refused as f64),
    ),
    (
        "telehaptic_tracking_position_rms_error_meters",
        "gauge",
        "RMS of q_m − α q_s as the station saw it over the last status interval.",
        |s| s.status.as_ref().map(|st| st.tracking.position_rms_error_m),
    ),
    (
        "telehaptic_tracking_force_newtons",
        "gauge",
        "The station's force estimate.",
        |s| s.status.as_ref().map(|st| st.tracking.force_n),
    ),
    (
        "telehaptic_tracking_peak_force_newtons",
        "gauge",
        "Largest |force estimate| over the last status interval.",
        |s| s.status.as_ref().map(|st| st.tracking.peak_force_n),
    ),
    (
        "telehaptic_passivity_observer_joules",
        "gauge",
        "The device-port passivity observer's energy.",
        |s| s.status.as_ref().map(|st| st.tracking.passivity_observer_j),
    ),
    (
        "telehaptic_channel_observer_joules",
        "gauge",
        "The network two-port's passivity observer at this end.",
        |s| s.status.as_ref().map(|st| st.tracking.channel_observer_j),
    ),
    (
        "telehaptic_channel_energy_min_joules",
        "gauge",
        "The network two-port observer's lowest value since the station started.",
        |s| s.status.as_ref().map(|st| st.tracking.channel_energy_min_j),
    ),
    (
        "telehaptic_recorder_periods_written_total",
        "counter",
        "Control periods written to the recording.",
        |s| {
            s.status
                .as_ref()
                .and_then(|st| st.recorder.as_ref())
                .map(|r| r.periods_written as f64)
        },
    ),
    (
        "telehaptic_recorder_overflows_total",
        "counter",
        "Periods lost because the ring to the recorder was full.",
        |s| {
            s.status
                .as_ref()
                .and_then(|st| st.recorder.as_ref())
                .map(|r| r.overflows as f64)
        },
    ),
    (
        "telehaptic_recorder_lag_periods",
        "gauge",
        "Periods waiting in the ring to the recorder.",
        |s| {
            s.status
                .as_ref()
                .and_then(|st| st.recorder.as_ref())
                .map(|r| r.lag_periods as f64)
        },
    ),
];

/// Appends the count of recordings answers refused for want of the site's tag.
pub fn render_recording_replies_refused(out: &mut String, refused: u64) {
    family(
        out,
        "telehaptic_recording_replies_refused_total",
        "counter",
        "Recordings answers refused: not tagged with this site's operator key (not the station they claim to be).",
    )
    .sample(
        "telehaptic_recording_replies_refused_total",
        &[],
        refused as f64,
    );
}

/// `/metrics` for `stations` and the service's HTTP traffic.
#[must_use]
pub fn render(
    stations: &[StationView],
    statuses_rejected: crate::registry::Rejections,
    http: &HttpMetrics,
) -> String {
    let mut out = String::with_capacity(4096 + 2048 * stations.len());
    let ids = |s: &StationView| [("trial", s.trial.clone()), ("role", s.role.to_owned())];
    for (name, kind, help, value) in STATION_FAMILIES {
        let mut f = family(&mut out, name, kind, help);
        for s in stations {
            if let Some(v) = value(s) {
                let [(a, av), (b, bv)] = ids(s);
                f.sample(name, &[(a, &av), (b, &bv)], v);
            }
        }
    }
    let mut f = family(
        &mut out,
        "telehaptic_loop_lateness_seconds",
        "gauge",
        "Control-period start lateness over the last status interval, by quantile (1 = max).",
    );
    for s in stations {
        let Some(st) = &s.status else { continue };
        for (q, us) in [
            ("0.5", st.timing.lateness_p50_us),
            ("0.99", st.timing.lateness_p99_us),
            ("1", st.timing.lateness_max_us),
        ] {
            f.sample(
                "telehaptic_loop_lateness_seconds",
                &[("trial", &s.trial), ("role", s.role), ("quantile", q)],
                us * 1e-6,
            );
        }
    }
    let mut f = family(
        &mut out,
        "telehaptic_station_state",
        "gauge",
        "1 for the safety state the station is in.",
    );
    for s in stations {
        let Some(st) = &s.status else { continue };
        for state in STATES {
            f.sample(
                "telehaptic_station_state",
                &[("trial", &s.trial), ("role", s.role), ("state", state)],
                f64::from(u8::from(st.state == state)),
            );
        }
    }
    let mut f = family(
        &mut out,
        "telehaptic_status_rejected_total",
        "counter",
        "Status documents dropped: malformed (another schema, a bad trial name), key_mismatch (the body names another station than its key), registry_full.",
    );
    for (reason, n) in [
        ("malformed", statuses_rejected.malformed),
        ("key_mismatch", statuses_rejected.key_mismatch),
        ("registry_full", statuses_rejected.registry_full),
    ] {
        f.sample(
            "telehaptic_status_rejected_total",
            &[("reason", reason)],
            n as f64,
        );
    }
    let h = http.snapshot();
    render_http(
        &mut out,
        &h.requests,
        &DURATION_BUCKETS_S,
        &h.bucket_counts,
        h.sum_s,
        h.total,
    );
    out
}

/// Writes the HTTP request families.
pub(crate) fn render_http(
    out: &mut String,
    requests: &[(String, u16, u64)],
    buckets_s: &[f64],
    counts: &[u64],
    sum_s: f64,
    total: u64,
) {
    let mut f = family(
        out,
        "telehaptic_http_requests_total",
        "counter",
        "HTTP requests served, by matched route and status code.",
    );
    for (route, status, n) in requests {
        f.sample(
            "telehaptic_http_requests_total",
            &[("route", route), ("code", &status.to_string())],
            *n as f64,
        );
    }
    let name = "telehaptic_http_request_duration_seconds";
    let mut f = family(out, name, "histogram", "HTTP request handling time.");
    let mut cumulative = 0;
    for (le, n) in buckets_s.iter().zip(counts) {
        cumulative += n;
        f.sample(
            &format!("{name}_bucket"),
            &[("le", &number(*le))],
            cumulative as f64,
        );
    }
    f.sample(&format!("{name}_bucket"), &[("le", "+Inf")], total as f64);
    f.sample(&format!("{name}_sum"), &[], sum_s);
    f.sample(&format!("{name}_count"), &[], total as f64);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::Registry;
    use protocol::status::StationStatus;
    use std::time::{Duration, Instant, SystemTime};

    #[test]
    fn every_station_series_is_labelled_and_typed_once() {
        let mut r = Registry::new(Duration::from_secs(2));
        let (now, wall) = (Instant::now(), SystemTime::now());
        let mut s = StationStatus::example();
        s.trial = "t1".into();
        s.state = "engaged".into();
        let key = crate::registry::StationId::new("t1", s.role).unwrap();
        r.on_status(now, wall, &key, s.clone()).unwrap();
        let rejected = crate::registry::Rejections {
            malformed: 3,
            key_mismatch: 2,
            registry_full: 0,
        };
        let text = render(&r.stations(now), rejected, &HttpMetrics::default());
        // One TYPE line per family, and the lateness quantiles in seconds.
        let types: Vec<_> = text.lines().filter(|l| l.starts_with("# TYPE")).collect();
        let mut unique = types.clone();
        unique.dedup();
        assert_eq!(types.len(), unique.len());
        let p99 = format!(
            "telehaptic_loop_lateness_seconds{{trial=\"t1\",role=\"{}\",quantile=\"0.99\"}} {}",
            s.role.as_str(),
            s.timing.lateness_p99_us * 1e-6
        );
        assert!(text.contains(&p99), "{p99} not in\n{text}");
        assert!(text.contains(&format!(
            "telehaptic_station_state{{trial=\"t1\",role=\"{}\",state=\"engaged\"}} 1",
            s.role.as_str()
        )));
        assert!(text.contains("telehaptic_status_rejected_total{reason=\"malformed\"} 3\n"));
        assert!(text.contains("telehaptic_status_rejected_total{reason=\"key_mismatch\"} 2\n"));
        assert!(text.contains("telehaptic_http_request_duration_seconds_bucket{le=\"+Inf\"} 0\n"));
    }

    #[test]
    fn label_values_and_numbers_are_escaped_as_the_format_says() {
        assert_eq!(escape("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(f64::INFINITY), "+Inf");
        assert_eq!(number(0.25), "0.25");
    }
}
