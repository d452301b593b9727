//! web-status against real stations over Zenoh on loopback: discovery by liveliness and
//! status, every endpoint over HTTP, and `/metrics` read by the official Prometheus text
//! parser (`prometheus_client` from PyPI, `tests/python/check_web_status.py`); then
//! `schemathesis` (PyPI) runs against the OpenAPI document while the trial is still running.

use std::process::{Command, Stdio};

use telehaptic_tests::{StationPair, free_port, python_dir, summary, workspace_binary};

/// A script the Python packages installed (their `bin` directory need not be on `PATH`).
fn python_script(name: &str) -> std::path::PathBuf {
    let out = Command::new("python3")
        .args([
            "-c",
            "import sysconfig; print(sysconfig.get_path('scripts'))",
        ])
        .output()
        .expect("python3");
    std::path::PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()).join(name)
}

#[test]
fn web_status_discovers_a_live_pair_and_serves_every_endpoint() {
    let pair = StationPair::new("web");
    let http_port = free_port();
    let config = pair.dir.join("web-status.toml");
    std::fs::write(
        &config,
        format!(
            "listen = \"127.0.0.1:{http_port}\"\n[zenoh]\nconnect = [{:?}]\n",
            pair.slave_endpoint
        ),
    )
    .unwrap();
    let mut web = Command::new(workspace_binary("web-status", "web-status"))
        .arg("--config")
        .arg(&config)
        .stderr(Stdio::piped())
        .spawn()
        .expect("web-status");
    let slave = pair
        .slave(&["--seconds", "15", "--no-record"])
        .spawn()
        .expect("slave-station");
    let master = pair
        .master(&["--seconds", "14", "--no-record"])
        .spawn()
        .expect("master-station");
    let check = Command::new("python3")
        .arg(python_dir().join("check_web_status.py"))
        .arg(format!("http://127.0.0.1:{http_port}"))
        .arg(&pair.trial)
        .arg("6")
        .output()
        .expect("python3 with prometheus_client (.ci/run installs it)");
    // The API against its own OpenAPI document, with the trial running.
    let schemathesis = Command::new(python_script("schemathesis"))
        .args(["run", "--max-examples", "30", "--seed", "1"])
        .arg(format!("http://127.0.0.1:{http_port}/api/openapi.json"))
        .output()
        .expect("schemathesis (pip install schemathesis; .ci/run installs it)");
    let (m, s) = (
        summary("master", &master.wait_with_output().unwrap()),
        summary("slave", &slave.wait_with_output().unwrap()),
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(i32::try_from(web.id()).unwrap()),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let web_exit = web.wait().unwrap();
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{report}\n{}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(
        schemathesis.status.success(),
        "schemathesis found failures:\n{}",
        String::from_utf8_lossy(&schemathesis.stdout)
    );
    let v: serde_json::Value = serde_json::from_str(&report).unwrap();
    assert_eq!(
        (v["healthz"].as_u64(), v["readyz"].as_u64()),
        (Some(200), Some(200))
    );
    let ids: Vec<_> = v["stations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap().to_owned())
        .collect();
    let (master_id, slave_id) = (
        format!("{}.master", pair.trial),
        format!("{}.slave", pair.trial),
    );
    assert!(
        ids.contains(&master_id) && ids.contains(&slave_id),
        "{ids:?}"
    );
    let one = &v["slave"];
    assert_eq!(one["code"], 200);
    assert_eq!(one["body"]["role"], "slave");
    assert_eq!(
        one["body"]["status"]["trial"].as_str(),
        Some(pair.trial.as_str())
    );
    assert!(
        one["body"]["status"]["timing"]["rate_hz"].as_f64().unwrap() > 9_000.0,
        "{one}"
    );
    assert_eq!(
        (v["bad_id"].as_u64(), v["unknown_id"].as_u64()),
        (Some(400), Some(404))
    );
    let trial = v["trials"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["trial"] == pair.trial.as_str())
        .expect("the trial is listed");
    assert_eq!(trial["outcome"], "running", "{trial}");
    assert_eq!(trial["stations"].as_array().unwrap().len(), 2, "{trial}");
    // The Prometheus text parsed, and carries both stations' series.
    let metrics = &v["metrics"];
    assert_eq!(metrics["code"], 200);
    assert!(
        metrics["content_type"]
            .as_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4"),
        "{metrics}"
    );
    let samples = metrics["samples"].as_object().unwrap();
    for role in ["master", "slave"] {
        let labels = format!("role={role},trial={}", pair.trial);
        for series in [
            "telehaptic_station_up",
            "telehaptic_loop_rate_hz",
            "telehaptic_loop_periods_total",
            "telehaptic_link_samples_received_total",
        ] {
            let key = format!("{series}{{{labels}}}");
            assert!(samples.contains_key(&key), "{key} missing");
        }
        assert_eq!(samples[&format!("telehaptic_station_up{{{labels}}}")], 1.0);
        let p99 = format!("telehaptic_loop_lateness_seconds{{quantile=0.99,{labels}}}");
        assert!(samples[&p99].as_f64().unwrap() < 0.01, "{p99}");
        let engaged = format!(
            "telehaptic_station_state{{role={role},state=engaged,trial={}}}",
            pair.trial
        );
        assert_eq!(samples[&engaged], 1.0, "{engaged}");
    }
    assert!(
        samples
            .keys()
            .any(|k| k.starts_with("telehaptic_http_requests_total{code=200,route=/api/stations}")),
        "HTTP requests are counted"
    );
    // Both stations ran their trial undisturbed, and web-status shut down cleanly.
    for (name, v) in [("master", &m), ("slave", &s)] {
        assert_eq!(v["sessions"].as_u64(), Some(1), "{name}: {v}");
        assert_ne!(v["state"].as_str(), Some("faulted"), "{name}: {v}");
    }
    assert!(web_exit.success(), "web-status exit {web_exit:?}");
}
