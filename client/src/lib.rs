//! Typed async client of the cl4ad curriculum service.
//!
//! # Layout
//! - [`CurriculumClient`]: one method per rpc of `cl4ad.v1.Curriculum`, over a
//!   tonic channel that reconnects by itself.
//! - [`Reporter`]: the worker-side pipeline for episode summaries: a background
//!   task that batches them into `ReportEpisodes` streams, retries with
//!   exponential backoff while the server is away, and re-sends whatever was not
//!   acknowledged. It assigns `seq` itself, so a re-send is de-duplicated by the
//!   server: at-least-once delivery, exactly-once effect.
//! - [`analysis`]: ranking history (Spearman rank persistence, top-k churn) for
//!   the paper's curriculum analysis plots.
//! - `src/bin/cl4ad.rs`: the `cl4ad` CLI to create and inspect curricula.

pub mod analysis;
mod reporter;

use std::time::Duration;

pub use cl4ad_proto::pb;
use pb::curriculum_client::CurriculumClient as RawClient;
pub use reporter::{Reporter, ReporterConfig, ReporterStats};
use tonic::transport::{Channel, Endpoint};

/// Largest message sent or accepted (a full distribution of a 1M-scenario curriculum ≈ 30 MB).
const MAX_MESSAGE_BYTES: usize = 64 << 20;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("invalid endpoint {endpoint:?}: {source}")]
    Endpoint { endpoint: String, source: tonic::transport::Error },
    #[error("cannot connect to {endpoint}: {source}")]
    Connect { endpoint: String, source: tonic::transport::Error },
    /// The server answered with an error status; shown as `NotFound: <message>`.
    #[error("{:?}: {}", .0.code(), .0.message())]
    Rpc(tonic::Status),
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> Self {
        ClientError::Rpc(s)
    }
}

impl ClientError {
    /// The gRPC status code, if the server answered.
    pub fn code(&self) -> Option<tonic::Code> {
        match self {
            ClientError::Rpc(s) => Some(s.code()),
            _ => None,
        }
    }
}

#[derive(Clone, Debug)]
pub struct CurriculumClient {
    inner: RawClient<Channel>,
}

fn endpoint(url: &str) -> Result<Endpoint, ClientError> {
    Endpoint::from_shared(url.to_string())
        .map(|e| e.connect_timeout(Duration::from_secs(5)).tcp_nodelay(true))
        .map_err(|source| ClientError::Endpoint { endpoint: url.to_string(), source })
}

impl CurriculumClient {
    /// Connects now; fails if the server cannot be reached.
    pub async fn connect(url: impl Into<String>) -> Result<Self, ClientError> {
        let url = url.into();
        let channel = endpoint(&url)?.connect().await.map_err(|source| ClientError::Connect { endpoint: url, source })?;
        Ok(Self::from_channel(channel))
    }

    /// Connects on first use (and reconnects after failures) instead of now.
    pub fn connect_lazy(url: &str) -> Result<Self, ClientError> {
        Ok(Self::from_channel(endpoint(url)?.connect_lazy()))
    }

    fn from_channel(channel: Channel) -> Self {
        CurriculumClient {
            inner: RawClient::new(channel)
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
        }
    }

    pub async fn create_curriculum(&self, req: pb::CreateCurriculumRequest) -> Result<pb::CurriculumInfo, ClientError> {
        Ok(self.inner.clone().create_curriculum(req).await?.into_inner())
    }

    pub async fn get_curriculum(&self, name: &str) -> Result<pb::CurriculumInfo, ClientError> {
        Ok(self.inner.clone().get_curriculum(pb::GetCurriculumRequest { name: name.to_string() }).await?.into_inner())
    }

    pub async fn list_curricula(&self) -> Result<Vec<pb::CurriculumInfo>, ClientError> {
        Ok(self.inner.clone().list_curricula(pb::ListCurriculaRequest {}).await?.into_inner().curricula)
    }

    pub async fn delete_curriculum(&self, name: &str) -> Result<(), ClientError> {
        self.inner.clone().delete_curriculum(pb::DeleteCurriculumRequest { name: name.to_string() }).await?;
        Ok(())
    }

    pub async fn sample_scenarios(
        &self,
        curriculum: &str,
        worker_id: &str,
        count: u32,
    ) -> Result<pb::SampleScenariosResponse, ClientError> {
        let req = pb::SampleScenariosRequest { curriculum: curriculum.to_string(), worker_id: worker_id.to_string(), count };
        Ok(self.inner.clone().sample_scenarios(req).await?.into_inner())
    }

    /// Sends `summaries` as one `ReportEpisodes` stream, as given (no seq assignment;
    /// [`Reporter`] does that for workers).
    pub async fn report_episodes(&self, summaries: Vec<pb::EpisodeSummary>) -> Result<pb::ReportEpisodesResponse, ClientError> {
        Ok(self.inner.clone().report_episodes(tokio_stream::iter(summaries)).await?.into_inner())
    }

    pub async fn buffer_state(&self, curriculum: &str, top_k: u32, include_distribution: bool) -> Result<pb::BufferState, ClientError> {
        let req = pb::GetBufferStateRequest { curriculum: curriculum.to_string(), top_k, include_distribution };
        Ok(self.inner.clone().get_buffer_state(req).await?.into_inner())
    }
}
