//! The curriculum config of SPEC §2: the one place its defaults live.

use serde::{Deserialize, Serialize};

use super::EngineError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Uniform over all N scenarios, with replacement.
    DomainRandomization,
    /// Prioritized Level Replay (paper eqs. 1–3, Algorithms 2–3).
    Plr,
    /// Rank-based P_score over a fixed scenario attribute; no staleness.
    Heuristic,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Utility {
    Amgae,
    Pvl,
    Maxmc,
    Learnability,
    LearnabilityHard,
    GcAde,
    ActMae,
}

impl Utility {
    pub const ALL: [Utility; 7] = [
        Utility::Amgae,
        Utility::Pvl,
        Utility::Maxmc,
        Utility::Learnability,
        Utility::LearnabilityHard,
        Utility::GcAde,
        Utility::ActMae,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Utility::Amgae => "amgae",
            Utility::Pvl => "pvl",
            Utility::Maxmc => "maxmc",
            Utility::Learnability => "learnability",
            Utility::LearnabilityHard => "learnability_hard",
            Utility::GcAde => "gc_ade",
            Utility::ActMae => "act_mae",
        }
    }

    pub fn parse(s: &str) -> Option<Utility> {
        Utility::ALL.into_iter().find(|u| u.name() == s)
    }
}

/// Heuristic curricula order scenarios by one attribute (paper §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Heuristic {
    /// Most controlled agents first.
    Dense,
    /// Fewest controlled agents first.
    Sparse,
    /// Highest mean logged speed first.
    Fast,
    /// Largest mean pairwise agent distance first.
    Far,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplayDecision {
    /// One Bernoulli(replay_rate) per SampleScenarios call (paper Algorithm 2).
    PerCall,
    /// One Bernoulli(replay_rate) per sampled world.
    PerWorld,
}

/// Sampler configuration. `Default` is SPEC §2's defaults, except `buffer_max`,
/// whose default (N) depends on the training set and is filled in by
/// [`CurriculumConfig::validate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CurriculumConfig {
    /// How scenarios are drawn. Default `plr`.
    pub strategy: Strategy,
    /// One utility, or several combined by averaged rank. Default `[maxmc]`.
    pub utilities: Vec<Utility>,
    /// Attribute ordering for `strategy = heuristic`. Default none (required then).
    pub heuristic: Option<Heuristic>,
    /// Probability d of replaying from the buffer. Default 0.5.
    pub replay_rate: f64,
    /// Weight ρ of P_stale in P_replay. Default 0.3.
    pub staleness_coef: f64,
    /// Rank temperature β. Default 2.0.
    pub temperature: f64,
    /// Max scored scenarios kept, B_max; 0 means N. Default 0 (= N).
    pub buffer_max: u32,
    /// α of the score moving average. Default 1.0 (latest mean replaces the score).
    pub score_ema: f64,
    /// `per_call` (Algorithm 2) or `per_world`. Default `per_call`.
    pub replay_decision: ReplayDecision,
    /// RNG seed. Default 0.
    pub seed: u64,
    /// Sampling iterations without a report after which an in-flight scenario
    /// returns to the unseen set. Default 8: with the paper's schedule (a sample
    /// call every 2M agent-steps, ~91-step episodes) a live worker reports long
    /// before that, and a dead worker's scenarios come back within a few calls.
    pub in_flight_ttl: u32,
}

impl Default for CurriculumConfig {
    fn default() -> Self {
        CurriculumConfig {
            strategy: Strategy::Plr,
            utilities: vec![Utility::Maxmc],
            heuristic: None,
            replay_rate: 0.5,
            staleness_coef: 0.3,
            temperature: 2.0,
            buffer_max: 0,
            score_ema: 1.0,
            replay_decision: ReplayDecision::PerCall,
            seed: 0,
            in_flight_ttl: 8,
        }
    }
}

/// Largest training set a curriculum accepts (2^24): keeps every per-scenario
/// table addressable by `u32` and the rank-weight table under 128 MiB.
pub const MAX_SCENARIOS: u32 = 1 << 24;

impl CurriculumConfig {
    /// Checks every field for a training set of `n` scenarios and fills the
    /// defaults that depend on it. Errors name the field, the value and the range.
    pub fn validate(mut self, n: u32, has_attributes: bool) -> Result<Self, EngineError> {
        let bad = |field: &str, msg: String| Err(EngineError::InvalidArgument { field: field.to_string(), message: msg });
        if n == 0 || n > MAX_SCENARIOS {
            return bad("num_scenarios", format!("{n} is outside [1, {MAX_SCENARIOS}]"));
        }
        if self.utilities.is_empty() {
            self.utilities = vec![Utility::Maxmc];
        }
        for (i, u) in self.utilities.iter().enumerate() {
            if self.utilities[..i].contains(u) {
                return bad(&format!("config.utilities[{i}]"), format!("{} is listed twice", u.name()));
            }
        }
        let unit = |field: &str, v: f64| -> Result<(), EngineError> {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(EngineError::InvalidArgument { field: field.into(), message: format!("{v} is outside [0, 1]") })
            }
        };
        unit("config.replay_rate", self.replay_rate)?;
        unit("config.staleness_coef", self.staleness_coef)?;
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            return bad("config.temperature", format!("{} must be a finite number > 0", self.temperature));
        }
        if !(self.score_ema.is_finite() && self.score_ema > 0.0 && self.score_ema <= 1.0) {
            return bad("config.score_ema", format!("{} is outside (0, 1]", self.score_ema));
        }
        if self.buffer_max == 0 {
            self.buffer_max = n;
        }
        if self.buffer_max > n {
            return bad("config.buffer_max", format!("{} exceeds num_scenarios = {n}", self.buffer_max));
        }
        if self.in_flight_ttl == 0 {
            return bad("config.in_flight_ttl", "0 must be >= 1 sampling iteration".into());
        }
        match (self.strategy, self.heuristic) {
            (Strategy::Heuristic, None) => {
                return bad("config.heuristic", "strategy = heuristic needs one of dense, sparse, fast, far".into());
            }
            (Strategy::Heuristic, Some(_)) if !has_attributes => {
                return bad("attributes", "strategy = heuristic needs per-scenario attributes (exactly N entries)".into());
            }
            (Strategy::Heuristic, Some(_)) => {}
            (_, Some(_)) => {
                return bad("config.heuristic", "is only meaningful with strategy = heuristic".into());
            }
            (_, None) => {}
        }
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_fill_buffer_max() {
        let c = CurriculumConfig::default().validate(100, false).unwrap();
        assert_eq!(c.buffer_max, 100);
        assert_eq!(c.utilities, vec![Utility::Maxmc]);
    }

    #[test]
    fn each_bad_field_is_named() {
        let cases: Vec<(CurriculumConfig, &str)> = vec![
            (CurriculumConfig { replay_rate: f64::NAN, ..Default::default() }, "config.replay_rate"),
            (CurriculumConfig { replay_rate: 1.5, ..Default::default() }, "config.replay_rate"),
            (CurriculumConfig { staleness_coef: -0.1, ..Default::default() }, "config.staleness_coef"),
            (CurriculumConfig { temperature: 0.0, ..Default::default() }, "config.temperature"),
            (CurriculumConfig { temperature: f64::INFINITY, ..Default::default() }, "config.temperature"),
            (CurriculumConfig { score_ema: 0.0, ..Default::default() }, "config.score_ema"),
            (CurriculumConfig { buffer_max: 101, ..Default::default() }, "config.buffer_max"),
            (CurriculumConfig { in_flight_ttl: 0, ..Default::default() }, "config.in_flight_ttl"),
            (CurriculumConfig { strategy: Strategy::Heuristic, ..Default::default() }, "config.heuristic"),
            (CurriculumConfig { heuristic: Some(Heuristic::Dense), ..Default::default() }, "config.heuristic"),
            (
                CurriculumConfig { utilities: vec![Utility::Pvl, Utility::Pvl], ..Default::default() },
                "config.utilities[1]",
            ),
        ];
        for (cfg, field) in cases {
            match cfg.validate(100, false) {
                Err(EngineError::InvalidArgument { field: f, .. }) => assert_eq!(f, field),
                other => panic!("expected error on {field}, got {other:?}"),
            }
        }
        let h = CurriculumConfig { strategy: Strategy::Heuristic, heuristic: Some(Heuristic::Far), ..Default::default() };
        assert!(matches!(h.clone().validate(10, false), Err(EngineError::InvalidArgument { field, .. }) if field == "attributes"));
        assert!(h.validate(10, true).is_ok());
        assert!(CurriculumConfig::default().validate(0, false).is_err());
    }
}
