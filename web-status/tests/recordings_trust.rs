//! Whom web-status believes about recordings, over a real Zenoh session: a station's own
//! recordings server (its replies tagged with the site's key), a rogue queryable answering for
//! another station, and a recording that is a 1 GiB zstd bomb. One test, so that the memory
//! figure is this process's alone.

use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use protocol::Role;
use protocol::keyexpr::TrialName;
use protocol::operator::OperatorKey;
use recording::serve::{RecordingsServer, ServeLimits};
use tower::ServiceExt;
use web_status::http::router;
use web_status::recordings_client::{FetchError, RecordingId, RecordingsClient};
use web_status::registry::Registry;
use web_status::security::Security;
use web_status::state::AppState;
use zenoh::Wait;

const TOKEN: &str = "recordings-trust-token-0123";

/// `/proc/self/status`'s `VmHWM` (KiB): the most this process has held.
fn peak_rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap()
}

/// An MCAP file of one zstd chunk declaring, and holding, `uncompressed` bytes of zeros.
fn zstd_bomb(uncompressed: u64) -> Vec<u8> {
    use std::io::Write;
    let mut encoder = zstd::stream::Encoder::new(Vec::new(), 19).unwrap();
    let block = vec![0_u8; 1 << 20];
    for _ in 0..uncompressed / block.len() as u64 {
        encoder.write_all(&block).unwrap();
    }
    let compressed = encoder.finish().unwrap();
    let string = |s: &str| {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    };
    let record = |op: u8, body: &[u8]| {
        let mut v = vec![op];
        v.extend_from_slice(&(body.len() as u64).to_le_bytes());
        v.extend_from_slice(body);
        v
    };
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0_u64.to_le_bytes());
    chunk.extend_from_slice(&1_u64.to_le_bytes());
    chunk.extend_from_slice(&uncompressed.to_le_bytes());
    chunk.extend_from_slice(&0_u32.to_le_bytes());
    chunk.extend_from_slice(&string("zstd"));
    chunk.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&compressed);
    let mut header = string("");
    header.extend_from_slice(&string("bomb"));
    let mut out = b"\x89MCAP0\r\n".to_vec();
    out.extend(record(0x01, &header));
    out.extend(record(0x06, &chunk));
    out.extend(record(0x0F, &0_u32.to_le_bytes()));
    out.extend(record(0x02, &[0_u8; 20]));
    out.extend_from_slice(b"\x89MCAP0\r\n");
    out
}

fn isolated_session() -> zenoh::Session {
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\""),
        ("listen/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
    ] {
        config.insert_json5(key, value).unwrap();
    }
    zenoh::open(config).wait().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_sites_stations_are_believed_and_a_zstd_bomb_is_refused_unopened() {
    let key = OperatorKey::from_bytes(&[9; 32]);
    let session = isolated_session();
    let dir = tempfile::tempdir().unwrap();
    let bomb = zstd_bomb(1 << 30);
    eprintln!("a 1 GiB zstd bomb in {} bytes", bomb.len());
    std::fs::write(dir.path().join("t1-slave-1.mcap"), &bomb).unwrap();
    // The slave of trial t1: its own server, tagging with the site's key.
    let _server = RecordingsServer::start(
        &session,
        &TrialName::new("t1").unwrap(),
        Role::Slave,
        dir.path(),
        key.clone(),
        ServeLimits::default(),
    )
    .unwrap();
    // A rogue: answers for the master of t1 (and for t1's slave too) with a made-up index,
    // untagged or tagged with another key.
    let forger = OperatorKey::from_bytes(&[6; 32]);
    let _rogue = session
        .declare_queryable("telehaptic/t1/*/recordings/**")
        .callback(move |q| {
            let index = br#"{"entries":[{"name":"t1-master-666","bytes":10,"modified_unix_ms":1}],"left_out":0}"#;
            let reply_key = q.key_expr().as_str().replace('*', "master");
            let tag = forger.tag_reply(&reply_key, q.parameters().get("n").unwrap_or(""), index);
            let _ = q.reply(reply_key.clone(), index.to_vec()).wait();
            let _ = q.reply(reply_key, index.to_vec()).attachment(tag.to_vec()).wait();
        })
        .await
        .unwrap();
    let refused = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let client = RecordingsClient::new(
        session.clone(),
        Duration::from_secs(2),
        key.clone(),
        refused.clone(),
    );
    // The list holds the genuine slave's recording only.
    let listed = client.list().await.unwrap();
    let ids: Vec<_> = listed.iter().map(|v| v.id.as_str()).collect();
    assert_eq!(ids, ["t1.slave.t1-slave-1"], "{listed:?}");
    assert!(
        refused.load(std::sync::atomic::Ordering::Relaxed) >= 2,
        "the rogue's answers counted"
    );
    // For the master only the rogue answers: refused, not served.
    let master: RecordingId = "t1.master.t1-master-666".parse().unwrap();
    match client.info(&master).await {
        Err(FetchError::Unauthenticated(n)) => assert!(n >= 2, "{n}"),
        other => panic!("the rogue's info was taken: {other:?}"),
    }
    // The bomb through the HTTP service: refused before decompression, memory bounded.
    let state = AppState::new(
        Registry::new(Duration::from_secs(2)),
        Security::new(Some(TOKEN.into()), false, 1000.0, 100.0),
    )
    .with_operator(key, "test".into());
    let _ = state.zenoh.set(session.clone());
    let app = router(state.clone(), 1 << 16, &[]);
    let before_kib = peak_rss_kib();
    let r = app
        .clone()
        .oneshot(
            Request::get("/api/recordings/t1.slave.t1-slave-1/summary")
                .header(header::AUTHORIZATION, format!("Bearer {TOKEN}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    let code = r.status();
    let body = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
    let body = String::from_utf8_lossy(&body);
    let grew_kib = peak_rss_kib().saturating_sub(before_kib);
    eprintln!("summary of the bomb: {code} {body}; peak RSS grew {grew_kib} KiB");
    assert_eq!(code, StatusCode::PAYLOAD_TOO_LARGE, "{body}");
    // Its declared 2^30 bytes plus the file's own.
    let decoded = (1_u64 << 30) + bomb.len() as u64;
    assert!(
        body.contains(&format!("would decode to {decoded} bytes")),
        "{body}"
    );
    assert!(grew_kib < 64 * 1024, "{grew_kib} KiB");
    // The metric counts the rogue's answers.
    let r = app
        .oneshot(Request::get("/metrics").body(Body::empty()).unwrap())
        .await
        .unwrap();
    let text = axum::body::to_bytes(r.into_body(), 1 << 22).await.unwrap();
    let text = String::from_utf8_lossy(&text);
    assert!(
        text.lines().any(
            |l| l.starts_with("telehaptic_recording_replies_refused_total ") && !l.ends_with(" 0")
        ),
        "{text}"
    );
}
