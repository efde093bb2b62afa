//! REST API (axum) under `/v1`, plus `/healthz`, `/readyz`, `/metrics`, the web page at `/ui`
//! (`ui.rs`), and `/openapi.json` with the vendored Swagger UI at `/docs` (both served by the
//! Swagger router). Handlers are thin: auth, parse, call `service::jobs`.

mod batches;
mod jobs;
mod molds;
mod observations;
mod openapi;
mod system;
mod ui;

use std::sync::Arc;
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::HeaderMap;
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post, put};

use super::api_error::ApiError;
use super::app::App;
use super::auth::Access;

pub use openapi::ApiDoc;

/// Checks the request's bearer token against `need`.
fn authorize(app: &App, headers: &HeaderMap, need: Access) -> Result<(), ApiError> {
    let h = headers
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    app.auth.check(h, need).map_err(ApiError::from)
}

async fn record_metrics(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let method = req.method().to_string();
    let t = Instant::now();
    let resp = next.run(req).await;
    app.metrics
        .http_request(&method, resp.status().as_u16(), t.elapsed().as_secs_f64());
    resp
}

async fn fallback() -> ApiError {
    ApiError::new(
        axum::http::StatusCode::NOT_FOUND,
        "not_found",
        "no such endpoint (GET /openapi.json lists them)",
    )
}

async fn method_not_allowed(req: Request, next: Next) -> Response {
    use axum::response::IntoResponse;
    let resp = next.run(req).await;
    if resp.status() == axum::http::StatusCode::METHOD_NOT_ALLOWED {
        let allow = resp.headers().get(axum::http::header::ALLOW).cloned();
        let mut r = ApiError::new(
            axum::http::StatusCode::METHOD_NOT_ALLOWED,
            "method_not_allowed",
            "this endpoint does not take that method",
        )
        .into_response();
        if let Some(a) = allow {
            r.headers_mut().insert(axum::http::header::ALLOW, a);
        }
        return r;
    }
    resp
}

/// The REST router.
pub fn router(app: Arc<App>) -> Router {
    let limit = app.config.body_limit_bytes;
    let auth = app.auth.enabled();
    let app_mold_files = app.config.mold_dir.is_some();
    let api = Router::new()
        .route("/v1/jobs", post(jobs::submit).get(jobs::list))
        .route("/v1/jobs/{id}", get(jobs::get_job).delete(jobs::delete_job))
        .route("/v1/jobs/{id}/cancel", post(jobs::cancel))
        .route("/v1/jobs/{id}/keep", put(jobs::keep).delete(jobs::unkeep))
        .route("/v1/jobs/{id}/plan", get(jobs::plan))
        .route("/v1/jobs/{id}/stages/{stage}", get(jobs::stage))
        .route(
            "/v1/jobs/{id}/stages/{stage}/sheet.obj",
            get(jobs::stage_obj),
        )
        .route("/v1/jobs/{id}/mold.obj", get(jobs::mold_obj))
        .route("/v1/jobs/{id}/observations", post(observations::observe))
        .route(
            "/v1/jobs/{id}/stages/{stage}/cloud",
            post(observations::cloud_file),
        )
        .route("/v1/jobs/{id}/decisions", get(observations::decisions))
        .route("/v1/jobs/{id}/executions", get(observations::executions))
        .route(
            "/v1/jobs/{id}/executions/{execution_id}",
            get(observations::execution).delete(observations::delete_execution),
        )
        .route("/v1/batches", post(batches::submit).get(batches::list))
        .route(
            "/v1/batches/{id}",
            get(batches::get_batch).delete(batches::delete),
        )
        .route("/v1/batches/{id}/cancel", post(batches::cancel))
        .route("/v1/molds", post(molds::upload).get(molds::list))
        .route(
            "/v1/molds/{id}",
            get(molds::get_mold).delete(molds::delete_mold),
        )
        .route("/v1/molds/{id}/mesh.obj", get(molds::mesh_obj))
        .route("/healthz", get(system::healthz))
        .route("/readyz", get(system::readyz))
        .route("/metrics", get(system::metrics))
        .route("/ui", get(ui::page))
        .route("/", get(ui::root))
        .fallback(fallback)
        .layer(middleware::from_fn(method_not_allowed))
        .layer(middleware::from_fn_with_state(app.clone(), record_metrics))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(app);
    api.merge(openapi::swagger(auth, app_mold_files))
}
