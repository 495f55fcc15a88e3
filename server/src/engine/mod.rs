//! The curriculum engine: Prioritized Level Replay, domain randomization and
//! heuristic curricula over a training set of N scenarios (SPEC §2, paper eqs. 1–3,
//! Algorithms 2–3).
//!
//! Pure and synchronous: no tonic, no tokio, no clock, no I/O. Every bit of state is
//! plain data in [`Engine`]; [`Engine::snapshot`] / [`Engine::restore`] round-trip it
//! exactly (RNG included), so a restored curriculum continues the same sample
//! sequence. Structures that are derivable from that data (the rank index, the
//! staleness tree, the rank-weight table) are rebuilt on restore, never stored.
//!
//! # Scenario life cycle
//! `Unseen` → (sampled as new) → `InFlight` → (first score folded) → `Scored`.
//! `InFlight` expires back to `Unseen` after `in_flight_ttl` sampling iterations
//! without a report; `Scored` returns to `Unseen` when evicted beyond `buffer_max`.
//! A report for an `Unseen` scenario (a late report after expiry or eviction, or a
//! scenario another job picked) is accepted and makes it `Scored`.
//!
//! # Cost per SampleScenarios(count = W)
//! Folding K pending scenarios: O(K (log N + B)) with B the rank-index block size;
//! each replay draw: O(log N) (rank from a cumulative table by binary search, then an
//! order-statistic select; or one Fenwick descent for the staleness term); each new
//! draw: O(1). Combined utilities (a list) re-rank the buffer at each fold that
//! changed a score, O(U·n log n); a single utility never sorts.

pub mod config;
pub mod fenwick;
pub mod rank_index;
pub mod rng;
pub mod utility;

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

pub use config::{CurriculumConfig, Heuristic, ReplayDecision, Strategy, Utility, MAX_SCENARIOS};
use fenwick::StalenessTree;
use rank_index::{key_id, rank_key, RankIndex};
use rng::Rng;
pub use utility::{score_episode, EpisodeView};

/// Max controlled agents per episode summary (GPUDrive's per-world object cap).
pub const MAX_AGENTS_PER_EPISODE: usize = 64;
/// Max scenarios per SampleScenarios call.
pub const MAX_SAMPLE_COUNT: u32 = 65_536;

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// A value outside its documented range; `field` names it as the proto does.
    #[error("{field}: {message}")]
    InvalidArgument { field: String, message: String },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> EngineError {
    EngineError::InvalidArgument { field: field.into(), message: message.into() }
}

/// Per-scenario attributes used by heuristic curricula and analysis.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScenarioAttributes {
    pub controlled_agents: u32,
    /// m/s
    pub mean_speed: f64,
    /// metres
    pub mean_pairwise_distance: f64,
    pub family: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum Status {
    Unseen = 0,
    InFlight = 1,
    Scored = 2,
}

/// The result of one SampleScenarios call.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sample {
    pub scenario_ids: Vec<u32>,
    /// Per id: drawn from the replay distribution (true) or new / uniform (false).
    pub replayed: Vec<bool>,
    pub iteration: u64,
}

/// One scored scenario as dashboards see it.
#[derive(Clone, Debug, PartialEq)]
pub struct ScoredEntry {
    pub scenario_id: u32,
    /// 1 = highest score.
    pub rank: u32,
    pub score: f64,
    pub p_replay: f64,
    pub last_sampled: u64,
}

/// A read-only summary of the sampler (GetBufferState, metrics).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BufferView {
    pub iteration: u64,
    pub num_scenarios: u32,
    pub buffer_size: u32,
    pub unseen: u32,
    pub in_flight: u32,
    pub pending: u32,
    pub top: Vec<ScoredEntry>,
    pub distribution: Vec<ScoredEntry>,
    pub replay_entropy: f64,
    pub top10_share: f64,
    pub mean_staleness: f64,
}

/// Everything that defines an engine, and nothing derivable: what is persisted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EngineSnapshot {
    pub format_version: u32,
    pub num_scenarios: u32,
    pub config: CurriculumConfig,
    pub attributes: Option<Vec<ScenarioAttributes>>,
    pub iteration: u64,
    pub rng: Rng,
    pub status: Vec<Status>,
    pub last_sampled: Vec<u64>,
    pub score: Vec<f64>,
    pub utility_scores: Vec<f64>,
    pub pending_sum: Vec<f64>,
    pub pending_count: Vec<u32>,
    pub dirty: Vec<u32>,
    pub r_max: Vec<Vec<f32>>,
    pub unseen: Vec<u32>,
    pub in_flight_queue: VecDeque<(u64, u32)>,
}

const SNAPSHOT_FORMAT: u32 = 1;
const CDF_STRIDE: usize = 256;
const NOT_UNSEEN: u32 = u32::MAX;

/// A curriculum's sampler state. Per-scenario data is struct-of-arrays indexed by
/// scenario id; `utility_scores` and `pending_sum` are `N × U` row-major.
#[derive(Clone, Debug)]
pub struct Engine {
    n: u32,
    config: CurriculumConfig,
    attributes: Option<Vec<ScenarioAttributes>>,
    /// l: SampleScenarios calls so far.
    iteration: u64,
    rng: Rng,
    status: Vec<Status>,
    /// l_i: iteration scenario i was last sampled (0 = never).
    last_sampled: Vec<u64>,
    /// The ranking score of each scored scenario: the moving average of its
    /// utility, or, for a list of utilities, minus its mean rank across them.
    score: Vec<f64>,
    /// Per-utility moving averages, only kept when more than one utility is used.
    utility_scores: Vec<f64>,
    pending_sum: Vec<f64>,
    pending_count: Vec<u32>,
    /// Scenario ids with pending_count > 0, each once.
    dirty: Vec<u32>,
    /// Per scenario, per controlled agent: best discounted return ever reported
    /// (maxmc). Empty vectors when maxmc is not used or nothing was reported.
    r_max: Vec<Vec<f32>>,
    /// Unseen ids (order matters for determinism) and each id's position in it.
    unseen: Vec<u32>,
    unseen_pos: Vec<u32>,
    /// (iteration sampled, id) of scenarios that were sampled as new, oldest first.
    in_flight_queue: VecDeque<(u64, u32)>,

    // ---- derived, rebuilt on restore ----
    ranking: RankIndex,
    staleness: StalenessTree,
    /// rank_cdf[k] = Σ_{r=1..k} r^(-1/β); rank_cdf[0] = 0.
    rank_cdf: Vec<f64>,
    /// rank_cdf[j · CDF_STRIDE]: a coarse copy small enough to stay in cache, so
    /// a rank draw touches the big table only within one stride.
    cdf_coarse: Vec<f64>,
    /// Heuristic strategy: ids best first.
    heuristic_order: Vec<u32>,
}

/// Checks one episode summary against a curriculum of `n` scenarios; errors name
/// the field (and agent index) the way the proto spells it.
pub fn validate_episode(ep: &EpisodeView<'_>, n: u32) -> Result<(), EngineError> {
    if ep.scenario_id >= n {
        return Err(invalid("scenario_id", format!("{} is outside [0, {n})", ep.scenario_id)));
    }
    let len = ep.agents();
    if len == 0 || len > MAX_AGENTS_PER_EPISODE {
        return Err(invalid(
            "discounted_return",
            format!("has {len} agents; expected 1 to {MAX_AGENTS_PER_EPISODE}"),
        ));
    }
    let lens = [
        ("mean_value", ep.mean_value.len()),
        ("mean_abs_gae", ep.mean_abs_gae.len()),
        ("mean_pos_gae", ep.mean_pos_gae.len()),
        ("goal_reached", ep.goal_reached.len()),
        ("collided", ep.collided.len()),
        ("offroad", ep.offroad.len()),
        ("ade", ep.ade.len()),
        ("act_mae", ep.act_mae.len()),
    ];
    for (field, l) in lens {
        if l != len {
            return Err(invalid(field, format!("has {l} entries; discounted_return has {len}")));
        }
    }
    let floats: [(&str, &[f32]); 6] = [
        ("discounted_return", ep.discounted_return),
        ("mean_value", ep.mean_value),
        ("mean_abs_gae", ep.mean_abs_gae),
        ("mean_pos_gae", ep.mean_pos_gae),
        ("ade", ep.ade),
        ("act_mae", ep.act_mae),
    ];
    for (field, xs) in floats {
        for (i, x) in xs.iter().enumerate() {
            if !x.is_finite() {
                return Err(invalid(format!("{field}[{i}]"), format!("{x} is not finite")));
            }
        }
    }
    for (field, xs) in [("mean_abs_gae", ep.mean_abs_gae), ("mean_pos_gae", ep.mean_pos_gae), ("ade", ep.ade)] {
        if let Some(i) = xs.iter().position(|&x| x < 0.0) {
            return Err(invalid(format!("{field}[{i}]"), format!("{} is negative; expected >= 0", xs[i])));
        }
    }
    if let Some(i) = ep.act_mae.iter().position(|&x| !(0.0..=1.0).contains(&x)) {
        return Err(invalid(format!("act_mae[{i}]"), format!("{} is outside [0, 1]", ep.act_mae[i])));
    }
    Ok(())
}

impl Engine {
    /// A fresh curriculum: every scenario unseen, l = 0.
    pub fn new(
        n: u32,
        config: CurriculumConfig,
        attributes: Option<Vec<ScenarioAttributes>>,
    ) -> Result<Engine, EngineError> {
        let config = config.validate(n, attributes.is_some())?;
        if let Some(attrs) = &attributes {
            if attrs.len() != n as usize {
                return Err(invalid("attributes", format!("has {} entries; expected num_scenarios = {n}", attrs.len())));
            }
            for (i, a) in attrs.iter().enumerate() {
                if !a.mean_speed.is_finite() {
                    return Err(invalid(format!("attributes[{i}].mean_speed"), format!("{} is not finite", a.mean_speed)));
                }
                if !a.mean_pairwise_distance.is_finite() {
                    return Err(invalid(
                        format!("attributes[{i}].mean_pairwise_distance"),
                        format!("{} is not finite", a.mean_pairwise_distance),
                    ));
                }
            }
        }
        let nu = n as usize;
        let u = config.utilities.len();
        let snapshot = EngineSnapshot {
            format_version: SNAPSHOT_FORMAT,
            num_scenarios: n,
            rng: Rng::seed_from(config.seed),
            utility_scores: if u > 1 { vec![0.0; nu * u] } else { Vec::new() },
            pending_sum: vec![0.0; nu * u],
            config,
            attributes,
            iteration: 0,
            status: vec![Status::Unseen; nu],
            last_sampled: vec![0; nu],
            score: vec![0.0; nu],
            pending_count: vec![0; nu],
            dirty: Vec::new(),
            r_max: vec![Vec::new(); nu],
            unseen: (0..n).collect(),
            in_flight_queue: VecDeque::new(),
        };
        Engine::restore(snapshot)
    }

    /// Rebuilds an engine from its snapshot; the derived structures are recomputed.
    pub fn restore(s: EngineSnapshot) -> Result<Engine, EngineError> {
        if s.format_version != SNAPSHOT_FORMAT {
            return Err(invalid("format_version", format!("{} is not supported; expected {SNAPSHOT_FORMAT}", s.format_version)));
        }
        let n = s.num_scenarios as usize;
        let u = s.config.utilities.len();
        let sizes_ok = s.status.len() == n
            && s.last_sampled.len() == n
            && s.score.len() == n
            && s.pending_count.len() == n
            && s.r_max.len() == n
            && s.pending_sum.len() == n * u
            && (u == 1 || s.utility_scores.len() == n * u);
        if !sizes_ok {
            return Err(invalid("snapshot", "per-scenario arrays do not match num_scenarios"));
        }
        let mut unseen_pos = vec![NOT_UNSEEN; n];
        for (p, &id) in s.unseen.iter().enumerate() {
            if id as usize >= n || s.status[id as usize] != Status::Unseen {
                return Err(invalid("snapshot.unseen", format!("id {id} is not an unseen scenario")));
            }
            unseen_pos[id as usize] = p as u32;
        }
        let mut keys: Vec<u128> = (0..n)
            .filter(|&i| s.status[i] == Status::Scored)
            .map(|i| rank_key(s.score[i], i as u32))
            .collect();
        keys.sort_unstable();
        let staleness =
            StalenessTree::from_members(n, |i| (s.status[i] == Status::Scored).then(|| s.last_sampled[i]));
        let mut e = Engine {
            n: s.num_scenarios,
            ranking: RankIndex::from_sorted(keys),
            staleness,
            rank_cdf: vec![0.0],
            cdf_coarse: vec![0.0],
            heuristic_order: Vec::new(),
            config: s.config,
            attributes: s.attributes,
            iteration: s.iteration,
            rng: s.rng,
            status: s.status,
            last_sampled: s.last_sampled,
            score: s.score,
            utility_scores: s.utility_scores,
            pending_sum: s.pending_sum,
            pending_count: s.pending_count,
            dirty: s.dirty,
            r_max: s.r_max,
            unseen: s.unseen,
            unseen_pos,
            in_flight_queue: s.in_flight_queue,
        };
        if e.config.strategy == Strategy::Heuristic {
            e.build_heuristic_order();
            e.ensure_cdf(n);
        }
        e.ensure_cdf(e.ranking.len());
        Ok(e)
    }

    /// The engine's defining data; `Engine::restore(e.snapshot())` behaves exactly as `e`.
    pub fn snapshot(&self) -> EngineSnapshot {
        EngineSnapshot {
            format_version: SNAPSHOT_FORMAT,
            num_scenarios: self.n,
            config: self.config.clone(),
            attributes: self.attributes.clone(),
            iteration: self.iteration,
            rng: self.rng.clone(),
            status: self.status.clone(),
            last_sampled: self.last_sampled.clone(),
            score: self.score.clone(),
            utility_scores: self.utility_scores.clone(),
            pending_sum: self.pending_sum.clone(),
            pending_count: self.pending_count.clone(),
            dirty: self.dirty.clone(),
            r_max: self.r_max.clone(),
            unseen: self.unseen.clone(),
            in_flight_queue: self.in_flight_queue.clone(),
        }
    }

    pub fn num_scenarios(&self) -> u32 {
        self.n
    }
    pub fn config(&self) -> &CurriculumConfig {
        &self.config
    }
    pub fn attributes(&self) -> Option<&[ScenarioAttributes]> {
        self.attributes.as_deref()
    }
    pub fn iteration(&self) -> u64 {
        self.iteration
    }
    pub fn status(&self, id: u32) -> Status {
        self.status[id as usize]
    }
    pub fn score(&self, id: u32) -> Option<f64> {
        (self.status[id as usize] == Status::Scored).then(|| self.score[id as usize])
    }
    pub fn buffer_size(&self) -> usize {
        self.ranking.len()
    }
    pub fn unseen_count(&self) -> usize {
        self.unseen.len()
    }
    pub fn in_flight_count(&self) -> usize {
        self.n as usize - self.unseen.len() - self.ranking.len()
    }
    pub fn pending_count(&self) -> usize {
        self.dirty.len()
    }

    fn build_heuristic_order(&mut self) {
        let (Some(h), Some(attrs)) = (self.config.heuristic, self.attributes.as_ref()) else {
            return;
        };
        let mut keys: Vec<u128> = attrs
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let v = match h {
                    Heuristic::Dense => a.controlled_agents as f64,
                    Heuristic::Sparse => -(a.controlled_agents as f64),
                    Heuristic::Fast => a.mean_speed,
                    Heuristic::Far => a.mean_pairwise_distance,
                };
                rank_key(v, i as u32)
            })
            .collect();
        keys.sort_unstable();
        self.heuristic_order = keys.into_iter().map(key_id).collect();
    }

    /// Extends the cumulative rank-weight table to cover ranks 1..=len.
    fn ensure_cdf(&mut self, len: usize) {
        let inv_beta = 1.0 / self.config.temperature;
        let mut acc = *self.rank_cdf.last().expect("cdf starts with 0");
        for r in self.rank_cdf.len()..=len {
            acc += (r as f64).powf(-inv_beta);
            self.rank_cdf.push(acc);
            if r % CDF_STRIDE == 0 {
                self.cdf_coarse.push(acc);
            }
        }
    }

    /// The 0-based rank position r < n with rank_cdf[r] <= u < rank_cdf[r + 1],
    /// for u in [0, rank_cdf[n]).
    #[inline]
    fn rank_for(&self, u: f64, n: usize) -> usize {
        // Coarse: the last stride start whose cumulative weight is <= u.
        let j = self.cdf_coarse.partition_point(|&c| c <= u).saturating_sub(1);
        let lo = j * CDF_STRIDE;
        let hi = (lo + CDF_STRIDE).min(n);
        let r = lo + self.rank_cdf[lo + 1..=hi].partition_point(|&c| c <= u);
        r.min(n - 1)
    }

    #[inline]
    fn rank_weight(&self, rank: usize) -> f64 {
        self.rank_cdf[rank] - self.rank_cdf[rank - 1]
    }

    /// Records one validated episode's scores as pending for its scenario; they are
    /// folded into the ranking at the next [`Engine::sample`].
    pub fn report(&mut self, ep: &EpisodeView<'_>) -> Result<(), EngineError> {
        validate_episode(ep, self.n)?;
        let id = ep.scenario_id as usize;
        let u = self.config.utilities.len();
        for k in 0..u {
            let s = score_episode(self.config.utilities[k], ep, &mut self.r_max[id]);
            self.pending_sum[id * u + k] += s;
        }
        if self.pending_count[id] == 0 {
            self.dirty.push(id as u32);
        }
        self.pending_count[id] += 1;
        Ok(())
    }

    fn unseen_remove(&mut self, id: u32) {
        let p = self.unseen_pos[id as usize];
        debug_assert_ne!(p, NOT_UNSEEN);
        let last = *self.unseen.last().expect("non-empty");
        self.unseen.swap_remove(p as usize);
        if last != id {
            self.unseen_pos[last as usize] = p;
        }
        self.unseen_pos[id as usize] = NOT_UNSEEN;
    }

    fn unseen_push(&mut self, id: u32) {
        self.unseen_pos[id as usize] = self.unseen.len() as u32;
        self.unseen.push(id);
        self.status[id as usize] = Status::Unseen;
    }

    /// Turns a not-yet-scored scenario into a buffer member.
    fn enter_buffer(&mut self, id: u32) {
        if self.status[id as usize] == Status::Unseen {
            self.unseen_remove(id);
        }
        self.status[id as usize] = Status::Scored;
        self.staleness.insert(id as usize, self.last_sampled[id as usize]);
    }

    /// Folds pending episode means into scores with the α rule.
    fn fold_pending(&mut self) {
        if self.dirty.is_empty() {
            return;
        }
        let alpha = self.config.score_ema;
        let u = self.config.utilities.len();
        let dirty = std::mem::take(&mut self.dirty);
        for &id in &dirty {
            let i = id as usize;
            let count = self.pending_count[i] as f64;
            let was_scored = self.status[i] == Status::Scored;
            if u == 1 {
                let mean = self.pending_sum[i] / count;
                let new = if was_scored { (1.0 - alpha) * self.score[i] + alpha * mean } else { mean };
                if was_scored {
                    self.ranking.remove(rank_key(self.score[i], id));
                } else {
                    self.enter_buffer(id);
                }
                self.score[i] = new;
                self.ranking.insert(rank_key(new, id));
            } else {
                for k in 0..u {
                    let mean = self.pending_sum[i * u + k] / count;
                    let old = self.utility_scores[i * u + k];
                    self.utility_scores[i * u + k] = if was_scored { (1.0 - alpha) * old + alpha * mean } else { mean };
                }
                if !was_scored {
                    self.enter_buffer(id);
                }
            }
            self.pending_sum[i * u..(i + 1) * u].iter_mut().for_each(|x| *x = 0.0);
            self.pending_count[i] = 0;
        }
        self.dirty = dirty;
        self.dirty.clear();
        if u > 1 {
            self.rerank_combined();
        }
        self.ensure_cdf(self.ranking.len());
    }

    /// Averaged-rank combination of several utilities: each scored scenario's
    /// ranking score is minus its mean rank over the utilities (ties by id).
    fn rerank_combined(&mut self) {
        let u = self.config.utilities.len();
        let members: Vec<u32> = (0..self.n).filter(|&i| self.status[i as usize] == Status::Scored).collect();
        let mut rank_sum = vec![0.0f64; self.n as usize];
        let mut keys: Vec<u128> = Vec::with_capacity(members.len());
        for k in 0..u {
            keys.clear();
            keys.extend(members.iter().map(|&id| rank_key(self.utility_scores[id as usize * u + k], id)));
            keys.sort_unstable();
            for (r, key) in keys.iter().enumerate() {
                rank_sum[key_id(*key) as usize] += (r + 1) as f64;
            }
        }
        keys.clear();
        for &id in &members {
            let s = -(rank_sum[id as usize] / u as f64);
            self.score[id as usize] = s;
            keys.push(rank_key(s, id));
        }
        keys.sort_unstable();
        self.ranking = RankIndex::from_sorted(keys);
    }

    /// Discards the lowest-ranked members beyond `buffer_max` (back to unseen).
    fn evict(&mut self) {
        while self.ranking.len() > self.config.buffer_max as usize {
            let key = self.ranking.last().expect("non-empty");
            self.ranking.remove(key);
            let id = key_id(key);
            self.staleness.remove(id as usize, self.last_sampled[id as usize]);
            self.unseen_push(id);
        }
    }

    /// In-flight scenarios sampled more than `in_flight_ttl` iterations ago and
    /// still unreported go back to unseen.
    fn expire_in_flight(&mut self) {
        let ttl = self.config.in_flight_ttl as u64;
        while let Some(&(at, id)) = self.in_flight_queue.front() {
            if self.iteration - at <= ttl {
                break;
            }
            self.in_flight_queue.pop_front();
            let i = id as usize;
            if self.status[i] == Status::InFlight && self.last_sampled[i] == at {
                self.unseen_push(id);
            }
        }
    }

    /// One replay draw from P_replay = (1 − ρ)·P_score + ρ·P_stale.
    #[inline]
    fn draw_replay(&mut self, stale_total: u64) -> u32 {
        let use_stale = self.rng.bernoulli(self.config.staleness_coef);
        if use_stale && stale_total > 0 {
            let u = self.rng.below(stale_total);
            return self.staleness.find(self.iteration, u) as u32;
        }
        let n = self.ranking.len();
        let total = self.rank_cdf[n];
        let u = self.rng.next_f64() * total;
        key_id(self.ranking.select(self.rank_for(u, n)))
    }

    /// One SampleScenarios call (Algorithm 2): l ← l + 1, fold, evict, expire, draw.
    pub fn sample(&mut self, count: u32, out: &mut Sample) -> Result<(), EngineError> {
        if count == 0 || count > MAX_SAMPLE_COUNT {
            return Err(invalid("count", format!("{count} is outside [1, {MAX_SAMPLE_COUNT}]")));
        }
        self.iteration += 1;
        self.fold_pending();
        if self.config.strategy == Strategy::Plr {
            self.evict();
        }
        self.expire_in_flight();
        out.scenario_ids.clear();
        out.replayed.clear();
        out.iteration = self.iteration;
        match self.config.strategy {
            Strategy::DomainRandomization => {
                for _ in 0..count {
                    let id = self.rng.below(self.n as u64) as u32;
                    out.scenario_ids.push(id);
                    out.replayed.push(false);
                }
            }
            Strategy::Heuristic => {
                let n = self.n as usize;
                let total = self.rank_cdf[n];
                for _ in 0..count {
                    let u = self.rng.next_f64() * total;
                    out.scenario_ids.push(self.heuristic_order[self.rank_for(u, n)]);
                    out.replayed.push(true);
                }
            }
            Strategy::Plr => self.draw_plr(count, out),
        }
        self.mark_sampled(out);
        Ok(())
    }

    fn draw_plr(&mut self, count: u32, out: &mut Sample) {
        let l = self.iteration;
        // P_replay is fixed for the whole call: new draws do not enter the ranking
        // and staleness is updated only after every draw.
        let stale_total = self.staleness.total(l);
        let d = self.config.replay_rate;
        let replay_this_call = self.rng.bernoulli(d);
        for _ in 0..count {
            let want_replay = match self.config.replay_decision {
                ReplayDecision::PerCall => replay_this_call,
                ReplayDecision::PerWorld => self.rng.bernoulli(d),
            };
            let have_buffer = !self.ranking.is_empty();
            if have_buffer && (want_replay || self.unseen.is_empty()) {
                let id = self.draw_replay(stale_total);
                out.scenario_ids.push(id);
                out.replayed.push(true);
            } else if !self.unseen.is_empty() {
                let p = self.rng.below(self.unseen.len() as u64) as usize;
                let id = self.unseen[p];
                self.unseen_remove(id);
                self.status[id as usize] = Status::InFlight;
                out.scenario_ids.push(id);
                out.replayed.push(false);
            } else {
                // Nothing scored and nothing unseen: every scenario is in flight
                // (count > N, or workers that have not reported yet). Fall back to
                // uniform over Θ rather than fail the call.
                let id = self.rng.below(self.n as u64) as u32;
                out.scenario_ids.push(id);
                out.replayed.push(false);
            }
        }
    }

    /// l_θ ← l for every sampled θ; unseen ones drawn by DR / heuristic become in flight.
    fn mark_sampled(&mut self, out: &Sample) {
        let l = self.iteration;
        for &id in &out.scenario_ids {
            let i = id as usize;
            match self.status[i] {
                Status::Scored => {
                    self.staleness.touch(i, self.last_sampled[i], l);
                    self.last_sampled[i] = l;
                }
                Status::Unseen => {
                    self.unseen_remove(id);
                    self.status[i] = Status::InFlight;
                    self.last_sampled[i] = l;
                    self.in_flight_queue.push_back((l, id));
                }
                Status::InFlight => {
                    if self.last_sampled[i] != l {
                        self.last_sampled[i] = l;
                        self.in_flight_queue.push_back((l, id));
                    }
                }
            }
        }
    }

    /// P_replay(θ) for every scored scenario, in rank order, as the next
    /// SampleScenarios call would draw replays if no report arrives before it
    /// (staleness at l + 1). For `heuristic`, the fixed rank distribution over all
    /// of Θ; for domain randomization, 1/N.
    pub fn replay_distribution(&self) -> Vec<ScoredEntry> {
        match self.config.strategy {
            Strategy::Plr => {
                let n = self.ranking.len();
                if n == 0 {
                    return Vec::new();
                }
                let l = self.iteration + 1;
                let stale_total = self.staleness.total(l) as f64;
                let total = self.rank_cdf[n];
                let rho = self.config.staleness_coef;
                self.ranking
                    .iter()
                    .enumerate()
                    .map(|(r, key)| {
                        let id = key_id(key);
                        let p_score = self.rank_weight(r + 1) / total;
                        let li = self.last_sampled[id as usize];
                        let p = if stale_total > 0.0 {
                            (1.0 - rho) * p_score + rho * (l - li) as f64 / stale_total
                        } else {
                            p_score
                        };
                        ScoredEntry { scenario_id: id, rank: r as u32 + 1, score: self.score[id as usize], p_replay: p, last_sampled: li }
                    })
                    .collect()
            }
            Strategy::Heuristic => {
                let n = self.n as usize;
                let total = self.rank_cdf[n];
                let attrs = self.attributes.as_ref().expect("heuristic has attributes");
                self.heuristic_order
                    .iter()
                    .enumerate()
                    .map(|(r, &id)| {
                        let a = &attrs[id as usize];
                        let score = match self.config.heuristic.expect("validated") {
                            Heuristic::Dense | Heuristic::Sparse => a.controlled_agents as f64,
                            Heuristic::Fast => a.mean_speed,
                            Heuristic::Far => a.mean_pairwise_distance,
                        };
                        ScoredEntry {
                            scenario_id: id,
                            rank: r as u32 + 1,
                            score,
                            p_replay: self.rank_weight(r + 1) / total,
                            last_sampled: self.last_sampled[id as usize],
                        }
                    })
                    .collect()
            }
            Strategy::DomainRandomization => {
                let p = 1.0 / self.n as f64;
                self.ranking
                    .iter()
                    .enumerate()
                    .map(|(r, key)| {
                        let id = key_id(key);
                        ScoredEntry {
                            scenario_id: id,
                            rank: r as u32 + 1,
                            score: self.score[id as usize],
                            p_replay: p,
                            last_sampled: self.last_sampled[id as usize],
                        }
                    })
                    .collect()
            }
        }
    }

    /// Dashboard view: counts, the top `top_k` entries, optionally the full
    /// distribution, and its entropy / top-10 share / mean staleness.
    pub fn view(&self, top_k: usize, include_distribution: bool) -> BufferView {
        let dist = self.replay_distribution();
        let entropy = if self.config.strategy == Strategy::DomainRandomization {
            (self.n as f64).ln()
        } else {
            -dist.iter().filter(|e| e.p_replay > 0.0).map(|e| e.p_replay * e.p_replay.ln()).sum::<f64>()
        };
        let top10_share = if self.config.strategy == Strategy::DomainRandomization {
            10.0f64.min(self.n as f64) / self.n as f64
        } else {
            dist.iter().take(10).map(|e| e.p_replay).sum()
        };
        let members = self.ranking.len();
        let mean_staleness = if members == 0 {
            0.0
        } else {
            self.staleness.total(self.iteration) as f64 / members as f64
        };
        BufferView {
            iteration: self.iteration,
            num_scenarios: self.n,
            buffer_size: members as u32,
            unseen: self.unseen.len() as u32,
            in_flight: self.in_flight_count() as u32,
            pending: self.dirty.len() as u32,
            top: dist.iter().take(top_k).cloned().collect(),
            distribution: if include_distribution { dist } else { Vec::new() },
            replay_entropy: entropy,
            top10_share,
            mean_staleness,
        }
    }

    /// Scores of the ranked buffer at quantiles `qs` ∈ [0, 1] (0 = lowest score),
    /// O(log N) each; None when the buffer is empty.
    pub fn score_quantiles(&self, qs: &[f64]) -> Option<Vec<f64>> {
        let n = self.ranking.len();
        if n == 0 {
            return None;
        }
        Some(
            qs.iter()
                .map(|q| {
                    // Rank position 0 holds the highest score.
                    let pos = ((1.0 - q.clamp(0.0, 1.0)) * (n - 1) as f64).round() as usize;
                    self.score[key_id(self.ranking.select(pos)) as usize]
                })
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests;
