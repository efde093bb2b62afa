//! The web page (`GET /ui`; `GET /` leads there): one self-contained HTML file (`ui.html`, no
//! external scripts) that reads the REST API from the browser — readiness, queue depth and jobs
//! by status (from `/metrics`), the jobs newest first with progress and errors, and for a job its
//! plan stage by stage (the predicted sheet drawn from the archive, the grasps, the eight
//! constraints, the moves) or why it has none. With tokens configured the page itself needs
//! none; the token typed into it is sent with its requests (and kept in the browser's
//! localStorage).

use axum::http::header;
use axum::response::{Html, IntoResponse, Redirect, Response};

/// The page.
const PAGE: &str = include_str!("ui.html");

/// `GET /ui`.
pub async fn page() -> Response {
    (
        [
            (header::CACHE_CONTROL, "no-cache"),
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'self'; script-src 'self' 'unsafe-inline'; \
                 style-src 'self' 'unsafe-inline'; img-src 'self' data:",
            ),
        ],
        Html(PAGE),
    )
        .into_response()
}

/// `GET /`: to the page.
pub async fn root() -> Redirect {
    Redirect::to("/ui")
}
