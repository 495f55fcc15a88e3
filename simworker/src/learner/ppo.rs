//! Self-play PPO: rollout storage, GAE, the clipped-objective update, action sampling
//! and checkpoints.
//!
//! The loop that feeds it lives in [`crate::worker`]; this module knows nothing about
//! worlds, curricula or episodes beyond "agent-slot trajectories that end at a done".

use std::path::Path;

use anyhow::Context as _;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::config::PpoConfig;
use super::network::{BatchTensors, PolicyNet};
use super::normalize::ObsNormalizer;
use super::obs::{DenseBatch, ObsStore};
use crate::sim::NUM_ACTIONS;

const NO_NEXT: u32 = u32::MAX;

/// One batch of experience from all worlds, in time order. Trajectories are per agent
/// slot: `next[i]` is the index of the same slot's following transition in this batch,
/// or `NO_NEXT` when the trajectory ended (`done`) or continues past the batch (then
/// the caller's bootstrap value is used). Cleared, not reallocated, after each update.
#[derive(Default)]
pub struct Rollout {
    pub obs: ObsStore,
    pub slot: Vec<u32>,
    pub action: Vec<u8>,
    pub logp: Vec<f32>,
    pub value: Vec<f32>,
    pub reward: Vec<f32>,
    pub done: Vec<bool>,
    next: Vec<u32>,
    last_of_slot: Vec<u32>,
}

impl Rollout {
    pub fn new(num_slots: usize) -> Self {
        Self {
            obs: ObsStore::new(),
            last_of_slot: vec![NO_NEXT; num_slots],
            ..Default::default()
        }
    }

    pub fn len(&self) -> usize {
        self.slot.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slot.is_empty()
    }

    pub fn clear(&mut self) {
        self.obs.clear();
        for v in [&mut self.logp, &mut self.value, &mut self.reward] {
            v.clear();
        }
        self.slot.clear();
        self.action.clear();
        self.done.clear();
        self.next.clear();
        self.last_of_slot.fill(NO_NEXT);
    }

    /// Records one agent-step. `obs_row` indexes `step_obs`, the store the action was
    /// computed from.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        slot: usize,
        step_obs: &ObsStore,
        obs_row: usize,
        action: u8,
        logp: f32,
        value: f32,
        reward: f32,
        done: bool,
    ) {
        let i = self.slot.len() as u32;
        self.obs.push_from(step_obs, obs_row);
        self.slot.push(slot as u32);
        self.action.push(action);
        self.logp.push(logp);
        self.value.push(value);
        self.reward.push(reward);
        self.done.push(done);
        self.next.push(NO_NEXT);
        let prev = self.last_of_slot[slot];
        if prev != NO_NEXT {
            self.next[prev as usize] = i;
        }
        self.last_of_slot[slot] = if done { NO_NEXT } else { i };
    }

    /// GAE(γ, λ) advantages over every trajectory in the batch. `bootstrap(slot)` is
    /// V(o) of the slot's current observation for trajectories cut by the batch end.
    pub fn advantages(
        &self,
        gamma: f32,
        lambda: f32,
        bootstrap: impl Fn(usize) -> f32,
    ) -> Vec<f32> {
        let mut adv = vec![0.0f32; self.len()];
        for i in (0..self.len()).rev() {
            let (next_value, next_adv) = if self.done[i] {
                (0.0, 0.0)
            } else if self.next[i] != NO_NEXT {
                let j = self.next[i] as usize;
                (self.value[j], adv[j])
            } else {
                (bootstrap(self.slot[i] as usize), 0.0)
            };
            let not_done = if self.done[i] { 0.0 } else { 1.0 };
            let delta = self.reward[i] + gamma * next_value * not_done - self.value[i];
            adv[i] = delta + gamma * lambda * not_done * next_adv;
        }
        adv
    }
}

/// GAE over one finished episode of one agent (terminal at the end), used for the
/// episode summaries' `mean_abs_gae` / `mean_pos_gae`.
pub fn episode_gae(rewards: &[f32], values: &[f32], gamma: f32, lambda: f32) -> Vec<f32> {
    let mut adv = vec![0.0f32; rewards.len()];
    let mut next_adv = 0.0;
    let mut next_value = 0.0;
    for t in (0..rewards.len()).rev() {
        let delta = rewards[t] + gamma * next_value - values[t];
        next_adv = delta + gamma * lambda * next_adv;
        adv[t] = next_adv;
        next_value = values[t];
    }
    adv
}

/// Means over one update, for logs and CSV.
#[derive(Clone, Debug, Default, Serialize)]
pub struct UpdateStats {
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub approx_kl: f32,
    pub clip_frac: f32,
    pub grad_norm: f32,
    pub explained_variance: f32,
    pub minibatches: usize,
}

/// What a checkpoint's `meta.json` holds besides the weights and optimizer state.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub updates: u64,
    pub agent_steps: u64,
    pub config: PpoConfig,
    /// Observation statistics: part of the policy (the weights expect them).
    #[serde(default)]
    pub obs_norm: ObsNormalizer,
}

/// The learner: the network on an autodiff device, a frozen inference copy for rollouts,
/// and Adam.
pub struct Learner {
    pub config: PpoConfig,
    device: Device,
    model: PolicyNet,
    infer: PolicyNet,
    optim: ModuleOptimizer,
    rng: StdRng,
    obs_norm: ObsNormalizer,
    /// Policy updates applied so far; reported as `policy_version` in summaries.
    pub updates: u64,
}

/// Result of one batched forward pass for acting.
pub struct Act {
    pub actions: Vec<u8>,
    pub logp: Vec<f32>,
    pub value: Vec<f32>,
}

impl Learner {
    /// `device` is the plain compute device (e.g. `Device::flex()`); autodiff is added here.
    pub fn new(config: PpoConfig, device: Device, seed: u64) -> anyhow::Result<Self> {
        config.validate().map_err(anyhow::Error::msg)?;
        let device = device.autodiff();
        device.seed(seed);
        let model = PolicyNet::new(&config.network, &device);
        let infer = model.valid();
        let optim = AdamConfig::new().with_epsilon(config.adam_epsilon).init();
        Ok(Self {
            config,
            device,
            model,
            infer,
            optim,
            rng: StdRng::seed_from_u64(seed ^ 0x5eed_0001),
            obs_norm: ObsNormalizer::default(),
            updates: 0,
        })
    }

    fn norm(&self) -> Option<&ObsNormalizer> {
        self.config.normalize_obs.then_some(&self.obs_norm)
    }

    fn plain_device(&self) -> Device {
        self.device.clone().inner()
    }

    /// Logits and values of the rows of `obs` (inference copy, no graph).
    pub fn evaluate(&self, obs: &ObsStore) -> (Vec<f32>, Vec<f32>) {
        if obs.is_empty() {
            return (Vec::new(), Vec::new());
        }
        let rows: Vec<usize> = (0..obs.len()).collect();
        self.evaluate_dense(&obs.dense(&rows))
    }

    /// Runs the inference copy and puts the outputs back in the caller's row order.
    fn evaluate_dense(&self, d: &DenseBatch) -> (Vec<f32>, Vec<f32>) {
        let out = self
            .infer
            .forward(BatchTensors::new(d, &self.plain_device(), self.norm()));
        let sorted_logits = out
            .logits
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32 logits");
        let sorted_value = out
            .value
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32 values");
        let mut logits = vec![0.0; sorted_logits.len()];
        let mut value = vec![0.0; sorted_value.len()];
        for (j, &i) in d.order.iter().enumerate() {
            logits[i * NUM_ACTIONS..(i + 1) * NUM_ACTIONS]
                .copy_from_slice(&sorted_logits[j * NUM_ACTIONS..(j + 1) * NUM_ACTIONS]);
            value[i] = sorted_value[j];
        }
        (logits, value)
    }

    /// Chooses one action per row: sampled from the softmax (training) or its argmax
    /// (`deterministic`, evaluation).
    pub fn act(&mut self, obs: &ObsStore, deterministic: bool) -> Act {
        let (logits, value) = self.evaluate(obs);
        let n = value.len();
        let mut act = Act {
            actions: Vec::with_capacity(n),
            logp: Vec::with_capacity(n),
            value,
        };
        for row in logits.chunks_exact(NUM_ACTIONS) {
            let (a, lp) = choose(row, deterministic, &mut self.rng);
            act.actions.push(a as u8);
            act.logp.push(lp);
        }
        act
    }

    /// One PPO update over `rollout` (`update_epochs` passes of shuffled minibatches).
    pub fn update(&mut self, rollout: &Rollout, bootstrap: impl Fn(usize) -> f32) -> UpdateStats {
        let c = self.config.clone();
        let n = rollout.len();
        let adv = rollout.advantages(c.gamma, c.gae_lambda, bootstrap);
        let returns: Vec<f32> = adv.iter().zip(&rollout.value).map(|(a, v)| a + v).collect();
        let num_mb = (n / c.minibatch_size).max(1);
        let mb = n / num_mb;
        let mut idx: Vec<usize> = (0..n).collect();
        let mut st = UpdateStats::default();
        for _ in 0..c.update_epochs {
            idx.shuffle(&mut self.rng);
            for k in 0..num_mb {
                let rows = &idx[k * mb..if k + 1 == num_mb { n } else { (k + 1) * mb }];
                let s = self.minibatch_step(rollout, rows, &adv, &returns);
                st.policy_loss += s.0;
                st.value_loss += s.1;
                st.entropy += s.2;
                st.approx_kl += s.3;
                st.clip_frac += s.4;
                st.grad_norm += s.5;
                st.minibatches += 1;
            }
        }
        let m = st.minibatches.max(1) as f32;
        for x in [
            &mut st.policy_loss,
            &mut st.value_loss,
            &mut st.entropy,
            &mut st.approx_kl,
            &mut st.clip_frac,
            &mut st.grad_norm,
        ] {
            *x /= m;
        }
        st.explained_variance = explained_variance(&rollout.value, &returns);
        if self.config.normalize_obs {
            let (ego, partners, road) = rollout.obs.packed();
            self.obs_norm.update(ego, partners, road);
        }
        self.infer = self.model.valid();
        self.updates += 1;
        st
    }

    /// One gradient step on minibatch `rows`. The minibatch is processed in
    /// micro-batches of `micro_batch_size` whose gradients are summed before the single
    /// clip + Adam step: each micro-batch loss is weighted by its share of the
    /// minibatch, so the gradient equals the full minibatch's; only peak tensor sizes
    /// shrink (burn allocates per op, and big buffers cost page faults). Advantages are
    /// normalised over the whole minibatch first, as without micro-batching.
    /// Returns (policy loss, value loss, entropy, approx KL, clip fraction, grad norm).
    fn minibatch_step(
        &mut self,
        r: &Rollout,
        rows: &[usize],
        adv: &[f32],
        returns: &[f32],
    ) -> (f32, f32, f32, f32, f32, f32) {
        let c = self.config.clone();
        let b = rows.len();
        let mut a: Vec<f32> = rows.iter().map(|&i| adv[i]).collect();
        if c.norm_adv && b > 1 {
            let mean = a.iter().sum::<f32>() / b as f32;
            let var = a.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / (b - 1) as f32;
            let inv = 1.0 / (var.sqrt() + 1e-8);
            a.iter_mut().for_each(|x| *x = (*x - mean) * inv);
        }
        let micro = c.micro_batch_size.clamp(1, b);
        let mut acc = GradientsAccumulator::<PolicyNet>::new();
        let mut sums = [0.0f32; 5];
        let mut start = 0;
        while start < b {
            let end = (start + micro).min(b);
            let weight = (end - start) as f32 / b as f32;
            let s = self.micro_step(
                r,
                &rows[start..end],
                &a[start..end],
                returns,
                weight,
                &mut acc,
            );
            for (t, v) in sums.iter_mut().zip(s) {
                *t += weight * v;
            }
            start = end;
        }
        let mut grads = acc.grads();
        let norm = clip_global_norm(&self.model, &mut grads, c.max_grad_norm);
        let model = self.model.clone();
        self.model = self.optim.step(c.learning_rate, model, grads);
        (sums[0], sums[1], sums[2], sums[3], sums[4], norm)
    }

    /// Forward + backward of one micro-batch with loss weight `weight`; its gradients go
    /// into `acc`. `adv` is already normalised and aligned with `rows`. Returns the
    /// unweighted (policy loss, value loss, entropy, approx KL, clip fraction).
    fn micro_step(
        &self,
        r: &Rollout,
        rows: &[usize],
        adv: &[f32],
        returns: &[f32],
        weight: f32,
        acc: &mut GradientsAccumulator<PolicyNet>,
    ) -> [f32; 5] {
        let c = &self.config;
        let b = rows.len();
        let dev = &self.device;
        let dense = r.obs.dense(rows);
        // The network sees rows in the batch's bucket order; align every per-row input.
        let order = &dense.order;
        let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [b]), dev);
        let adv_t = t1(order.iter().map(|&j| adv[j]).collect());
        let ret_t = t1(order.iter().map(|&j| returns[rows[j]]).collect());
        let old_logp = t1(order.iter().map(|&j| r.logp[rows[j]]).collect());
        let actions = Tensor::<2, Int>::from_data(
            TensorData::new(
                order
                    .iter()
                    .map(|&j| r.action[rows[j]] as i32)
                    .collect::<Vec<i32>>(),
                [b, 1],
            ),
            dev,
        );

        let out = self
            .model
            .forward(BatchTensors::new(&dense, dev, self.norm()));
        let logp_all = log_softmax(out.logits, 1);
        let new_logp: Tensor<1> = logp_all.clone().gather(1, actions).reshape([b]);
        let entropy = (logp_all.clone().exp() * logp_all).sum_dim(1).mean().neg();
        let log_ratio = new_logp - old_logp;
        let ratio = log_ratio.clone().exp();
        let pg1 = adv_t.clone().neg() * ratio.clone();
        let pg2 = adv_t.neg() * ratio.clone().clamp(1.0 - c.clip_coef, 1.0 + c.clip_coef);
        let pg_loss = pg1.max_pair(pg2).mean();
        let v_loss = (out.value - ret_t).square().mean().mul_scalar(0.5);
        let loss = (pg_loss.clone() - entropy.clone().mul_scalar(c.ent_coef)
            + v_loss.clone().mul_scalar(c.vf_coef))
        .mul_scalar(weight);

        // Diagnostics, detached from the graph (CleanRL's approx_kl = E[(r−1) − log r]).
        let ratio_d = ratio.detach().inner();
        let log_ratio_d = log_ratio.detach().inner();
        let kl = (ratio_d.clone().sub_scalar(1.0) - log_ratio_d)
            .mean()
            .into_scalar::<f32>();
        let clip_frac = ratio_d
            .sub_scalar(1.0)
            .abs()
            .greater_elem(c.clip_coef)
            .float()
            .mean()
            .into_scalar::<f32>();

        let grads = loss.backward();
        acc.accumulate(&self.model, GradientsParams::from_grads(grads, &self.model));
        let pg = pg_loss.detach().inner().into_scalar::<f32>();
        let vl = v_loss.detach().inner().into_scalar::<f32>();
        let ent = entropy.detach().inner().into_scalar::<f32>();
        [pg, vl, ent, kl, clip_frac]
    }

    /// A fingerprint of the weights (sum of |w| over all parameters); tests use it to check
    /// that an update changed the policy.
    pub fn weight_fingerprint(&self) -> f64 {
        self.infer
            .linears()
            .iter()
            .map(|l| {
                let w = l.weight.val().abs().sum().into_scalar::<f32>() as f64;
                let b = l
                    .bias
                    .as_ref()
                    .map(|b| b.val().abs().sum().into_scalar::<f32>() as f64)
                    .unwrap_or(0.0);
                w + b
            })
            .sum()
    }

    /// Saves weights, optimizer state and step counters into `dir` (created if needed).
    pub fn save_checkpoint(&self, dir: &Path, agent_steps: u64) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating checkpoint dir {}", dir.display()))?;
        self.model
            .clone()
            .save_file(dir.join("model.bpk"))
            .map_err(|e| anyhow::anyhow!("saving model weights: {e:?}"))?;
        self.optim
            .save(dir.join("optimizer.bpk"))
            .map_err(|e| anyhow::anyhow!("saving optimizer state: {e:?}"))?;
        let meta = CheckpointMeta {
            updates: self.updates,
            agent_steps,
            config: self.config.clone(),
            obs_norm: self.obs_norm.clone(),
        };
        std::fs::write(dir.join("meta.json"), serde_json::to_string_pretty(&meta)?)?;
        Ok(())
    }

    /// Restores a checkpoint written by [`Self::save_checkpoint`]; returns its agent-step
    /// count so the caller can continue the schedule where it stopped. The network widths
    /// must match the checkpoint's.
    pub fn load_checkpoint(&mut self, dir: &Path) -> anyhow::Result<u64> {
        let meta: CheckpointMeta = serde_json::from_str(
            &std::fs::read_to_string(dir.join("meta.json"))
                .with_context(|| format!("reading {}/meta.json", dir.display()))?,
        )?;
        anyhow::ensure!(
            meta.config.network == self.config.network,
            "checkpoint network {:?} differs from the configured {:?}; pass the checkpoint's widths",
            meta.config.network,
            self.config.network
        );
        self.model = self
            .model
            .clone()
            .try_load_file(dir.join("model.bpk"))
            .map_err(|e| anyhow::anyhow!("loading {}/model.bpk: {e:?}", dir.display()))?;
        let optim = AdamConfig::new()
            .with_epsilon(self.config.adam_epsilon)
            .init();
        self.optim = optim
            .load(dir.join("optimizer.bpk"))
            .map_err(|e| anyhow::anyhow!("loading {}/optimizer.bpk: {e:?}", dir.display()))?;
        self.infer = self.model.valid();
        self.updates = meta.updates;
        self.obs_norm = meta.obs_norm;
        Ok(meta.agent_steps)
    }
}

/// Scales all gradients so their joint L2 norm is at most `max_norm`; returns the norm
/// before clipping. burn's own `GradientClipping::Norm` clips each tensor separately,
/// which is not what PPO implementations (PyTorch `clip_grad_norm_`) do.
fn clip_global_norm(model: &PolicyNet, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let linears = model.linears();
    let mut sq: Option<Tensor<1>> = None;
    let mut add = |t: Tensor<1>| {
        sq = Some(match sq.take() {
            Some(s) => s + t,
            None => t,
        })
    };
    for l in &linears {
        if let Some(g) = grads.get::<2>(l.weight.id) {
            add(g.square().sum());
        }
        if let Some(b) = &l.bias
            && let Some(g) = grads.get::<1>(b.id)
        {
            add(g.square().sum());
        }
    }
    let Some(sq) = sq else { return 0.0 };
    let norm = sq.into_scalar::<f32>().sqrt();
    if norm > max_norm && norm.is_finite() {
        let scale = max_norm / (norm + 1e-6);
        for l in &linears {
            if let Some(g) = grads.remove::<2>(l.weight.id) {
                grads.register(l.weight.id, g.mul_scalar(scale));
            }
            if let Some(b) = &l.bias
                && let Some(g) = grads.remove::<1>(b.id)
            {
                grads.register(b.id, g.mul_scalar(scale));
            }
        }
    }
    norm
}

/// 1 − Var(returns − values) / Var(returns): how much of the return the critic explains.
fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let n = values.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let var = |v: &mut dyn Iterator<Item = f64>| {
        let xs: Vec<f64> = v.collect();
        let m = xs.iter().sum::<f64>() / n;
        xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n
    };
    let vr = var(&mut returns.iter().map(|&x| x as f64));
    if vr == 0.0 {
        return 0.0;
    }
    let vd = var(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    (1.0 - vd / vr) as f32
}

/// Picks an action from one row of logits; returns it with its log-probability.
fn choose(logits: &[f32], deterministic: bool, rng: &mut StdRng) -> (usize, f32) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = logits.iter().map(|&l| (l - max).exp()).sum();
    let log_z = max + sum.ln();
    let a = if deterministic {
        logits
            .iter()
            .enumerate()
            .fold(0, |best, (i, &l)| if l > logits[best] { i } else { best })
    } else {
        let mut u = rng.random::<f32>() * sum;
        let mut pick = logits.len() - 1;
        for (i, &l) in logits.iter().enumerate() {
            u -= (l - max).exp();
            if u <= 0.0 {
                pick = i;
                break;
            }
        }
        pick
    };
    (a, logits[a] - log_z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_gae_matches_a_hand_computed_case() {
        // r = [0, 1], V = [0.5, 0.2], terminal after t=1.
        let (g, l) = (0.9f32, 0.8f32);
        let adv = episode_gae(&[0.0, 1.0], &[0.5, 0.2], g, l);
        let d1 = 1.0 - 0.2;
        let d0 = 0.0 + g * 0.2 - 0.5;
        assert!((adv[1] - d1).abs() < 1e-6);
        assert!((adv[0] - (d0 + g * l * d1)).abs() < 1e-6);
    }

    #[test]
    fn rollout_gae_follows_slots_and_stops_at_dones() {
        let mut r = Rollout::new(2);
        let mut obs = ObsStore::new();
        obs.push_row(&vec![0.0; crate::sim::OBS_DIM]);
        // slot 0: two steps, done at the second; slot 1: two steps, cut by the batch end.
        r.push(0, &obs, 0, 0, 0.0, 0.5, 0.0, false);
        r.push(1, &obs, 0, 0, 0.0, 0.1, 0.3, false);
        r.push(0, &obs, 0, 0, 0.0, 0.2, 1.0, true);
        r.push(1, &obs, 0, 0, 0.0, 0.4, 0.0, false);
        let (g, l) = (0.9f32, 0.8f32);
        let adv = r.advantages(g, l, |slot| if slot == 1 { 2.0 } else { f32::NAN });
        let ep0 = episode_gae(&[0.0, 1.0], &[0.5, 0.2], g, l);
        assert!((adv[0] - ep0[0]).abs() < 1e-6 && (adv[2] - ep0[1]).abs() < 1e-6);
        let d3 = 0.0 + g * 2.0 - 0.4;
        let d1 = 0.3 + g * 0.4 - 0.1;
        assert!((adv[3] - d3).abs() < 1e-6);
        assert!((adv[1] - (d1 + g * l * d3)).abs() < 1e-6);
    }

    #[test]
    fn deterministic_choice_is_the_argmax_and_logp_normalises() {
        let mut rng = StdRng::seed_from_u64(1);
        let mut logits = vec![0.0f32; NUM_ACTIONS];
        logits[7] = 3.0;
        let (a, lp) = choose(&logits, true, &mut rng);
        assert_eq!(a, 7);
        let z: f32 = logits.iter().map(|l| l.exp()).sum();
        assert!((lp - (3.0 - z.ln())).abs() < 1e-5);
        let total: f32 = (0..NUM_ACTIONS).map(|i| (logits[i] - z.ln()).exp()).sum();
        assert!((total - 1.0).abs() < 1e-5);
    }
}
