//! The HTTP service: health, readiness, Prometheus metrics and the JSON API.
//!
//! | route | what |
//! |---|---|
//! | `GET /healthz` | the process serves requests |
//! | `GET /readyz` | the Zenoh session and its subscriptions are up (503 naming what is missing) |
//! | `GET /metrics` | Prometheus text: every station's loop, link, safety, tracking, recorder; HTTP |
//! | `GET /api/stations` | every station heard of: alive, stale, last seen, last status |
//! | `GET /api/stations/{id}` | one station, `id` = `<trial>.<role>` (400 if malformed, 404 if unknown) |
//! | `GET /api/trials` | trials seen, their stations, first and last seen, outcome |
//! | `GET /api/openapi.json` | the OpenAPI 3.1 document of these routes, derived from the served types |
//!
//! Handlers hold the registry's lock only to copy a snapshot out; formatting happens after.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use axum::extract::{MatchedPath, Path, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::OpenApi;

use crate::registry::{Registry, StationId, StationView, TrialView};

/// What `/readyz` checks.
#[derive(Debug, Default)]
pub struct Readiness {
    /// The Zenoh session is open.
    pub zenoh_session: AtomicBool,
    /// The status subscriber is declared.
    pub status_subscriber: AtomicBool,
    /// The liveliness subscriber is declared.
    pub liveliness_subscriber: AtomicBool,
}

impl Readiness {
    /// What is missing, by name; empty when ready.
    #[must_use]
    pub fn missing(&self) -> Vec<&'static str> {
        [
            ("zenoh session", &self.zenoh_session),
            ("status subscriber", &self.status_subscriber),
            ("liveliness subscriber", &self.liveliness_subscriber),
        ]
        .into_iter()
        .filter(|(_, up)| !up.load(Ordering::Acquire))
        .map(|(name, _)| name)
        .collect()
    }
}

/// Upper bounds of the request-duration histogram (s).
const DURATION_BUCKETS_S: [f64; 10] = [
    0.000_1, 0.000_25, 0.000_5, 0.001, 0.002_5, 0.005, 0.01, 0.025, 0.1, 1.0,
];

/// The service's own HTTP counters and request-duration histogram.
#[derive(Debug, Default)]
pub struct HttpMetrics {
    requests: Mutex<BTreeMap<(String, u16), u64>>,
    buckets: [AtomicU64; DURATION_BUCKETS_S.len()],
    sum_ns: AtomicU64,
    total: AtomicU64,
}

impl HttpMetrics {
    fn record(&self, route: &str, status: u16, seconds: f64) {
        *self
            .requests
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry((route.to_owned(), status))
            .or_default() += 1;
        if let Some(i) = DURATION_BUCKETS_S.iter().position(|le| seconds <= *le) {
            self.buckets[i].fetch_add(1, Ordering::Relaxed);
        }
        self.sum_ns
            .fetch_add((seconds * 1e9) as u64, Ordering::Relaxed);
        self.total.fetch_add(1, Ordering::Relaxed);
    }

    /// Appends the HTTP families to `out`.
    pub fn render(&self, out: &mut String) {
        let requests: Vec<_> = self
            .requests
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .iter()
            .map(|((route, status), n)| (route.clone(), *status, *n))
            .collect();
        let counts: Vec<u64> = self
            .buckets
            .iter()
            .map(|b| b.load(Ordering::Relaxed))
            .collect();
        crate::prometheus::render_http(
            out,
            &requests,
            &DURATION_BUCKETS_S,
            &counts,
            self.sum_ns.load(Ordering::Relaxed) as f64 * 1e-9,
            self.total.load(Ordering::Relaxed),
        );
    }
}

/// What the handlers share.
#[derive(Debug, Clone)]
pub struct AppState {
    /// Stations and trials heard of.
    pub registry: Arc<Mutex<Registry>>,
    /// Readiness flags, set by discovery.
    pub readiness: Arc<Readiness>,
    /// HTTP counters.
    pub http: Arc<HttpMetrics>,
}

impl AppState {
    /// Fresh state around `registry`.
    #[must_use]
    pub fn new(registry: Registry) -> Self {
        Self {
            registry: Arc::new(Mutex::new(registry)),
            readiness: Arc::new(Readiness::default()),
            http: Arc::new(HttpMetrics::default()),
        }
    }

    fn snapshot<T>(&self, f: impl FnOnce(&Registry, Instant) -> T) -> T {
        let r = self.registry.lock().unwrap_or_else(PoisonError::into_inner);
        f(&r, Instant::now())
    }
}

/// An API error: a status code and a message, as JSON `{"error": …}`.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The request names something malformed.
    #[error("{0}")]
    BadRequest(String),
    /// Nothing by that name.
    #[error("{0}")]
    NotFound(String),
}

/// An error's body.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// What went wrong.
    pub error: String,
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let code = match self {
            ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
        };
        (
            code,
            Json(ErrorBody {
                error: self.to_string(),
            }),
        )
            .into_response()
    }
}

/// `/healthz`'s body.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Health {
    /// Always `ok`.
    pub status: String,
}

/// `/readyz`'s body.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Ready {
    /// Everything is up.
    pub ready: bool,
    /// What is not up yet, by name.
    pub missing: Vec<String>,
}

/// The process serves requests.
#[utoipa::path(get, path = "/healthz", responses((status = 200, body = Health)))]
async fn healthz() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
    })
}

/// The Zenoh session and both subscriptions are up.
#[utoipa::path(get, path = "/readyz", responses(
    (status = 200, body = Ready, description = "ready"),
    (status = 503, body = Ready, description = "not ready: `missing` names what is not up"),
))]
async fn readyz(State(s): State<AppState>) -> Response {
    let missing = s.readiness.missing();
    let code = if missing.is_empty() {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    let body = Ready {
        ready: missing.is_empty(),
        missing: missing.into_iter().map(str::to_owned).collect(),
    };
    (code, Json(body)).into_response()
}

/// Prometheus text format 0.0.4: every station's loop, link, safety, tracking and recorder,
/// and this service's HTTP traffic.
#[utoipa::path(get, path = "/metrics", responses(
    (status = 200, body = String, content_type = "text/plain; version=0.0.4; charset=utf-8"),
))]
async fn metrics(State(s): State<AppState>) -> Response {
    let (stations, rejected) = s.snapshot(|r, now| (r.stations(now), r.statuses_rejected()));
    let text = crate::prometheus::render(&stations, rejected, &s.http);
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response()
}

/// Every station heard of.
#[utoipa::path(get, path = "/api/stations", responses((status = 200, body = Vec<StationView>)))]
async fn stations(State(s): State<AppState>) -> Json<Vec<StationView>> {
    Json(s.snapshot(|r, now| r.stations(now)))
}

/// The `{id}` of a station route.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Path)]
pub struct StationPath {
    /// `<trial>.<role>`, e.g. `default.slave` (trial names are `[a-z0-9_-]`, up to 64).
    #[param(pattern = r"^[a-z0-9][a-z0-9_-]{0,63}\.(master|slave)$")]
    pub id: String,
}

/// One station.
#[utoipa::path(get, path = "/api/stations/{id}",
    params(StationPath),
    responses(
        (status = 200, body = StationView),
        (status = 400, body = ErrorBody, description = "malformed id"),
        (status = 404, body = ErrorBody, description = "no such station"),
    ))]
async fn station(
    State(s): State<AppState>,
    Path(StationPath { id }): Path<StationPath>,
) -> Result<Json<StationView>, ApiError> {
    let id: StationId = id
        .parse()
        .map_err(|e| ApiError::BadRequest(format!("station id {id:?}: {e}")))?;
    s.snapshot(|r, now| r.station(now, &id))
        .map(Json)
        .ok_or_else(|| ApiError::NotFound(format!("no station {id}")))
}

/// Every trial seen.
#[utoipa::path(get, path = "/api/trials", responses((status = 200, body = Vec<TrialView>)))]
async fn trials(State(s): State<AppState>) -> Json<Vec<TrialView>> {
    Json(s.snapshot(|r, now| r.trials(now)))
}

/// The service's API description.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "Telehaptic web-status",
        description = "Station health, metrics and trials, from what the stations publish over Zenoh."
    ),
    paths(healthz, readyz, metrics, stations, station, trials, openapi),
    components(schemas(StationView, TrialView, ErrorBody, Health, Ready))
)]
pub struct ApiDoc;

/// This document.
#[utoipa::path(get, path = "/api/openapi.json", responses((status = 200, body = Object)))]
async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

async fn not_found() -> ApiError {
    ApiError::NotFound("no such route".into())
}

/// Counts every request by matched route and status, and times it.
async fn track(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |p| p.as_str().to_owned());
    let start = Instant::now();
    let response = next.run(req).await;
    s.http.record(
        &route,
        response.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    response
}

/// The service's router.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/api/stations", get(stations))
        .route("/api/stations/{id}", get(station))
        .route("/api/trials", get(trials))
        .route("/api/openapi.json", get(openapi))
        .fallback(not_found)
        .layer(axum::middleware::from_fn_with_state(state.clone(), track))
        .with_state(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use protocol::status::StationStatus;
    use std::time::{Duration, SystemTime};
    use tower::ServiceExt;

    async fn get_json(app: &Router, uri: &str) -> (StatusCode, serde_json::Value) {
        let r = app
            .clone()
            .oneshot(Request::get(uri).body(Body::empty()).unwrap())
            .await
            .unwrap();
        let code = r.status();
        let bytes = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
        (code, serde_json::from_slice(&bytes).unwrap_or_default())
    }

    fn state_with_one_station() -> AppState {
        let mut registry = Registry::new(Duration::from_secs(2));
        let mut s = StationStatus::example();
        s.trial = "t1".into();
        registry
            .on_status(Instant::now(), SystemTime::now(), s)
            .unwrap();
        AppState::new(registry)
    }

    #[tokio::test]
    async fn the_api_serves_stations_trials_and_names_bad_ids() {
        let state = state_with_one_station();
        let app = router(state.clone());
        let (code, list) = get_json(&app, "/api/stations").await;
        assert_eq!(code, StatusCode::OK);
        let id = list[0]["id"].as_str().unwrap().to_owned();
        assert!(id.starts_with("t1."), "{list}");
        let (code, one) = get_json(&app, &format!("/api/stations/{id}")).await;
        assert_eq!((code, one["trial"].as_str()), (StatusCode::OK, Some("t1")));
        let (code, err) = get_json(&app, "/api/stations/..%2F..%2Fetc.slave").await;
        assert_eq!(code, StatusCode::BAD_REQUEST, "{err}");
        let (code, _) = get_json(&app, "/api/stations/t2.master").await;
        assert_eq!(code, StatusCode::NOT_FOUND);
        let (code, trials) = get_json(&app, "/api/trials").await;
        assert_eq!(
            (code, trials[0]["trial"].as_str()),
            (StatusCode::OK, Some("t1"))
        );
        let (code, _) = get_json(&app, "/nothing").await;
        assert_eq!(code, StatusCode::NOT_FOUND);
        // Every request above was counted by route and code.
        let mut text = String::new();
        state.http.render(&mut text);
        assert!(
            text.contains(
                "telehaptic_http_requests_total{route=\"/api/stations/{id}\",code=\"400\"} 1"
            ),
            "{text}"
        );
        assert!(
            text.contains("telehaptic_http_request_duration_seconds_count 6"),
            "{text}"
        );
    }

    #[tokio::test]
    async fn readiness_names_what_is_missing() {
        let state = state_with_one_station();
        let app = router(state.clone());
        let (code, body) = get_json(&app, "/readyz").await;
        assert_eq!(code, StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(body["missing"][0], "zenoh session");
        for flag in [
            &state.readiness.zenoh_session,
            &state.readiness.status_subscriber,
            &state.readiness.liveliness_subscriber,
        ] {
            flag.store(true, Ordering::Release);
        }
        let (code, body) = get_json(&app, "/readyz").await;
        assert_eq!(
            (code, body["ready"].as_bool()),
            (StatusCode::OK, Some(true))
        );
        let (code, _) = get_json(&app, "/healthz").await;
        assert_eq!(code, StatusCode::OK);
    }

    #[tokio::test]
    async fn the_openapi_document_describes_every_route_the_router_serves() {
        let app = router(state_with_one_station());
        let (code, doc) = get_json(&app, "/api/openapi.json").await;
        assert_eq!(code, StatusCode::OK);
        assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{doc}");
        let paths = doc["paths"].as_object().unwrap();
        for route in [
            "/healthz",
            "/readyz",
            "/metrics",
            "/api/stations",
            "/api/stations/{id}",
            "/api/trials",
            "/api/openapi.json",
        ] {
            assert!(paths.contains_key(route), "{route} not documented");
            let (code, _) = get_json(&app, &route.replace("{id}", "t9.slave")).await;
            assert_ne!(code, StatusCode::METHOD_NOT_ALLOWED, "{route}");
            assert!(
                code != StatusCode::NOT_FOUND || route.contains("{id}"),
                "{route} documented but not served"
            );
        }
        // The station schema carries the status document's own schema.
        let schemas = doc["components"]["schemas"].as_object().unwrap();
        for name in ["StationView", "StationStatus", "LoopStatus", "ErrorBody"] {
            assert!(schemas.contains_key(name), "{name} missing");
        }
    }
}
