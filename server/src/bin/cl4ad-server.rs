//! `cl4ad-server`: flags (and an optional TOML file) → [`ServerConfig`] →
//! [`cl4ad_server::run`]. Exit codes: 0 after a graceful stop (SIGINT/SIGTERM),
//! 1 on a bad config or a failure to bind or serve.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use cl4ad_server::ServerConfig;
use tracing_subscriber::EnvFilter;

#[derive(Parser, Debug)]
#[command(name = "cl4ad-server", version, about = "cl4ad curriculum server: PLR curricula over gRPC, with Prometheus metrics")]
struct Flags {
    /// TOML config file; flags given on the command line override its values.
    #[arg(long, env = "CL4AD_CONFIG")]
    config: Option<PathBuf>,
    /// gRPC listen address [default: 127.0.0.1:50051]
    #[arg(long, env = "CL4AD_GRPC_ADDR")]
    grpc_addr: Option<SocketAddr>,
    /// Prometheus /metrics listen address [default: 127.0.0.1:9464]
    #[arg(long, env = "CL4AD_METRICS_ADDR")]
    metrics_addr: Option<SocketAddr>,
    /// Directory for curriculum snapshots (state survives restarts) [default: none, in memory]
    #[arg(long, env = "CL4AD_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Seconds between snapshots of changed curricula [default: 5]
    #[arg(long)]
    snapshot_interval_secs: Option<f64>,
    /// Log filter (tracing EnvFilter syntax), e.g. "info,cl4ad_server=debug"
    #[arg(long, env = "RUST_LOG", default_value = "info")]
    log: String,
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    ctrl_c.await.ok();
    tracing::info!("shutdown signal received; draining");
}

fn effective_config(flags: &Flags) -> anyhow::Result<ServerConfig> {
    let mut config = match &flags.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            ServerConfig::from_toml(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => ServerConfig::default(),
    };
    if let Some(a) = flags.grpc_addr {
        config.grpc_addr = a;
    }
    if let Some(a) = flags.metrics_addr {
        config.metrics_addr = a;
    }
    if let Some(d) = &flags.data_dir {
        config.data_dir = Some(d.clone());
    }
    if let Some(s) = flags.snapshot_interval_secs {
        config.snapshot_interval_secs = s;
    }
    config.validate().map_err(anyhow::Error::msg)?;
    Ok(config)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let flags = Flags::parse();
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_new(&flags.log).context("--log")?)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stdout()))
        .init();
    let config = effective_config(&flags)?;
    println!("# cl4ad-server effective config\n{}", config.to_toml());
    let grpc = tokio::net::TcpListener::bind(config.grpc_addr)
        .await
        .with_context(|| format!("binding gRPC address {}", config.grpc_addr))?;
    let metrics = tokio::net::TcpListener::bind(config.metrics_addr)
        .await
        .with_context(|| format!("binding metrics address {}", config.metrics_addr))?;
    cl4ad_server::run(grpc, Some(metrics), config, shutdown_signal()).await
}
