//! Evaluation of the current policy on a fixed scenario set: one episode per scenario,
//! all scenarios as worlds of one batch, actions either the argmax (deterministic) or
//! sampled from the policy. Reported per controlled agent: discounted return, success
//! (goal reached), collision, offroad, GC-ADE (mean ADE) and Act-MAE.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::learner::{Learner, ObsStore};
use crate::sim::{BatchSim, EpisodeStats, MAX_AGENTS, OBS_DIM, Scenario, SimConfig};

/// How evaluation actions are chosen; stated in every CSV row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum EvalMode {
    /// argmax of the policy.
    Deterministic,
    /// sampled from the policy, as in training.
    Sampled,
    /// both, one row each.
    Both,
}

impl EvalMode {
    pub fn modes(self) -> Vec<bool> {
        match self {
            EvalMode::Deterministic => vec![true],
            EvalMode::Sampled => vec![false],
            EvalMode::Both => vec![true, false],
        }
    }
}

/// Per-agent means over one evaluation.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EvalResult {
    pub episodes: usize,
    pub agents: usize,
    pub discounted_return: f64,
    pub success: f64,
    pub collision: f64,
    pub offroad: f64,
    pub gc_ade: f64,
    pub act_mae: f64,
    /// Agent-steps simulated for this evaluation (not counted as training steps).
    pub agent_steps: u64,
}

/// Runs one episode of every scenario in `set` with the current policy.
pub fn evaluate(
    learner: &mut Learner,
    set: &[Arc<Scenario>],
    deterministic: bool,
    sim_config: &SimConfig,
) -> EvalResult {
    if set.is_empty() {
        return EvalResult::default();
    }
    let gamma = learner.config.gamma;
    let worlds: Vec<(Arc<Scenario>, u32)> = set
        .iter()
        .enumerate()
        .map(|(i, s)| (s.clone(), i as u32))
        .collect();
    let mut sim = BatchSim::new(sim_config.clone(), worlds);
    let slots = sim.num_slots();
    let mut obs = vec![0.0f32; slots * OBS_DIM];
    let mut actions = vec![0u8; slots];
    let mut rewards = vec![0.0f32; slots];
    let mut dones = vec![0u8; slots];
    // Discounted return and step count of each slot's first episode.
    let mut ret = vec![0.0f64; slots];
    let mut t = vec![0i32; slots];
    let mut finished: Vec<Option<EpisodeStats>> = vec![None; sim.num_worlds()];
    let mut left = sim.num_worlds();
    let mut step_obs = ObsStore::new();
    let mut active_slots = Vec::with_capacity(slots);
    let mut drained = Vec::new();
    let mut res = EvalResult::default();
    while left > 0 {
        sim.observe(&mut obs);
        active_slots.clear();
        step_obs.clear();
        for (s, &a) in sim.active().iter().enumerate() {
            if a && finished[s / MAX_AGENTS].is_none() {
                active_slots.push(s);
                step_obs.push_row(&obs[s * OBS_DIM..(s + 1) * OBS_DIM]);
            }
        }
        let act = learner.act(&step_obs, deterministic);
        for (k, &s) in active_slots.iter().enumerate() {
            actions[s] = act.actions[k];
        }
        sim.step(&actions, &mut rewards, &mut dones);
        res.agent_steps += active_slots.len() as u64;
        for &s in &active_slots {
            ret[s] += gamma.powi(t[s]) as f64 * rewards[s] as f64;
            t[s] += 1;
        }
        drained.clear();
        sim.drain_finished(&mut drained);
        for st in drained.drain(..) {
            let w = st.world;
            if finished[w].is_none() {
                left -= 1;
                finished[w] = Some(st);
            }
        }
    }
    for st in finished.iter().flatten() {
        res.episodes += 1;
        for (k, a) in st.agents.iter().enumerate() {
            res.agents += 1;
            res.discounted_return += ret[st.world * MAX_AGENTS + k];
            res.success += a.goal_reached as u8 as f64;
            res.collision += a.collided as u8 as f64;
            res.offroad += a.offroad as u8 as f64;
            res.gc_ade += a.ade as f64;
            res.act_mae += a.act_mae as f64;
        }
    }
    let n = res.agents.max(1) as f64;
    for x in [
        &mut res.discounted_return,
        &mut res.success,
        &mut res.collision,
        &mut res.offroad,
        &mut res.gc_ade,
        &mut res.act_mae,
    ] {
        *x /= n;
    }
    res
}
