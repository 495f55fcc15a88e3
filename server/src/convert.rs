//! The one boundary between generated protobuf types and domain types.

use cl4ad_proto::pb;

use crate::engine::{
    BufferView, CurriculumConfig, EpisodeView, Heuristic, ReplayDecision, ScenarioAttributes, ScoredEntry, Strategy,
    Utility,
};
use crate::registry::{CurriculumState, ServiceError};

fn invalid(field: &str, message: String) -> ServiceError {
    ServiceError::InvalidArgument { field: field.to_string(), message }
}

pub fn utility_from_pb(v: i32, field: &str) -> Result<Utility, ServiceError> {
    Ok(match pb::Utility::try_from(v).map_err(|_| invalid(field, format!("{v} is not a Utility value")))? {
        pb::Utility::Unspecified | pb::Utility::Maxmc => Utility::Maxmc,
        pb::Utility::Amgae => Utility::Amgae,
        pb::Utility::Pvl => Utility::Pvl,
        pb::Utility::Learnability => Utility::Learnability,
        pb::Utility::LearnabilityHard => Utility::LearnabilityHard,
        pb::Utility::GcAde => Utility::GcAde,
        pb::Utility::ActMae => Utility::ActMae,
    })
}

pub fn utility_to_pb(u: Utility) -> pb::Utility {
    match u {
        Utility::Amgae => pb::Utility::Amgae,
        Utility::Pvl => pb::Utility::Pvl,
        Utility::Maxmc => pb::Utility::Maxmc,
        Utility::Learnability => pb::Utility::Learnability,
        Utility::LearnabilityHard => pb::Utility::LearnabilityHard,
        Utility::GcAde => pb::Utility::GcAde,
        Utility::ActMae => pb::Utility::ActMae,
    }
}

/// A proto config (unset fields = defaults) → engine config (not yet validated
/// against N; `Engine::new` does that).
pub fn config_from_pb(c: Option<pb::CurriculumConfig>) -> Result<CurriculumConfig, ServiceError> {
    let c = c.unwrap_or_default();
    let d = CurriculumConfig::default();
    let strategy = match pb::Strategy::try_from(c.strategy)
        .map_err(|_| invalid("config.strategy", format!("{} is not a Strategy value", c.strategy)))?
    {
        pb::Strategy::Unspecified | pb::Strategy::Plr => Strategy::Plr,
        pb::Strategy::DomainRandomization => Strategy::DomainRandomization,
        pb::Strategy::Heuristic => Strategy::Heuristic,
    };
    let heuristic = match pb::Heuristic::try_from(c.heuristic)
        .map_err(|_| invalid("config.heuristic", format!("{} is not a Heuristic value", c.heuristic)))?
    {
        pb::Heuristic::Unspecified => None,
        pb::Heuristic::Dense => Some(Heuristic::Dense),
        pb::Heuristic::Sparse => Some(Heuristic::Sparse),
        pb::Heuristic::Fast => Some(Heuristic::Fast),
        pb::Heuristic::Far => Some(Heuristic::Far),
    };
    let replay_decision = match pb::ReplayDecision::try_from(c.replay_decision)
        .map_err(|_| invalid("config.replay_decision", format!("{} is not a ReplayDecision value", c.replay_decision)))?
    {
        pb::ReplayDecision::Unspecified | pb::ReplayDecision::PerCall => ReplayDecision::PerCall,
        pb::ReplayDecision::PerWorld => ReplayDecision::PerWorld,
    };
    let utilities = c
        .utilities
        .iter()
        .enumerate()
        .map(|(i, &u)| utility_from_pb(u, &format!("config.utilities[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CurriculumConfig {
        strategy,
        utilities,
        heuristic,
        replay_rate: c.replay_rate.unwrap_or(d.replay_rate),
        staleness_coef: c.staleness_coef.unwrap_or(d.staleness_coef),
        temperature: c.temperature.unwrap_or(d.temperature),
        buffer_max: c.buffer_max.unwrap_or(d.buffer_max),
        score_ema: c.score_ema.unwrap_or(d.score_ema),
        replay_decision,
        seed: c.seed.unwrap_or(d.seed),
        in_flight_ttl: c.in_flight_ttl.unwrap_or(d.in_flight_ttl),
    })
}

pub fn config_to_pb(c: &CurriculumConfig) -> pb::CurriculumConfig {
    pb::CurriculumConfig {
        strategy: match c.strategy {
            Strategy::DomainRandomization => pb::Strategy::DomainRandomization,
            Strategy::Plr => pb::Strategy::Plr,
            Strategy::Heuristic => pb::Strategy::Heuristic,
        } as i32,
        utilities: c.utilities.iter().map(|&u| utility_to_pb(u) as i32).collect(),
        heuristic: match c.heuristic {
            None => pb::Heuristic::Unspecified,
            Some(Heuristic::Dense) => pb::Heuristic::Dense,
            Some(Heuristic::Sparse) => pb::Heuristic::Sparse,
            Some(Heuristic::Fast) => pb::Heuristic::Fast,
            Some(Heuristic::Far) => pb::Heuristic::Far,
        } as i32,
        replay_rate: Some(c.replay_rate),
        staleness_coef: Some(c.staleness_coef),
        temperature: Some(c.temperature),
        buffer_max: Some(c.buffer_max),
        score_ema: Some(c.score_ema),
        replay_decision: match c.replay_decision {
            ReplayDecision::PerCall => pb::ReplayDecision::PerCall,
            ReplayDecision::PerWorld => pb::ReplayDecision::PerWorld,
        } as i32,
        seed: Some(c.seed),
        in_flight_ttl: Some(c.in_flight_ttl),
    }
}

pub fn attributes_from_pb(a: Vec<pb::ScenarioAttributes>) -> Option<Vec<ScenarioAttributes>> {
    if a.is_empty() {
        return None;
    }
    Some(
        a.into_iter()
            .map(|a| ScenarioAttributes {
                controlled_agents: a.controlled_agents,
                mean_speed: a.mean_speed,
                mean_pairwise_distance: a.mean_pairwise_distance,
                family: a.family,
            })
            .collect(),
    )
}

pub fn info_to_pb(name: &str, s: &CurriculumState) -> pb::CurriculumInfo {
    pb::CurriculumInfo {
        name: name.to_string(),
        num_scenarios: s.engine.num_scenarios(),
        config: Some(config_to_pb(s.engine.config())),
        has_attributes: s.engine.attributes().is_some(),
        sampling_iteration: s.engine.iteration(),
        episodes_applied: s.counters.applied,
        episodes_duplicated: s.counters.duplicated,
        episodes_rejected: s.counters.rejected,
    }
}

pub fn episode_view(s: &pb::EpisodeSummary) -> EpisodeView<'_> {
    EpisodeView {
        scenario_id: s.scenario_id,
        discounted_return: &s.discounted_return,
        mean_value: &s.mean_value,
        mean_abs_gae: &s.mean_abs_gae,
        mean_pos_gae: &s.mean_pos_gae,
        goal_reached: &s.goal_reached,
        collided: &s.collided,
        offroad: &s.offroad,
        ade: &s.ade,
        act_mae: &s.act_mae,
    }
}

fn entry_to_pb(e: ScoredEntry) -> pb::ScoredScenario {
    pb::ScoredScenario {
        scenario_id: e.scenario_id,
        rank: e.rank,
        score: e.score,
        p_replay: e.p_replay,
        last_sampled: e.last_sampled,
    }
}

pub fn buffer_state_to_pb(name: &str, v: BufferView) -> pb::BufferState {
    pb::BufferState {
        curriculum: name.to_string(),
        sampling_iteration: v.iteration,
        num_scenarios: v.num_scenarios,
        buffer_size: v.buffer_size,
        unseen: v.unseen,
        in_flight: v.in_flight,
        pending: v.pending,
        top: v.top.into_iter().map(entry_to_pb).collect(),
        distribution: v.distribution.into_iter().map(entry_to_pb).collect(),
        replay_entropy: v.replay_entropy,
        top10_share: v.top10_share,
        mean_staleness: v.mean_staleness,
    }
}
