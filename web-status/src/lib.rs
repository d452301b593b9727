//! The status service researchers watch trials through (`../shared/DESIGN.md` §10).
//!
//! It never touches a station's control loop: stations publish JSON status at 10 Hz on
//! `telehaptic/<trial>/<role>/status` and hold a liveliness token on
//! `telehaptic/<trial>/<role>`; this service subscribes to both over its own Zenoh session
//! ([`discovery`]), keeps what it heard in a [`registry::Registry`] (pure, time passed in), and
//! serves it over HTTP ([`http`]): health, readiness, Prometheus metrics ([`prometheus`]) and
//! a JSON API. Handlers copy what they need out of the registry under a short lock and do
//! their formatting outside it, so HTTP load costs the stations nothing but the status they
//! already publish.

pub mod config;
pub mod discovery;
pub mod http;
pub mod live;
pub mod prometheus;
pub mod recordings;
pub mod registry;
pub mod security;
pub mod summary;
