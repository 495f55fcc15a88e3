use std::collections::HashMap;

use cl4ad_client::pb;
use cl4ad_tests::{plr_request, summary, TestServer};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resent_summaries_are_acknowledged_not_applied_twice() {
    let t = TestServer::start().await;
    t.client.create_curriculum(plr_request("dedup", 20, pb::Utility::GcAde)).await.unwrap();
    let it = t.client.sample_scenarios("dedup", "w1", 20).await.unwrap().sampling_iteration;
    let batch: Vec<pb::EpisodeSummary> = (0..5).map(|i| summary("dedup", "w1", 100 + i, i as u32, it, 1, 1.0)).collect();
    let first = t.client.report_episodes(batch.clone()).await.unwrap();
    assert_eq!((first.applied, first.duplicated), (5, 0));
    // The whole batch again (a retry after a lost ack), plus one new summary.
    let mut again = batch.clone();
    again.push(summary("dedup", "w1", 105, 5, it, 1, 1.0));
    let second = t.client.report_episodes(again).await.unwrap();
    assert_eq!((second.applied, second.duplicated), (1, 5));
    assert_eq!(second.high_water[0].seq, 105);
    // Another worker's seq space is independent.
    let other = t.client.report_episodes(vec![summary("dedup", "w2", 100, 6, it, 1, 1.0)]).await.unwrap();
    assert_eq!(other.applied, 1);
    let info = t.client.get_curriculum("dedup").await.unwrap();
    assert_eq!((info.episodes_applied, info.episodes_duplicated), (7, 5));
    t.client.sample_scenarios("dedup", "w1", 1).await.unwrap();
    let state = t.client.buffer_state("dedup", 0, true).await.unwrap();
    assert_eq!(state.buffer_size, 7);
    // gc_ade = 1.0 for each: applied once each, so every score is exactly 1.
    assert!(state.distribution.iter().all(|e| e.score == 1.0));
}

/// Several clients at once, on one shared curriculum and on separate ones: every
/// summary is counted exactly once and sampling iterations are not lost.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_clients_on_shared_and_separate_curricula() {
    let t = TestServer::start().await;
    t.client.create_curriculum(plr_request("shared", 1000, pb::Utility::Maxmc)).await.unwrap();
    for j in 0..2 {
        t.client.create_curriculum(plr_request(&format!("own-{j}"), 1000, pb::Utility::Pvl)).await.unwrap();
    }
    let mut tasks = Vec::new();
    for w in 0..6u32 {
        let client = cl4ad_client::CurriculumClient::connect(t.server.endpoint()).await.unwrap();
        let name = if w < 4 { "shared".to_string() } else { format!("own-{}", w - 4) };
        tasks.push(tokio::spawn(async move {
            let worker = format!("worker-{w}");
            let mut seq = 0;
            for _round in 0..10 {
                let s = client.sample_scenarios(&name, &worker, 16).await.unwrap();
                let batch: Vec<_> = s
                    .scenario_ids
                    .iter()
                    .map(|&id| {
                        seq += 1;
                        summary(&name, &worker, seq, id, s.sampling_iteration, 3, (id % 7) as f32 * 0.1)
                    })
                    .collect();
                let r = client.report_episodes(batch).await.unwrap();
                assert_eq!(r.applied, 16);
            }
        }));
    }
    for task in tasks {
        task.await.unwrap();
    }
    let shared = t.client.get_curriculum("shared").await.unwrap();
    assert_eq!(shared.sampling_iteration, 40);
    assert_eq!(shared.episodes_applied, 4 * 10 * 16);
    for j in 0..2 {
        let own = t.client.get_curriculum(&format!("own-{j}")).await.unwrap();
        assert_eq!((own.sampling_iteration, own.episodes_applied), (10, 160));
    }
}

/// A scripted episode stream where scenarios 0..10 of 200 always score high:
/// after a warm-up that scores everything, replays concentrate on them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scores_drive_sampling_toward_high_utility_scenarios() {
    let t = TestServer::start().await;
    let mut req = plr_request("learn", 200, pb::Utility::Pvl);
    let cfg = req.config.as_mut().unwrap();
    cfg.temperature = Some(0.3);
    cfg.replay_rate = Some(0.9);
    cfg.seed = Some(7);
    t.client.create_curriculum(req).await.unwrap();
    let utility = |id: u32| if id < 10 { 1.0 } else { 0.01 };
    let mut seq = 0u64;
    let mut hot_share = Vec::new();
    for round in 0..40 {
        let s = t.client.sample_scenarios("learn", "w", 50).await.unwrap();
        let hot = s.scenario_ids.iter().zip(&s.replayed).filter(|(id, r)| **r && **id < 10).count();
        let replays = s.replayed.iter().filter(|r| **r).count();
        if round >= 20 && replays > 0 {
            hot_share.push(hot as f64 / replays as f64);
        }
        let batch: Vec<_> = s
            .scenario_ids
            .iter()
            .map(|&id| {
                seq += 1;
                summary("learn", "w", seq, id, s.sampling_iteration, 2, utility(id))
            })
            .collect();
        t.client.report_episodes(batch).await.unwrap();
    }
    let mean_share = hot_share.iter().sum::<f64>() / hot_share.len() as f64;
    // Uniform replay would give 10/200 = 5 %; rank weights with β = 0.3 and
    // ρ = 0.3 staleness put most replay mass on the ten top-ranked scenarios.
    assert!(mean_share > 0.5, "hot share of replays {mean_share:.3} (per round: {hot_share:?})");
    let state = t.client.buffer_state("learn", 10, false).await.unwrap();
    let mut top: Vec<u32> = state.top.iter().map(|e| e.scenario_id).collect();
    top.sort_unstable();
    assert_eq!(top, (0..10).collect::<Vec<_>>());
    assert!(state.top10_share > 0.5);
    // The DR baseline on the same stream stays uniform.
    let dr = pb::CreateCurriculumRequest {
        config: Some(pb::CurriculumConfig { strategy: pb::Strategy::DomainRandomization as i32, ..Default::default() }),
        ..plr_request("dr", 200, pb::Utility::Pvl)
    };
    t.client.create_curriculum(dr).await.unwrap();
    let mut counts: HashMap<bool, usize> = HashMap::new();
    for _ in 0..20 {
        let s = t.client.sample_scenarios("dr", "w", 50).await.unwrap();
        for id in s.scenario_ids {
            *counts.entry(id < 10).or_default() += 1;
        }
    }
    let dr_share = counts[&true] as f64 / 1000.0;
    assert!(dr_share < 0.15, "DR hot share {dr_share}");
}
