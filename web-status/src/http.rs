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
//! | `GET /api/recordings` | every recording of every station that answers over Zenoh |
//! | `GET /api/recordings/{id}` | one recording's size, chunking, finished flag and MCAP metadata |
//! | `GET /api/recordings/{id}/download` | the MCAP file, streamed chunk by chunk (token) |
//! | `GET /api/recordings/{id}/csv` | the state channel as CSV (token) |
//! | `GET /api/recordings/{id}/summary` | figures over the recording; `…/summary.svg` plots it |
//! | `POST /api/stations/{id}/estop`, `…/acknowledge`, `…/start` | operator commands to a station (token) |
//! | `GET /api/openapi.json` | the OpenAPI 3.1 document of these routes, derived from the served types |
//!
//! Handlers hold the registry's lock only to copy a snapshot out; formatting happens after.
//! Every route but `/healthz` and `/readyz` is rate-limited per client ([`crate::security`]);
//! control and downloads need the bearer token; bodies over `limits.body_bytes` are refused
//! with 413 before anything reads them. Recording work is bounded: downloads stream one
//! 256 KiB chunk at a time, CSV and summaries read at most `limits.export_bytes`.

use std::sync::atomic::Ordering;
use std::time::Instant;

use axum::body::{Body, Bytes};
use axum::extract::{MatchedPath, Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use protocol::recordings_api::RecordingInfo;
use protocol::{ControlCommand, ControlMessage, Frame, Message};
use serde::Serialize;
use utoipa::OpenApi;

use crate::error::{ApiError, ErrorBody};
use crate::recordings_client::{RecordingId, RecordingView};
use crate::registry::{StationId, StationView, TrialView};
use crate::security::{Refusal, client_ip};
use crate::state::{AppState, DOWNLOADS_AT_ONCE};
use crate::summary::RecordingSummary;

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
    let (stations, rejected) = s.snapshot(|r, now| (r.stations(now), r.rejections()));
    let mut text = crate::prometheus::render(&stations, rejected, &s.http);
    crate::prometheus::render_recording_replies_refused(
        &mut text,
        s.recording_replies_refused.load(Ordering::Relaxed),
    );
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

/// The `{id}` of a recording route.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Path)]
pub struct RecordingPath {
    /// `<trial>.<role>.<name>`: the station holding it and the file's stem there.
    #[param(pattern = r"^[a-z0-9][a-z0-9_-]{0,63}\.(master|slave)\.[a-z0-9][a-z0-9_-]{0,127}$")]
    pub id: String,
}

fn recording_id(id: &str) -> Result<RecordingId, ApiError> {
    id.parse()
        .map_err(|e| ApiError::BadRequest(format!("recording id {id:?}: {e}")))
}

/// Every recording of every station that answers over Zenoh, newest first. Needs the token
/// unless `auth.open_recordings`.
#[utoipa::path(get, path = "/api/recordings", security((), ("bearer" = [])), responses(
    (status = 200, body = Vec<RecordingView>),
    (status = 401, body = ErrorBody, description = "no or wrong bearer token (unless auth.open_recordings)"),
    (status = 429, body = ErrorBody, description = "rate limited"),
))]
async fn recordings(State(s): State<AppState>) -> Result<Json<Vec<RecordingView>>, ApiError> {
    Ok(Json(s.recordings()?.list().await?))
}

/// One recording: size, chunking, whether the station finished it, its MCAP metadata. Needs
/// the token unless `auth.open_recordings`; without it, the metadata leaves out the resolved
/// configuration, paths and file contents.
#[utoipa::path(get, path = "/api/recordings/{id}", params(RecordingPath), security((), ("bearer" = [])), responses(
    (status = 200, body = RecordingInfo),
    (status = 401, body = ErrorBody, description = "no or wrong bearer token (unless auth.open_recordings)"),
    (status = 400, body = ErrorBody, description = "malformed id"),
    (status = 404, body = ErrorBody, description = "no such recording, or its station does not answer"),
    (status = 429, body = ErrorBody, description = "rate limited"),
))]
async fn recording(
    State(s): State<AppState>,
    axum::Extension(Authenticated(authenticated)): axum::Extension<Authenticated>,
    Path(RecordingPath { id }): Path<RecordingPath>,
) -> Result<Json<RecordingInfo>, ApiError> {
    let id = recording_id(&id)?;
    let mut info = s.recordings()?.info(&id).await?;
    if !authenticated {
        crate::recordings_client::redact(&mut info);
    }
    Ok(Json(info))
}

/// The MCAP file, streamed from its station one chunk at a time.
#[utoipa::path(get, path = "/api/recordings/{id}/download", params(RecordingPath),
    security(("bearer" = [])),
    responses(
        (status = 200, description = "the MCAP file", content_type = "application/octet-stream"),
        (status = 400, body = ErrorBody, description = "malformed id"),
        (status = 401, body = ErrorBody, description = "no or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "no such recording"),
        (status = 429, body = ErrorBody, description = "rate limited"),
    ))]
async fn download(
    State(s): State<AppState>,
    Path(RecordingPath { id }): Path<RecordingPath>,
) -> Result<Response, ApiError> {
    let id = recording_id(&id)?;
    let permit = s.downloads.clone().try_acquire_owned().map_err(|_| {
        ApiError::Busy(format!(
            "{DOWNLOADS_AT_ONCE} downloads are streaming already; retry shortly"
        ))
    })?;
    let client = s.recordings()?;
    let info = client.info(&id).await?;
    let total = info.entry.bytes;
    let file_name = info.entry.name.file_name();
    // Chunk i is fetched only when the body wants it; the stream stops at the size the info
    // reported, so a recording still being written downloads as a consistent prefix.
    let chunks = futures_util::stream::unfold((0_u64, 0_u64), move |(i, sent)| {
        let (client, id, chunks) = (client.clone(), id.clone(), info.chunks);
        // Held while the body streams: dropped with the stream, when it ends or the client
        // goes away.
        let _permit = &permit;
        async move {
            if i >= chunks || sent >= total {
                return None;
            }
            match client.chunk(&id, i).await {
                Ok(mut bytes) => {
                    let keep = (total - sent).min(bytes.len() as u64);
                    bytes.truncate(keep as usize);
                    Some((Ok(Bytes::from(bytes)), (i + 1, sent + keep)))
                }
                Err(e) => Some((Err(e), (chunks, total))),
            }
        }
    });
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/octet-stream"),
            ),
            (header::CONTENT_LENGTH, HeaderValue::from(total)),
            (
                header::CONTENT_DISPOSITION,
                HeaderValue::from_str(&format!("attachment; filename=\"{file_name}\""))
                    .map_err(|e| ApiError::BadRequest(e.to_string()))?,
            ),
        ],
        Body::from_stream(chunks),
    )
        .into_response())
}

/// Fetches a whole recording (bounded by `export_bytes`) and parses it off the async threads.
async fn fetch_recording(
    s: &AppState,
    id: &RecordingId,
) -> Result<
    (
        recording::read::Recording,
        tokio::sync::OwnedSemaphorePermit,
    ),
    ApiError,
> {
    let permit = s.exports.clone().try_acquire_owned().map_err(|_| {
        ApiError::Busy("another export is running (one at a time); retry shortly".into())
    })?;
    let client = s.recordings()?;
    let info = client.info(id).await?;
    if info.entry.bytes > s.export_bytes {
        return Err(ApiError::TooLarge(format!(
            "{id} is {} bytes, over this service's export limit of {} (limits.export_bytes); download it instead",
            info.entry.bytes, s.export_bytes
        )));
    }
    let bytes = client.fetch(id, &info).await?;
    let decoded = recording::read::decoded_bytes(&bytes)
        .map_err(|e| ApiError::BadGateway(format!("{id} is not a readable recording: {e}")))?;
    if decoded > s.export_decoded_bytes {
        return Err(ApiError::TooLarge(format!(
            "{id} would decode to {decoded} bytes (its chunks declare that much uncompressed data), over this service's limit of {} (limits.export_decoded_bytes); download it instead",
            s.export_decoded_bytes
        )));
    }
    let recording =
        tokio::task::spawn_blocking(move || recording::read::read_recording_bytes(&bytes))
            .await
            .map_err(|e| ApiError::BadGateway(e.to_string()))?
            .map_err(|e| ApiError::BadGateway(format!("{id} is not a readable recording: {e}")))?;
    Ok((recording, permit))
}

/// The state channel as CSV, one row per period (the columns of the recording schema).
#[utoipa::path(get, path = "/api/recordings/{id}/csv", params(RecordingPath),
    security(("bearer" = [])),
    responses(
        (status = 200, description = "CSV", content_type = "text/csv"),
        (status = 400, body = ErrorBody, description = "malformed id"),
        (status = 401, body = ErrorBody, description = "no or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "no such recording"),
        (status = 413, body = ErrorBody, description = "larger than limits.export_bytes"),
        (status = 503, body = ErrorBody, description = "another export is running (Retry-After)"),
        (status = 429, body = ErrorBody, description = "rate limited"),
    ))]
async fn csv(
    State(s): State<AppState>,
    Path(RecordingPath { id }): Path<RecordingPath>,
) -> Result<Response, ApiError> {
    let id = recording_id(&id)?;
    let (recording, _permit) = fetch_recording(&s, &id).await?;
    let text = tokio::task::spawn_blocking(move || {
        let mut out = Vec::new();
        recording::read::write_periods_csv(&recording, &mut out).map(|()| out)
    })
    .await
    .map_err(|e| ApiError::BadGateway(e.to_string()))?
    .map_err(|e| ApiError::BadGateway(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], text).into_response())
}

/// A recording's figures, with a link to its plot.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct SummaryBody {
    /// The recording.
    pub id: String,
    /// Its figures.
    pub summary: RecordingSummary,
    /// Position, force and delay against time (SVG).
    pub plot: String,
}

/// Figures over a recording (tracking, forces, round trip, loop lateness).
#[utoipa::path(get, path = "/api/recordings/{id}/summary", params(RecordingPath), security((), ("bearer" = [])), responses(
    (status = 401, body = ErrorBody, description = "no or wrong bearer token (unless auth.open_recordings)"),
    (status = 200, body = SummaryBody),
    (status = 400, body = ErrorBody, description = "malformed id"),
    (status = 404, body = ErrorBody, description = "no such recording"),
    (status = 413, body = ErrorBody, description = "larger than limits.export_bytes"),
        (status = 503, body = ErrorBody, description = "another export is running (Retry-After)"),
    (status = 429, body = ErrorBody, description = "rate limited"),
))]
async fn summary(
    State(s): State<AppState>,
    Path(RecordingPath { id }): Path<RecordingPath>,
) -> Result<Json<SummaryBody>, ApiError> {
    let id = recording_id(&id)?;
    let (recording, _permit) = fetch_recording(&s, &id).await?;
    let summary = tokio::task::spawn_blocking(move || crate::summary::summarise(&recording))
        .await
        .map_err(|e| ApiError::BadGateway(e.to_string()))?;
    Ok(Json(SummaryBody {
        plot: format!("/api/recordings/{id}/summary.svg"),
        id: id.to_string(),
        summary,
    }))
}

/// A recording's position, force and delay against time, as SVG.
#[utoipa::path(get, path = "/api/recordings/{id}/summary.svg", params(RecordingPath), security((), ("bearer" = [])), responses(
    (status = 401, body = ErrorBody, description = "no or wrong bearer token (unless auth.open_recordings)"),
    (status = 200, description = "SVG", content_type = "image/svg+xml"),
    (status = 400, body = ErrorBody, description = "malformed id"),
    (status = 404, body = ErrorBody, description = "no such recording"),
    (status = 413, body = ErrorBody, description = "larger than limits.export_bytes"),
        (status = 503, body = ErrorBody, description = "another export is running (Retry-After)"),
    (status = 429, body = ErrorBody, description = "rate limited"),
))]
async fn summary_svg(
    State(s): State<AppState>,
    Path(RecordingPath { id }): Path<RecordingPath>,
) -> Result<Response, ApiError> {
    let id = recording_id(&id)?;
    let (recording, _permit) = fetch_recording(&s, &id).await?;
    let title = id.to_string();
    let svg = tokio::task::spawn_blocking(move || crate::summary::plot_svg(&recording, &title))
        .await
        .map_err(|e| ApiError::BadGateway(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// What a command route answers.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct CommandSent {
    /// The station.
    pub station: String,
    /// `estop`, `acknowledge` or `start`.
    pub command: String,
    /// The command's sequence number from this service.
    pub seq: u32,
}

async fn send_command(
    s: &AppState,
    id: &str,
    command: ControlCommand,
    name: &str,
) -> Result<(StatusCode, Json<CommandSent>), ApiError> {
    let id: StationId = id
        .parse()
        .map_err(|e| ApiError::BadRequest(format!("station id {id:?}: {e}")))?;
    if s.snapshot(|r, now| r.station(now, &id)).is_none() {
        return Err(ApiError::NotFound(format!("no station {id}")));
    }
    let seq = s.command_seq.fetch_add(1, Ordering::Relaxed);
    let key = id
        .key(protocol::keyexpr::Stream::Command)
        .ok_or_else(|| ApiError::BadRequest(format!("station id {id}")))?;
    let message = ControlMessage { seq, command };
    let payload = match &s.operator {
        Some(op) => {
            op.0.sign(&key, &message, &op.1, protocol::operator::unix_now_ns())
                .map_err(|e| ApiError::BadGateway(format!("signing the command: {e}")))?
        }
        None => Frame::encode(1, &Message::Control(message))
            .map_err(|e| ApiError::BadGateway(format!("encoding the command: {e}")))?
            .as_slice()
            .to_vec(),
    };
    s.session()?
        .put(key, payload)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::InteractiveHigh)
        .await
        .map_err(|e| ApiError::BadGateway(format!("zenoh: {e}")))?;
    tracing::warn!(station = %id, command = name, seq, "operator command sent");
    Ok((
        StatusCode::ACCEPTED,
        Json(CommandSent {
            station: id.to_string(),
            command: name.to_owned(),
            seq,
        }),
    ))
}

/// Emergency stop: the station latches a fault (and its peer with it) until acknowledged.
/// Watch its status.
#[utoipa::path(post, path = "/api/stations/{id}/estop", params(StationPath),
    security(("bearer" = [])),
    responses(
        (status = 202, body = CommandSent, description = "sent over Zenoh (reliable)"),
        (status = 400, body = ErrorBody, description = "malformed id"),
        (status = 401, body = ErrorBody, description = "no or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "no such station"),
        (status = 413, body = ErrorBody, description = "body too large"),
        (status = 429, body = ErrorBody, description = "rate limited"),
    ))]
async fn estop(
    State(s): State<AppState>,
    Path(StationPath { id }): Path<StationPath>,
) -> Result<(StatusCode, Json<CommandSent>), ApiError> {
    send_command(&s, &id, ControlCommand::EStop, "estop").await
}

/// Acknowledges a latched fault or e-stop: the station goes idle; `…/start` engages it.
#[utoipa::path(post, path = "/api/stations/{id}/acknowledge", params(StationPath),
    security(("bearer" = [])),
    responses(
        (status = 202, body = CommandSent, description = "sent over Zenoh (reliable)"),
        (status = 400, body = ErrorBody, description = "malformed id"),
        (status = 401, body = ErrorBody, description = "no or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "no such station"),
        (status = 413, body = ErrorBody, description = "body too large"),
        (status = 429, body = ErrorBody, description = "rate limited"),
    ))]
async fn acknowledge(
    State(s): State<AppState>,
    Path(StationPath { id }): Path<StationPath>,
) -> Result<(StatusCode, Json<CommandSent>), ApiError> {
    send_command(&s, &id, ControlCommand::AcknowledgeFault, "acknowledge").await
}

/// Starts an idle station (after an acknowledge, engaging needs this): it aligns with its peer
/// and engages once both report no fault. Only this site's operator may start a station.
#[utoipa::path(post, path = "/api/stations/{id}/start", params(StationPath),
    security(("bearer" = [])),
    responses(
        (status = 202, body = CommandSent, description = "sent over Zenoh (reliable)"),
        (status = 400, body = ErrorBody, description = "malformed id"),
        (status = 401, body = ErrorBody, description = "no or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "no such station"),
        (status = 413, body = ErrorBody, description = "body too large"),
        (status = 429, body = ErrorBody, description = "rate limited"),
    ))]
async fn start(
    State(s): State<AppState>,
    Path(StationPath { id }): Path<StationPath>,
) -> Result<(StatusCode, Json<CommandSent>), ApiError> {
    send_command(&s, &id, ControlCommand::Start, "start").await
}

/// The service's API description.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "Telehaptic web-status",
        description = "Station health, metrics, trials and recordings, from what the stations publish and serve over Zenoh; authenticated operator commands."
    ),
    paths(
        healthz, readyz, metrics, stations, station, trials, recordings, recording, download,
        csv, summary, summary_svg, estop, acknowledge, start, openapi
    ),
    components(schemas(
        StationView, TrialView, ErrorBody, Health, Ready, RecordingView, RecordingInfo,
        SummaryBody, CommandSent
    )),
    modifiers(&BearerScheme)
)]
pub struct ApiDoc;

/// Declares the `bearer` security scheme the guarded routes name.
struct BearerScheme;

impl utoipa::Modify for BearerScheme {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme(
                "bearer",
                SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)),
            );
    }
}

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

/// Which limiter and whether the token applies.
#[derive(Debug, Clone, Copy)]
enum Guard {
    /// Read-only status: the status limiter; the token only with `protect_status`.
    Status,
    /// The recordings list and one recording's info (each a query to stations): the
    /// recordings limiter; the token unless `auth.open_recordings`.
    RecordingsRead,
    /// Reads that fetch whole recordings (summary, plot): the heavy limiter; token as for
    /// the recordings.
    HeavyRead,
    /// Control and downloads: the heavy limiter and the token.
    Protected,
}

/// Whether the request carried the right token (set by the guard; handlers redact what an
/// unauthenticated reader of an open route may not see).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Authenticated(pub bool);

async fn guard(s: &AppState, class: Guard, mut req: Request, next: Next) -> Response {
    let security = &s.security;
    if s.loopback_hosts_only {
        let host = req
            .headers()
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .unwrap_or_default();
        if !crate::security::is_loopback_host(host) {
            return Refusal::ForeignHost(host.chars().take(64).collect()).into_response();
        }
    }
    // The rate limit first, so that guessing the token is as slow as any other request.
    let limiter = match class {
        Guard::Status => &security.status_limit,
        Guard::RecordingsRead => &security.recordings_limit,
        Guard::HeavyRead | Guard::Protected => &security.heavy_limit,
    };
    if let Err(wait_s) = limiter.take(client_ip(&req), Instant::now()) {
        return Refusal::RateLimited(wait_s).into_response();
    }
    if matches!(class, Guard::RecordingsRead | Guard::HeavyRead)
        && let Err(wait_s) = security.recordings_total.take(
            std::net::IpAddr::V4(std::net::Ipv4Addr::UNSPECIFIED),
            Instant::now(),
        )
    {
        return Refusal::RateLimited(wait_s).into_response();
    }
    let needs_token = match class {
        Guard::Protected => true,
        Guard::RecordingsRead | Guard::HeavyRead => {
            !security.open_recordings || security.protect_status
        }
        Guard::Status => security.protect_status,
    };
    let authorised = security.authorise(req.headers());
    if needs_token && let Err(refusal) = authorised {
        return refusal.into_response();
    }
    req.extensions_mut()
        .insert(Authenticated(authorised.is_ok()));
    next.run(req).await
}

async fn guard_status(State(s): State<AppState>, req: Request, next: Next) -> Response {
    guard(&s, Guard::Status, req, next).await
}

async fn guard_recordings(State(s): State<AppState>, req: Request, next: Next) -> Response {
    guard(&s, Guard::RecordingsRead, req, next).await
}

async fn guard_heavy_read(State(s): State<AppState>, req: Request, next: Next) -> Response {
    guard(&s, Guard::HeavyRead, req, next).await
}

async fn guard_protected(State(s): State<AppState>, req: Request, next: Next) -> Response {
    guard(&s, Guard::Protected, req, next).await
}

/// The service's router; `cors_origins` may call it from other browser origins.
pub fn router(state: AppState, body_bytes: usize, cors_origins: &[String]) -> Router {
    use axum::middleware::from_fn_with_state as with;
    let probes = Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz));
    let status = Router::new()
        .route("/", get(crate::live_page::page))
        .route("/api/live", get(crate::live_page::events))
        .route("/metrics", get(metrics))
        .route("/api/stations", get(stations))
        .route("/api/stations/{id}", get(station))
        .route("/api/trials", get(trials))
        .route("/api/openapi.json", get(openapi))
        .route_layer(with(state.clone(), guard_status));
    let recordings_read = Router::new()
        .route("/api/recordings", get(recordings))
        .route("/api/recordings/{id}", get(recording))
        .route_layer(with(state.clone(), guard_recordings));
    let heavy = Router::new()
        .route("/api/recordings/{id}/summary", get(summary))
        .route("/api/recordings/{id}/summary.svg", get(summary_svg))
        .route_layer(with(state.clone(), guard_heavy_read));
    let protected = Router::new()
        .route("/api/recordings/{id}/download", get(download))
        .route("/api/recordings/{id}/csv", get(csv))
        .route("/api/stations/{id}/estop", post(estop))
        .route("/api/stations/{id}/acknowledge", post(acknowledge))
        .route("/api/stations/{id}/start", post(start))
        .route_layer(with(state.clone(), guard_protected));
    let mut app = probes
        .merge(status)
        .merge(recordings_read)
        .merge(heavy)
        .merge(protected)
        .fallback(not_found)
        .layer(tower_http::limit::RequestBodyLimitLayer::new(body_bytes));
    if !cors_origins.is_empty() {
        let origins: Vec<HeaderValue> = cors_origins
            .iter()
            .filter_map(|o| HeaderValue::from_str(o).ok())
            .collect();
        app = app.layer(
            tower_http::cors::CorsLayer::new()
                .allow_origin(origins)
                .allow_methods([axum::http::Method::GET, axum::http::Method::POST])
                .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE]),
        );
    }
    app.layer(with(state.clone(), track)).with_state(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::Registry;
    use crate::security::Security;
    use axum::body::Body;
    use protocol::status::StationStatus;
    use std::time::{Duration, SystemTime};
    use tower::ServiceExt;

    async fn get_json(app: &Router, uri: &str) -> (StatusCode, serde_json::Value) {
        get_json_as(app, uri, None).await
    }

    async fn get_json_as(
        app: &Router,
        uri: &str,
        token: Option<&str>,
    ) -> (StatusCode, serde_json::Value) {
        let mut req = Request::get(uri);
        if let Some(t) = token {
            req = req.header(header::AUTHORIZATION, format!("Bearer {t}"));
        }
        let r = app
            .clone()
            .oneshot(req.body(Body::empty()).unwrap())
            .await
            .unwrap();
        let code = r.status();
        let bytes = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
        (code, serde_json::from_slice(&bytes).unwrap_or_default())
    }

    fn state_with_one_station() -> AppState {
        state_with(3.0)
    }

    fn state_with(heavy_per_s: f64) -> AppState {
        let mut registry = Registry::new(Duration::from_secs(2));
        let mut s = StationStatus::example();
        s.trial = "t1".into();
        let key = StationId::new("t1", s.role).unwrap();
        registry
            .on_status(Instant::now(), SystemTime::now(), &key, s)
            .unwrap();
        AppState::new(
            registry,
            Security::new(Some(TOKEN.into()), false, 1000.0, heavy_per_s),
        )
        .with_operator(
            protocol::operator::OperatorKey::from_bytes(&[3; 32]),
            "test".into(),
        )
    }

    const TOKEN: &str = "test-token-0123456789";
    const ALLOWED_ORIGIN: &str = "https://lab.example.org";

    fn app(state: AppState) -> Router {
        router(state, 64 * 1024, &[ALLOWED_ORIGIN.to_owned()])
    }

    async fn send(app: &Router, req: Request) -> Response {
        app.clone().oneshot(req).await.unwrap()
    }

    #[tokio::test]
    async fn the_api_serves_stations_trials_and_names_bad_ids() {
        let state = state_with_one_station();
        let app = app(state.clone());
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
        let text = crate::prometheus::render(&[], Default::default(), &state.http);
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
        let app = app(state.clone());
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
        let app = app(state_with_one_station());
        let (code, doc) = get_json(&app, "/api/openapi.json").await;
        assert_eq!(code, StatusCode::OK);
        assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{doc}");
        // A bilateral recording's summary has `"palpation": null`: the schema must allow it.
        let palpation =
            &doc["components"]["schemas"]["RecordingSummary"]["properties"]["palpation"];
        let nullable = palpation["type"]
            .as_array()
            .is_some_and(|t| t.contains(&"null".into()))
            || palpation["nullable"] == true
            || palpation["oneOf"]
                .as_array()
                .is_some_and(|o| o.iter().any(|v| v["type"] == "null"));
        assert!(nullable, "{palpation}");
        let paths = doc["paths"].as_object().unwrap();
        for route in [
            "/healthz",
            "/readyz",
            "/metrics",
            "/api/stations",
            "/api/stations/{id}",
            "/api/trials",
            "/api/recordings",
            "/api/recordings/{id}",
            "/api/recordings/{id}/download",
            "/api/recordings/{id}/csv",
            "/api/recordings/{id}/summary",
            "/api/recordings/{id}/summary.svg",
            "/api/stations/{id}/estop",
            "/api/stations/{id}/acknowledge",
            "/api/stations/{id}/start",
            "/api/openapi.json",
        ] {
            assert!(paths.contains_key(route), "{route} not documented");
            let method = paths[route]
                .as_object()
                .unwrap()
                .keys()
                .next()
                .unwrap()
                .clone();
            let uri = route.replace(
                "{id}",
                if route.contains("recordings") {
                    "t9.slave.r1"
                } else {
                    "t9.slave"
                },
            );
            let req = Request::builder()
                .method(method.to_uppercase().as_str())
                .uri(&uri)
                .body(Body::empty())
                .unwrap();
            let code = send(&app, req).await.status();
            assert_ne!(code, StatusCode::METHOD_NOT_ALLOWED, "{route}");
            assert!(
                code != StatusCode::NOT_FOUND || route.contains("{id}"),
                "{route} documented but not served"
            );
        }
        assert!(
            doc["components"]["securitySchemes"]["bearer"].is_object(),
            "the bearer scheme is declared"
        );
        // The station schema carries the status document's own schema.
        let schemas = doc["components"]["schemas"].as_object().unwrap();
        for name in ["StationView", "StationStatus", "LoopStatus", "ErrorBody"] {
            assert!(schemas.contains_key(name), "{name} missing");
        }
    }
    fn post(uri: &str, token: Option<&str>, body: Vec<u8>) -> Request {
        let mut b = Request::post(uri).header(header::CONTENT_LENGTH, body.len());
        if let Some(t) = token {
            b = b.header(header::AUTHORIZATION, format!("Bearer {t}"));
        }
        b.body(Body::from(body)).unwrap()
    }

    #[tokio::test]
    async fn control_and_downloads_need_the_token_and_hostile_input_is_refused() {
        let state = state_with(100.0);
        let app = app(state);
        let id = "t1.slave";
        // No token, a wrong one: 401 with a Bearer challenge, on every command route.
        for command in ["estop", "acknowledge", "start"] {
            for token in [None, Some("wrong-token-0123456789")] {
                let r = send(
                    &app,
                    post(&format!("/api/stations/{id}/{command}"), token, vec![]),
                )
                .await;
                assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{command} {token:?}");
                assert_eq!(r.headers()[header::WWW_AUTHENTICATE], "Bearer");
            }
        }
        let r = send(
            &app,
            Request::get("/api/recordings/t1.slave.r1/download")
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
        // With the token: the station is known, but this test has no Zenoh session.
        let r = send(
            &app,
            post(
                &format!("/api/stations/{id}/acknowledge"),
                Some(TOKEN),
                vec![],
            ),
        )
        .await;
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        let r = send(
            &app,
            post("/api/stations/nobody.master/estop", Some(TOKEN), vec![]),
        )
        .await;
        assert_eq!(r.status(), StatusCode::NOT_FOUND);
        // The recordings routes need the token by default (before anything is asked).
        for uri in [
            "/api/recordings",
            "/api/recordings/t1.slave.r1",
            "/api/recordings/t1.slave.r1/summary",
            "/api/recordings/t1.slave.r1/summary.svg",
        ] {
            let (code, body) = get_json(&app, uri).await;
            assert_eq!(code, StatusCode::UNAUTHORIZED, "{uri}: {body}");
        }
        // Path traversal in a recording id: 400.
        for uri in [
            "/api/recordings/..%2F..%2Fetc%2Fpasswd",
            "/api/recordings/t1.slave...%2Fx",
            "/api/recordings/t1.slave.x.mcap",
        ] {
            let (code, body) = get_json_as(&app, uri, Some(TOKEN)).await;
            assert_eq!(code, StatusCode::BAD_REQUEST, "{uri}: {body}");
        }
        let mut req = Request::get("/api/recordings/..%2Fx.slave.y/download")
            .body(Body::empty())
            .unwrap();
        req.headers_mut().insert(
            header::AUTHORIZATION,
            format!("Bearer {TOKEN}").parse().unwrap(),
        );
        assert_eq!(send(&app, req).await.status(), StatusCode::BAD_REQUEST);
        // A 1 MB body: 413 before anything reads it, token or not.
        for token in [None, Some(TOKEN)] {
            let r = send(
                &app,
                post(
                    &format!("/api/stations/{id}/estop"),
                    token,
                    vec![b'x'; 1 << 20],
                ),
            )
            .await;
            assert_eq!(r.status(), StatusCode::PAYLOAD_TOO_LARGE, "{token:?}");
        }
    }

    #[tokio::test]
    async fn exports_run_one_at_a_time() {
        let state = state_with_one_station();
        let app = app(state.clone());
        // An export in progress holds the one slot: a second is told to come back.
        let running = state.exports.clone().try_acquire_owned().unwrap();
        for route in ["summary", "summary.svg"] {
            let r = send(
                &app,
                Request::get(format!("/api/recordings/t1.slave.r1/{route}"))
                    .header(header::AUTHORIZATION, format!("Bearer {TOKEN}"))
                    .body(Body::empty())
                    .unwrap(),
            )
            .await;
            assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE, "{route}");
            assert_eq!(r.headers()[header::RETRY_AFTER], "1");
        }
        drop(running);
        // Free again: it gets as far as the missing Zenoh session.
        let (code, body) =
            get_json_as(&app, "/api/recordings/t1.slave.r1/summary", Some(TOKEN)).await;
        assert_eq!(code, StatusCode::SERVICE_UNAVAILABLE);
        assert!(body["error"].as_str().unwrap().contains("Zenoh"), "{body}");
    }

    #[tokio::test]
    async fn heavy_routes_are_rate_limited_per_client() {
        let app = app(state_with_one_station());
        // Three a second, bursts of three: the fourth summary in a row is refused.
        let mut codes = Vec::new();
        for _ in 0..4 {
            let (code, _) = get_json(&app, "/api/recordings/t1.slave.r1/summary").await;
            codes.push(code);
        }
        assert!(
            codes[..3]
                .iter()
                .all(|c| *c != StatusCode::TOO_MANY_REQUESTS),
            "{codes:?}"
        );
        let r = send(
            &app,
            Request::get("/api/recordings/t1.slave.r1/summary")
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);
        assert!(r.headers().contains_key(header::RETRY_AFTER));
        // The status routes have their own, larger budget.
        let (code, _) = get_json(&app, "/api/stations").await;
        assert_eq!(code, StatusCode::OK);
    }

    #[tokio::test]
    async fn cross_origin_access_is_granted_to_configured_origins_only() {
        let app = app(state_with_one_station());
        let preflight = |origin: &str| {
            Request::builder()
                .method("OPTIONS")
                .uri("/api/stations/t1.slave/estop")
                .header(header::ORIGIN, origin)
                .header(header::ACCESS_CONTROL_REQUEST_METHOD, "POST")
                .header(header::ACCESS_CONTROL_REQUEST_HEADERS, "authorization")
                .body(Body::empty())
                .unwrap()
        };
        let ok = send(&app, preflight(ALLOWED_ORIGIN)).await;
        assert_eq!(
            ok.headers()[header::ACCESS_CONTROL_ALLOW_ORIGIN],
            ALLOWED_ORIGIN
        );
        let other = send(&app, preflight("https://evil.example")).await;
        assert!(
            !other
                .headers()
                .contains_key(header::ACCESS_CONTROL_ALLOW_ORIGIN)
        );
    }

    #[tokio::test]
    async fn the_live_page_and_its_event_stream_show_the_stations() {
        let app = app(state_with_one_station());
        let r = send(&app, Request::get("/").body(Body::empty()).unwrap()).await;
        assert_eq!(r.status(), StatusCode::OK);
        let html = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
        let html = String::from_utf8(html.to_vec()).unwrap();
        assert!(
            html.contains("new EventSource(\"/api/live\")"),
            "the page subscribes"
        );
        let r = send(&app, Request::get("/api/live").body(Body::empty()).unwrap()).await;
        assert_eq!(r.headers()[header::CONTENT_TYPE], "text/event-stream");
        let mut body = r.into_body().into_data_stream();
        use futures_util::StreamExt;
        let first = tokio::time::timeout(Duration::from_secs(2), body.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        let text = String::from_utf8(first.to_vec()).unwrap();
        assert!(text.starts_with("event: stations\ndata: "), "{text}");
        let json: serde_json::Value =
            serde_json::from_str(text.trim_start_matches("event: stations\ndata: ").trim())
                .unwrap();
        assert_eq!(json[0]["id"], "t1.slave");
        assert_eq!(json[0]["trace"][0]["position_m"], 1e-3);
    }
}
