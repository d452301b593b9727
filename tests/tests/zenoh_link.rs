//! Real Zenoh sessions on loopback: two stations exchange samples and control frames, and a
//! Python client (eclipse-zenoh from PyPI) reads a station's JSON status.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use protocol::keyexpr::TrialName;
use protocol::message::{ControlCommand, ControlMessage, Expect, Message, Role, Sample, decode};
use protocol::status::StationStatus;
use protocol::supervision::Supervision;
use protocol::zenoh_link::{ZenohConfig, ZenohLink};
use protocol::{Frame, Link};
use tests::{free_port, python_dir};

fn pair(trial: &TrialName) -> (ZenohLink, ZenohLink) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let master = ZenohLink::open(
        &ZenohConfig {
            listen: vec![endpoint.clone()],
            ..ZenohConfig::default()
        },
        trial,
        Role::Master,
    )
    .expect("master session");
    let slave = ZenohLink::open(
        &ZenohConfig {
            connect: vec![endpoint],
            ..ZenohConfig::default()
        },
        trial,
        Role::Slave,
    )
    .expect("slave session");
    (master, slave)
}

#[test]
fn stations_exchange_samples_and_control_over_zenoh() {
    let trial = TrialName::new("zenoh-link-test").unwrap();
    let (mut master, mut slave) = pair(&trial);
    // Samples are best effort: send until the first arrives (the session is up), then count.
    let frame = |seq| {
        Frame::encode(
            1,
            &Message::Sample(Sample {
                seq,
                ..Sample::zeros(3)
            }),
        )
        .unwrap()
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut first = None;
    while first.is_none() && Instant::now() < deadline {
        master.send_sample(&frame(0)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
        first = slave.try_recv_sample().unwrap();
    }
    assert!(first.is_some(), "no sample crossed within 10 s");
    while slave.try_recv_sample().unwrap().is_some() {}
    // The receiver's inbox keeps the newest 64: drain it while sending, as a station does.
    let mut got = Vec::new();
    let mut drain = |slave: &mut ZenohLink| {
        while let Some(f) = slave.try_recv_sample().unwrap() {
            if let Ok((_, Message::Sample(s))) = decode(
                f.as_slice(),
                &Expect {
                    dof: Some(3),
                    ..Expect::ANY
                },
            ) {
                got.push(s.seq);
            }
        }
    };
    for seq in 1..=200 {
        master.send_sample(&frame(seq)).unwrap();
        std::thread::sleep(Duration::from_micros(500));
        drain(&mut slave);
    }
    std::thread::sleep(Duration::from_millis(200));
    drain(&mut slave);
    println!("zenoh loopback: {} of 200 samples arrived", got.len());
    assert!(got.len() >= 190, "{}", got.len());
    assert!(
        got.windows(2).all(|w| w[0] < w[1]),
        "samples arrived out of order"
    );
    // Control goes the other way, reliably.
    let stop = Message::Control(ControlMessage {
        seq: 1,
        command: ControlCommand::EStop,
    });
    slave
        .send_control(&Frame::encode(1, &stop).unwrap())
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut control = None;
    while control.is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
        control = master.try_recv_control().unwrap();
    }
    assert_eq!(
        decode(control.expect("control frame").as_slice(), &Expect::ANY)
            .unwrap()
            .1,
        stop
    );
}

#[test]
fn a_python_client_reads_the_json_status() {
    let trial = TrialName::new("python-status").unwrap();
    let port = free_port();
    let station = ZenohLink::open(
        &ZenohConfig {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..ZenohConfig::default()
        },
        &trial,
        Role::Slave,
    )
    .expect("station session");
    let mut supervision = station.supervision();
    let mut child = Command::new("python3")
        .arg(python_dir().join("status_subscriber.py"))
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("30")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect(
            "python3 with eclipse-zenoh (pip install eclipse-zenoh==1.10.2; .ci/run installs it)",
        );
    let status = StationStatus {
        trial: trial.to_string(),
        ..StationStatus::example()
    };
    let deadline = Instant::now() + Duration::from_secs(40);
    let exit = loop {
        supervision.publish_status(&status).unwrap();
        if let Some(exit) = child.try_wait().unwrap() {
            break exit;
        }
        assert!(
            Instant::now() < deadline,
            "the Python client did not finish"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let (mut out, mut err) = (String::new(), String::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(exit.success(), "python client failed: {err}");
    let line: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON line");
    assert_eq!(line["key"], "telehaptic/python-status/slave/status");
    let parsed = StationStatus::from_json(&line["status"].to_string()).unwrap();
    assert_eq!(parsed, status);
    println!("python client received: {}", out.trim());
}
