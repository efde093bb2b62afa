//! The planning service (`layup serve`): configuration, the SQLite store and durable queue,
//! planning workers, REST (axum), gRPC (tonic), auth and metrics. The only module besides the
//! CLI that touches the outside world.

pub mod api_error;
pub mod app;
pub mod auth;
pub mod config;
pub mod execution_lock;
pub mod grpc;
pub mod job_input;
pub mod jobs;
pub mod lease_owner;
pub mod memory;
pub mod metrics;
pub mod mold_backfill;
pub mod monitor;
pub mod plan_doc;
pub mod progress;
pub mod proto;
pub mod queue;
pub mod rest;
pub mod retention;
pub mod server;
pub mod store;
pub mod threads;
pub mod views;
pub mod worker;
