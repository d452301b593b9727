//! `telehaptic-relay` against a hostile or broken neighbour: datagrams from 10⁴ source ports,
//! a TCP consumer that stops reading, more connections than it relays. Its threads and memory
//! stay bounded (read from `/proc`), and it still serves a new client once idle ones expire.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tests::{Running, free_port, workspace_binary};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// `Threads`, `VmRSS` (KiB) and the effective uid of a process, from `/proc/<pid>/status`.
fn proc_status(pid: nix::unistd::Pid) -> (u64, u64, u32) {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("/proc status");
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or_else(|| panic!("{name} in {text}"))
    };
    let euid = text
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|v| v.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .expect("Uid");
    (field("Threads:"), field("VmRSS:"), euid)
}

fn relay(args: &[&str]) -> Running {
    let mut command = Command::new(workspace_binary("relay", "telehaptic-relay"));
    command
        .arg("run")
        .args(["--fifo", "0"])
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let running = Running::spawn(&mut command);
    std::thread::sleep(Duration::from_millis(300));
    running
}

/// Sends `payload` to the relay from a fresh socket and waits for the echo back.
fn echoed_through(relay_at: &str, payload: &[u8]) -> bool {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut buf = [0_u8; 64];
    for _ in 0..5 {
        s.send_to(payload, relay_at).unwrap();
        if let Ok((n, _)) = s.recv_from(&mut buf) {
            return &buf[..n] == payload;
        }
    }
    false
}

#[test]
fn ten_thousand_udp_source_ports_keep_the_relay_bounded_and_idle_clients_expire() {
    let _serial = serial();
    // The upstream: echoes every datagram to whoever sent it (the relay's socket for that
    // client).
    let echo = UdpSocket::bind("127.0.0.1:0").unwrap();
    let upstream = echo.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stopping = stop.clone();
    echo.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let echoer = std::thread::spawn(move || {
        let mut buf = [0_u8; 2048];
        while !stopping.load(Ordering::Relaxed) {
            if let Ok((n, from)) = echo.recv_from(&mut buf) {
                let _ = echo.send_to(&buf[..n], from);
            }
        }
    });
    let listen = format!("127.0.0.1:{}", free_port());
    let r = relay(&[
        "--udp",
        &format!("{listen}={upstream}"),
        "--udp-idle-s",
        "1",
    ]);
    assert!(echoed_through(&listen, b"first"), "the relay relays");
    let (threads_idle, rss_idle_kib, euid) = proc_status(r.pid());
    if nix::unistd::Uid::effective().is_root() {
        assert_ne!(
            euid, 0,
            "started as root, the relay dropped to an unprivileged user"
        );
    }
    let t0 = Instant::now();
    for i in 0..10_000_u32 {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.send_to(&i.to_le_bytes(), &listen).unwrap();
    }
    let (threads, rss_kib, _) = proc_status(r.pid());
    eprintln!(
        "10^4 source ports in {:.2} s: relay threads {threads_idle} -> {threads}, RSS {rss_idle_kib} -> {rss_kib} KiB",
        t0.elapsed().as_secs_f64()
    );
    // Three threads per client, at most 64 clients, and the listener's and main's.
    assert!(threads <= 3 * 64 + 8, "{threads} threads");
    assert!(rss_kib < rss_idle_kib + 64 * 1024, "{rss_kib} KiB");
    // Once they are idle for a second they are forgotten: threads go back, a new client is
    // served.
    std::thread::sleep(Duration::from_millis(2_000));
    let (threads_after, rss_after_kib, _) = proc_status(r.pid());
    eprintln!("after the idle expiry: {threads_after} threads, RSS {rss_after_kib} KiB");
    assert!(
        threads_after <= threads_idle,
        "{threads_after} > {threads_idle}"
    );
    assert!(echoed_through(&listen, b"after"), "a new client is served");
    let _ = r.interrupt_and_wait();
    stop.store(true, Ordering::Relaxed);
    echoer.join().unwrap();
}

#[test]
fn a_stalled_tcp_consumer_and_a_connection_flood_keep_the_relay_bounded() {
    let _serial = serial();
    // The upstream writes as fast as it may to every connection; each writer counts what the
    // relay took from it.
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let upstream = server.local_addr().unwrap();
    let written = Arc::new(AtomicU64::new(0));
    let counted = written.clone();
    std::thread::spawn(move || {
        for conn in server.incoming().flatten() {
            let counted = counted.clone();
            std::thread::spawn(move || {
                let mut conn = conn;
                let _ = conn.set_write_timeout(Some(Duration::from_secs(20)));
                let block = vec![0x5a_u8; 64 * 1024];
                while let Ok(n) = conn.write(&block) {
                    counted.fetch_add(n as u64, Ordering::Relaxed);
                }
            });
        }
    });
    let listen = format!("127.0.0.1:{}", free_port());
    let r = relay(&["--tcp", &format!("{listen}={upstream}")]);
    let (threads_idle, rss_idle_kib, _) = proc_status(r.pid());
    // One consumer that never reads.
    let stalled = TcpStream::connect(&listen).unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let taken = written.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_secs(1));
    let taken_later = written.load(Ordering::Relaxed);
    let (threads, rss_kib, _) = proc_status(r.pid());
    eprintln!(
        "stalled consumer: the relay took {:.1} MiB then {:.1} MiB more in 1 s; RSS {rss_idle_kib} -> {rss_kib} KiB, threads {threads_idle} -> {threads}",
        taken as f64 / 1048576.0,
        (taken_later - taken) as f64 / 1048576.0
    );
    // Its 16 MiB bound plus the kernel's socket buffers on both sides.
    assert!(taken_later < 64 << 20, "{taken_later} bytes taken");
    assert!(taken_later - taken < 1 << 20, "still taking bytes");
    assert!(rss_kib < rss_idle_kib + 48 * 1024, "{rss_kib} KiB");
    // 100 more connections: at most 64 are relayed, the rest closed at once.
    let mut flood = Vec::new();
    for _ in 0..100 {
        flood.push(TcpStream::connect(&listen).unwrap());
    }
    std::thread::sleep(Duration::from_millis(500));
    let (threads_flood, _, _) = proc_status(r.pid());
    eprintln!("101 connections: {threads_flood} threads");
    assert!(threads_flood <= threads_idle + 4 * 64, "{threads_flood}");
    // Closed by the relay: end of stream (or a reset); a relayed one reads the upstream's bytes.
    let closed = flood
        .iter_mut()
        .map(|c| {
            c.set_read_timeout(Some(Duration::from_millis(200)))
                .unwrap();
            match c.read(&mut [0_u8; 1]) {
                Ok(0) => true,
                Err(e) => e.kind() == std::io::ErrorKind::ConnectionReset,
                Ok(_) => false,
            }
        })
        .filter(|closed| *closed)
        .count();
    assert!(closed >= 100 - 63, "{closed} of 100 closed");
    drop((stalled, flood));
    let _ = r.interrupt_and_wait();
}
