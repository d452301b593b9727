//! web-status as a process, against a hostile Zenoh publisher and a hostile HTTP client:
//! a status whose body names another station than its key is refused and counted; 10⁴ random
//! trial names keep its registry and its memory bounded; 2 000 idle connections leave the
//! e-stop route answering within 100 ms; a `Host` that is not loopback is refused.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::Command;
use std::time::{Duration, Instant};

use protocol::Role;
use protocol::status::StationStatus;
use tests::{Running, free_port, operator_key, workspace_binary};
use zenoh::Wait;

const TOKEN: &str = "web-status-bounds-token-42";

/// One HTTP/1.1 request on a connection of its own; the status code and the body.
fn http(port: u16, method: &str, path: &str, token: Option<&str>, host: &str) -> (u16, String) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).expect("web-status listens");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {host}\r\n{auth}Content-Length: 0\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    let _ = s.read_to_string(&mut text);
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_owned();
    (code, body)
}

fn get(port: u16, path: &str) -> (u16, String) {
    http(port, "GET", path, None, "127.0.0.1")
}

/// `VmRSS` of a process (KiB).
fn rss_kib(pid: nix::unistd::Pid) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap()
}

fn status(trial: &str, role: Role) -> Vec<u8> {
    StationStatus {
        trial: trial.into(),
        role,
        ..StationStatus::example()
    }
    .to_json()
    .unwrap()
    .into_bytes()
}

/// The value of the sample `line` (a metric with its labels) in Prometheus text.
fn metric(text: &str, line: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(line))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(f64::NAN)
}

fn wait_for(what: &str, within: Duration, mut ok: impl FnMut() -> bool) {
    let until = Instant::now() + within;
    while !ok() {
        assert!(Instant::now() < until, "{what} within {within:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn web_status_trusts_keys_stays_bounded_and_answers_an_estop_past_idle_connections() {
    let dir = std::env::temp_dir().join(format!("telehaptic-web-bounds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (zenoh_port, http_port) = (free_port(), free_port());
    // This test is the stations' side of Zenoh: a peer web-status connects to.
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\"".to_owned()),
        (
            "listen/endpoints",
            format!("[\"tcp/127.0.0.1:{zenoh_port}\"]"),
        ),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        config.insert_json5(key, &value).unwrap();
    }
    let session = zenoh::open(config).wait().unwrap();
    let web_config = dir.join("web-status.toml");
    std::fs::write(
        &web_config,
        format!(
            "listen = \"127.0.0.1:{http_port}\"\n[zenoh]\nconnect = [\"tcp/127.0.0.1:{zenoh_port}\"]\n[operator]\nkey_file = {:?}\n",
            operator_key(&dir).display().to_string()
        ),
    )
    .unwrap();
    let web = Running::spawn(
        Command::new(workspace_binary("web-status", "web-status"))
            .arg("--config")
            .arg(&web_config)
            .env("TELEHAPTIC_WEB_TOKEN", TOKEN)
            .stderr(std::fs::File::create(dir.join("web-status.log")).unwrap()),
    );
    // Blocking, not dropped under congestion: every document reaches web-status.
    let put = |key: &str, payload: Vec<u8>| {
        session
            .put(key, payload)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .unwrap();
    };
    wait_for("web-status ready", Duration::from_secs(30), || {
        std::net::TcpStream::connect(("127.0.0.1", http_port)).is_ok()
            && get(http_port, "/readyz").0 == 200
    });
    // A genuine status on its own key is listed.
    wait_for("t1.master listed", Duration::from_secs(20), || {
        put("telehaptic/t1/master/status", status("t1", Role::Master));
        get(http_port, "/api/stations/t1.master").0 == 200
    });
    // On the master's key, a body claiming to be the slave, or another trial's master.
    put("telehaptic/t1/master/status", status("t1", Role::Slave));
    put("telehaptic/t1/master/status", status("t2", Role::Master));
    wait_for(
        "two key mismatches counted",
        Duration::from_secs(10),
        || {
            let text = get(http_port, "/metrics").1;
            metric(
                &text,
                "telehaptic_status_rejected_total{reason=\"key_mismatch\"}",
            ) >= 2.0
        },
    );
    assert_eq!(get(http_port, "/api/stations/t1.slave").0, 404);
    assert_eq!(get(http_port, "/api/stations/t2.master").0, 404);
    // 10^4 random trial names, each on its own (matching) key.
    let before_kib = rss_kib(web.pid());
    let t0 = Instant::now();
    for i in 0..10_000_u32 {
        let trial = format!("random-{:08x}", i.wrapping_mul(2_654_435_761));
        put(
            &format!("telehaptic/{trial}/slave/status"),
            status(&trial, Role::Slave),
        );
    }
    // All but the 255 the registry still had room for (t1.master holds one place) are refused.
    wait_for("the names arrived", Duration::from_secs(60), || {
        let text = get(http_port, "/metrics").1;
        metric(
            &text,
            "telehaptic_status_rejected_total{reason=\"registry_full\"}",
        ) >= 9_745.0
    });
    let after_kib = rss_kib(web.pid());
    let listed: serde_json::Value =
        serde_json::from_str(&get(http_port, "/api/stations").1).unwrap();
    let text = get(http_port, "/metrics").1;
    let full = metric(
        &text,
        "telehaptic_status_rejected_total{reason=\"registry_full\"}",
    );
    eprintln!(
        "10^4 trial names in {:.1} s: {} stations held, {full} refused as registry_full; web-status RSS {before_kib} -> {after_kib} KiB",
        t0.elapsed().as_secs_f64(),
        listed.as_array().unwrap().len()
    );
    // web-status's `registry::MAX_STATIONS`.
    assert!(listed.as_array().unwrap().len() <= 256);
    assert!(
        after_kib < before_kib + 32 * 1024,
        "{before_kib} -> {after_kib} KiB"
    );
    // DNS rebinding: a page on another origin reaching 127.0.0.1 by name is refused.
    assert_eq!(
        http(http_port, "GET", "/api/stations", None, "evil.example:8080").0,
        421
    );
    // 2 000 idle connections, then an e-stop.
    nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE, 8192, 8192)
        .or_else(|_| {
            let (_, hard) =
                nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE)?;
            nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE, hard, hard)
        })
        .expect("raising this test's open-file limit");
    let idle: Vec<TcpStream> = (0..2_000)
        .map(|_| TcpStream::connect(("127.0.0.1", http_port)).expect("an idle connection"))
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    let t = Instant::now();
    let (code, body) = http(
        http_port,
        "POST",
        "/api/stations/t1.master/estop",
        Some(TOKEN),
        "127.0.0.1",
    );
    let estop_ms = t.elapsed().as_secs_f64() * 1e3;
    eprintln!(
        "e-stop past {} idle connections: {code} in {estop_ms:.1} ms",
        idle.len()
    );
    assert_eq!(code, 202, "{body}");
    assert!(estop_ms < 100.0, "{estop_ms:.1} ms");
    drop(idle);
    let _ = web.interrupt_and_wait();
    let _ = std::fs::remove_dir_all(&dir);
}
