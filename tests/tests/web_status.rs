//! web-status against real stations over Zenoh on loopback: discovery by liveliness and
//! status, every endpoint over HTTP, and `/metrics` read by the official Prometheus text
//! parser (`prometheus_client` from PyPI, `tests/python/check_web_status.py`); a recording a
//! station keeps in its own directory listed, downloaded byte for byte, exported and
//! summarised through Zenoh; what must be refused (401, 400, 413); an e-stop and its
//! acknowledgement; the live page in headless Chromium (`tests/python/live_page.py`); then
//! `schemathesis` (PyPI) runs against the OpenAPI document while the trial is still running.

use std::process::Command;

use tests::{Running, StationPair, free_port, python_dir, recordings, summary, workspace_binary};

/// The stations' control rate in this test.
const WEB_TEST_RATE_HZ: f64 = 10_000.0;

/// The bearer token the test's web-status is given through its environment.
const TOKEN: &str = "web-status-test-token-42";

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
    // The control threads under SCHED_FIFO, the stations' I/O (link and Zenoh) under ordinary
    // scheduling. With every station thread under FIFO, web-status and Chromium below them
    // were starved (the page showed both stations stale for a minute in CI; with batched
    // samples the test still took 293 s against 30–46 s). With none under FIFO, a control
    // loop that started late drove its simulated device with the last current for that long,
    // and in CI the master faulted on its velocity limit. Running slower is not a way out: at
    // 2 and 5 kHz the slave's force estimate spiked and faulted (the observers are tuned for
    // 10 kHz).
    let pair = StationPair::new("web").with_realtime(&format!(
        "rate_hz = {WEB_TEST_RATE_HZ:?}\nio_fifo_priority = 0"
    ));
    let http_port = free_port();
    let config = pair.dir.join("web-status.toml");
    std::fs::write(
        &config,
        format!(
            // Connected to both stations, as the default configuration is: a master found only
            // through the slave's gossip came and went under load in debug builds. Exports stop
            // at 16 MiB (the pre-trial's recording is 4 MB): a debug build summarising a running
            // trial's 64 MiB took longer than schemathesis's 10 s timeout. Queries wait up to
            // 10 s: in CI a recording chunk took longer than the default 2 s from a station
            // sharing the cores under ordinary scheduling (see the pair above).
            "listen = \"127.0.0.1:{http_port}\"\n[zenoh]\nconnect = [{:?}, {:?}]\n[limits]\nexport_bytes = 16777216\nquery_timeout_s = 10.0\n[operator]\nkey_file = {:?}\n",
            pair.slave_endpoint,
            pair.master_endpoint,
            tests::operator_key(&pair.dir).display().to_string()
        ),
    )
    .unwrap();
    // A first, short trial leaves one finished recording in each station's own directory.
    let (pre_slave, pre_master) = (
        pair.slave(&["--seconds", "3"])
            .spawn()
            .expect("slave-station"),
        pair.master(&["--seconds", "2.5"])
            .spawn()
            .expect("master-station"),
    );
    let _ = summary("pre-trial slave", &pre_slave.wait_with_output().unwrap());
    let _ = summary("pre-trial master", &pre_master.wait_with_output().unwrap());
    let kept = recordings(&pair.dir, "slave");
    assert_eq!(kept.len(), 1, "{kept:?}");
    let recording_id = format!(
        "{}.slave.{}",
        pair.trial,
        kept[0].file_stem().unwrap().to_str().unwrap()
    );
    // web-status runs elsewhere, with no path to any recordings directory: only Zenoh.
    let web_dir = pair.dir.join("web-status-cwd");
    std::fs::create_dir_all(&web_dir).unwrap();
    let web = Running::spawn(
        Command::new(workspace_binary("web-status", "web-status"))
            .arg("--config")
            .arg(&config)
            .current_dir(&web_dir)
            .env("TELEHAPTIC_WEB_TOKEN", TOKEN)
            // To a file: a pipe nobody reads fills up, and then every log line blocks the
            // thread that writes it (Zenoh's, in web-status) — the stations seemed to vanish.
            .stderr(std::fs::File::create(pair.dir.join("web-status.log")).unwrap()),
    );
    // The trial runs until the checks are done and is then stopped with SIGINT (a fixed
    // length raced the checks on a loaded machine: the master had ended before the slave's
    // e-stop was acknowledged). The limit only bounds a run the test forgot.
    let slave = Running::spawn(&mut pair.slave(&["--seconds", "600"]));
    let master = Running::spawn(&mut pair.master(&["--seconds", "600"]));
    let trial_start = std::time::Instant::now();
    // The live page in a real browser, first, while the trial runs (Chromium waits for the
    // slave to engage itself).
    let screenshot = std::env::var_os("TELEHAPTIC_SCREENSHOT")
        .map_or_else(|| pair.dir.join("live-page.png"), std::path::PathBuf::from);
    // At the lowest CPU priority, so that Chromium starting up does not starve web-status.
    let browser = Command::new("nice")
        .args(["-n", "19", "python3"])
        .arg(python_dir().join("live_page.py"))
        .arg(format!("http://127.0.0.1:{http_port}"))
        .arg(format!("{}.slave", pair.trial))
        .arg(&screenshot)
        // Up to 90 s for the card to show the slave engaged: in CI, Chromium took 12 s to start
        // and the page showed both stations stale for the next 30 s on the saturated cores.
        .arg("90")
        .output()
        .expect("python3 with selenium, and Debian's chromium and chromium-driver (.ci/run installs them)");
    eprintln!(
        "browser done at {:.1} s",
        trial_start.elapsed().as_secs_f64()
    );
    let downloaded = pair.dir.join("downloaded.mcap");
    let check = Command::new("python3")
        .arg(python_dir().join("check_web_status.py"))
        .arg(format!("http://127.0.0.1:{http_port}"))
        .arg(&pair.trial)
        .arg("8")
        .arg(TOKEN)
        .arg(&recording_id)
        .arg(&downloaded)
        .output()
        .expect("python3 with prometheus_client (.ci/run installs it)");

    eprintln!(
        "checks done at {:.1} s",
        trial_start.elapsed().as_secs_f64()
    );
    // The API against its own OpenAPI document, with the trial running. Every answer must be
    // documented (status code, content type, schema), but a schema-valid request may be
    // refused: the running trial's recordings outgrow `limits.export_bytes` within a minute
    // (413), and the rate limits and the one-export-at-a-time rule answer 429 and 503.
    let schemathesis = Command::new(python_script("schemathesis"))
        .args(["run", "--max-examples", "30", "--seed", "1"])
        // The rate limit answers before the token is looked at (429 before 401), so that
        // guessing the token is no faster than any other request: schemathesis's
        // `missing_required_header` wants 401 there. That a request without the token is
        // refused is checked above (`refused`) and in web-status's unit tests.
        .args([
            "--exclude-checks",
            "positive_data_acceptance,missing_required_header",
        ])
        .args(["--request-timeout", "30"])
        .arg(format!("http://127.0.0.1:{http_port}/api/openapi.json"))
        .output()
        .expect("schemathesis (pip install schemathesis; .ci/run installs it)");
    eprintln!(
        "schemathesis done at {:.1} s",
        trial_start.elapsed().as_secs_f64()
    );
    // The master first: a slave stopped first would see its peer vanish and hold.
    let (m_out, s_out) = Running::interrupt_both_and_wait(master, slave);
    let (m, s) = (summary("master", &m_out), summary("slave", &s_out));
    web.signal(nix::sys::signal::Signal::SIGTERM);
    let web_exit = web.wait().status;
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{report}\n{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let seen = String::from_utf8_lossy(&browser.stdout);
    eprintln!("check: {report}\nbrowser: {seen}\nmaster: {m}\nslave: {s}");
    assert!(
        browser.status.success(),
        "{seen}\n{}",
        String::from_utf8_lossy(&browser.stderr)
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
        // The measured rate: ordinary scheduling misses deadlines (see the pair above).
        one["body"]["status"]["timing"]["rate_hz"].as_f64().unwrap() > 0.7 * WEB_TEST_RATE_HZ,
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
    // The recordings, from the stations over Zenoh: both stations' files are listed (the
    // pre-trial's and the running trial's), and the pre-trial slave's downloads byte for byte.
    assert_eq!(v["recordings"]["code"], 200, "{}", v["recordings"]);
    let listed: Vec<&str> = v["recordings"]["list"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert!(listed.contains(&recording_id.as_str()), "{listed:?}");
    assert_eq!(listed.len(), 4, "two per station: {listed:?}");
    let info = &v["recording"]["body"];
    assert_eq!(info["finished"], true, "{info}");
    assert_eq!(info["metadata"]["trial"]["role"], "slave", "{info}");
    assert_eq!(v["download"]["code"], 200, "{}", v["download"]);
    assert_eq!(
        std::fs::read(&downloaded).unwrap(),
        std::fs::read(&kept[0]).unwrap(),
        "the download is the station's file, byte for byte"
    );
    let periods = tests::python_read_recording(&downloaded)["periods"]
        .as_u64()
        .unwrap();
    assert_eq!(v["csv"]["code"], 200);
    assert_eq!(v["csv"]["rows"].as_u64(), Some(periods), "{}", v["csv"]);
    assert_eq!(v["csv"]["header"][0], "time_ns");
    assert_eq!(v["summary"]["code"], 200, "{}", v["summary"]);
    assert_eq!(
        v["summary"]["body"]["summary"]["periods"].as_u64(),
        Some(periods)
    );
    assert_eq!(
        (v["svg"]["code"].as_u64(), v["svg"]["polylines"].as_u64()),
        (Some(200), Some(6))
    );
    // Refusals.
    let refused = &v["refused"];
    for (what, code) in [
        ("estop_without_token", 401),
        ("estop_wrong_token", 401),
        ("download_without_token", 401),
        ("csv_without_token", 401),
        ("list_without_token", 401),
        ("info_without_token", 401),
        ("summary_without_token", 401),
        ("traversal", 400),
        ("traversal_download", 400),
        ("megabyte_body", 413),
    ] {
        assert_eq!(refused[what].as_u64(), Some(code), "{what}: {refused}");
    }
    // The e-stop latched at the slave and, as its peer's, at the master; acknowledged, both
    // stayed idle until started, then engaged again.
    assert_eq!(v["estop"]["code"], 202, "{}", v["estop"]);
    assert_eq!(v["estop"]["latched"], true, "{}", v["estop"]);
    assert_eq!(v["estop"]["peer_latched"], true, "{}", v["estop"]);
    let ack = &v["acknowledge"];
    assert_eq!(
        ack["codes"],
        serde_json::json!([202, 202, 202, 202]),
        "{ack}"
    );
    assert_eq!(ack["idle"], true, "{ack}");
    assert_eq!(
        ack["idle_after_1s"], "idle",
        "acknowledged, not started: {ack}"
    );
    assert_eq!(ack["engaged"], true, "{ack}");
    // The browser saw the slave engaged and its plots redrawn as events arrived.
    let b: serde_json::Value = serde_json::from_str(&seen).unwrap();
    assert_eq!(b["engaged"], true, "{b}");
    let updates = b["updates"].as_array().unwrap();
    assert!(
        updates[1].as_u64() > updates[0].as_u64(),
        "the plots keep updating: {b}"
    );
    let png = std::fs::read(&screenshot).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{} bytes",
        png.len()
    );
    // Both stations ran one session each (the slave's e-stop, acknowledgement and
    // re-alignment are three more transitions than a plain trial's), and web-status shut down
    // cleanly.
    for (name, v) in [("master", &m), ("slave", &s)] {
        assert_eq!(v["sessions"].as_u64(), Some(1), "{name}: {v}");
        if v["state"].as_str() == Some("faulted") {
            let newest = recordings(&pair.dir, name).pop();
            let context = newest
                .and_then(|f| recording::read::read_recording(&f).ok())
                .map(|r| tests::checks::fault_context(&r))
                .unwrap_or_default();
            panic!("{name} faulted: {v}\n{context}");
        }
        assert_eq!(v["interrupted"], true, "{name} ended by SIGINT: {v}");
    }
    assert!(s["transitions"].as_u64().unwrap() >= 5, "{s}");
    assert!(web_exit.success(), "web-status exit {web_exit:?}");
}
