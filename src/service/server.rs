//! Starting and stopping `layup serve`: open the store, bind the REST and gRPC listeners
//! (loopback only when no tokens are configured; TLS when configured), start the workers, and on
//! SIGTERM / Ctrl-C shut down gracefully — stop claiming, let running planners stop at their next
//! checkpoint and give their jobs back to the queue, drain the listeners, close the database.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_stream::wrappers::TcpListenerStream;
use tracing::{info, warn};

use super::app::App;
use super::config::Config;
use super::grpc::PlannerService;
use super::proto::{self, planner_server::PlannerServer};
use super::store::Store;
use super::{rest, worker};

/// Both bound addresses (after port 0 was resolved).
#[derive(Clone, Copy, Debug)]
pub struct Bound {
    pub http: SocketAddr,
    pub grpc: SocketAddr,
}

fn loopback(addr: SocketAddr, what: &str) -> SocketAddr {
    if addr.ip().is_loopback() {
        return addr;
    }
    warn!(
        "no tokens configured: the {what} listener binds loopback only (asked for {addr}); \
         configure tokens to listen on other interfaces"
    );
    let ip = match addr.ip() {
        IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(_) => IpAddr::V6(std::net::Ipv6Addr::LOCALHOST),
    };
    SocketAddr::new(ip, addr.port())
}

/// Runs the server until `shutdown` resolves; `on_bound` learns the addresses once listening.
pub async fn run(
    mut config: Config,
    shutdown: impl std::future::Future<Output = ()> + Send,
    on_bound: impl FnOnce(Bound),
) -> anyhow::Result<()> {
    if config.tokens.is_empty() {
        info!("no tokens configured: authentication is off and the listeners bind loopback only");
        config.http = loopback(config.http, "REST");
        config.grpc = loopback(config.grpc, "gRPC");
    }
    let tls = match &config.tls {
        Some(t) => {
            // ring, not aws-lc-rs: it builds without cmake or a C toolchain beyond cc.
            #[allow(deprecated)]
            let _ = rustls::crypto::ring::default_provider().install_default();
            let cert = std::fs::read(&t.cert)
                .with_context(|| format!("tls.cert: {}", t.cert.display()))?;
            let key =
                std::fs::read(&t.key).with_context(|| format!("tls.key: {}", t.key.display()))?;
            Some((cert, key))
        }
        None => None,
    };
    crate::service::memory::keep_freed_memory();
    if !crate::service::threads::init_planner_pool(config.planner_nice) {
        info!("the planning thread pool already exists: planner_nice not applied");
    }
    let store = Store::open(&config.db)
        .await
        .with_context(|| format!("db: {}", config.db))?;
    let mold_limits = crate::geometry::MoldLimits {
        max_triangles: config.max_mold_triangles,
        ..Default::default()
    };
    super::mold_backfill::backfill(&store, mold_limits)
        .await
        .context("filling in the geometry of molds stored by an older version")?;
    let http_listener = TcpListener::bind(config.http)
        .await
        .with_context(|| format!("http: cannot listen on {}", config.http))?;
    let grpc_listener = TcpListener::bind(config.grpc)
        .await
        .with_context(|| format!("grpc: cannot listen on {}", config.grpc))?;
    let bound = Bound {
        http: http_listener.local_addr()?,
        grpc: grpc_listener.local_addr()?,
    };
    let app = App::new(config.clone(), store.clone());
    let (stop_tx, stop_rx) = watch::channel(false);

    // Workers.
    let workers: Vec<_> = (0..config.workers)
        .map(|i| tokio::spawn(worker::run(Arc::clone(&app), i)))
        .collect();

    // Automatic retention (off unless `retain_finished_s` is set).
    let retention = config
        .retain_finished_s
        .map(|s| tokio::spawn(super::retention::expire_unused(store.clone(), s)));

    // REST.
    let router = rest::router(Arc::clone(&app));
    let mut rest_stop = stop_rx.clone();
    let rest_task = match &tls {
        None => tokio::spawn(async move {
            axum::serve(http_listener, router)
                .with_graceful_shutdown(async move {
                    let _ = rest_stop.wait_for(|s| *s).await;
                })
                .await
                .context("REST server")
        }),
        Some((cert, key)) => {
            let cfg = axum_server::tls_rustls::RustlsConfig::from_pem(cert.clone(), key.clone())
                .await
                .context("tls: the certificate or key is not valid PEM")?;
            let handle = axum_server::Handle::new();
            let h = handle.clone();
            tokio::spawn(async move {
                let _ = rest_stop.wait_for(|s| *s).await;
                h.graceful_shutdown(Some(Duration::from_secs(10)));
            });
            let std_listener = http_listener.into_std()?;
            tokio::spawn(async move {
                axum_server::from_tcp_rustls(std_listener, cfg)?
                    .handle(handle)
                    .serve(router.into_make_service())
                    .await
                    .context("REST server (TLS)")
            })
        }
    };

    // gRPC with health and reflection.
    let (health, health_service) = tonic_health::server::health_reporter();
    health.set_serving::<PlannerServer<PlannerService>>().await;
    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;
    let limit = config.body_limit_bytes;
    let planner = PlannerServer::new(PlannerService::new(Arc::clone(&app)))
        .max_decoding_message_size(limit)
        .max_encoding_message_size(usize::MAX);
    let mut builder = tonic::transport::Server::builder();
    if let Some((cert, key)) = &tls {
        builder = builder
            .tls_config(
                tonic::transport::ServerTlsConfig::new()
                    .identity(tonic::transport::Identity::from_pem(cert, key)),
            )
            .context("tls")?;
    }
    let mut grpc_stop = stop_rx.clone();
    let grpc_router = builder
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(planner);
    let grpc_task = tokio::spawn(async move {
        grpc_router
            .serve_with_incoming_shutdown(TcpListenerStream::new(grpc_listener), async move {
                let _ = grpc_stop.wait_for(|s| *s).await;
            })
            .await
            .context("gRPC server")
    });

    info!(
        http = %bound.http, grpc = %bound.grpc, db = %config.db, workers = config.workers,
        tls = tls.is_some(), "layup serve listening"
    );
    on_bound(bound);

    shutdown.await;
    info!("shutting down: no new work; running jobs go back to the queue at their next checkpoint");
    app.shutting_down.store(true, Ordering::Relaxed);
    health
        .set_not_serving::<PlannerServer<PlannerService>>()
        .await;
    for j in app.live.lock().expect("live jobs lock").values() {
        j.cancel.store(true, Ordering::Relaxed);
    }
    app.wake.notify_waiters();
    for w in workers {
        if tokio::time::timeout(Duration::from_secs(30), w)
            .await
            .is_err()
        {
            warn!("a worker did not stop within 30 s; its lease will expire");
        }
    }
    if let Some(r) = retention {
        // A sweep is one transaction: aborted, it rolls back.
        r.abort();
    }
    let _ = stop_tx.send(true);
    for (name, t) in [("REST", rest_task), ("gRPC", grpc_task)] {
        match tokio::time::timeout(Duration::from_secs(10), t).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => warn!("{name}: {e:#}"),
            Ok(Err(e)) => warn!("{name}: {e}"),
            Err(_) => warn!("{name}: did not drain within 10 s"),
        }
    }
    store.close().await;
    info!("stopped");
    Ok(())
}

/// Resolves on SIGTERM or Ctrl-C.
pub async fn signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
