//! The live page (`GET /`) and its server-sent events (`GET /api/live`).
//!
//! The page is one static HTML document with inline script (no build step, nothing fetched
//! from elsewhere): station cards with state and timing, canvas plots of position and force
//! over the last five seconds, and the recordings table. Every [`LIVE_INTERVAL`] the event
//! stream sends each station's state and its recent trace (the 100 Hz points stations put in
//! their status), so a page that reconnects draws the full window at once. At most
//! [`MAX_LIVE_CLIENTS`] streams run at a time, and [`MAX_LIVE_PER_CLIENT`] for one client
//! (loopback counts as one, an IPv6 client by its /64: [`crate::security::client_key`]);
//! more are refused with 503.

use std::convert::Infallible;
use std::net::IpAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};

use crate::state::AppState;

/// How often the event stream sends.
pub const LIVE_INTERVAL: Duration = Duration::from_millis(250);
/// Event streams served at once.
pub const MAX_LIVE_CLIENTS: usize = 64;
/// Event streams served at once to one client.
pub const MAX_LIVE_PER_CLIENT: usize = 8;

static LIVE_CLIENTS: AtomicUsize = AtomicUsize::new(0);

type PerClient = Arc<Mutex<std::collections::HashMap<IpAddr, usize>>>;

/// The page.
pub async fn page() -> Response {
    (
        [(header::CACHE_CONTROL, "no-cache")],
        Html(include_str!("live.html")),
    )
        .into_response()
}

/// Releases a stream's slots, the service's and its client's, when the client goes away (the
/// stream is dropped).
#[derive(Debug)]
struct Slot(PerClient, IpAddr);

impl Drop for Slot {
    fn drop(&mut self) {
        LIVE_CLIENTS.fetch_sub(1, Ordering::AcqRel);
        let mut per = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(n) = per.get_mut(&self.1) {
            *n -= 1;
            if *n == 0 {
                per.remove(&self.1);
            }
        }
    }
}

/// Takes a stream slot for `client`, or says why not.
fn take_slot(per_client: &PerClient, client: IpAddr) -> Result<Slot, String> {
    let mut per = per_client.lock().unwrap_or_else(PoisonError::into_inner);
    let mine = per.get(&client).copied().unwrap_or(0);
    if mine >= MAX_LIVE_PER_CLIENT {
        return Err(format!(
            "at most {MAX_LIVE_PER_CLIENT} live streams per client"
        ));
    }
    if LIVE_CLIENTS.fetch_add(1, Ordering::AcqRel) >= MAX_LIVE_CLIENTS {
        LIVE_CLIENTS.fetch_sub(1, Ordering::AcqRel);
        return Err(format!("at most {MAX_LIVE_CLIENTS} live streams at a time"));
    }
    per.insert(client, mine + 1);
    Ok(Slot(per_client.clone(), client))
}

/// The event stream: a `stations` event every [`LIVE_INTERVAL`].
pub async fn events(State(s): State<AppState>, req: Request) -> Response {
    let client = crate::security::client_ip(&req);
    let slot = match take_slot(&s.live_clients, client) {
        Ok(slot) => slot,
        Err(why) => return (StatusCode::SERVICE_UNAVAILABLE, why).into_response(),
    };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_client_cannot_take_every_stream() {
        let per: PerClient = Arc::default();
        let (greedy, other): (IpAddr, IpAddr) =
            ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let held: Vec<Slot> = (0..MAX_LIVE_PER_CLIENT)
            .map(|_| take_slot(&per, greedy).unwrap())
            .collect();
        assert!(take_slot(&per, greedy).unwrap_err().contains("per client"));
        let theirs = take_slot(&per, other).expect("another client still gets one");
        drop(held);
        drop(theirs);
        assert!(per.lock().unwrap().is_empty(), "slots are given back");
        assert!(take_slot(&per, greedy).is_ok());
    }
}
