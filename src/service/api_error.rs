//! `ApiError`: every refusal of the REST API as JSON `{error, field?, detail}` with its status;
//! the same errors map to gRPC status codes. 500s never carry internals (they are logged).

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use super::auth::AuthError;
use super::job_input::JobInputError;
use super::store::StoreError;

/// The JSON body of an error response.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// A stable machine-readable code (`invalid_json`, `invalid_job`, `not_found`, …).
    pub error: String,
    /// The JSON path of the field at fault, when one is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// What is wrong, for people.
    pub detail: String,
}

/// A refused or failed request.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub error: &'static str,
    pub field: Option<String>,
    pub detail: String,
}

impl ApiError {
    pub fn new(status: StatusCode, error: &'static str, detail: impl Into<String>) -> Self {
        Self {
            status,
            error,
            field: None,
            detail: detail.into(),
        }
    }

    pub fn field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    pub fn not_found(what: &str, id: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no {what} `{}`", clip(id, ECHO_MAX_CHARS)),
        )
    }

    pub fn bad_request(field: &str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "invalid_request", detail).field(field)
    }

    pub fn internal(e: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {e}");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "internal error (logged on the server)",
        )
    }

    /// The refusal as one line: the field at fault, then what is wrong with it (a detail that
    /// already starts with its field, "stage: the plan has …", is not prefixed twice).
    pub fn message(&self) -> String {
        match &self.field {
            Some(f) if !self.detail.starts_with(&format!("{f}:")) => {
                format!("{f}: {}", self.detail)
            }
            _ => self.detail.clone(),
        }
    }

    /// The gRPC status of the same refusal.
    pub fn to_status(&self) -> tonic::Status {
        // The message travels in a header (grpc-message), and clients refuse headers beyond
        // ~8 KB (grpc-core: "metadata size exceeds soft limit"), which would hide the refusal.
        let msg = clip(&self.message(), STATUS_MAX_CHARS);
        match self.status {
            StatusCode::BAD_REQUEST
            | StatusCode::UNPROCESSABLE_ENTITY
            | StatusCode::PAYLOAD_TOO_LARGE => tonic::Status::invalid_argument(msg),
            StatusCode::NOT_FOUND => tonic::Status::not_found(msg),
            StatusCode::CONFLICT => tonic::Status::failed_precondition(msg),
            StatusCode::UNAUTHORIZED => tonic::Status::unauthenticated(msg),
            StatusCode::FORBIDDEN => tonic::Status::permission_denied(msg),
            StatusCode::SERVICE_UNAVAILABLE => tonic::Status::unavailable(msg),
            _ => tonic::Status::internal(msg),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.error.to_string(),
            field: self.field,
            detail: self.detail,
        };
        let mut r = (self.status, Json(body)).into_response();
        if self.status == StatusCode::UNAUTHORIZED {
            r.headers_mut().insert(
                axum::http::header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer"),
            );
        }
        r
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::IdempotencyConflict { key, differs } => Self::new(
                StatusCode::CONFLICT,
                "idempotency_conflict",
                format!(
                    "Idempotency-Key `{key}` was already used for a request with another {differs}"
                ),
            )
            .field("Idempotency-Key"),
            StoreError::MoldGone { id, field } => Self::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_job",
                format!(
                    "no mold `{}` (deleted meanwhile)",
                    clip(&id, ECHO_MAX_CHARS)
                ),
            )
            .field(field),
            e => Self::internal(e),
        }
    }
}

impl From<AuthError> for ApiError {
    fn from(e: AuthError) -> Self {
        match e {
            AuthError::Unauthenticated(_) => {
                Self::new(StatusCode::UNAUTHORIZED, "unauthenticated", e.message())
            }
            AuthError::Forbidden(_) => Self::new(StatusCode::FORBIDDEN, "forbidden", e.message()),
        }
    }
}

impl From<JobInputError> for ApiError {
    fn from(e: JobInputError) -> Self {
        match e {
            JobInputError::Syntax(d) => {
                Self::new(StatusCode::BAD_REQUEST, "invalid_json", d).field("(body)")
            }
            JobInputError::Invalid(i) => {
                Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_job", i.reason).field(i.field)
            }
            JobInputError::Store(s) => s.into(),
        }
    }
}

/// Most characters of a caller's identifier echoed back in a message.
pub(crate) const ECHO_MAX_CHARS: usize = 80;
/// Most characters of a gRPC status message.
const STATUS_MAX_CHARS: usize = 2000;

/// `text` cut to at most `max` characters, marked with "…" when cut.
pub(crate) fn clip(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        Some((at, _)) => format!("{}…", &text[..at]),
        None => text.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10,000-character id in a gRPC status once made Python clients fail with
    /// RESOURCE_EXHAUSTED ("metadata size exceeds soft limit (10272 vs. 8192)") instead of
    /// NOT_FOUND: echoed ids and status messages are clipped.
    #[test]
    fn long_ids_and_details_are_clipped_in_messages_and_statuses() {
        let id = "x".repeat(10_000);
        let e = ApiError::not_found("job", &id);
        assert_eq!(
            e.detail,
            format!("no job `{}…`", "x".repeat(ECHO_MAX_CHARS))
        );
        assert_eq!(e.to_status().code(), tonic::Code::NotFound);
        let long = ApiError::bad_request("job_json", "é".repeat(5_000));
        let msg = long.to_status().message().to_string();
        assert_eq!(
            msg.chars().count(),
            STATUS_MAX_CHARS + 1,
            "clipped, with its mark"
        );
        assert!(msg.starts_with("job_json: é") && msg.ends_with('…'));
        // A detail that already names its field is not prefixed twice.
        let e = ApiError::bad_request("stage", "stage: the plan has stages 0..3, got 9");
        assert_eq!(
            e.to_status().message(),
            "stage: the plan has stages 0..3, got 9"
        );
        assert_eq!(clip("short", 80), "short");
    }
}
