//! Finding stations over Zenoh: a subscriber on every station's status
//! (`telehaptic/**/status`) and a liveliness subscriber on `telehaptic/*/*` (with history, so
//! stations already running are found at start). Both write into the registry from Zenoh's
//! callbacks under its short lock; a document that is too large, not UTF-8, not a status or
//! of another schema is counted and dropped.

use std::sync::atomic::Ordering;
use std::sync::{Mutex, PoisonError};
use std::time::{Instant, SystemTime};

use protocol::keyexpr::{PREFIX, StationKey};
use protocol::status::StationStatus;
use protocol::zenoh_link::ZenohConfig;
use zenoh::sample::SampleKind;

use crate::registry::{Registry, StationId};
use crate::state::AppState;

/// The largest status document accepted (bytes): a station's is about 1.5 kB.
pub const MAX_STATUS_BYTES: usize = 64 * 1024;

/// Joining Zenoh failed.
#[derive(Debug, thiserror::Error)]
pub enum DiscoveryError {
    /// The configuration was refused.
    #[error(transparent)]
    Config(#[from] protocol::zenoh_link::ZenohError),
    /// The session or a subscriber could not be declared.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// The live subscriptions; dropping it leaves Zenoh.
pub struct Discovery {
    session: zenoh::Session,
    _status: zenoh::pubsub::Subscriber<()>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
}

impl std::fmt::Debug for Discovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Discovery")
            .field("zid", &self.session.zid())
            .finish_non_exhaustive()
    }
}

impl Discovery {
    /// The Zenoh session (for queries).
    #[must_use]
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }
}

fn lock(registry: &Mutex<Registry>) -> std::sync::MutexGuard<'_, Registry> {
    registry.lock().unwrap_or_else(PoisonError::into_inner)
}

fn payload_len(sample: &zenoh::sample::Sample) -> usize {
    sample.payload().len()
}

/// A status document as received, parsed and bounded.
fn parse_status(payload: &[u8]) -> Option<StationStatus> {
    if payload.len() > MAX_STATUS_BYTES {
        return None;
    }
    StationStatus::from_json(std::str::from_utf8(payload).ok()?).ok()
}

/// Opens the session and declares both subscribers, setting `state`'s readiness flags.
///
/// # Errors
/// [`DiscoveryError`] if the configuration is refused or Zenoh fails.
pub async fn start(config: &ZenohConfig, state: &AppState) -> Result<Discovery, DiscoveryError> {
    let zenoh_err = |e: zenoh::Error| DiscoveryError::Zenoh(e.to_string());
    let session = zenoh::open(config.to_zenoh()?).await.map_err(zenoh_err)?;
    // Recordings queries and operator commands go over the same session.
    let _ = state.zenoh.set(session.clone());
    state.readiness.zenoh_session.store(true, Ordering::Release);
    let registry = state.registry.clone();
    let status = session
        .declare_subscriber(StationKey::all_status())
        .callback(move |sample| {
            let (now, wall) = (Instant::now(), SystemTime::now());
            // The station is the one the key names; the body must agree.
            let key = sample
                .key_expr()
                .as_str()
                .parse::<StationKey>()
                .ok()
                .filter(|k| k.stream == protocol::keyexpr::Stream::Status)
                .and_then(|k| StationId::new(k.trial.as_str(), k.role).ok());
            // Parsed (bounded, off the lock) before the registry is taken.
            let status = (payload_len(&sample) <= MAX_STATUS_BYTES)
                .then(|| parse_status(&sample.payload().to_bytes()))
                .flatten();
            let mut r = lock(&registry);
            match (key, status) {
                (Some(key), Some(status)) => {
                    if let Err(e) = r.on_status(now, wall, &key, status) {
                        tracing::debug!(key = %sample.key_expr(), error = %e, "status dropped");
                    }
                }
                _ => r.on_malformed(),
            }
        })
        .await
        .map_err(zenoh_err)?;
    state
        .readiness
        .status_subscriber
        .store(true, Ordering::Release);
    let registry = state.registry.clone();
    let liveliness = session
        .liveliness()
        .declare_subscriber(format!("{PREFIX}/*/*"))
        .history(true)
        .callback(move |sample| {
            if let Ok(id) = StationId::from_liveliness_key(sample.key_expr().as_str()) {
                let alive = sample.kind() == SampleKind::Put;
                tracing::info!(station = %id, alive, "liveliness");
                lock(&registry).on_liveliness(Instant::now(), SystemTime::now(), id, alive);
            }
        })
        .await
        .map_err(zenoh_err)?;
    state
        .readiness
        .liveliness_subscriber
        .store(true, Ordering::Release);
    Ok(Discovery {
        session,
        _status: status,
        _liveliness: liveliness,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_payloads_are_bounded_and_parsed_or_refused() {
        let ok = StationStatus::example().to_json().unwrap();
        assert!(parse_status(ok.as_bytes()).is_some());
        assert!(parse_status(b"\xff\xfe").is_none(), "not UTF-8");
        assert!(parse_status(b"{\"schema\": 2}").is_none(), "not a status");
        let mut huge = ok.clone().into_bytes();
        huge.resize(MAX_STATUS_BYTES + 1, b' ');
        assert!(parse_status(&huge).is_none(), "too large");
    }
}
