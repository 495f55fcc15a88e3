//! The cl4ad curriculum server: named PLR curricula behind a gRPC API
//! (`cl4ad.v1.Curriculum`), with on-disk snapshots and Prometheus metrics.
//!
//! # Layout
//! - [`engine`]: the pure curriculum engine (PLR, domain randomization, heuristics,
//!   utilities, their data structures). No tonic, no tokio, no clock.
//! - [`registry`]: the named curricula, each behind its own lock, with
//!   (worker_id, seq) de-duplication and ingestion counters.
//! - [`service`]: the tonic handlers; they only convert and delegate.
//! - [`convert`]: the one boundary between protobuf and domain types.
//! - [`store`]: crash-safe snapshots on disk.
//! - [`metrics`]: Prometheus exporter and the `/metrics` HTTP endpoint.
//! - [`config`]: [`ServerConfig`], the daemon's flags / TOML file.
//! - [`embedded`]: [`EmbeddedServer`], a real server on 127.0.0.1:0 inside the
//!   calling process (tests, `simworker train` without `--server`).
//!
//! The binary only parses flags and calls [`run`], so tests drive the same code.

pub mod config;
pub mod convert;
pub mod embedded;
pub mod engine;
pub mod metrics;
pub mod registry;
pub mod service;
pub mod store;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use cl4ad_proto::pb::curriculum_server::CurriculumServer;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_stream::wrappers::TcpListenerStream;
use tokio_stream::StreamExt;

pub use config::ServerConfig;
pub use embedded::EmbeddedServer;
use registry::Registry;
use service::CurriculumService;
use store::Store;

/// Largest message accepted or sent, 64 MiB: a full replay distribution of a 1M
/// scenario curriculum is about 30 MB.
const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Serves gRPC on `grpc` and, if given, `/metrics` on `metrics`, until `shutdown`
/// resolves; then stops accepting, drains in-flight rpcs, and writes a final
/// snapshot of every changed curriculum.
pub async fn run(
    grpc: TcpListener,
    metrics: Option<TcpListener>,
    config: ServerConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    config.validate().map_err(anyhow::Error::msg)?;
    let store = match &config.data_dir {
        Some(dir) => Some(Store::open(dir).with_context(|| format!("opening data_dir {}", dir.display()))?),
        None => None,
    };
    let registry = Arc::new(Registry::open(store).context("restoring curricula from data_dir")?);
    crate::metrics::handle();

    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    if let Some(listener) = metrics {
        tracing::info!(addr = %listener.local_addr()?, "serving /metrics");
        tasks.push(tokio::spawn(crate::metrics::serve(listener, registry.clone(), stop_rx.clone())));
    }
    {
        let registry = registry.clone();
        let mut stop = stop_rx.clone();
        let every = Duration::from_secs_f64(config.snapshot_interval_secs);
        tasks.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = tick.tick() => {
                        // Snapshots do file I/O and fsync: keep them off the async workers.
                        let r = registry.clone();
                        let saved = tokio::task::spawn_blocking(move || r.persist_dirty()).await.unwrap_or(0);
                        if saved > 0 {
                            tracing::debug!(saved, "snapshots written");
                        }
                    }
                    _ = stop.changed() => break,
                }
            }
        }));
    }

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<CurriculumServer<CurriculumService>>().await;
    let service = CurriculumServer::new(CurriculumService::new(registry.clone()))
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    tracing::info!(addr = %grpc.local_addr()?, "serving gRPC cl4ad.v1.Curriculum");
    let incoming = TcpListenerStream::new(grpc).map(|conn| {
        let stream = conn?;
        // Small unary rpcs must not wait on Nagle's algorithm.
        stream.set_nodelay(true)?;
        Ok::<_, std::io::Error>(stream)
    });
    let served = tonic::transport::Server::builder()
        .add_service(health_service)
        .add_service(service)
        .serve_with_incoming_shutdown(incoming, shutdown)
        .await;

    stop_tx.send(true).ok();
    for t in tasks {
        t.await.ok();
    }
    let saved = tokio::task::spawn_blocking(move || registry.persist_dirty()).await.unwrap_or(0);
    tracing::info!(saved, "server stopped; final snapshots written");
    served.context("gRPC server failed")
}
