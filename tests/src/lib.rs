//! Shared helpers of the workspace integration tests: an in-process server on
//! 127.0.0.1:0 and a plain-HTTP scrape of its `/metrics`.

use std::net::SocketAddr;

use cl4ad_client::{pb, CurriculumClient};
use cl4ad_server::{EmbeddedServer, ServerConfig};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

pub struct TestServer {
    pub server: EmbeddedServer,
    pub client: CurriculumClient,
}

impl TestServer {
    pub async fn start() -> TestServer {
        Self::start_with(ServerConfig::default()).await
    }

    pub async fn start_with(config: ServerConfig) -> TestServer {
        let server = EmbeddedServer::start(config).await.expect("server starts");
        let client = CurriculumClient::connect(server.endpoint()).await.expect("client connects");
        TestServer { server, client }
    }
}

/// GET `path` over HTTP/1.1 and return (status line, body).
pub async fn http_get(addr: SocketAddr, path: &str) -> (String, String) {
    let mut s = tokio::net::TcpStream::connect(addr).await.expect("connect metrics port");
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let text = String::from_utf8(buf).expect("utf-8 response");
    let (head, body) = text.split_once("\r\n\r\n").expect("HTTP response has a header block");
    (head.lines().next().unwrap_or_default().to_string(), body.to_string())
}

/// The value of the first Prometheus sample whose line starts with `series`
/// (metric name plus label block, exactly as rendered).
pub fn metric_value(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(series).and_then(|rest| rest.strip_prefix(' ')).and_then(|v| v.trim().parse().ok()))
}

/// A PLR curriculum request with a given utility and N.
pub fn plr_request(name: &str, n: u32, utility: pb::Utility) -> pb::CreateCurriculumRequest {
    pb::CreateCurriculumRequest {
        name: name.to_string(),
        num_scenarios: n,
        config: Some(pb::CurriculumConfig { utilities: vec![utility as i32], ..Default::default() }),
        attributes: vec![],
        if_not_exists: false,
    }
}

/// A valid summary for `agents` agents with every float set to `x`.
pub fn summary(curriculum: &str, worker: &str, seq: u64, scenario_id: u32, iteration: u64, agents: usize, x: f32) -> pb::EpisodeSummary {
    pb::EpisodeSummary {
        curriculum: curriculum.to_string(),
        worker_id: worker.to_string(),
        seq,
        scenario_id,
        sampling_iteration: iteration,
        policy_version: 1,
        steps: 91,
        discounted_return: vec![x; agents],
        mean_value: vec![x; agents],
        mean_abs_gae: vec![x.abs(); agents],
        mean_pos_gae: vec![x.max(0.0); agents],
        goal_reached: vec![true; agents],
        collided: vec![false; agents],
        offroad: vec![false; agents],
        ade: vec![x.abs(); agents],
        act_mae: vec![x.clamp(0.0, 1.0); agents],
    }
}
