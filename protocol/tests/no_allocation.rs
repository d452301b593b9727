//! The send side of the stations' sample paths allocates nothing per sample after warm-up: a
//! counting global allocator watches `send_samples` on the link thread's own thread, for the
//! shared-memory ring (`default`, two stations on one host) and the sealed datagrams (`wan`).
//! Samples on Zenoh's publisher do allocate: `put` takes an owned payload (`ZBytes`), one copy
//! of the packet per put inside Zenoh's API, which the third test pins so the docs stay true.
//! (The count is per thread, so Zenoh's own runtime threads do not enter it.)

use std::time::{Duration, Instant};

use alloc_counter::allocations;
use protocol::keyexpr::TrialName;
use protocol::sample_path::{PathChoice, SamplePathConfig};
use protocol::zenoh_link::{ZenohConfig, ZenohLink};
use protocol::{Frame, Link, Message, Role, Sample};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

/// A master and a slave link on loopback, their samples on `path` once agreed.
fn pair(tag: &str, path: PathChoice) -> (ZenohLink, ZenohLink) {
    let port = free_port();
    let trial = TrialName::new(&format!("alloc-{tag}-{}", std::process::id())).unwrap();
    let samples = SamplePathConfig {
        path,
        ..SamplePathConfig::default()
    };
    let slave = ZenohLink::open(
        &ZenohConfig {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            samples: samples.clone(),
            ..ZenohConfig::default()
        },
        &trial,
        Role::Slave,
    )
    .unwrap();
    let master = ZenohLink::open(
        &ZenohConfig {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            samples,
            ..ZenohConfig::default()
        },
        &trial,
        Role::Master,
    )
    .unwrap();
    (master, slave)
}

fn packet(first: u32) -> Vec<Frame> {
    (first..first + 10)
        .map(|seq| {
            Frame::encode(
                1,
                &Message::Sample(Sample {
                    seq,
                    ..Sample::zeros(1)
                }),
            )
            .unwrap()
        })
        .collect()
}

/// Agrees on the path (retrying the offer until the slave's queryable is known), exchanges
/// packets both ways until each side sends on it, then counts what 2 000 more packets
/// (20 000 samples) from each side allocate on this thread.
fn send_side_allocations(master: &mut ZenohLink, slave: &mut ZenohLink, want: &str) -> usize {
    let start = Instant::now();
    let mut seq = 0;
    let mut asked = Instant::now() - Duration::from_secs(1);
    while master.sample_path() != want || slave.sample_path() != want {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no {want} path: master on {}, slave on {}",
            master.sample_path(),
            slave.sample_path()
        );
        if asked.elapsed() > Duration::from_millis(200) && master.sample_path() == "zenoh" {
            master.establish_samples();
            asked = Instant::now();
        }
        let p = packet(seq);
        seq += 10;
        master.send_samples(&p).unwrap();
        slave.send_samples(&p).unwrap();
        std::thread::sleep(Duration::from_millis(2));
        while master.try_recv_sample().unwrap().is_some() {}
        while slave.try_recv_sample().unwrap().is_some() {}
    }
    let packets: Vec<Vec<Frame>> = (0..2_000).map(|i| packet(seq + 10 * i)).collect();
    let mut allocated = 0;
    for chunk in packets.chunks(50) {
        let before = allocations();
        for p in chunk {
            master.send_samples(p).unwrap();
            slave.send_samples(p).unwrap();
        }
        allocated += allocations() - before;
        // Drained outside the count: the receiving side is not under test here.
        while master.try_recv_sample().unwrap().is_some() {}
        while slave.try_recv_sample().unwrap().is_some() {}
    }
    allocated
}

#[test]
fn shared_memory_sends_allocate_nothing() {
    let (mut m, mut s) = pair("shm", PathChoice::Auto);
    assert_eq!(send_side_allocations(&mut m, &mut s, "shm"), 0);
}

#[test]
fn sealed_datagram_sends_allocate_nothing() {
    let (mut m, mut s) = pair("udp", PathChoice::Datagram);
    assert_eq!(send_side_allocations(&mut m, &mut s, "datagram"), 0);
}

#[test]
fn zenoh_puts_allocate_a_copy_per_packet() {
    let (mut m, _s) = pair("zenoh", PathChoice::Zenoh);
    let p = packet(0);
    for _ in 0..100 {
        m.send_samples(&p).unwrap();
    }
    let before = allocations();
    for _ in 0..100 {
        m.send_samples(&p).unwrap();
    }
    let per_put = (allocations() - before) as f64 / 100.0;
    assert!(per_put >= 1.0, "{per_put} allocations per put");
}
