use cl4ad_client::pb;
use cl4ad_tests::{plr_request, TestServer};
use tonic::Code;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn create_get_list_delete_round_trip() {
    let t = TestServer::start().await;
    let info = t.client.create_curriculum(plr_request("life-a", 100, pb::Utility::Pvl)).await.unwrap();
    assert_eq!(info.num_scenarios, 100);
    let cfg = info.config.unwrap();
    // Every default is filled in and echoed.
    assert_eq!(cfg.replay_rate, Some(0.5));
    assert_eq!(cfg.staleness_coef, Some(0.3));
    assert_eq!(cfg.temperature, Some(2.0));
    assert_eq!(cfg.buffer_max, Some(100));
    assert_eq!(cfg.score_ema, Some(1.0));
    assert_eq!(cfg.strategy, pb::Strategy::Plr as i32);
    assert_eq!(cfg.utilities, vec![pb::Utility::Pvl as i32]);
    t.client.create_curriculum(plr_request("life-b", 5, pb::Utility::Maxmc)).await.unwrap();
    let names: Vec<String> = t.client.list_curricula().await.unwrap().into_iter().map(|i| i.name).collect();
    assert_eq!(names, vec!["life-a", "life-b"]);
    assert_eq!(t.client.get_curriculum("life-b").await.unwrap().num_scenarios, 5);
    t.client.delete_curriculum("life-a").await.unwrap();
    assert_eq!(t.client.get_curriculum("life-a").await.unwrap_err().code(), Some(Code::NotFound));
    assert_eq!(t.client.list_curricula().await.unwrap().len(), 1);
    t.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn if_not_exists_lets_jobs_share_and_conflicts_are_refused() {
    let t = TestServer::start().await;
    let req = plr_request("shared", 50, pb::Utility::Maxmc);
    t.client.create_curriculum(req.clone()).await.unwrap();
    t.client.sample_scenarios("shared", "job-a", 3).await.unwrap();
    let again = t.client.create_curriculum(pb::CreateCurriculumRequest { if_not_exists: true, ..req.clone() }).await.unwrap();
    assert_eq!(again.sampling_iteration, 1, "the existing curriculum is returned, not reset");
    let dup = t.client.create_curriculum(req.clone()).await.unwrap_err();
    assert_eq!(dup.code(), Some(Code::AlreadyExists));
    let other = pb::CreateCurriculumRequest { num_scenarios: 51, if_not_exists: true, ..req };
    assert_eq!(t.client.create_curriculum(other).await.unwrap_err().code(), Some(Code::AlreadyExists));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_service_reports_serving() {
    let t = TestServer::start().await;
    let channel = tonic::transport::Endpoint::from_shared(t.server.endpoint()).unwrap().connect().await.unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let resp = health
        .check(tonic_health::pb::HealthCheckRequest { service: "cl4ad.v1.Curriculum".into() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(resp.status(), tonic_health::pb::health_check_response::ServingStatus::Serving);
}
