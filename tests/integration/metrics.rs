use cl4ad_client::pb;
use cl4ad_tests::{http_get, metric_value, plr_request, summary, TestServer};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_scrape_shows_buffer_gauges_moving() {
    let t = TestServer::start().await;
    let addr = t.server.metrics_addr();
    t.client.create_curriculum(plr_request("metrics-c", 30, pb::Utility::GcAde)).await.unwrap();
    let (status, before) = http_get(addr, "/metrics").await;
    assert!(status.contains("200"), "{status}");
    let g = |text: &str, name: &str| metric_value(text, &format!("{name}{{curriculum=\"metrics-c\"}}"));
    assert_eq!(g(&before, "cl4ad_buffer_size"), Some(0.0));
    assert_eq!(g(&before, "cl4ad_unseen"), Some(30.0));
    assert!(before.contains("# HELP cl4ad_buffer_size"), "metrics are described");
    assert!(before.contains("# TYPE cl4ad_buffer_size gauge"));

    let s = t.client.sample_scenarios("metrics-c", "w", 12).await.unwrap();
    let batch: Vec<_> = s
        .scenario_ids
        .iter()
        .enumerate()
        .map(|(i, &id)| summary("metrics-c", "w", i as u64 + 1, id, s.sampling_iteration, 1, i as f32))
        .collect();
    t.client.report_episodes(batch.clone()).await.unwrap();
    t.client.report_episodes(batch[..2].to_vec()).await.unwrap(); // duplicates
    let mut bad = batch[0].clone();
    bad.seq = 99;
    bad.ade[0] = f32::NAN;
    t.client.report_episodes(vec![bad]).await.unwrap();
    let (_, mid) = http_get(addr, "/metrics").await;
    assert_eq!(g(&mid, "cl4ad_in_flight"), Some(12.0));
    assert_eq!(g(&mid, "cl4ad_pending"), Some(12.0));
    assert_eq!(g(&mid, "cl4ad_episodes_applied_total"), Some(12.0));
    assert_eq!(g(&mid, "cl4ad_episodes_duplicated_total"), Some(2.0));
    assert_eq!(g(&mid, "cl4ad_episodes_rejected_total"), Some(1.0));

    t.client.sample_scenarios("metrics-c", "w", 4).await.unwrap();
    let (_, after) = http_get(addr, "/metrics").await;
    assert_eq!(g(&after, "cl4ad_buffer_size"), Some(12.0));
    assert_eq!(g(&after, "cl4ad_unseen"), Some(30.0 - 12.0 - g(&after, "cl4ad_in_flight").unwrap()));
    assert_eq!(g(&after, "cl4ad_sampling_iteration"), Some(2.0));
    let entropy = g(&after, "cl4ad_replay_entropy_nats").unwrap();
    assert!(entropy > 0.0 && entropy <= (12f64).ln() + 1e-9, "entropy {entropy}");
    let q1 = metric_value(&after, "cl4ad_score{curriculum=\"metrics-c\",quantile=\"1\"}").unwrap();
    let q0 = metric_value(&after, "cl4ad_score{curriculum=\"metrics-c\",quantile=\"0\"}").unwrap();
    assert_eq!((q0, q1), (0.0, 11.0));
    assert!(after.contains("cl4ad_sample_latency_seconds_bucket{curriculum=\"metrics-c\""), "latency histogram present");
    let count = metric_value(&after, "cl4ad_sample_latency_seconds_count{curriculum=\"metrics-c\"}").unwrap();
    assert_eq!(count, 2.0);

    let (status, body) = http_get(addr, "/health").await;
    assert!(status.contains("200") && body.contains("OK"));
    let (status, _) = http_get(addr, "/nope").await;
    assert!(status.contains("404"));
}
