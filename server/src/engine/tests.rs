//! Engine tests: closed forms of P_score / P_stale / P_replay on small buffers, a
//! property test of the empirical replay frequencies, and the edge cases of SPEC §2.

use super::*;
use proptest::prelude::{any, prop_assert, prop_assert_eq, prop_oneof, proptest, Just, ProptestConfig};

/// Owned per-agent arrays for building `EpisodeView`s in tests.
#[derive(Clone, Debug)]
struct Ep {
    id: u32,
    ret: Vec<f32>,
    val: Vec<f32>,
    abs: Vec<f32>,
    pos: Vec<f32>,
    goal: Vec<bool>,
    col: Vec<bool>,
    off: Vec<bool>,
    ade: Vec<f32>,
    mae: Vec<f32>,
}

impl Ep {
    /// A one-agent episode whose `gc_ade` score is `score`.
    fn with_ade(id: u32, score: f64) -> Ep {
        Ep {
            id,
            ret: vec![0.0],
            val: vec![0.0],
            abs: vec![0.0],
            pos: vec![0.0],
            goal: vec![false],
            col: vec![false],
            off: vec![false],
            ade: vec![score as f32],
            mae: vec![0.0],
        }
    }
    fn view(&self) -> EpisodeView<'_> {
        EpisodeView {
            scenario_id: self.id,
            discounted_return: &self.ret,
            mean_value: &self.val,
            mean_abs_gae: &self.abs,
            mean_pos_gae: &self.pos,
            goal_reached: &self.goal,
            collided: &self.col,
            offroad: &self.off,
            ade: &self.ade,
            act_mae: &self.mae,
        }
    }
}

fn cfg(replay_rate: f64, staleness_coef: f64, temperature: f64) -> CurriculumConfig {
    CurriculumConfig {
        utilities: vec![Utility::GcAde],
        replay_rate,
        staleness_coef,
        temperature,
        ..Default::default()
    }
}

/// An engine after one sample call (l = 1) that drew all N scenarios as new, with
/// one pending `gc_ade` report per scenario carrying `scores` (folded at the next call).
fn scored_engine(scores: &[f64], config: CurriculumConfig) -> Engine {
    let n = scores.len() as u32;
    let mut e = Engine::new(n, config, None).unwrap();
    let mut s = Sample::default();
    e.sample(n, &mut s).unwrap(); // buffer empty → all N new, without replacement
    let mut ids = s.scenario_ids.clone();
    ids.sort_unstable();
    assert_eq!(ids, (0..n).collect::<Vec<_>>(), "first call must draw every unseen scenario once");
    for (i, &sc) in scores.iter().enumerate() {
        e.report(&Ep::with_ade(i as u32, sc).view()).unwrap();
    }
    e
}

fn sample(e: &mut Engine, count: u32) -> Sample {
    let mut s = Sample::default();
    e.sample(count, &mut s).unwrap();
    s
}

fn p_of(dist: &[ScoredEntry], id: u32) -> f64 {
    dist.iter().find(|x| x.scenario_id == id).map(|x| x.p_replay).unwrap_or(0.0)
}

fn close(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} vs {b} (tol {tol})");
}

#[test]
fn p_score_closed_form_with_temperature() {
    // ids 0..3 with scores → ranks: id1 (0.9) = 1, id3 (0.7) = 2, id0 (0.5) = 3, id2 (0.1) = 4.
    let mut e = scored_engine(&[0.5, 0.9, 0.1, 0.7], cfg(1.0, 0.0, 0.5));
    sample(&mut e, 1); // folds the scores
    let d = e.replay_distribution();
    let order: Vec<u32> = d.iter().map(|x| x.scenario_id).collect();
    assert_eq!(order, vec![1, 3, 0, 2]);
    // β = 0.5 → weight rank^-2: 1, 1/4, 1/9, 1/16.
    let w = [1.0, 0.25, 1.0 / 9.0, 1.0 / 16.0];
    let z: f64 = w.iter().sum();
    for (r, x) in d.iter().enumerate() {
        close(x.p_replay, w[r] / z, 1e-12);
        assert_eq!(x.rank, r as u32 + 1);
    }
}

#[test]
fn p_stale_closed_form_and_mixture() {
    let mut e = scored_engine(&[3.0, 2.0, 1.0], cfg(1.0, 1.0, 2.0));
    // Call 2 folds and replays one scenario; call 3 another. Then l_i differ.
    let s2 = sample(&mut e, 1).scenario_ids[0];
    let s3 = sample(&mut e, 1).scenario_ids[0];
    let l_next = e.iteration() + 1; // 4
    let li = |id: u32| -> u64 {
        if id == s3 {
            3
        } else if id == s2 {
            2
        } else {
            1
        }
    };
    let d = e.replay_distribution();
    let total: u64 = (0..3).map(|id| l_next - li(id)).sum();
    for id in 0..3 {
        close(p_of(&d, id), (l_next - li(id)) as f64 / total as f64, 1e-12);
        assert_eq!(d.iter().find(|x| x.scenario_id == id).unwrap().last_sampled, li(id));
    }
    // Mixture with ρ = 0.3 on the same history.
    let mut m = scored_engine(&[3.0, 2.0, 1.0], cfg(1.0, 0.3, 2.0));
    let m2 = sample(&mut m, 1).scenario_ids[0];
    let m3 = sample(&mut m, 1).scenario_ids[0];
    let lm = |id: u32| -> u64 {
        if id == m3 {
            3
        } else if id == m2 {
            2
        } else {
            1
        }
    };
    let dm = m.replay_distribution();
    let w: Vec<f64> = (1..=3).map(|r: i32| (r as f64).powf(-0.5)).collect();
    let z: f64 = w.iter().sum();
    let st: u64 = (0..3).map(|id| 4 - lm(id)).sum();
    for id in 0..3u32 {
        let rank = id as usize; // scores 3, 2, 1 → id 0 is rank 1
        let expect = 0.7 * w[rank] / z + 0.3 * (4 - lm(id)) as f64 / st as f64;
        close(p_of(&dm, id), expect, 1e-12);
    }
    close(dm.iter().map(|x| x.p_replay).sum(), 1.0, 1e-12);
}

#[test]
fn all_equal_staleness_is_uniform_and_ties_break_by_id() {
    let mut e = scored_engine(&[1.0, 1.0, 1.0, 1.0], cfg(1.0, 1.0, 2.0));
    sample(&mut e, 1);
    assert_eq!(e.buffer_size(), 4);
    let order: Vec<u32> = e.replay_distribution().iter().map(|x| x.scenario_id).collect();
    assert_eq!(order, vec![0, 1, 2, 3], "equal scores rank by id ascending");
    // All sampled at l = 1 and folded without another draw: staleness is equal.
    let mut f = scored_engine(&[5.0, 5.0, 5.0], cfg(1.0, 1.0, 2.0));
    f.fold_pending();
    for x in f.replay_distribution() {
        close(x.p_replay, 1.0 / 3.0, 1e-12);
    }
}

#[test]
fn empty_buffer_draws_new_without_replacement_then_falls_back_to_uniform() {
    let mut e = Engine::new(5, cfg(1.0, 0.3, 2.0), None).unwrap();
    let s = sample(&mut e, 8);
    let mut new: Vec<u32> = s.scenario_ids[..5].to_vec();
    new.sort_unstable();
    assert_eq!(new, vec![0, 1, 2, 3, 4], "all unseen first, each once");
    assert!(s.replayed.iter().all(|r| !r));
    assert_eq!(e.unseen_count(), 0);
    assert_eq!(e.in_flight_count(), 5);
    assert!(s.scenario_ids[5..].iter().all(|&id| id < 5));
    assert!(e.replay_distribution().is_empty());
}

#[test]
fn in_flight_is_not_offered_again_and_expires() {
    // replay_rate 1: once something is scored every draw is a replay, so an expired
    // scenario stays visible as unseen.
    let config = CurriculumConfig { in_flight_ttl: 2, ..cfg(1.0, 0.3, 2.0) };
    let mut e = Engine::new(4, config, None).unwrap();
    let first = sample(&mut e, 2).scenario_ids; // l = 1
    let second = sample(&mut e, 2).scenario_ids; // l = 2: the other two
    let mut all: Vec<u32> = first.iter().chain(second.iter()).copied().collect();
    all.sort_unstable();
    assert_eq!(all, vec![0, 1, 2, 3]);
    assert_eq!(e.in_flight_count(), 4);
    // Report one of the first two: it becomes scored at the next call.
    e.report(&Ep::with_ade(first[0], 1.0).view()).unwrap();
    sample(&mut e, 1); // l = 3: first[1] (sampled at 1) is 2 iterations old: not expired yet
    assert_eq!(e.status(first[0]), Status::Scored);
    assert_eq!(e.status(first[1]), Status::InFlight);
    let s4 = sample(&mut e, 1); // l = 4: 3 iterations without report > ttl 2 → unseen
    assert_eq!(s4.scenario_ids, vec![first[0]]);
    assert_eq!(e.status(first[1]), Status::Unseen);
    assert_eq!(e.status(second[0]), Status::InFlight, "sampled at l = 2, only 2 iterations old");
    // A late report for an expired scenario is still accepted and scores it.
    e.report(&Ep::with_ade(first[1], 2.0).view()).unwrap();
    sample(&mut e, 1);
    assert_eq!(e.status(first[1]), Status::Scored);
    assert_eq!(e.score(first[1]), Some(2.0));
}

#[test]
fn eviction_keeps_the_best_buffer_max() {
    let config = CurriculumConfig { buffer_max: 2, ..cfg(1.0, 0.0, 2.0) };
    let mut e = scored_engine(&[1.0, 4.0, 2.0, 3.0], config);
    let s = sample(&mut e, 1000);
    assert_eq!(e.buffer_size(), 2);
    assert_eq!(e.status(1), Status::Scored);
    assert_eq!(e.status(3), Status::Scored);
    assert_eq!(e.status(0), Status::Unseen);
    assert_eq!(e.status(2), Status::Unseen);
    assert!(s.scenario_ids.iter().all(|&id| id == 1 || id == 3), "replays only from the kept buffer");
}

#[test]
fn score_moving_average_folds_mean_of_pending() {
    let config = CurriculumConfig { score_ema: 0.5, ..cfg(1.0, 0.0, 2.0) };
    let mut e = scored_engine(&[1.0, 0.0], config);
    sample(&mut e, 1);
    assert_eq!(e.score(0), Some(1.0), "first score enters as is");
    e.report(&Ep::with_ade(0, 3.0).view()).unwrap();
    e.report(&Ep::with_ade(0, 5.0).view()).unwrap(); // mean of pending = 4
    assert_eq!(e.pending_count(), 1);
    sample(&mut e, 1);
    assert_eq!(e.score(0), Some(0.5 * 1.0 + 0.5 * 4.0));
    assert_eq!(e.pending_count(), 0);
}

#[test]
fn combined_utilities_rank_by_mean_rank() {
    let config = CurriculumConfig { utilities: vec![Utility::GcAde, Utility::ActMae], ..cfg(1.0, 0.0, 2.0) };
    let mut e = Engine::new(3, config, None).unwrap();
    sample(&mut e, 3);
    // gc_ade ranks: id0 > id1 > id2; act_mae ranks: id2 > id0 > id1.
    // Mean ranks: id0 (1+2)/2 = 1.5, id1 (2+3)/2 = 2.5, id2 (3+1)/2 = 2.
    for (id, ade, mae) in [(0u32, 3.0f32, 0.5f32), (1, 2.0, 0.1), (2, 1.0, 0.9)] {
        let mut ep = Ep::with_ade(id, ade as f64);
        ep.mae = vec![mae];
        e.report(&ep.view()).unwrap();
    }
    sample(&mut e, 1);
    let order: Vec<u32> = e.replay_distribution().iter().map(|x| x.scenario_id).collect();
    assert_eq!(order, vec![0, 2, 1]);
    assert_eq!(e.score(2), Some(-2.0));
}

#[test]
fn domain_randomization_is_uniform_with_replacement() {
    let config = CurriculumConfig { strategy: Strategy::DomainRandomization, ..Default::default() };
    let mut e = Engine::new(10, config, None).unwrap();
    let s = sample(&mut e, 50_000);
    let mut counts = [0u32; 10];
    for id in s.scenario_ids {
        counts[id as usize] += 1;
    }
    for c in counts {
        assert!((4_600..5_400).contains(&c), "count {c} far from 5000");
    }
}

#[test]
fn heuristic_orders_by_attribute_with_rank_weights() {
    let attrs: Vec<ScenarioAttributes> = [3u32, 10, 1, 7]
        .iter()
        .map(|&c| ScenarioAttributes { controlled_agents: c, ..Default::default() })
        .collect();
    let config = CurriculumConfig { strategy: Strategy::Heuristic, heuristic: Some(Heuristic::Dense), temperature: 1.0, ..Default::default() };
    let mut e = Engine::new(4, config.clone(), Some(attrs.clone())).unwrap();
    let d = e.replay_distribution();
    assert_eq!(d.iter().map(|x| x.scenario_id).collect::<Vec<_>>(), vec![1, 3, 0, 2]);
    let z = 1.0 + 0.5 + 1.0 / 3.0 + 0.25;
    close(d[0].p_replay, 1.0 / z, 1e-12);
    close(d[3].p_replay, 0.25 / z, 1e-12);
    let s = sample(&mut e, 40_000);
    let f1 = s.scenario_ids.iter().filter(|&&x| x == 1).count() as f64 / 40_000.0;
    close(f1, 1.0 / z, 0.01);
    let sparse = CurriculumConfig { heuristic: Some(Heuristic::Sparse), ..config };
    let e2 = Engine::new(4, sparse, Some(attrs)).unwrap();
    assert_eq!(e2.replay_distribution().iter().map(|x| x.scenario_id).collect::<Vec<_>>(), vec![2, 0, 3, 1]);
}

#[test]
fn per_world_replay_decision_mixes_new_and_replayed() {
    let config = CurriculumConfig { replay_decision: ReplayDecision::PerWorld, ..cfg(0.5, 0.3, 2.0) };
    let mut e = Engine::new(100_000, config, None).unwrap();
    sample(&mut e, 10);
    for id in 0..100_000u32 {
        if e.status(id) == Status::InFlight {
            e.report(&Ep::with_ade(id, 1.0).view()).unwrap();
        }
    }
    let s = sample(&mut e, 20_000);
    let replayed = s.replayed.iter().filter(|&&r| r).count() as f64 / 20_000.0;
    close(replayed, 0.5, 0.02);
    // per_call: the whole call is one decision.
    let mut c = Engine::new(1000, cfg(0.5, 0.3, 2.0), None).unwrap();
    sample(&mut c, 10);
    for id in 0..1000u32 {
        if c.status(id) == Status::InFlight {
            c.report(&Ep::with_ade(id, 1.0).view()).unwrap();
        }
    }
    for _ in 0..20 {
        let s = sample(&mut c, 50);
        assert!(s.replayed.iter().all(|&r| r == s.replayed[0]), "per_call mixes decisions: {:?}", s.replayed);
    }
}

#[test]
fn same_seed_same_samples_and_snapshot_restore_continues_exactly() {
    let run = |seed: u64| {
        let mut e = Engine::new(50, CurriculumConfig { seed, utilities: vec![Utility::Maxmc], ..Default::default() }, None).unwrap();
        let mut out = Vec::new();
        for round in 0..6u32 {
            let s = sample(&mut e, 7);
            for &id in &s.scenario_ids {
                let mut ep = Ep::with_ade(id, 0.0);
                ep.ret = vec![(id % 5) as f32 + round as f32 * 0.1];
                e.report(&ep.view()).unwrap();
            }
            out.push(s.scenario_ids);
        }
        (e, out)
    };
    let (mut a, sa) = run(42);
    let (_, sb) = run(42);
    let (_, sc) = run(43);
    assert_eq!(sa, sb);
    assert_ne!(sa, sc);
    // Snapshot through the on-disk encoding and continue both.
    let bytes = postcard::to_stdvec(&a.snapshot()).unwrap();
    let mut b = Engine::restore(postcard::from_bytes(&bytes).unwrap()).unwrap();
    assert_eq!(b.snapshot(), a.snapshot());
    for _ in 0..5 {
        assert_eq!(sample(&mut a, 9), sample(&mut b, 9));
    }
}

#[test]
fn report_rejects_bad_episodes_naming_the_field() {
    let mut e = Engine::new(3, cfg(1.0, 0.3, 2.0), None).unwrap();
    let mut bad = Ep::with_ade(3, 0.0);
    assert!(matches!(e.report(&bad.view()), Err(EngineError::InvalidArgument { field, .. }) if field == "scenario_id"));
    bad.id = 0;
    bad.val = vec![f32::NAN];
    assert!(matches!(e.report(&bad.view()), Err(EngineError::InvalidArgument { field, .. }) if field == "mean_value[0]"));
    bad.val = vec![0.0, 1.0];
    assert!(matches!(e.report(&bad.view()), Err(EngineError::InvalidArgument { field, .. }) if field == "mean_value"));
    bad.val = vec![0.0];
    bad.mae = vec![1.5];
    assert!(matches!(e.report(&bad.view()), Err(EngineError::InvalidArgument { field, .. }) if field == "act_mae[0]"));
    assert_eq!(e.pending_count(), 0, "nothing of a rejected report is applied");
    assert!(matches!(e.sample(0, &mut Sample::default()), Err(EngineError::InvalidArgument { field, .. }) if field == "count"));
    assert_eq!(e.iteration(), 0, "a rejected sample call does not advance l");
}

#[test]
fn score_quantiles_select_by_rank() {
    let mut e = scored_engine(&[5.0, 1.0, 3.0, 2.0, 4.0], cfg(1.0, 0.3, 2.0));
    assert_eq!(e.score_quantiles(&[0.5]), None, "nothing folded yet");
    sample(&mut e, 1);
    assert_eq!(e.score_quantiles(&[0.0, 0.5, 1.0]).unwrap(), vec![1.0, 3.0, 5.0]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The empirical frequency of 100k replay draws matches the closed-form
    /// P_replay within 4.5 binomial standard deviations (+1e-3), over random small
    /// buffers: scores with ties, temperatures, staleness coefficients and
    /// staleness histories.
    #[test]
    fn empirical_replay_frequencies_match_closed_form(
        scores in proptest::collection::vec(0u8..6, 2..9),
        rho in prop_oneof![Just(0.0), Just(1.0), 0.0f64..1.0],
        beta in 0.1f64..4.0,
        history in proptest::collection::vec(1u32..3, 0..4),
        seed in any::<u64>(),
    ) {
        let scores: Vec<f64> = scores.into_iter().map(|s| s as f64 * 0.5).collect();
        let config = CurriculumConfig { seed, ..cfg(1.0, rho, beta) };
        let mut e = scored_engine(&scores, config);
        for c in history {
            sample(&mut e, c);
        }
        e.fold_pending();
        let dist = e.replay_distribution();
        prop_assert_eq!(dist.len(), scores.len());
        let total: f64 = dist.iter().map(|x| x.p_replay).sum();
        prop_assert!((total - 1.0).abs() < 1e-9);
        // 2 × 50k draws through the real sample path, each from a copy of the
        // same state with its own RNG stream (a call is capped at 65,536).
        const M: u32 = 100_000;
        let mut counts = vec![0u32; scores.len()];
        for k in 0..2u64 {
            let mut c = e.clone();
            c.rng = rng::Rng::seed_from(seed ^ (k + 1).wrapping_mul(0x9E37_79B9));
            let s = sample(&mut c, M / 2);
            prop_assert!(s.replayed.iter().all(|&r| r));
            for id in s.scenario_ids {
                counts[id as usize] += 1;
            }
        }
        for x in &dist {
            let f = counts[x.scenario_id as usize] as f64 / M as f64;
            let sd = (x.p_replay * (1.0 - x.p_replay) / M as f64).sqrt();
            prop_assert!((f - x.p_replay).abs() <= 4.5 * sd + 1e-3,
                "id {} p {} f {}", x.scenario_id, x.p_replay, f);
        }
    }
}

#[test]
fn coarse_rank_lookup_equals_a_full_binary_search() {
    let mut e = Engine::new(3000, cfg(1.0, 0.3, 0.7), None).unwrap();
    e.ensure_cdf(2999);
    let mut rng = rng::Rng::seed_from(5);
    for n in [1usize, 2, 255, 256, 257, 511, 512, 1000, 2999] {
        for _ in 0..500 {
            let u = rng.next_f64() * e.rank_cdf[n];
            let naive = e.rank_cdf[1..=n].partition_point(|&c| c <= u).min(n - 1);
            assert_eq!(e.rank_for(u, n), naive, "n {n} u {u}");
        }
        assert_eq!(e.rank_for(0.0, n), 0);
    }
}
