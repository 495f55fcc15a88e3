//! `BatchSim` semantics: dynamics, goals and removal, per-step penalties,
//! horizon and resets, pending scenarios, buffer contracts, and determinism
//! across thread counts.

use std::sync::Arc;

use cl4ad_simworker::sim::procedural::generate;
use cl4ad_simworker::sim::{
    BatchSim, EpisodeStats, MAX_AGENTS, OBS_DIM, Object, ObjectType, Road, RoadType, Scenario,
    SimConfig, Trajectory, load_scenarios,
};

/// Action index of (accel_i, steer_i) on the default grids; 45 = (0 m/s², 0 rad).
fn act(accel_i: u8, steer_i: u8) -> u8 {
    accel_i * 13 + steer_i
}
const IDLE: u8 = 45;

fn car(x: f32, y: f32, yaw: f32, speed: f32, goal: [f32; 2]) -> Object {
    let (s, c) = yaw.sin_cos();
    Object {
        id: None,
        kind: ObjectType::Vehicle,
        length: 4.0,
        width: 2.0,
        height: 1.5,
        goal,
        goal_z: 0.0,
        mark_as_expert: false,
        log: Trajectory {
            position: (0..91)
                .map(|t| {
                    [
                        x + speed * c * 0.1 * t as f32,
                        y + speed * s * 0.1 * t as f32,
                    ]
                })
                .collect(),
            z: vec![0.0; 91],
            velocity: vec![[speed * c, speed * s]; 91],
            heading: vec![yaw; 91],
            valid: vec![true; 91],
        },
    }
}

fn scene(objects: Vec<Object>, roads: Vec<Road>) -> Arc<Scenario> {
    Arc::new(Scenario::new(
        "t".into(),
        String::new(),
        roads,
        objects,
        "test",
    ))
}

struct Run {
    sim: BatchSim,
    rewards: Vec<f32>,
    dones: Vec<u8>,
}

impl Run {
    fn new(worlds: Vec<(Arc<Scenario>, u32)>) -> Run {
        let sim = BatchSim::new(SimConfig::default(), worlds);
        let n = sim.num_slots();
        Run {
            sim,
            rewards: vec![0.0; n],
            dones: vec![0; n],
        }
    }
    fn step(&mut self, a: u8) {
        let actions = vec![a; self.sim.num_slots()];
        self.sim.step(&actions, &mut self.rewards, &mut self.dones);
    }
    fn drain(&mut self) -> Vec<EpisodeStats> {
        let mut v = Vec::new();
        self.sim.drain_finished(&mut v);
        v
    }
}

#[test]
fn bicycle_dynamics_move_the_agent() {
    let mut r = Run::new(vec![(
        scene(vec![car(0.0, 0.0, 0.0, 10.0, [500.0, 0.0])], vec![]),
        0,
    )]);
    let mut poses = Vec::new();
    r.step(act(6, 6)); // +4 m/s², straight
    r.sim.object_poses(0, &mut poses);
    assert!(
        (poses[0].x - (10.0 + 0.2) * 0.1).abs() < 1e-5,
        "x = {}",
        poses[0].x
    );
    assert!((poses[0].speed - 10.4).abs() < 1e-5);
    assert_eq!(poses[0].yaw, 0.0);
    r.step(act(3, 12)); // full left steer: yaw rate v·cos β·tan δ / L
    r.sim.object_poses(0, &mut poses);
    let tan_d = 1.57f32.tan();
    let beta = (0.5 * tan_d).atan();
    let w = 10.4 * beta.cos() * tan_d / 4.0;
    assert!(
        (poses[0].yaw - w * 0.1).abs() < 1e-4,
        "yaw {} want {}",
        poses[0].yaw,
        w * 0.1
    );
}

#[test]
fn reaching_the_goal_rewards_once_removes_and_resets() {
    // Two agents: the first reaches its goal in one step, the second never.
    let a = car(0.0, 0.0, 0.0, 10.0, [2.5, 0.0]);
    let b = car(0.0, 20.0, 0.0, 0.0, [400.0, 20.0]);
    let mut r = Run::new(vec![(scene(vec![a, b], vec![]), 7)]);
    r.step(IDLE);
    assert_eq!((r.rewards[0], r.dones[0]), (1.0, 1));
    assert_eq!((r.rewards[1], r.dones[1]), (0.0, 0));
    assert_eq!(r.sim.active()[..2], [false, true]);
    // The removed agent is no longer in the scene.
    let mut poses = Vec::new();
    r.sim.object_poses(0, &mut poses);
    assert!(!poses[0].present);
    for _ in 0..89 {
        r.step(IDLE);
        assert_eq!(r.rewards[0], 0.0, "inactive slots get 0");
        assert!(r.drain().is_empty());
    }
    r.step(IDLE); // step 91: the horizon
    assert_eq!(r.dones[1], 1);
    assert_eq!(r.sim.truncated()[1], 1);
    let e = r.drain();
    assert_eq!(e.len(), 1);
    assert_eq!((e[0].world, e[0].tag, e[0].steps), (0, 7, 91));
    assert!(e[0].agents[0].goal_reached && !e[0].agents[1].goal_reached);
    // Reset inside step: both agents are back.
    assert_eq!(r.sim.active()[..2], [true, true]);
    assert_eq!(r.sim.episode_step(0), 0);
}

#[test]
fn a_world_whose_agents_are_all_done_resets_early() {
    let mut r = Run::new(vec![(
        scene(vec![car(0.0, 0.0, 0.0, 10.0, [2.5, 0.0])], vec![]),
        1,
    )]);
    r.step(IDLE);
    let e = r.drain();
    assert_eq!(e.len(), 1);
    assert_eq!(e[0].steps, 1);
    assert!(e[0].agents[0].goal_reached);
    assert!(r.sim.active()[0], "the world was reset inside step");
}

#[test]
fn contact_penalties_apply_on_every_step_without_termination() {
    // Two stationary agents side by side, 1 m apart: boxes 0.7 × 2 m = 1.4 m wide overlap.
    let a = car(0.0, 0.0, 0.0, 0.0, [300.0, 0.0]);
    let b = car(0.0, 1.0, 0.0, 0.0, [300.0, 1.0]);
    let edge = Road {
        kind: RoadType::RoadEdge,
        geometry: vec![[-10.0, 30.0], [10.0, 30.0]],
        z: vec![0.0; 2],
        map_element_id: None,
        id: None,
    };
    let mut r = Run::new(vec![(scene(vec![a, b], vec![edge.clone()]), 0)]);
    for _ in 0..10 {
        r.step(IDLE);
        assert_eq!(&r.rewards[..2], &[-0.75, -0.75]);
        assert_eq!(&r.dones[..2], &[0, 0]);
    }
    // 1.45 m apart they no longer touch (the 0.7-scaled widths add up to 1.4 m).
    let a = car(0.0, 0.0, 0.0, 0.0, [300.0, 0.0]);
    let b = car(0.0, 1.45, 0.0, 0.0, [300.0, 1.45]);
    let mut r = Run::new(vec![(scene(vec![a, b], vec![edge]), 0)]);
    r.step(IDLE);
    assert_eq!(&r.rewards[..2], &[0.0, 0.0]);
    // Offroad: an agent across a road edge pays on every step, and so does a
    // collision at the same time (penalties add).
    let edge = Road {
        kind: RoadType::RoadEdge,
        geometry: vec![[-10.0, 0.5], [10.0, 0.5]],
        z: vec![0.0; 2],
        map_element_id: None,
        id: None,
    };
    let a = car(0.0, 0.0, 0.0, 0.0, [300.0, 0.0]);
    let b = car(0.0, 1.0, 0.0, 0.0, [300.0, 1.0]);
    let mut r = Run::new(vec![(scene(vec![a, b], vec![edge]), 0)]);
    for _ in 0..3 {
        r.step(IDLE);
        assert_eq!(&r.rewards[..2], &[-1.5, -1.5]);
    }
    for _ in 0..88 {
        r.step(IDLE);
    }
    let e = r.drain();
    assert!(
        e[0].agents
            .iter()
            .all(|a| a.collided && a.offroad && !a.goal_reached)
    );
}

#[test]
fn a_new_scenario_takes_effect_at_the_next_reset() {
    let one = scene(vec![car(0.0, 0.0, 0.0, 0.0, [300.0, 0.0])], vec![]);
    let three = scene(
        vec![
            car(0.0, 0.0, 0.0, 0.0, [300.0, 0.0]),
            car(0.0, 10.0, 0.0, 0.0, [300.0, 10.0]),
            car(0.0, 20.0, 0.0, 0.0, [300.0, 20.0]),
        ],
        vec![],
    );
    let mut r = Run::new(vec![(one.clone(), 1), (one, 2)]);
    assert_eq!(r.sim.num_slots(), 2 * MAX_AGENTS);
    r.sim.set_scenario(1, three, 99);
    for _ in 0..90 {
        r.step(IDLE);
        assert_eq!(
            r.sim.num_agents(1),
            1,
            "the current episode keeps its scenario"
        );
    }
    r.step(IDLE);
    let e = r.drain();
    assert_eq!(
        e.iter().map(|e| (e.world, e.tag)).collect::<Vec<_>>(),
        vec![(0, 1), (1, 2)]
    );
    assert_eq!(r.sim.num_agents(1), 3);
    assert_eq!(r.sim.scenario(1).1, 99);
    assert_eq!(
        r.sim.active()[MAX_AGENTS..MAX_AGENTS + 4],
        [true, true, true, false]
    );
    for _ in 0..91 {
        r.step(IDLE);
    }
    let e = r.drain();
    assert_eq!((e[1].tag, e[1].agents.len()), (99, 3));
    // The world keeps its scenario until given a new one.
    assert_eq!(r.sim.scenario(1).1, 99);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let scenarios: Vec<_> = (0..12)
        .map(|i| (Arc::new(generate(0, i)), i as u32))
        .collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = BatchSim::new(SimConfig::default(), scenarios.clone());
            let n = sim.num_slots();
            let mut obs = vec![0f32; n * OBS_DIM];
            let (mut rew, mut done) = (vec![0f32; n], vec![0u8; n]);
            let mut rng = 12345u64;
            let mut trace = Vec::new();
            for _ in 0..120 {
                let actions: Vec<u8> = (0..n)
                    .map(|_| {
                        rng = rng
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        ((rng >> 33) % 91) as u8
                    })
                    .collect();
                sim.observe(&mut obs);
                sim.step(&actions, &mut rew, &mut done);
                trace.push((
                    obs.iter().map(|x| x.to_bits() as u64).sum::<u64>(),
                    rew.clone(),
                    done.clone(),
                ));
            }
            let mut e = Vec::new();
            sim.drain_finished(&mut e);
            (trace, e)
        })
    };
    assert!(run(1) == run(2), "1 and 2 threads disagree");
}

#[test]
fn random_driving_on_real_maps_produces_sane_statistics() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/gpudrive-examples"
    );
    // Tags = file index: 2 and 3 are the real WOMD maps.
    let worlds: Vec<_> = load_scenarios(dir)
        .unwrap()
        .into_iter()
        .enumerate()
        .map(|(i, s)| (Arc::new(s), i as u32))
        .collect();
    let mut r = Run::new(worlds);
    let n = r.sim.num_slots();
    let mut expert = vec![0u8; n];
    let mut all = Vec::new();
    for _ in 0..91 {
        r.sim.expert_actions(&mut expert);
        assert!(expert.iter().all(|&a| (a as usize) < 91));
        r.sim.step(&expert, &mut r.rewards, &mut r.dones);
        all.extend(r.drain());
    }
    let mut worlds_seen: Vec<usize> = all.iter().map(|e| e.world).collect();
    worlds_seen.dedup();
    worlds_seen.sort();
    worlds_seen.dedup();
    assert_eq!(
        worlds_seen,
        vec![0, 1, 2, 3],
        "every world ends an episode within the horizon"
    );
    for e in &all {
        for a in &e.agents {
            assert!(a.ade.is_finite() && a.ade >= 0.0);
            assert!((0.0..=1.0).contains(&a.act_mae), "act_mae {}", a.act_mae);
        }
    }
    // On the WOMD maps the snapped expert drifts but stays near the log on average.
    let real: Vec<_> = all
        .iter()
        .filter(|e| e.tag >= 2)
        .flat_map(|e| e.agents.iter())
        .collect();
    assert!(!real.is_empty());
    let ade = real.iter().map(|a| a.ade).sum::<f32>() / real.len() as f32;
    assert!(ade < 5.0, "expert ADE {ade} m on the WOMD examples");
}
