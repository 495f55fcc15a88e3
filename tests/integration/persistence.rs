use cl4ad_client::pb;
use cl4ad_server::ServerConfig;
use cl4ad_tests::{plr_request, summary, TestServer};

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cl4ad-test-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn state_survives_a_restart_on_the_same_data_dir() {
    let dir = temp_dir("persist");
    let config = ServerConfig { data_dir: Some(dir.clone()), snapshot_interval_secs: 60.0, ..Default::default() };
    let t = TestServer::start_with(config.clone()).await;
    t.client.create_curriculum(plr_request("keep", 100, pb::Utility::Maxmc)).await.unwrap();
    let mut seq = 0;
    for _ in 0..3 {
        let s = t.client.sample_scenarios("keep", "w", 20).await.unwrap();
        let batch: Vec<_> = s
            .scenario_ids
            .iter()
            .map(|&id| {
                seq += 1;
                summary("keep", "w", seq, id, s.sampling_iteration, 2, (id % 9) as f32)
            })
            .collect();
        t.client.report_episodes(batch).await.unwrap();
    }
    let before = t.client.buffer_state("keep", 10, true).await.unwrap();
    let info_before = t.client.get_curriculum("keep").await.unwrap();
    t.server.shutdown().await.unwrap(); // final snapshot on graceful stop

    let t2 = TestServer::start_with(config).await;
    assert_eq!(t2.client.buffer_state("keep", 10, true).await.unwrap(), before);
    assert_eq!(t2.client.get_curriculum("keep").await.unwrap(), info_before);
    // De-duplication state survived too: re-sending seq 1 is a duplicate.
    let r = t2.client.report_episodes(vec![summary("keep", "w", 1, 0, 1, 2, 1.0)]).await.unwrap();
    assert_eq!((r.applied, r.duplicated), (0, 1));
    // Deleting removes the snapshot: a third start has nothing.
    t2.client.delete_curriculum("keep").await.unwrap();
    t2.server.shutdown().await.unwrap();
    let t3 = TestServer::start_with(ServerConfig { data_dir: Some(dir.clone()), ..Default::default() }).await;
    assert!(t3.client.list_curricula().await.unwrap().is_empty());
    t3.server.shutdown().await.unwrap();
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupt_snapshot_fails_startup_with_the_file_named() {
    let dir = temp_dir("corrupt");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("broken.cl4ad"), b"not a snapshot").unwrap();
    let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let config = ServerConfig { data_dir: Some(dir.clone()), ..Default::default() };
    let err = cl4ad_server::run(grpc, None, config, async {}).await.unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("broken.cl4ad") && msg.contains("magic"), "{msg}");
    std::fs::remove_dir_all(&dir).ok();
}
