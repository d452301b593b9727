//! Safety authority between real station processes over Zenoh on loopback: stop is open to
//! everyone and crosses the link, only the operator resumes, and a latched stop survives a
//! `kill -9`.
//!
//! - An e-stop posted to either station through web-status faults the other one within the
//!   watchdog plus a period (timed from both recordings), each recording naming its origin; a
//!   local `eclipse-zenoh` client without the operator key cannot acknowledge or start either
//!   (bare commands, a forged MAC, and a "peer" acknowledge on the other station's control
//!   key), its bare e-stop is honoured; after the operator's acknowledge both stay idle until
//!   the operator's start.
//! - An e-stopped slave killed with SIGKILL and restarted comes up faulted, holds, and engages
//!   only after its operator's acknowledge and start.

use std::collections::BTreeMap;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::operator::{OperatorKey, unix_now_ns};
use protocol::status::StationStatus;
use protocol::{ControlCommand, ControlMessage, Frame, Message};
use recording::read::{Recording, read_recording};
use tests::{
    Running, StationPair, free_port, operator_key, python_dir, recordings, summary,
    workspace_binary,
};
use zenoh::Wait;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The watchdog (20 ms) plus one period (0.1 ms): how soon the other station must stop.
const STOP_BOUND_S: f64 = 0.0201;

const TOKEN: &str = "safety-authority-test-token";

/// When `station`'s recording first entered `faulted` for `reason` at or after `after_ns`.
fn faulted_at(r: &Recording, reason: &str, after_ns: u64) -> Option<u64> {
    r.events.iter().find_map(|e| {
        let t = e["time_ns"].as_u64()?;
        (e["to"] == "faulted" && e["reason"] == reason && t >= after_ns).then_some(t)
    })
}

/// `(origin, command, accepted)` of every command a recording logged.
fn command_log(r: &Recording) -> Vec<(String, String, bool)> {
    r.commands
        .iter()
        .map(|c| {
            (
                c["origin"].as_str().unwrap_or("?").to_owned(),
                c["command"].as_str().unwrap_or("?").to_owned(),
                c["accepted"].as_bool().unwrap_or(false),
            )
        })
        .collect()
}

/// Waits until something listens on `endpoint` (`tcp/127.0.0.1:PORT`): a station's Zenoh is up.
fn wait_listening(endpoint: &str) {
    let address = endpoint.trim_start_matches("tcp/");
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::net::TcpStream::connect(address).is_err() {
        assert!(Instant::now() < deadline, "nothing listens on {endpoint}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn newest_recording(pair: &StationPair, role: &str) -> Recording {
    let files = recordings(&pair.dir, role);
    read_recording(files.last().expect("a recording")).expect("a readable recording")
}

/// A running pair (each started once its peer's Zenoh listens) and a web-status connected to
/// both with the pair's operator key and [`TOKEN`]; its HTTP port.
struct WatchedTrial {
    slave: Running,
    master: Running,
    web: Running,
    http_port: u16,
}

fn start_watched(pair: &StationPair, seconds: &str) -> WatchedTrial {
    let http_port = free_port();
    let config = pair.dir.join("web-status.toml");
    std::fs::write(
        &config,
        format!(
            "listen = \"127.0.0.1:{http_port}\"\n[zenoh]\nconnect = [{:?}, {:?}]\n[operator]\nkey_file = {:?}\n",
            pair.slave_endpoint,
            pair.master_endpoint,
            operator_key(&pair.dir).display().to_string()
        ),
    )
    .unwrap();
    let slave = Running::spawn(&mut pair.slave(&["--seconds", seconds]));
    wait_listening(&pair.slave_endpoint);
    let master = Running::spawn(&mut pair.master(&["--seconds", seconds]));
    wait_listening(&pair.master_endpoint);
    let web = Running::spawn(
        Command::new(workspace_binary("web-status", "web-status"))
            .arg("--config")
            .arg(&config)
            .env("TELEHAPTIC_WEB_TOKEN", TOKEN)
            .stderr(std::fs::File::create(pair.dir.join("web-status.log")).unwrap()),
    );
    WatchedTrial {
        slave,
        master,
        web,
        http_port,
    }
}

#[test]
fn stop_is_open_and_crosses_the_link_and_only_the_operator_resumes() {
    let _serial = serial();
    let pair = StationPair::new("authority");
    let WatchedTrial {
        slave,
        master,
        web,
        http_port,
    } = start_watched(&pair, "600");
    let checks = Command::new("python3")
        .arg(python_dir().join("safety_authority.py"))
        .arg(format!("http://127.0.0.1:{http_port}"))
        .arg(&pair.trial)
        .arg(TOKEN)
        .arg(format!("{},{}", pair.slave_endpoint, pair.master_endpoint))
        .output()
        .expect("python3 with eclipse-zenoh and prometheus-client");
    let (m, s) = Running::interrupt_both_and_wait(master, slave);
    let _ = web.interrupt_and_wait();
    assert!(
        checks.status.success(),
        "safety_authority.py: {}",
        String::from_utf8_lossy(&checks.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&checks.stdout).expect("one JSON document");
    eprintln!("safety_authority.py saw: {v:#}");
    let (m, s) = (summary("master", &m), summary("slave", &s));
    assert_eq!(v["engaged_at_start"], true, "{v}");
    for (step, peer) in [
        ("master_estop", "slave_latched"),
        ("slave_estop", "master_latched"),
    ] {
        assert_eq!(v[step]["code"], 202, "{step}: {}", v[step]);
        assert_eq!(v[step]["latched"], true, "{step}: {}", v[step]);
        assert_eq!(v[step][peer], true, "{step}: {}", v[step]);
    }
    // Nothing the keyless client sent resumed either station; every attempt was counted.
    let keyless = &v["keyless_resume"];
    for sid in ["master", "slave"] {
        let id = format!("{}.{sid}", pair.trial);
        assert_eq!(keyless["states"][&id][0], "faulted", "{keyless}");
    }
    // The slave: bare acknowledge and start, the forged MAC, the "peer" acknowledge; the
    // master: bare acknowledge and start, the "peer" start.
    let refused = |sid: &str| keyless["refused"][format!("{}.{sid}", pair.trial)].as_u64();
    assert_eq!(
        (refused("slave"), refused("master")),
        (Some(4), Some(3)),
        "{keyless}"
    );
    assert_eq!(
        v["metrics_refused"]["slave"], 4.0,
        "{}",
        v["metrics_refused"]
    );
    assert_eq!(
        v["metrics_refused"]["master"], 3.0,
        "{}",
        v["metrics_refused"]
    );
    assert_eq!(
        (
            s["commands_refused"].as_u64(),
            m["commands_refused"].as_u64()
        ),
        (Some(4), Some(3))
    );
    // The operator's acknowledge leaves both idle; the start engages them.
    for step in [
        "resume_after_master_estop",
        "resume_after_slave_estop",
        "resume_after_keyless_estop",
    ] {
        let r = &v[step];
        assert_eq!(
            r["codes"],
            serde_json::json!([202, 202, 202, 202]),
            "{step}: {r}"
        );
        assert_eq!(r["idle"], true, "{step}: {r}");
        assert_eq!(
            r["idle_after_1s"],
            serde_json::json!(["idle", "idle"]),
            "{step}: {r}"
        );
        assert_eq!(r["engaged"], true, "{step}: {r}");
    }
    // The keyless client's bare e-stop was honoured, and crossed the link.
    assert_eq!(
        v["keyless_estop"]["latched"], true,
        "{}",
        v["keyless_estop"]
    );
    assert_eq!(
        v["keyless_estop"]["master_latched"], true,
        "{}",
        v["keyless_estop"]
    );
    // How soon the other station stopped, from the two recordings (one clock on one host).
    let (rm, rs) = (
        newest_recording(&pair, "master"),
        newest_recording(&pair, "slave"),
    );
    let master_stop = faulted_at(&rm, "e_stop", 0).expect("the master's e-stop");
    let slave_follows = faulted_at(&rs, "peer_e_stop", master_stop).expect("the slave follows");
    let slave_stop = faulted_at(&rs, "e_stop", slave_follows).expect("the slave's e-stop");
    let master_follows = faulted_at(&rm, "peer_e_stop", slave_stop).expect("the master follows");
    let lag = |from: u64, to: u64| (to as f64 - from as f64) * 1e-9;
    let (to_slave, to_master) = (
        lag(master_stop, slave_follows),
        lag(slave_stop, master_follows),
    );
    eprintln!(
        "e-stop master -> slave faulted after {:.2} ms; slave -> master after {:.2} ms",
        to_slave * 1e3,
        to_master * 1e3
    );
    assert!(
        to_slave <= STOP_BOUND_S && to_master <= STOP_BOUND_S,
        "the other station stopped {:.2} / {:.2} ms later (bound {:.1} ms)",
        to_slave * 1e3,
        to_master * 1e3,
        STOP_BOUND_S * 1e3
    );
    // Each recording names the stop's origin: web-status at the station it was posted to, the
    // peer at the other; and every refused attempt.
    let (logm, logs) = (command_log(&rm), command_log(&rs));
    let has = |log: &[(String, String, bool)], origin: &str, command: &str, accepted: bool| {
        log.iter()
            .any(|(o, c, a)| o == origin && c == command && *a == accepted)
    };
    assert!(has(&logm, "web-status", "e_stop", true), "{logm:?}");
    assert!(
        has(&logs, "peer", "peer_e_stop", true) || has(&logs, "peer", "e_stop", true),
        "{logs:?}"
    );
    assert!(has(&logs, "web-status", "e_stop", true), "{logs:?}");
    assert!(has(&logs, "unsigned", "acknowledge", false), "{logs:?}");
    assert!(has(&logs, "unsigned", "start", false), "{logs:?}");
    assert!(has(&logs, "unverified", "unknown", false), "{logs:?}");
    assert!(has(&logs, "peer", "acknowledge", false), "{logs:?}");
    assert!(has(&logs, "unsigned", "e_stop", true), "{logs:?}");
    assert!(has(&logs, "web-status", "start", true), "{logs:?}");
    assert!(has(&logm, "peer", "start", false), "{logm:?}");
    // Both ended the trial engaged, by SIGINT.
    for (name, v) in [("master", &m), ("slave", &s)] {
        assert_eq!(v["state"], "engaged", "{name}: {v}");
        assert_eq!(v["interrupted"], true, "{name}: {v}");
    }
}

/// The newest status each station published, by role, from a Zenoh subscriber.
struct StatusWatch {
    seen: Arc<Mutex<BTreeMap<String, StationStatus>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl StatusWatch {
    fn new(session: &zenoh::Session, trial: &str) -> Self {
        let seen: Arc<Mutex<BTreeMap<String, StationStatus>>> = Arc::default();
        let sink = seen.clone();
        let sub = session
            .declare_subscriber(format!("telehaptic/{trial}/*/status"))
            .callback(move |sample| {
                let text = sample.payload().try_to_string().unwrap_or_default();
                if let Ok(s) = StationStatus::from_json(&text) {
                    let role = s.role.as_str().to_owned();
                    sink.lock().unwrap().insert(role, s);
                }
            })
            .wait()
            .expect("a status subscriber");
        Self { seen, _sub: sub }
    }

    /// Waits until `role`'s newest status satisfies `done`; panics after `timeout`.
    fn wait(
        &self,
        role: &str,
        what: &str,
        timeout: Duration,
        done: impl Fn(&StationStatus) -> bool,
    ) {
        let deadline = Instant::now() + timeout;
        loop {
            let last = self.seen.lock().unwrap().get(role).cloned();
            if last.as_ref().is_some_and(&done) {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "{role} did not show {what} within {timeout:?}: {last:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn is(state: &'static str, fault: Option<&'static str>) -> impl Fn(&StationStatus) -> bool {
    move |s| s.state == state && s.fault.as_deref() == fault
}

/// A Zenoh session connected to both stations, and a watch on their status.
fn connect(pair: &StationPair) -> (zenoh::Session, StatusWatch) {
    let mut config = zenoh::Config::default();
    config
        .insert_json5(
            "connect/endpoints",
            &format!("[{:?}, {:?}]", pair.slave_endpoint, pair.master_endpoint),
        )
        .unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    let session = zenoh::open(config).wait().expect("a Zenoh session");
    let watch = StatusWatch::new(&session, &pair.trial);
    (session, watch)
}

/// Puts `command` on `role`'s command key, signed with `key` (as `test-console`) or bare.
fn send(
    session: &zenoh::Session,
    trial: &str,
    role: &str,
    command: ControlCommand,
    key: Option<&OperatorKey>,
) {
    let station = format!("telehaptic/{trial}/{role}/command");
    let m = ControlMessage { seq: 1, command };
    let payload = match key {
        Some(k) => k.sign(&station, &m, "test-console", unix_now_ns()).unwrap(),
        None => Frame::encode(1, &Message::Control(m))
            .unwrap()
            .as_slice()
            .to_vec(),
    };
    session
        .put(&station, payload)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .unwrap();
}

#[test]
fn an_e_stopped_station_killed_and_restarted_comes_up_faulted() {
    let _serial = serial();
    let pair = StationPair::new("latch");
    let trial = pair.trial.clone();
    let key = OperatorKey::read_or_create(&operator_key(&pair.dir)).unwrap();
    let mut slave = Running::spawn(&mut pair.slave(&["--seconds", "600"]));
    wait_listening(&pair.slave_endpoint);
    let master = Running::spawn(&mut pair.master(&["--seconds", "600"]));
    wait_listening(&pair.master_endpoint);
    let (session, watch) = connect(&pair);
    let engaged = is("engaged", None);
    watch.wait("slave", "engaged", Duration::from_secs(90), &engaged);
    // A bare e-stop (honoured from anyone) latches both.
    send(&session, &trial, "slave", ControlCommand::EStop, None);
    watch.wait(
        "slave",
        "its e-stop",
        Duration::from_secs(5),
        is("faulted", Some("e_stop")),
    );
    watch.wait(
        "master",
        "the peer's e-stop",
        Duration::from_secs(5),
        is("faulted", Some("peer_e_stop")),
    );
    // SIGKILL: no shutdown path runs. The latch is on disk already.
    slave.signal(nix::sys::signal::Signal::SIGKILL);
    let _ = slave.wait();
    let latch = pair.dir.join("slave-recordings").join("slave.safety.json");
    let text = std::fs::read_to_string(&latch).expect("the persisted latch");
    assert!(text.contains("e_stop"), "{text}");
    drop((watch, session));
    slave = Running::spawn(&mut pair.slave(&["--seconds", "600"]));
    wait_listening(&pair.slave_endpoint);
    let (session, watch) = connect(&pair);
    // It comes up faulted, pairs again, and stays faulted: no engaging by itself.
    watch.wait(
        "slave",
        "faulted after the restart",
        Duration::from_secs(60),
        |s| s.state == "faulted" && s.fault.as_deref() == Some("e_stop") && s.sessions >= 1,
    );
    std::thread::sleep(Duration::from_secs(2));
    watch.wait(
        "slave",
        "still faulted",
        Duration::from_secs(1),
        is("faulted", Some("e_stop")),
    );
    // A bare acknowledge is refused; the operator's resumes, and the starts engage both.
    send(
        &session,
        &trial,
        "slave",
        ControlCommand::AcknowledgeFault,
        None,
    );
    watch.wait(
        "slave",
        "a refused bare acknowledge",
        Duration::from_secs(3),
        |s| s.state == "faulted" && s.link.commands_refused == 1,
    );
    for role in ["slave", "master"] {
        send(
            &session,
            &trial,
            role,
            ControlCommand::AcknowledgeFault,
            Some(&key),
        );
    }
    for role in ["slave", "master"] {
        watch.wait(role, "idle", Duration::from_secs(5), is("idle", None));
    }
    for role in ["slave", "master"] {
        send(&session, &trial, role, ControlCommand::Start, Some(&key));
    }
    for role in ["slave", "master"] {
        watch.wait(role, "engaged again", Duration::from_secs(10), &engaged);
    }
    let (m, s) = Running::interrupt_both_and_wait(master, slave);
    let (_m, s) = (summary("master", &m), summary("slave", &s));
    assert_eq!(s["state"], "engaged", "{s}");
    // The restarted slave's recording: faulted (e_stop) from its first period, then idle,
    // aligning, engaged; and the latch on disk is cleared.
    let r = newest_recording(&pair, "slave");
    assert_eq!(r.periods[0]["state"], "faulted", "{:?}", r.periods[0]);
    assert_eq!(r.periods[0]["reason"], "e_stop", "{:?}", r.periods[0]);
    let to: Vec<&str> = r.events.iter().filter_map(|e| e["to"].as_str()).collect();
    assert_eq!(to, ["idle", "aligning", "engaged"], "{:?}", r.events);
    let text = std::fs::read_to_string(&latch).unwrap();
    assert_eq!(text, "{\"latched\":null}");
}

/// Unmounts a test's tmpfs when the test ends.
struct Mounted(std::path::PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_recorder_that_runs_out_of_disk_holds_the_station_and_ends_the_trial() {
    if let Some(why) = tests::netns_unavailable() {
        eprintln!("skipped: mounting a tmpfs {why}");
        return;
    }
    let _serial = serial();
    let pair = StationPair::new("recorder-full");
    // The slave records into 2 MB: under two seconds of a 10 kHz trial (1.2 MB/s).
    let dir = pair.dir.join("slave-recordings");
    std::fs::create_dir_all(&dir).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"])
        .arg(&dir)
        .status()
        .expect("mount");
    assert!(mounted.success(), "mount -t tmpfs: {mounted}");
    let _mount = Mounted(dir);
    let WatchedTrial {
        slave,
        master,
        web,
        http_port,
    } = start_watched(&pair, "60");
    let addr: std::net::SocketAddr = format!("127.0.0.1:{http_port}").parse().unwrap();
    let get = |path: &str| -> Option<serde_json::Value> {
        let (code, body) = tests::netem::http_get(addr, path).ok()?;
        (code == 200)
            .then(|| serde_json::from_str(&body).ok())
            .flatten()
    };
    // web-status shows the slave holding for `recording_failed`, in status documents that keep
    // coming while it holds.
    let slave_id = format!("{}.slave", pair.trial);
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut failed_statuses = std::collections::BTreeSet::new();
    let mut shown = None;
    while Instant::now() < deadline && failed_statuses.len() < 3 {
        if let Some(v) = get(&format!("/api/stations/{slave_id}"))
            && v["status"]["fault"] == "recording_failed"
        {
            failed_statuses.insert(v["status"]["time_ns"].as_u64().unwrap_or(0));
            shown.get_or_insert(v);
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    let shown = shown.expect("web-status never showed the slave's recording_failed");
    eprintln!("web-status showed: {}", shown["status"]);
    assert_eq!(shown["status"]["state"], "safe_hold", "{shown}");
    assert!(
        shown["status"]["recorder"]["error"].is_string(),
        "the recorder's error: {shown}"
    );
    assert!(
        failed_statuses.len() >= 3,
        "status kept flowing while it held: {failed_statuses:?}"
    );
    // The slave ends the trial by itself, held, with the reason.
    let s = summary("slave", &slave.wait());
    eprintln!("slave summary: {s}");
    assert_eq!(
        (s["state"].as_str(), s["reason"].as_str()),
        (Some("safe_hold"), Some("recording_failed")),
        "{s}"
    );
    assert!(s["recording_error"].is_string(), "{s}");
    assert!(
        s["timing"]["periods"].as_u64().unwrap() < 200_000,
        "ended early: {s}"
    );
    // The trial's outcome says why.
    std::thread::sleep(Duration::from_millis(300));
    let trials = get("/api/trials").expect("the trials");
    let trial = trials
        .as_array()
        .and_then(|t| t.iter().find(|t| t["trial"] == pair.trial.as_str()))
        .cloned()
        .unwrap_or_default();
    assert_eq!(trial["outcome"], "recording_failed", "{trials}");
    let _ = master.interrupt_and_wait();
    let _ = web.interrupt_and_wait();
    // What was written before the disk filled is readable.
    let r = newest_recording(&pair, "slave");
    assert!(
        r.periods.len() > 5_000,
        "{} periods readable",
        r.periods.len()
    );
}
