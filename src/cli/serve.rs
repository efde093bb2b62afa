//! `layup serve`: the planning service (REST + gRPC + workers on a SQLite queue). Prints one
//! JSON line `{"http": ADDR, "grpc": ADDR}` on stdout once listening (port 0 resolved), logs
//! on stderr.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

use super::Failure;
use crate::service::config::{Config, Overrides};

#[derive(clap::Args)]
pub struct Args {
    /// TOML configuration file (also `LAYUP_CONFIG`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// REST listen address (default 127.0.0.1:8080; also `LAYUP_HTTP`).
    #[arg(long)]
    http: Option<SocketAddr>,
    /// gRPC listen address (default 127.0.0.1:50051; also `LAYUP_GRPC`).
    #[arg(long)]
    grpc: Option<SocketAddr>,
    /// Database URL (default sqlite://layup.db; also `LAYUP_DB`).
    #[arg(long)]
    db: Option<String>,
    /// Planning workers (default: the number of cores; also `LAYUP_WORKERS`).
    #[arg(long)]
    workers: Option<usize>,
    /// Directory that `mold.file` paths of submitted jobs resolve in (also `LAYUP_MOLD_DIR`).
    #[arg(long)]
    mold_dir: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<(), Failure> {
    let flags = Overrides {
        config: args.config,
        http: args.http,
        grpc: args.grpc,
        db: args.db,
        workers: args.workers,
        mold_dir: args.mold_dir,
    };
    let config = Config::load(&flags, &|k| std::env::var(k).ok())
        .map_err(|e| Failure::input(e.to_string()))?;
    let filter = std::env::var("RUST_LOG").unwrap_or_else(|_| config.log.clone());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_new(&filter)
                .map_err(|e| Failure::input(format!("log: `{filter}`: {e}")))?,
        )
        .with_writer(std::io::stderr)
        .try_init();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("layup-async")
        .build()
        .map_err(|e| Failure::other(format!("cannot start the runtime: {e}")))?;
    rt.block_on(crate::service::server::run(
        config,
        crate::service::server::signal(),
        |b| {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(
                out,
                "{}",
                serde_json::json!({"http": b.http.to_string(), "grpc": b.grpc.to_string()})
            );
            let _ = out.flush();
        },
    ))
    .map_err(|e| Failure::other(format!("{e:#}")))
}
