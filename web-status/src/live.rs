//! The live page (`GET /`) and its server-sent events (`GET /api/live`).
//!
//! The page is one static HTML document with inline script (no build step, nothing fetched
//! from elsewhere): station cards with state and timing, canvas plots of position and force
//! over the last five seconds, and the recordings table. Every [`LIVE_INTERVAL`] the event
//! stream sends each station's state and its recent trace (the 100 Hz points stations put in
//! their status), so a page that reconnects draws the full window at once. At most
//! [`MAX_LIVE_CLIENTS`] streams run at a time; more are refused with 503.

use std::convert::Infallible;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};

use crate::http::AppState;

/// How often the event stream sends.
pub const LIVE_INTERVAL: Duration = Duration::from_millis(250);
/// Event streams served at once.
pub const MAX_LIVE_CLIENTS: usize = 64;

static LIVE_CLIENTS: AtomicUsize = AtomicUsize::new(0);

/// The page.
pub async fn page() -> Response {
    (
        [(header::CACHE_CONTROL, "no-cache")],
        Html(include_str!("live.html")),
    )
        .into_response()
}

/// Releases a stream's slot when the client goes away (the stream is dropped).
struct Slot;

impl Drop for Slot {
    fn drop(&mut self) {
        LIVE_CLIENTS.fetch_sub(1, Ordering::AcqRel);
    }
}

/// The event stream: a `stations` event every [`LIVE_INTERVAL`].
pub async fn events(State(s): State<AppState>) -> Response {
    if LIVE_CLIENTS.fetch_add(1, Ordering::AcqRel) >= MAX_LIVE_CLIENTS {
        LIVE_CLIENTS.fetch_sub(1, Ordering::AcqRel);
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("at most {MAX_LIVE_CLIENTS} live streams at a time"),
        )
            .into_response();
    }
    let slot = Slot;
    let stream = futures_util::stream::unfold((s, slot, true), |(s, slot, first)| async move {
        if !first {
            tokio::time::sleep(LIVE_INTERVAL).await;
        }
        let stations = s.snapshot_live();
        let data = serde_json::to_string(&stations).unwrap_or_else(|_| "[]".into());
        let event = Event::default().event("stations").data(data);
        Some((Ok::<_, Infallible>(event), (s, slot, false)))
    });
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}
