//! The PPO learner learns: on a one-step contextual bandit (the right action depends on
//! the sign of an ego feature and on whether a road point is present) the greedy policy
//! goes from chance to nearly always right, and the critic learns the reward. This checks
//! the whole autograd path (late-fusion forward, masked max-pool, loss, global clipping,
//! Adam) without the simulator.

use cl4ad_simworker::learner::{
    Learner, NetworkConfig, ObsStore, PpoConfig, Rollout, default_device,
};
use cl4ad_simworker::sim::{NUM_ACTIONS, OBS_DIM, ROAD_OFFSET};

fn row(sign: f32, road: bool) -> Vec<f32> {
    let mut r = vec![0.0; OBS_DIM];
    r[0] = sign;
    if road {
        r[ROAD_OFFSET + 2] = 0.5;
    }
    r
}

fn target(sign: f32, road: bool) -> u8 {
    match (sign > 0.0, road) {
        (true, false) => 0,
        (true, true) => 45,
        (false, false) => 90,
        (false, true) => 13,
    }
}

#[test]
fn ppo_solves_a_contextual_bandit() {
    let cfg = PpoConfig {
        batch_size: 512,
        minibatch_size: 128,
        update_epochs: 4,
        learning_rate: 3e-3,
        ent_coef: 0.0,
        network: NetworkConfig {
            ego_hidden: 16,
            partner_hidden: 8,
            road_hidden: 8,
            trunk_hidden: 32,
        },
        ..PpoConfig::default()
    };
    let mut learner = Learner::new(cfg, default_device(), 3).unwrap();
    let contexts: Vec<(f32, bool)> = (0..cfg_batch())
        .map(|i| (if i % 2 == 0 { 1.0 } else { -1.0 }, i % 4 >= 2))
        .collect();
    let mut obs = ObsStore::new();
    for &(s, r) in &contexts {
        obs.push_row(&row(s, r));
    }
    let greedy_accuracy = |l: &mut Learner| {
        let a = l.act(&obs, true);
        a.actions
            .iter()
            .zip(&contexts)
            .filter(|(a, (s, r))| **a == target(*s, *r))
            .count() as f64
            / contexts.len() as f64
    };
    let before = greedy_accuracy(&mut learner);
    assert!(before < 0.5, "starts near chance ({before})");
    let mut rollout = Rollout::new(contexts.len());
    for _ in 0..40 {
        rollout.clear();
        let act = learner.act(&obs, false);
        for (k, &(s, r)) in contexts.iter().enumerate() {
            let reward = if act.actions[k] == target(s, r) {
                1.0
            } else {
                0.0
            };
            rollout.push(
                k,
                &obs,
                k,
                act.actions[k],
                act.logp[k],
                act.value[k],
                reward,
                true,
            );
        }
        learner.update(&rollout, |_| 0.0);
    }
    let after = greedy_accuracy(&mut learner);
    assert!(
        after > 0.95,
        "greedy accuracy after training: {after} (before {before})"
    );
    let (logits, values) = learner.evaluate(&obs);
    assert_eq!(logits.len(), contexts.len() * NUM_ACTIONS);
    let mean_v = values.iter().sum::<f32>() / values.len() as f32;
    assert!(mean_v > 0.5, "critic learned the reward level ({mean_v})");
}

#[test]
fn a_checkpoint_restores_the_policy_exactly() {
    let cfg = PpoConfig {
        batch_size: 256,
        minibatch_size: 128,
        network: NetworkConfig {
            ego_hidden: 8,
            partner_hidden: 8,
            road_hidden: 8,
            trunk_hidden: 16,
        },
        ..PpoConfig::default()
    };
    let mut obs = ObsStore::new();
    for i in 0..256 {
        obs.push_row(&row(if i % 3 == 0 { 1.0 } else { -0.5 }, i % 2 == 0));
    }
    let mut a = Learner::new(cfg.clone(), default_device(), 5).unwrap();
    let mut rollout = Rollout::new(256);
    let act = a.act(&obs, false);
    for k in 0..256 {
        rollout.push(
            k,
            &obs,
            k,
            act.actions[k],
            act.logp[k],
            act.value[k],
            (k % 2) as f32,
            true,
        );
    }
    a.update(&rollout, |_| 0.0);
    let dir = std::env::temp_dir().join(format!("cl4ad-ckpt-{}", std::process::id()));
    a.save_checkpoint(&dir, 1234).unwrap();
    let mut b = Learner::new(cfg, default_device(), 99).unwrap();
    assert_ne!(
        a.evaluate(&obs).1,
        b.evaluate(&obs).1,
        "different seeds start different"
    );
    assert_eq!(b.load_checkpoint(&dir).unwrap(), 1234);
    assert_eq!(b.updates, 1);
    assert_eq!(
        a.evaluate(&obs),
        b.evaluate(&obs),
        "weights and observation statistics restored"
    );
    b.update(&rollout, |_| 0.0); // the restored optimizer state steps without error
    std::fs::remove_dir_all(&dir).ok();
}

fn cfg_batch() -> usize {
    512
}
