//! Asynchronous episode management (paper §4): per-agent reward/value traces of the
//! episodes in progress, turned into one `EpisodeSummary` the moment a world's episode
//! ends, then freed. Memory is proportional to the active episodes, not to the number of
//! episodes between two curriculum calls.

use cl4ad_proto::pb;

use crate::learner::episode_gae;
use crate::sim::{EpisodeStats, MAX_AGENTS};

/// Per-slot traces of the current episode. Invariant: `rewards[s].len() ==
/// values[s].len()` = steps slot `s` has been active in its world's current episode.
pub struct EpisodeTracker {
    rewards: Vec<Vec<f32>>,
    values: Vec<Vec<f32>>,
    gamma: f32,
    lambda: f32,
}

/// Success, collision and offroad counts of finished episodes, for the progress bar and
/// the training CSV.
#[derive(Clone, Copy, Debug, Default)]
pub struct OutcomeCounts {
    pub episodes: u64,
    pub agents: u64,
    pub goal: u64,
    pub collided: u64,
    pub offroad: u64,
}

impl OutcomeCounts {
    pub fn add(&mut self, stats: &EpisodeStats) {
        self.episodes += 1;
        for a in &stats.agents {
            self.agents += 1;
            self.goal += a.goal_reached as u64;
            self.collided += a.collided as u64;
            self.offroad += a.offroad as u64;
        }
    }

    /// (success, collision, offroad) rates over agents; NaN-free (0 when empty).
    pub fn rates(&self) -> (f64, f64, f64) {
        let n = self.agents.max(1) as f64;
        (
            self.goal as f64 / n,
            self.collided as f64 / n,
            self.offroad as f64 / n,
        )
    }
}

/// Where the finished episode came from: set by the worker when it assigned the scenario.
#[derive(Clone, Copy, Debug)]
pub struct Assignment {
    pub scenario_id: u32,
    pub sampling_iteration: u64,
}

impl EpisodeTracker {
    pub fn new(num_slots: usize, gamma: f32, lambda: f32) -> Self {
        Self {
            rewards: vec![Vec::new(); num_slots],
            values: vec![Vec::new(); num_slots],
            gamma,
            lambda,
        }
    }

    /// Records one agent-step of slot `slot`: V(o_t) from the rollout and the reward it got.
    #[inline]
    pub fn record(&mut self, slot: usize, value: f32, reward: f32) {
        self.rewards[slot].push(reward);
        self.values[slot].push(value);
    }

    /// Builds the summary of `stats`' world episode and clears that world's traces.
    /// Agents are in the scenario's controlled-agent order, slot = world·MAX_AGENTS + n.
    /// `curriculum`, `worker_id` and `seq` are left for the reporter to fill.
    pub fn finish(
        &mut self,
        stats: &EpisodeStats,
        assignment: Assignment,
        policy_version: u64,
    ) -> pb::EpisodeSummary {
        let n = stats.agents.len();
        let base = stats.world * MAX_AGENTS;
        let mut s = pb::EpisodeSummary {
            scenario_id: assignment.scenario_id,
            sampling_iteration: assignment.sampling_iteration,
            policy_version,
            steps: stats.steps,
            ..Default::default()
        };
        for (k, a) in stats.agents.iter().enumerate() {
            let slot = base + k;
            let (r, v) = (&self.rewards[slot], &self.values[slot]);
            let (ret, mean_v, abs_gae, pos_gae) = if r.is_empty() {
                (0.0, 0.0, 0.0, 0.0)
            } else {
                let ret = r.iter().rev().fold(0.0f32, |acc, &x| x + self.gamma * acc);
                let adv = episode_gae(r, v, self.gamma, self.lambda);
                let m = r.len() as f32;
                (
                    ret,
                    v.iter().sum::<f32>() / m,
                    adv.iter().map(|x| x.abs()).sum::<f32>() / m,
                    adv.iter().map(|x| x.max(0.0)).sum::<f32>() / m,
                )
            };
            s.discounted_return.push(finite(ret));
            s.mean_value.push(finite(mean_v));
            s.mean_abs_gae.push(finite(abs_gae));
            s.mean_pos_gae.push(finite(pos_gae));
            s.goal_reached.push(a.goal_reached);
            s.collided.push(a.collided);
            s.offroad.push(a.offroad);
            s.ade.push(finite(a.ade).max(0.0));
            s.act_mae.push(finite(a.act_mae).clamp(0.0, 1.0));
        }
        for slot in base..base + MAX_AGENTS.min(self.rewards.len() - base) {
            self.rewards[slot].clear();
            self.values[slot].clear();
        }
        debug_assert!(n <= MAX_AGENTS);
        s
    }

    /// Slots with a trace in progress (tests use it to check memory is released).
    pub fn active_traces(&self) -> usize {
        self.rewards.iter().filter(|r| !r.is_empty()).count()
    }
}

/// The server rejects non-finite floats; a diverged value must not poison the stream,
/// so it is reported as 0 (and shows up as such in the curriculum's scores).
#[inline]
fn finite(x: f32) -> f32 {
    if x.is_finite() { x } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::AgentStats;

    #[test]
    fn summary_has_per_agent_returns_and_gae_and_frees_the_world() {
        let mut t = EpisodeTracker::new(2 * MAX_AGENTS, 0.5, 1.0);
        let w = 1;
        // agent 0: rewards [0, 1], values [0.25, 0.5]; agent 1: one step, reward -0.75.
        t.record(w * MAX_AGENTS, 0.25, 0.0);
        t.record(w * MAX_AGENTS + 1, 0.0, -0.75);
        t.record(w * MAX_AGENTS, 0.5, 1.0);
        t.record(3, 9.0, 9.0); // another world's trace must survive
        let agent = |goal| AgentStats {
            goal_reached: goal,
            collided: !goal,
            offroad: false,
            ade: 1.5,
            act_mae: 0.2,
        };
        let stats = EpisodeStats {
            world: w,
            tag: 7,
            steps: 2,
            agents: vec![agent(true), agent(false)],
        };
        let s = t.finish(
            &stats,
            Assignment {
                scenario_id: 7,
                sampling_iteration: 3,
            },
            11,
        );
        assert_eq!(
            (
                s.scenario_id,
                s.sampling_iteration,
                s.policy_version,
                s.steps
            ),
            (7, 3, 11, 2)
        );
        assert_eq!(s.discounted_return, vec![0.5, -0.75]);
        assert_eq!(s.mean_value, vec![0.375, 0.0]);
        // agent 0 GAE (λ=1): A1 = 1 - 0.5 = 0.5; A0 = 0 + 0.5*0.5 - 0.25 + 0.5*0.5 = 0.25
        assert_eq!(s.mean_abs_gae[0], 0.375);
        assert_eq!(s.mean_pos_gae[1], 0.0);
        assert_eq!(s.goal_reached, vec![true, false]);
        assert_eq!(t.active_traces(), 1);
    }

    #[test]
    fn outcome_rates_are_per_agent() {
        let mut c = OutcomeCounts::default();
        let a = |g, col| AgentStats {
            goal_reached: g,
            collided: col,
            offroad: false,
            ade: 0.0,
            act_mae: 0.0,
        };
        c.add(&EpisodeStats {
            world: 0,
            tag: 0,
            steps: 1,
            agents: vec![
                a(true, false),
                a(false, true),
                a(false, false),
                a(true, true),
            ],
        });
        assert_eq!(c.rates(), (0.5, 0.5, 0.0));
    }
}
