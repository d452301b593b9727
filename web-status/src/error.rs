//! What a handler answers when it fails, as JSON.

use axum::Json;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::recordings_client::FetchError;

/// An API error: a status code and a message, as JSON `{"error": …}`.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The request names something malformed.
    #[error("{0}")]
    BadRequest(String),
    /// Nothing by that name.
    #[error("{0}")]
    NotFound(String),
    /// Too large to do here.
    #[error("{0}")]
    TooLarge(String),
    /// A station answered with something unusable.
    #[error("{0}")]
    BadGateway(String),
    /// Not ready yet.
    #[error("{0}")]
    Unavailable(String),
    /// Another export is running; try again shortly (503 with `Retry-After`).
    #[error("{0}")]
    Busy(String),
}

impl From<FetchError> for ApiError {
    fn from(e: FetchError) -> Self {
        match &e {
            FetchError::NoSession => ApiError::Unavailable(e.to_string()),
            // Nobody holds it: from the client's side, it does not exist.
            FetchError::NoAnswer(_) => ApiError::NotFound(e.to_string()),
            FetchError::Refused(f) if f.code == 404 => ApiError::NotFound(f.error.clone()),
            FetchError::Refused(f) if f.code == 400 => ApiError::BadRequest(f.error.clone()),
            FetchError::Refused(f) if f.code == 503 => ApiError::Busy(f.error.clone()),
            FetchError::Refused(_)
            | FetchError::Unauthenticated(_)
            | FetchError::Malformed(_)
            | FetchError::Zenoh(_)
            | FetchError::TimedOut { .. } => ApiError::BadGateway(e.to_string()),
        }
    }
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
            ApiError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::BadGateway(_) => StatusCode::BAD_GATEWAY,
            ApiError::Unavailable(_) | ApiError::Busy(_) => StatusCode::SERVICE_UNAVAILABLE,
        };
        let retry = matches!(self, ApiError::Busy(_));
        let mut response = (
            code,
            Json(ErrorBody {
                error: self.to_string(),
            }),
        )
            .into_response();
        if retry {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, header::HeaderValue::from_static("1"));
        }
        response
    }
}
