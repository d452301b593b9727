//! A palpation trial across processes: `slave-station --palpation` records a cohort in virtual
//! time, `telehaptic-design stiffness --recording` analyses the file, and web-status
//! summarises and plots it, fetched over Zenoh from a second, live palpation trial that serves
//! the same directory; SIGINT then stops that live trial mid-measurement, safely.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tests::{Running, free_port, station_config, workspace_binary};

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

/// web-status's token (the CSV export asks for it).
const TOKEN: &str = "palpation-test-token-0123456789";

/// `GET path` from `port` with the token: the status code and the body; code 0 while nothing
/// listens.
fn get(port: u16, path: &str) -> (u16, String) {
    let Ok(mut s) = TcpStream::connect(("127.0.0.1", port)) else {
        return (0, String::new());
    };
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {TOKEN}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let code = text
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default();
    // Chunked bodies (axum's default for large answers): strip the chunk sizes.
    let body = if text
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        let mut out = String::new();
        let mut rest = body.as_str();
        while let Some((size, after)) = rest.split_once("\r\n") {
            let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
            if n == 0 {
                break;
            }
            out.push_str(&after[..n]);
            rest = &after[n + 2..];
        }
        out
    } else {
        body
    };
    (code, body)
}

/// Runs `command` to success and parses what it printed as JSON.
fn json_of(command: &mut Command) -> serde_json::Value {
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_recorded_cohort_is_analysed_by_the_cli_and_summarised_by_web_status() {
    let dir = tempfile::tempdir().unwrap();
    let slave_port = free_port();
    let config = station_config(dir.path(), "slave", slave_port, None);
    let recordings = dir.path().join("slave-recordings");
    // Two control and two crypt tubules at one point each.
    let cohort = dir.path().join("cohort.toml");
    write(
        &cohort,
        "sensor = \"fts-100\"\nseed = 4\n[protocol]\nmax_deformation_m = 100e-6\npoints_m = [[0.0, 0.0, 0.0]]\n\
         [[cohorts]]\npreset = \"tubule-control\"\nn = 2\n[[cohorts]]\npreset = \"tubule-crypt\"\nn = 2\n",
    );
    let slave = workspace_binary("station", "slave-station");
    let summary = json_of(
        Command::new(&slave)
            .args(["--palpation"])
            .arg(&cohort)
            .args(["--virtual", "--json", "--trial", "palp", "--config"])
            .arg(&config),
    );
    assert_eq!(summary["phase"], "done", "{summary}");
    let file = std::path::PathBuf::from(summary["recording"].as_str().unwrap());
    assert_eq!(file.parent().unwrap(), recordings);

    // The CLI's analysis of the file.
    let design = workspace_binary("design", "telehaptic-design");
    let a = json_of(
        Command::new(&design)
            .args(["stiffness", "--json", "--recording"])
            .arg(&file),
    );
    let specimens = a["specimens"].as_array().unwrap();
    assert_eq!(specimens.len(), 4);
    for s in specimens {
        let (k, model) = (
            s["k_tilde_n_per_m"].as_f64().unwrap(),
            s["model_index_n_per_m"].as_f64().unwrap(),
        );
        assert!((k / model - 1.0).abs() < 0.05, "{s}");
    }
    assert_eq!(a["pushes"][0]["sections"], 10);
    assert!(a["pushes"][0]["k_j_n_per_m"].as_array().unwrap().len() == 10);

    // web-status, connected to the slave; a live palpation trial serves the directory.
    let http_port = free_port();
    let web_config = dir.path().join("web.toml");
    write(
        &web_config,
        &format!(
            // The site's operator key, the station's: it tags its recordings answers with it.
            "listen = \"127.0.0.1:{http_port}\"\n[zenoh]\nconnect = [\"tcp/127.0.0.1:{slave_port}\"]\n[limits]\nquery_timeout_s = 10.0\n[operator]\nkey_file = {:?}\n",
            tests::operator_key(dir.path()).display().to_string()
        ),
    );
    let web = Running::spawn(
        Command::new(workspace_binary("web-status", "web-status"))
            .arg("--config")
            .arg(&web_config)
            .current_dir(dir.path())
            .env("TELEHAPTIC_WEB_TOKEN", TOKEN)
            .stderr(std::fs::File::create(dir.path().join("web.log")).unwrap()),
    );
    let live = dir.path().join("live.toml");
    // A testis pushed 500 µm at 10 µm/s takes a minute: long enough to ask, then interrupt.
    write(
        &live,
        "seed = 2\n[protocol]\npoints_m = [[0.0, 0.0, 0.0]]\n[[cohorts]]\npreset = \"testis-control\"\nn = 1\n",
    );
    let trial = Running::spawn(
        Command::new(&slave)
            .arg("--palpation")
            .arg(&live)
            .args(["--json", "--trial", "palp", "--config"])
            .arg(&config)
            .stdout(std::process::Stdio::piped())
            .stderr(std::fs::File::create(dir.path().join("live.log")).unwrap()),
    );
    let id = format!("palp.slave.{}", file.file_stem().unwrap().to_str().unwrap());
    let start = Instant::now();
    let body = loop {
        let (code, body) = get(http_port, &format!("/api/recordings/{id}/summary"));
        if code == 200 {
            break body;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "summary: {code} {body}\nweb-status: {}\nstation: {}",
            std::fs::read_to_string(dir.path().join("web.log")).unwrap_or_default(),
            std::fs::read_to_string(dir.path().join("live.log")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(500));
    };
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let p = &v["summary"]["palpation"];
    assert_eq!(p["specimens"].as_array().unwrap().len(), 4, "{v}");
    assert_eq!(p["groups"][0]["name"], "tubule-control");
    assert_eq!(p["test"]["test"], "welch");
    let (code, svg) = get(http_port, &format!("/api/recordings/{id}/summary.svg"));
    assert_eq!(code, 200);
    assert_eq!(svg.matches("class=\"swarm\"").count(), 4, "{svg}");
    assert_eq!(svg.matches("<polyline").count(), 4);
    let (code, csv) = get(http_port, &format!("/api/recordings/{id}/csv"));
    assert_eq!(code, 200);
    assert!(
        csv.starts_with("time_ns,period,lateness_ns,specimen,point"),
        "{}",
        &csv[..80.min(csv.len())]
    );

    // Stopped mid-trial: the probe retracts home, the trial ends `aborted (operator)`.
    std::thread::sleep(Duration::from_secs(3));
    let out = trial.interrupt_and_wait();
    web.signal(nix::sys::signal::Signal::SIGTERM);
    let _ = web.wait();
    assert!(
        out.status.success(),
        "{}",
        std::fs::read_to_string(dir.path().join("live.log")).unwrap()
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (s["phase"].as_str(), s["fault"].as_str()),
        (Some("aborted"), Some("operator")),
        "{s}"
    );
    let live_file = s["recording"].as_str().unwrap();
    let rec = recording::read::read_recording(Path::new(live_file)).unwrap();
    let last = rec.palpation.last().unwrap();
    assert!(
        last["probe_position_m"].as_f64().unwrap().abs() < 1e-6,
        "{last:?}"
    );
    assert_eq!(last["true_force_n"].as_f64(), Some(0.0));
}
