//! The status service researchers watch trials through (`docs/` has the design).
//!
//! It never touches a station's control loop: stations publish JSON status at 10 Hz on
//! `telehaptic/<trial>/<role>/status` and hold a liveliness token on
//! `telehaptic/<trial>/<role>`; this service subscribes to both over its own Zenoh session
//! ([`discovery`]), keeps what it heard in a [`registry::Registry`] (pure, time passed in), and
//! serves it over HTTP ([`http`]): health, readiness, Prometheus metrics ([`prometheus`]) and
//! a JSON API. Handlers copy what they need out of the registry under a short lock and do
//! their formatting outside it, so HTTP load costs the stations nothing but the status they
//! already publish. It serves with bounds of its own ([`listener`]: a connection cap and a
//! header timeout) and trusts keys, not bodies: a status is the station's its key names.

pub mod config;
pub mod discovery;
pub mod error;
pub mod http;
pub mod listener;
pub mod live_page;
pub mod prometheus;
pub mod recordings_client;
pub mod registry;
pub mod security;
pub mod state;
pub mod summary;
