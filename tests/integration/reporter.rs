use std::time::Duration;

use cl4ad_client::{pb, Reporter, ReporterConfig};
use cl4ad_server::ServerConfig;
use cl4ad_tests::{plr_request, summary};

/// The reporter starts while no server listens, keeps summaries, and delivers
/// them exactly once after the server comes up on that address.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reporter_retries_until_the_server_is_up_and_delivers_once() {
    let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = probe.local_addr().unwrap();
    drop(probe);
    let endpoint = format!("http://{addr}");
    let mut cfg = ReporterConfig::new(endpoint.clone(), "rep-w");
    cfg.batch_size = 7;
    cfg.flush_interval = Duration::from_millis(20);
    cfg.initial_backoff = Duration::from_millis(20);
    cfg.max_backoff = Duration::from_millis(100);
    let reporter = Reporter::spawn(cfg);
    for i in 0..30u32 {
        reporter.report(summary("rep", "", 0, i % 10, 0, 1, 0.5));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let waiting = reporter.stats();
    assert_eq!(waiting.acknowledged, 0);
    assert_eq!(waiting.pending, 30);
    assert!(waiting.retries >= 1 && waiting.last_error.is_some(), "{waiting:?}");

    let grpc = tokio::net::TcpListener::bind(addr).await.unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(cl4ad_server::run(grpc, None, ServerConfig::default(), async {
        stopped.await.ok();
    }));
    let client = cl4ad_client::CurriculumClient::connect(endpoint).await.unwrap();
    client.create_curriculum(plr_request("rep", 10, pb::Utility::Maxmc)).await.unwrap();
    tokio::time::timeout(Duration::from_secs(20), reporter.flush()).await.expect("flush completes once the server is up");
    let stats = reporter.stats();
    assert_eq!(stats.acknowledged, 30);
    assert_eq!(stats.applied, 30, "{stats:?}");
    assert_eq!(stats.pending, 0);
    // More after the outage, then a clean shutdown flushes them.
    for i in 0..5u32 {
        reporter.report(summary("rep", "", 0, i, 0, 1, 0.25));
    }
    let end = reporter.shutdown().await;
    assert_eq!((end.applied, end.dropped, end.pending), (35, 0, 0));
    let info = client.get_curriculum("rep").await.unwrap();
    assert_eq!((info.episodes_applied, info.episodes_duplicated), (35, 0));
    stop.send(()).ok();
    server.await.unwrap().unwrap();
}
