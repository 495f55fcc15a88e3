//! A real cl4ad server inside the calling process, on loopback ports chosen by
//! the OS. Workers and tests still talk gRPC to it, so the embedded default and a
//! remote deployment exercise the same path.

use std::net::SocketAddr;

use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

use crate::config::ServerConfig;

pub struct EmbeddedServer {
    grpc_addr: SocketAddr,
    metrics_addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<anyhow::Result<()>>,
}

impl EmbeddedServer {
    /// Binds 127.0.0.1:0 for gRPC and for `/metrics` (the addresses in `config`
    /// are ignored; its data_dir and snapshot interval are used) and starts serving.
    pub async fn start(config: ServerConfig) -> anyhow::Result<EmbeddedServer> {
        let grpc = TcpListener::bind("127.0.0.1:0").await?;
        let metrics = TcpListener::bind("127.0.0.1:0").await?;
        let grpc_addr = grpc.local_addr()?;
        let metrics_addr = metrics.local_addr()?;
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(crate::run(grpc, Some(metrics), config, async {
            stopped.await.ok();
        }));
        Ok(EmbeddedServer { grpc_addr, metrics_addr, stop: Some(stop), task })
    }

    /// `http://127.0.0.1:PORT`, for clients.
    pub fn endpoint(&self) -> String {
        format!("http://{}", self.grpc_addr)
    }

    pub fn grpc_addr(&self) -> SocketAddr {
        self.grpc_addr
    }

    pub fn metrics_addr(&self) -> SocketAddr {
        self.metrics_addr
    }

    /// Graceful stop: drains rpcs and writes final snapshots; returns the server's result.
    pub async fn shutdown(mut self) -> anyhow::Result<()> {
        if let Some(stop) = self.stop.take() {
            stop.send(()).ok();
        }
        (&mut self.task).await?
    }
}
