//! Two sites through two `telehaptic-router`s, every link mutual TLS with the lab's
//! certificates and the routers' access control on: `deploy/zenoh/router.json5`,
//! `client.json5` and `gen-certs.sh`, exactly as deployed, with only the addresses and
//! certificate paths overridden for loopback.
//!
//! - the stations pair with the master behind router A and the slave behind router B, and a
//!   web-status identity sees both stations' status and presence;
//! - a station whose certificate another CA signed is refused by the router;
//! - a station publishing on the other role's keys, or web-status on a station's, is denied
//!   while their own keys go through.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use protocol::message::Role;
use protocol::zenoh_link::{ZenohConfig, ZenohLink, ZenohTls};
use tests::{Running, StationPair, free_port, gen_certs, site_router, summary};
use zenoh::Wait;

/// The control rate of the two-site trial: the thesis's 10 kHz.
///
/// Measured on this 2-core machine while samples were *express* (each its own batch): over TLS
/// one router passed only about 30 % of a 2 kHz pair's samples through two routers (RTT p50
/// 11 ms), and over plain TCP 10 kHz stations exchanged 5 277 of 39 981 (RTT p50 487 ms).
/// With samples batched under back-pressure (`protocol::zenoh_link`, module docs) the slave
/// received 37 849 of the master's 39 934 samples at 10 kHz over mutual TLS through both
/// routers (94.8 %, RTT p50 5.0 ms), and at 2 kHz 7 992 of 7 992 (RTT p50 1.5 ms).
const TWO_SITE_RATE_HZ: f64 = 10_000.0;

/// The least fraction of the master's samples the slave must receive through both routers
/// (the master runs inside the slave's run, so all of them were sent to a live slave).
const TWO_SITE_DELIVERED: f64 = 0.8;

/// The routers and stations of one test at a time (two cores).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn deploy(path: &str) -> PathBuf {
    tests::netem::repo().join("deploy").join(path)
}

/// A lab: certificates from the lab CA (and a rogue CA's), two site routers on loopback.
struct Lab {
    dir: PathBuf,
    certs: PathBuf,
    rogue: PathBuf,
    port_a: u16,
    port_b: u16,
    routers: Vec<Running>,
}

impl Lab {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("telehaptic-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (certs, rogue) = (dir.join("certs"), dir.join("rogue"));
        gen_certs(&certs, &["--ca-name", "Telehaptic lab CA"]);
        gen_certs(&rogue, &["--ca-name", "Somebody else's CA"]);
        let (port_a, port_b) = (free_port(), free_port());
        let listen = |p: u16| format!("tls/127.0.0.1:{p}");
        let router_a = site_router(&certs, "router-a", &listen(port_a), &[], None);
        let router_b = site_router(&certs, "router-b", &listen(port_b), &[listen(port_a)], None);
        Self {
            dir,
            certs,
            rogue,
            port_a,
            port_b,
            routers: vec![router_a, router_b],
        }
    }

    /// The `[zenoh]` section of `name` (a certificate name) at the site listening on `port`,
    /// with its certificate from `certs` (the lab's, or the rogue CA's) and the lab CA.
    fn client(&self, name: &str, port: u16, certs: &Path) -> ZenohConfig {
        ZenohConfig {
            mode: "client".into(),
            connect: vec![format!("tls/127.0.0.1:{port}")],
            config_file: Some(deploy("zenoh/client.json5")),
            tls: Some(ZenohTls {
                ca: self.certs.join("ca.pem"),
                certificate: certs.join(format!("{name}.pem")),
                key: certs.join(format!("{name}.key")),
            }),
            ..ZenohConfig::default()
        }
    }

    fn session(&self, name: &str, port: u16) -> zenoh::Session {
        let config = self.client(name, port, &self.certs).to_zenoh().unwrap();
        zenoh::open(config).wait().expect("a lab client session")
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// Receives from `sub` until `done` holds for what came, or `timeout`.
fn collect(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    seen: &mut Vec<(String, String)>,
    timeout: Duration,
    done: impl Fn(&[(String, String)]) -> bool,
) {
    let deadline = Instant::now() + timeout;
    while !done(seen) && Instant::now() < deadline {
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(50)) {
            let payload = s.payload().try_to_string().unwrap_or_default().into_owned();
            seen.push((s.key_expr().to_string(), payload));
        }
    }
}

#[test]
fn stations_pair_across_two_sites_through_routers_over_mutual_tls() {
    let _serial = serial();
    let mut lab = Lab::new("two-site-lab");
    let section = |name: &str, port: u16| {
        let c = lab.client(name, port, &lab.certs);
        let tls = c.tls.as_ref().unwrap();
        format!(
            "mode = \"client\"\nconnect = {:?}\nconfig_file = {:?}\n\n[zenoh.tls]\nca = {:?}\ncertificate = {:?}\nkey = {:?}\n",
            c.connect,
            c.config_file.as_ref().unwrap(),
            tls.ca,
            tls.certificate,
            tls.key
        )
    };
    let pair = StationPair::with_zenoh(
        "two-site",
        &section("master", lab.port_a),
        &section("slave", lab.port_b),
    )
    .at_rate(TWO_SITE_RATE_HZ);
    // web-status's identity at site A watches both stations through the routers.
    let observer = lab.session("web-status", lab.port_a);
    let status = observer
        .declare_subscriber(format!("telehaptic/{}/*/status", pair.trial))
        .wait()
        .unwrap();
    let presence = observer
        .liveliness()
        .declare_subscriber(format!("telehaptic/{}/*", pair.trial))
        .wait()
        .unwrap();
    let slave = Running::spawn(&mut pair.slave(&["--seconds", "6", "--no-record"]));
    let master = Running::spawn(&mut pair.master(&["--seconds", "4", "--no-record"]));
    let mut statuses = Vec::new();
    collect(&status, &mut statuses, Duration::from_secs(8), |seen| {
        ["master", "slave"].iter().all(|r| {
            seen.iter()
                .any(|(k, _)| k.ends_with(&format!("/{r}/status")))
        })
    });
    let mut tokens = Vec::new();
    while let Ok(Some(t)) = presence.try_recv() {
        tokens.push(t.key_expr().to_string());
    }
    let (m, s) = (master.wait(), slave.wait());
    // Zenoh's TLS link crashed a multi-threaded router under this load (see `router/`).
    for (router, name) in lab.routers.iter_mut().zip(["router-a", "router-b"]) {
        assert!(router.is_running(), "{name} died during the trial");
    }
    let (m, s) = (summary("master", &m), summary("slave", &s));
    for (name, v, peer) in [("master", &m, &s), ("slave", &s, &m)] {
        assert_eq!(v["sessions"].as_u64(), Some(1), "{name} paired: {v}");
        assert_eq!(v["frames_rejected"].as_u64(), Some(0), "{name}: {v}");
        let (got, sent) = (
            v["samples_received"].as_u64().unwrap(),
            peer["samples_sent"].as_u64().unwrap(),
        );
        assert!(got > 0, "{name}: no sample crossed the routers: {v}");
        if name == "slave" {
            assert!(
                got as f64 >= TWO_SITE_DELIVERED * sent as f64,
                "the slave received {got} of the master's {sent} samples through the routers"
            );
        }
        eprintln!(
            "{name}: {got} of the peer's {sent} samples ({:.1} %), RTT p50 {:.2} ms",
            100.0 * got as f64 / sent.max(1) as f64,
            v["rtt_p50_us"].as_f64().unwrap_or(f64::NAN) / 1e3
        );
    }
    for role in ["master", "slave"] {
        assert!(
            statuses
                .iter()
                .any(|(k, _)| k.ends_with(&format!("/{role}/status"))),
            "web-status heard no {role} status: {statuses:?}"
        );
        assert!(
            tokens
                .iter()
                .any(|k| k == &format!("telehaptic/{}/{role}", pair.trial)),
            "web-status saw no {role} presence: {tokens:?}"
        );
    }
}

#[test]
fn the_router_refuses_a_station_whose_certificate_another_ca_signed() {
    let _serial = serial();
    let lab = Lab::new("rogue-ca");
    let trial = protocol::keyexpr::TrialName::new("rogue").unwrap();
    // It trusts the lab CA (so it would accept the router), but its own certificate is
    // someone else's: the router's client authentication must refuse it.
    let started = Instant::now();
    let rogue = ZenohLink::open(
        &lab.client("master", lab.port_a, &lab.rogue),
        &trial,
        Role::Master,
    );
    let err = rogue.expect_err("a certificate from another CA was accepted");
    eprintln!(
        "refused after {:.1} s: {err}",
        started.elapsed().as_secs_f64()
    );
    // Without any certificate: refused too.
    let mut bare = lab.client("master", lab.port_a, &lab.rogue);
    bare.config_file = None;
    bare.tls = None;
    bare.connect = vec![format!("tcp/127.0.0.1:{}", lab.port_a)];
    assert!(ZenohLink::open(&bare, &trial, Role::Master).is_err());
    // The same station with the lab's certificate joins.
    ZenohLink::open(
        &lab.client("master", lab.port_a, &lab.certs),
        &trial,
        Role::Master,
    )
    .expect("the lab's own master certificate");
}

#[test]
fn the_acl_holds_each_role_to_its_own_keys() {
    let _serial = serial();
    let lab = Lab::new("acl");
    let master = lab.session("master", lab.port_a);
    let slave = lab.session("slave", lab.port_b);
    let observer = lab.session("web-status", lab.port_a);
    let commander = lab.session("web-status", lab.port_b);
    let everything = observer
        .declare_subscriber("telehaptic/acl/**")
        .wait()
        .unwrap();
    let slave_commands = slave
        .declare_subscriber("telehaptic/acl/slave/command")
        .wait()
        .unwrap();
    let put = |s: &zenoh::Session, key: &str, value: &str| {
        s.put(key, value)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .unwrap();
    };
    // Until the subscriptions have crossed both routers: probes on keys each may use.
    let (mut seen, mut commands) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(10);
    while !(seen.iter().any(|(_, v)| v == "probe") && commands.iter().any(|(_, v)| v == "probe")) {
        assert!(
            Instant::now() < deadline,
            "no probe arrived: {seen:?} {commands:?}"
        );
        put(&master, "telehaptic/acl/master/status", "probe");
        put(&commander, "telehaptic/acl/slave/command", "probe");
        collect(&everything, &mut seen, Duration::from_millis(100), |_| {
            false
        });
        collect(
            &slave_commands,
            &mut commands,
            Duration::from_millis(1),
            |_| false,
        );
    }
    // In order on each session: a forged put between two allowed ones. Had it passed, it
    // would have arrived before the second allowed one.
    put(&master, "telehaptic/acl/master/state", "master-own-1");
    put(
        &master,
        "telehaptic/acl/slave/state",
        "master-forges-slave-state",
    );
    put(
        &master,
        "telehaptic/acl/slave/command",
        "master-commands-slave",
    );
    put(&master, "telehaptic/acl/master/state", "master-own-2");
    put(
        &commander,
        "telehaptic/acl/slave/state",
        "web-status-forges-slave-state",
    );
    put(
        &commander,
        "telehaptic/acl/slave/command",
        "web-status-commands-slave",
    );
    put(
        &slave,
        "telehaptic/acl/master/control",
        "slave-forges-master-control",
    );
    put(&slave, "telehaptic/acl/slave/state", "slave-own");
    let arrived = |seen: &[(String, String)], v: &str| seen.iter().any(|(_, x)| x == v);
    collect(&everything, &mut seen, Duration::from_secs(5), |s| {
        ["master-own-2", "web-status-commands-slave", "slave-own"]
            .iter()
            .all(|v| arrived(s, v))
    });
    collect(
        &slave_commands,
        &mut commands,
        Duration::from_secs(5),
        |s| arrived(s, "web-status-commands-slave"),
    );
    let mut got: Vec<_> = seen
        .into_iter()
        .filter(|(_, v)| v != "probe")
        .map(|(k, v)| format!("{k}={v}"))
        .collect();
    got.sort();
    assert_eq!(
        got,
        [
            "telehaptic/acl/master/state=master-own-1",
            "telehaptic/acl/master/state=master-own-2",
            "telehaptic/acl/slave/command=web-status-commands-slave",
            "telehaptic/acl/slave/state=slave-own",
        ],
        "what web-status saw"
    );
    let commands: Vec<_> = commands
        .into_iter()
        .filter(|(_, v)| v != "probe")
        .map(|(_, v)| v)
        .collect();
    assert_eq!(
        commands,
        ["web-status-commands-slave"],
        "what the slave was commanded"
    );
}

/// A router with no configuration would listen in plaintext on every interface with no access
/// control: it refuses to start and says which of TLS and the ACL is missing; `--cfg` cannot
/// switch the site file's ACL off; `--insecure-loopback` allows an open router on loopback
/// only.
#[test]
fn the_router_refuses_to_run_open_unless_told_insecure_loopback() {
    let router = tests::workspace_binary("router", "telehaptic-router");
    let run = |args: &[&str]| {
        std::process::Command::new(&router)
            .args(args)
            .arg("--check")
            .output()
            .expect("telehaptic-router")
    };
    let bare = run(&[]);
    let err = String::from_utf8_lossy(&bare.stderr);
    assert!(!bare.status.success(), "{err}");
    assert!(
        err.contains("TLS missing") || err.contains("no listen endpoints"),
        "{err}"
    );
    assert!(err.contains("ACL missing"), "{err}");
    let site = deploy("zenoh/router.json5");
    let site = site.to_str().unwrap();
    let no_acl = run(&["--config", site, "--cfg", "access_control/enabled:false"]);
    let err = String::from_utf8_lossy(&no_acl.stderr);
    assert!(!no_acl.status.success(), "{err}");
    assert!(err.contains("ACL missing"), "{err}");
    assert!(
        run(&["--config", site]).status.success(),
        "the site file is closed"
    );
    let lo = [
        "--insecure-loopback",
        "--cfg",
        "listen/endpoints:[\"tcp/127.0.0.1:7999\"]",
    ];
    assert!(run(&lo).status.success());
    let wide = run(&[
        "--insecure-loopback",
        "--cfg",
        "listen/endpoints:[\"tcp/0.0.0.0:7999\"]",
    ]);
    assert!(!wide.status.success());
    assert!(String::from_utf8_lossy(&wide.stderr).contains("loopback listeners only"));
}
