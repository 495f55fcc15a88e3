use cl4ad_client::pb;
use cl4ad_tests::{plr_request, summary, TestServer};
use tonic::Code;

fn assert_invalid(err: cl4ad_client::ClientError, field: &str) {
    assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
    assert!(err.to_string().contains(field), "error {err:?} should name {field}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_create_requests_name_the_field() {
    let t = TestServer::start().await;
    let base = plr_request("ok-name", 10, pb::Utility::Maxmc);
    let with = |f: &dyn Fn(&mut pb::CurriculumConfig)| {
        let mut r = base.clone();
        f(r.config.as_mut().unwrap());
        r
    };
    let cases: Vec<(pb::CreateCurriculumRequest, &str)> = vec![
        (with(&|c| c.replay_rate = Some(f64::NAN)), "config.replay_rate"),
        (with(&|c| c.replay_rate = Some(2.0)), "config.replay_rate"),
        (with(&|c| c.staleness_coef = Some(-1.0)), "config.staleness_coef"),
        (with(&|c| c.temperature = Some(0.0)), "config.temperature"),
        (with(&|c| c.temperature = Some(f64::INFINITY)), "config.temperature"),
        (with(&|c| c.score_ema = Some(1.5)), "config.score_ema"),
        (with(&|c| c.buffer_max = Some(11)), "config.buffer_max"),
        (with(&|c| c.in_flight_ttl = Some(0)), "config.in_flight_ttl"),
        (with(&|c| c.strategy = 99), "config.strategy"),
        (with(&|c| c.utilities = vec![42]), "config.utilities[0]"),
        (with(&|c| c.strategy = pb::Strategy::Heuristic as i32), "config.heuristic"),
        (pb::CreateCurriculumRequest { num_scenarios: 0, ..base.clone() }, "num_scenarios"),
        (pb::CreateCurriculumRequest { name: "".into(), ..base.clone() }, "name"),
        (pb::CreateCurriculumRequest { name: "a/b".into(), ..base.clone() }, "name"),
        (
            pb::CreateCurriculumRequest { attributes: vec![pb::ScenarioAttributes::default(); 3], ..base.clone() },
            "attributes",
        ),
        (
            pb::CreateCurriculumRequest {
                attributes: vec![pb::ScenarioAttributes { mean_speed: f64::NAN, ..Default::default() }; 10],
                ..base.clone()
            },
            "attributes[0].mean_speed",
        ),
    ];
    for (req, field) in cases {
        assert_invalid(t.client.create_curriculum(req).await.unwrap_err(), field);
    }
    assert!(t.client.list_curricula().await.unwrap().is_empty(), "no bad request created anything");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_curriculum_is_not_found_everywhere() {
    let t = TestServer::start().await;
    assert_eq!(t.client.get_curriculum("nope").await.unwrap_err().code(), Some(Code::NotFound));
    assert_eq!(t.client.delete_curriculum("nope").await.unwrap_err().code(), Some(Code::NotFound));
    assert_eq!(t.client.sample_scenarios("nope", "w", 1).await.unwrap_err().code(), Some(Code::NotFound));
    assert_eq!(t.client.buffer_state("nope", 0, false).await.unwrap_err().code(), Some(Code::NotFound));
    let resp = t.client.report_episodes(vec![summary("nope", "w", 1, 0, 0, 1, 0.5)]).await.unwrap();
    assert_eq!(resp.rejected, 1);
    assert_eq!(resp.rejections[0].code, "NOT_FOUND");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_sample_and_state_requests() {
    let t = TestServer::start().await;
    t.client.create_curriculum(plr_request("c", 10, pb::Utility::Maxmc)).await.unwrap();
    assert_invalid(t.client.sample_scenarios("c", "w", 0).await.unwrap_err(), "count");
    assert_invalid(t.client.sample_scenarios("c", "w", 70_000).await.unwrap_err(), "count");
    assert_invalid(t.client.buffer_state("c", 10_001, false).await.unwrap_err(), "top_k");
    assert_eq!(t.client.get_curriculum("c").await.unwrap().sampling_iteration, 0, "a refused call changes nothing");
}

/// Each bad summary is rejected on its own, naming the field; the good ones in
/// the same stream are applied.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_summaries_are_rejected_one_by_one_and_nothing_accepted_is_lost() {
    let t = TestServer::start().await;
    t.client.create_curriculum(plr_request("r", 10, pb::Utility::Amgae)).await.unwrap();
    let it = t.client.sample_scenarios("r", "w", 10).await.unwrap().sampling_iteration;
    let good = |seq: u64, id: u32| summary("r", "w", seq, id, it, 2, 0.5);
    let mut nan = good(2, 1);
    nan.mean_value[1] = f32::NAN;
    let mut inf = good(3, 1);
    inf.discounted_return[0] = f32::INFINITY;
    let mut out_of_range = good(4, 1);
    out_of_range.scenario_id = 10;
    let mut mismatched = good(5, 1);
    mismatched.ade.push(1.0);
    let mut empty = good(6, 1);
    for v in [&mut empty.discounted_return, &mut empty.mean_value, &mut empty.mean_abs_gae, &mut empty.mean_pos_gae, &mut empty.ade, &mut empty.act_mae] {
        v.clear();
    }
    empty.goal_reached.clear();
    empty.collided.clear();
    empty.offroad.clear();
    let mut too_many = good(7, 1);
    too_many = summary("r", "w", too_many.seq, 1, it, 65, 0.5);
    let mut ahead = good(8, 1);
    ahead.sampling_iteration = it + 5;
    let mut no_worker = good(9, 1);
    no_worker.worker_id.clear();
    let mut neg_gae = good(10, 1);
    neg_gae.mean_abs_gae[0] = -1.0;
    let stream = vec![good(1, 0), nan, inf, out_of_range, mismatched, empty, too_many, ahead, no_worker, neg_gae, good(11, 2)];
    let resp = t.client.report_episodes(stream).await.unwrap();
    assert_eq!(resp.applied, 2);
    assert_eq!(resp.rejected, 9);
    let msgs: Vec<&str> = resp.rejections.iter().map(|r| r.message.as_str()).collect();
    let expect = [
        "mean_value[1]",
        "discounted_return[0]",
        "scenario_id",
        "ade",
        "discounted_return",
        "discounted_return",
        "sampling_iteration",
        "worker_id",
        "mean_abs_gae[0]",
    ];
    for (m, field) in msgs.iter().zip(expect) {
        assert!(m.starts_with(field), "rejection {m:?} should name {field}");
    }
    assert!(resp.rejections.iter().all(|r| r.code == "INVALID_ARGUMENT"));
    let hw: Vec<(String, u64)> = resp.high_water.iter().map(|h| (h.worker_id.clone(), h.seq)).collect();
    assert_eq!(hw, vec![("w".to_string(), 11)]);
    let info = t.client.get_curriculum("r").await.unwrap();
    assert_eq!((info.episodes_applied, info.episodes_rejected), (2, 9));
    // The two good episodes are scored at the next sample call.
    t.client.sample_scenarios("r", "w", 1).await.unwrap();
    assert_eq!(t.client.buffer_state("r", 5, false).await.unwrap().buffer_size, 2);
}
