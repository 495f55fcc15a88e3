//! The procedural dataset: determinism, coverage of families and sizes, and the
//! issue's acceptance test — replaying the logged (inverted-dynamics, grid)
//! expert actions reaches ≥ 99% of goals with no collision and no offroad.

use std::collections::BTreeMap;
use std::sync::Arc;

use cl4ad_simworker::sim::procedural::{FAMILIES, generate};
use cl4ad_simworker::sim::{BatchSim, EpisodeStats, MAX_AGENTS, SimConfig, load_scenarios};

/// Runs one episode in every world with the expert actions; returns the stats.
fn replay_expert(scenarios: Vec<Arc<cl4ad_simworker::sim::Scenario>>) -> Vec<EpisodeStats> {
    let w = scenarios.len();
    let mut sim = BatchSim::new(
        SimConfig::default(),
        scenarios
            .into_iter()
            .enumerate()
            .map(|(i, s)| (s, i as u32))
            .collect(),
    );
    let n = sim.num_slots();
    let (mut actions, mut rewards, mut dones) = (vec![0u8; n], vec![0f32; n], vec![0u8; n]);
    let mut out = Vec::new();
    let mut seen = vec![false; w];
    while seen.iter().any(|s| !s) {
        sim.expert_actions(&mut actions);
        sim.step(&actions, &mut rewards, &mut dones);
        let mut f = Vec::new();
        sim.drain_finished(&mut f);
        for e in f {
            if !seen[e.world] {
                seen[e.world] = true;
                out.push(e);
            }
        }
    }
    out
}

#[test]
fn generation_is_deterministic_per_seed_and_index() {
    for i in [0u64, 7, 123] {
        let a = generate(0, i);
        let b = generate(0, i);
        assert_eq!(a, b, "scenario {i} differs between two generations");
    }
    assert_ne!(
        generate(0, 5),
        generate(1, 5),
        "seeds must give different scenarios"
    );
    let src = load_scenarios("procedural:3").unwrap();
    assert_eq!(
        src[2],
        generate(0, 2),
        "`procedural:N` means generator seed 0"
    );
    let src = load_scenarios("procedural:2:seed=9").unwrap();
    assert_eq!(src[1], generate(9, 1));
}

#[test]
fn bad_procedural_sources_say_what_is_expected() {
    let e = load_scenarios("procedural:abc").unwrap_err().to_string();
    assert!(
        e.contains("N is not a non-negative integer") && e.contains("procedural:N:seed=S"),
        "{e}"
    );
    let e = load_scenarios("procedural:3:sed=1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown option `sed=1`"), "{e}");
}

#[test]
fn families_sizes_and_attributes_cover_the_range() {
    let mut per_family: BTreeMap<String, usize> = BTreeMap::new();
    let (mut min_agents, mut max_agents) = (usize::MAX, 0);
    let mut speeds = Vec::new();
    for i in 0..120 {
        let s = generate(3, i);
        *per_family.entry(s.attributes.family.clone()).or_default() += 1;
        let n = s.objects.len();
        assert!((1..=64).contains(&n), "{}: {n} vehicles", s.name);
        assert!(
            s.attributes.controlled_agents >= 1,
            "{}: no controlled agent",
            s.name
        );
        min_agents = min_agents.min(n);
        max_agents = max_agents.max(n);
        speeds.push(s.attributes.mean_speed);
    }
    for f in FAMILIES {
        assert!(
            per_family.get(f).copied().unwrap_or(0) >= 10,
            "family {f} under-represented: {per_family:?}"
        );
    }
    assert!(
        min_agents <= 2 && max_agents >= 30,
        "vehicle counts span only {min_agents}..{max_agents}"
    );
    let (lo, hi) = speeds
        .iter()
        .fold((f64::MAX, 0f64), |(l, h), &s| (l.min(s), h.max(s)));
    assert!(
        lo < 5.0 && hi > 9.0,
        "mean speeds span only {lo:.1}..{hi:.1} m/s"
    );
}

/// The acceptance test of the issue, on 250 scenarios (~10 s in debug).
#[test]
fn expert_replay_reaches_goals_without_collisions_or_offroad() {
    let scenarios: Vec<_> = (0..250).map(|i| Arc::new(generate(0, i))).collect();
    let names: Vec<String> = scenarios.iter().map(|s| s.name.clone()).collect();
    let stats = replay_expert(scenarios);
    let (mut agents, mut goals) = (0usize, 0usize);
    for e in &stats {
        for (k, a) in e.agents.iter().enumerate() {
            agents += 1;
            goals += a.goal_reached as usize;
            assert!(!a.collided, "{} agent {k} collided", names[e.world]);
            assert!(!a.offroad, "{} agent {k} went offroad", names[e.world]);
            // The logs were driven with grid actions, so the expert reproduces them.
            assert!(
                a.ade < 0.05,
                "{} agent {k}: ADE {} m",
                names[e.world],
                a.ade
            );
            assert!(
                a.act_mae < 1e-3,
                "{} agent {k}: Act-MAE {}",
                names[e.world],
                a.act_mae
            );
        }
    }
    let rate = goals as f64 / agents as f64;
    println!(
        "expert replay: {goals}/{agents} goals ({:.2}%) over {} scenarios",
        100.0 * rate,
        stats.len()
    );
    assert!(agents > 1000, "only {agents} agents in 250 scenarios");
    assert!(rate >= 0.99, "goal rate {rate:.4} over {agents} agents");
    assert!(stats.iter().all(|e| e.agents.len() <= MAX_AGENTS));
}
