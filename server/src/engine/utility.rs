//! Utility functions of SPEC §3: one episode summary → one score.
//!
//! The server, not the worker, turns summaries into scores, so one stream can
//! drive any utility and utilities can be switched or combined without re-running
//! workers. `maxmc` needs R_max per scenario per agent, which the engine keeps and
//! updates (before scoring) through [`score_episode`].

use super::config::Utility;

/// One finished episode, per controlled agent in the scenario's fixed order.
/// All arrays have the same length n ≥ 1 (checked by [`super::validate_episode`]).
#[derive(Clone, Copy, Debug)]
pub struct EpisodeView<'a> {
    pub scenario_id: u32,
    pub discounted_return: &'a [f32],
    pub mean_value: &'a [f32],
    pub mean_abs_gae: &'a [f32],
    pub mean_pos_gae: &'a [f32],
    pub goal_reached: &'a [bool],
    pub collided: &'a [bool],
    pub offroad: &'a [bool],
    pub ade: &'a [f32],
    pub act_mae: &'a [f32],
}

impl EpisodeView<'_> {
    pub fn agents(&self) -> usize {
        self.discounted_return.len()
    }
}

fn mean_f32(xs: &[f32]) -> f64 {
    xs.iter().map(|&x| x as f64).sum::<f64>() / xs.len() as f64
}

fn learnability(p: f64) -> f64 {
    p * (1.0 - p)
}

/// Scores one episode under `utility`. For `maxmc`, `r_max` is this scenario's
/// per-agent best discounted return so far; it is raised to include this episode
/// first ("updated before scoring"), so the score is never negative for an
/// agent whose value is below its own best return.
pub fn score_episode(utility: Utility, ep: &EpisodeView<'_>, r_max: &mut Vec<f32>) -> f64 {
    let n = ep.agents();
    match utility {
        Utility::Amgae => mean_f32(ep.mean_abs_gae),
        Utility::Pvl => mean_f32(ep.mean_pos_gae),
        Utility::Maxmc => {
            if r_max.len() < n {
                r_max.resize(n, f32::NEG_INFINITY);
            }
            let mut sum = 0.0f64;
            for a in 0..n {
                r_max[a] = r_max[a].max(ep.discounted_return[a]);
                sum += r_max[a] as f64 - ep.mean_value[a] as f64;
            }
            sum / n as f64
        }
        Utility::Learnability => {
            learnability(ep.goal_reached.iter().filter(|&&g| g).count() as f64 / n as f64)
        }
        Utility::LearnabilityHard => {
            let clean = (0..n).filter(|&a| ep.goal_reached[a] && !ep.collided[a] && !ep.offroad[a]).count();
            learnability(clean as f64 / n as f64)
        }
        Utility::GcAde => mean_f32(ep.ade),
        Utility::ActMae => mean_f32(ep.act_mae),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view<'a>(
        ret: &'a [f32],
        val: &'a [f32],
        abs: &'a [f32],
        pos: &'a [f32],
        goal: &'a [bool],
        col: &'a [bool],
        off: &'a [bool],
        ade: &'a [f32],
        mae: &'a [f32],
    ) -> EpisodeView<'a> {
        EpisodeView {
            scenario_id: 0,
            discounted_return: ret,
            mean_value: val,
            mean_abs_gae: abs,
            mean_pos_gae: pos,
            goal_reached: goal,
            collided: col,
            offroad: off,
            ade,
            act_mae: mae,
        }
    }

    /// Hand-computed values for a 4-agent summary.
    #[test]
    fn each_utility_on_a_hand_computed_summary() {
        let ret = [1.0, 0.5, -0.75, 0.0];
        let val = [0.25, 0.5, 0.0, -0.5];
        let abs = [0.1, 0.2, 0.3, 0.4];
        let pos = [0.0, 0.2, 0.1, 0.1];
        let goal = [true, true, false, true];
        let col = [false, true, false, false];
        let off = [false, false, false, true];
        let ade = [1.0, 2.0, 3.0, 6.0];
        let mae = [0.5, 0.25, 0.25, 0.0];
        let ep = view(&ret, &val, &abs, &pos, &goal, &col, &off, &ade, &mae);
        let mut r = Vec::new();
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        close(score_episode(Utility::Amgae, &ep, &mut r), 0.25);
        close(score_episode(Utility::Pvl, &ep, &mut r), 0.1);
        // p = 3/4 → 3/16; hard: only agent 0 is clean → p = 1/4 → 3/16 too; use 2 clean below.
        close(score_episode(Utility::Learnability, &ep, &mut r), 0.1875);
        close(score_episode(Utility::LearnabilityHard, &ep, &mut r), 0.1875);
        close(score_episode(Utility::GcAde, &ep, &mut r), 3.0);
        close(score_episode(Utility::ActMae, &ep, &mut r), 0.25);
        // maxmc, first episode: R_max = returns; mean(R - V) = (0.75 + 0 - 0.75 + 0.5) / 4.
        close(score_episode(Utility::Maxmc, &ep, &mut r), 0.125);
        assert_eq!(r, ret.to_vec());
    }

    #[test]
    fn maxmc_keeps_the_best_return_per_agent() {
        let mut r = Vec::new();
        let z = [0.0f32; 2];
        let f = [false; 2];
        let first = view(&[2.0, -1.0], &z, &z, &z, &f, &f, &f, &z, &z);
        assert!((score_episode(Utility::Maxmc, &first, &mut r) - 0.5).abs() < 1e-9);
        // A worse second episode: R_max stays (2, -1); values 1 and 0 → (1 + -1)/2 = 0.
        let second = view(&[0.0, -3.0], &[1.0, 0.0], &z, &z, &f, &f, &f, &z, &z);
        assert!(score_episode(Utility::Maxmc, &second, &mut r).abs() < 1e-9);
        assert_eq!(r, vec![2.0, -1.0]);
        // Raised before scoring: new best 5 for agent 1, value 1 → (2-0 + 5-1)/2 = 3.
        let third = view(&[0.0, 5.0], &[0.0, 1.0], &z, &z, &f, &f, &f, &z, &z);
        assert!((score_episode(Utility::Maxmc, &third, &mut r) - 3.0).abs() < 1e-9);
    }

    #[test]
    fn learnability_hard_excludes_collisions_and_offroad() {
        let z = [0.0f32; 4];
        let goal = [true, true, true, true];
        let col = [true, false, false, false];
        let off = [false, true, false, false];
        let ep = view(&z, &z, &z, &z, &goal, &col, &off, &z, &z);
        let mut r = Vec::new();
        assert!(score_episode(Utility::Learnability, &ep, &mut r).abs() < 1e-12); // p = 1
        assert!((score_episode(Utility::LearnabilityHard, &ep, &mut r) - 0.25).abs() < 1e-12); // p = 1/2
    }
}
