//! A live trial between two real station processes over Zenoh on loopback (own ports, so it
//! does not collide with stations a person is running on the defaults).

use std::process::{Command, Stdio};

use telehaptic_tests::{free_port, workspace_binary};

fn station_config(
    dir: &std::path::Path,
    name: &str,
    listen: u16,
    connect: Option<u16>,
) -> std::path::PathBuf {
    let connect = connect
        .map(|p| format!("connect = [\"tcp/127.0.0.1:{p}\"]\n"))
        .unwrap_or_default();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("[zenoh]\nlisten = [\"tcp/127.0.0.1:{listen}\"]\n{connect}"),
    )
    .expect("write config");
    path
}

#[test]
fn master_and_slave_processes_engage_and_exchange_samples_over_zenoh() {
    let master_bin = workspace_binary("master-station", "master-station");
    let slave_bin = workspace_binary("slave-station", "slave-station");
    let dir = std::env::temp_dir().join(format!("telehaptic-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (slave_port, master_port) = (free_port(), free_port());
    let slave_cfg = station_config(&dir, "slave", slave_port, None);
    let master_cfg = station_config(&dir, "master", master_port, Some(slave_port));
    let trial = format!("live-test-{}", std::process::id());
    let common = |bin: &std::path::Path, cfg: &std::path::Path, seconds: &str| {
        let mut c = Command::new(bin);
        c.args([
            "--trial",
            &trial,
            "--seconds",
            seconds,
            "--json",
            "--impair",
            "delay=5ms",
            "--config",
        ])
        .arg(cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
        c
    };
    // The slave starts first and runs a little longer, so the master never sees it leave.
    let slave = common(&slave_bin, &slave_cfg, "4")
        .spawn()
        .expect("slave-station");
    let master = common(&master_bin, &master_cfg, "3")
        .spawn()
        .expect("master-station");
    let (m, s) = (
        master.wait_with_output().unwrap(),
        slave.wait_with_output().unwrap(),
    );
    for (name, out) in [("master", &m), ("slave", &s)] {
        assert!(
            out.status.success(),
            "{name} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let parse = |out: &std::process::Output| -> serde_json::Value {
        serde_json::from_slice(&out.stdout).expect("a JSON summary")
    };
    let (m, s) = (parse(&m), parse(&s));
    for (name, v) in [("master", &m), ("slave", &s)] {
        assert!(
            v["engaged_periods"].as_u64().unwrap() > 1_000,
            "{name}: {v}"
        );
        assert!(
            v["samples_received"].as_u64().unwrap() > 10_000,
            "{name}: {v}"
        );
        assert_eq!(v["frames_rejected"].as_u64(), Some(0), "{name}: {v}");
        assert_ne!(v["state"].as_str(), Some("faulted"), "{name}: {v}");
    }
    assert_eq!(m["timing"]["periods"].as_u64(), Some(30_000));
    assert_eq!(s["timing"]["periods"].as_u64(), Some(40_000));
    let _ = std::fs::remove_dir_all(&dir);
}
