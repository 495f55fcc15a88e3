//! The late-fusion policy/value network (SPEC §5): an ego MLP, a shared per-partner MLP
//! and a shared per-road-point MLP, each max-pooled over its valid entries, concatenated
//! into a shared trunk with a 91-way actor head and a scalar critic head.
//!
//! Gradients come from burn's autodiff; nothing here is differentiated by hand.

use burn::module::Initializer;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::config::NetworkConfig;
use super::normalize::ObsNormalizer;
use super::obs::{Bucket, DenseBatch};
use crate::sim::{EGO_DIM, NUM_ACTIONS, PARTNER_DIM, ROAD_DIM};

/// Two linear layers with ReLU after each. The trailing ReLU makes outputs ≥ 0, so a
/// zero feature row standing in for padding never wins the max over a valid entry, and
/// a row with no valid entries pools to 0 (not −∞).
#[derive(Module, Debug)]
pub struct Mlp2 {
    l1: Linear,
    l2: Linear,
}

impl Mlp2 {
    fn new(d_in: usize, d_hidden: usize, device: &Device) -> Self {
        Self {
            l1: LinearConfig::new(d_in, d_hidden).init(device),
            l2: LinearConfig::new(d_hidden, d_hidden).init(device),
        }
    }

    fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        relu(self.l2.forward(relu(self.l1.forward(x))))
    }
}

/// The shared self-play policy.
#[derive(Module, Debug)]
pub struct PolicyNet {
    ego: Mlp2,
    partner: Mlp2,
    road: Mlp2,
    trunk: Mlp2,
    actor: Linear,
    critic: Linear,
}

/// Network outputs for a batch: `logits [B, NUM_ACTIONS]`, `value [B]`.
pub struct PolicyOutput {
    pub logits: Tensor<2>,
    pub value: Tensor<1>,
}

/// The batch as tensors on a device (built once per minibatch and once per rollout step).
pub struct BatchTensors {
    pub ego: Tensor<2>,
    pub partners: Tensor<2>,
    /// One index tensor per bucket (a `select` per bucket: its backward scatters into
    /// the packed `[n, H]` features, where slicing one big grid would allocate a zero
    /// grid per bucket).
    pub partner_index: Vec<Tensor<1, Int>>,
    pub road: Tensor<2>,
    pub road_index: Vec<Tensor<1, Int>>,
    pub buckets: Vec<Bucket>,
}

impl BatchTensors {
    /// `norm`: observation normalisation applied to the packed features (None = raw).
    pub fn new(d: &DenseBatch, device: &Device, norm: Option<&ObsNormalizer>) -> Self {
        let (mut ego, mut partners, mut road) = (d.ego.clone(), d.partners.clone(), d.road.clone());
        if let Some(n) = norm {
            n.apply(&mut ego, &mut partners, &mut road);
        }
        let t2 = |v: Vec<f32>, s: [usize; 2]| Tensor::<2>::from_data(TensorData::new(v, s), device);
        let split = |v: &[i32], k: fn(&Bucket) -> usize| {
            let mut at = 0;
            d.buckets
                .iter()
                .map(|bk| {
                    let n = bk.len * k(bk);
                    let part = v[at..at + n].to_vec();
                    at += n;
                    Tensor::<1, Int>::from_data(TensorData::new(part, [n]), device)
                })
                .collect()
        };
        Self {
            ego: t2(ego, [d.rows, EGO_DIM]),
            partners: t2(partners, [d.np_rows, PARTNER_DIM]),
            partner_index: split(&d.partner_index, |bk| bk.kp),
            road: t2(road, [d.nr_rows, ROAD_DIM]),
            road_index: split(&d.road_index, |bk| bk.kr),
            buckets: d.buckets.clone(),
        }
    }
}

impl PolicyNet {
    pub fn new(cfg: &NetworkConfig, device: &Device) -> Self {
        let fused = cfg.ego_hidden + cfg.partner_hidden + cfg.road_hidden;
        // A near-zero actor head starts the policy close to uniform over the 91 actions,
        // the usual PPO initialisation (CleanRL uses a 0.01-gain head): burn's default
        // Kaiming-uniform scaled by 0.01. Set through the initializer, not by mapping the
        // initialised weights, so the parameters are graph leaves.
        let actor = LinearConfig::new(cfg.trunk_hidden, NUM_ACTIONS)
            .with_initializer(Initializer::KaimingUniform {
                gain: 0.01 / 3f64.sqrt(),
                fan_out_only: false,
            })
            .init(device);
        Self {
            ego: Mlp2::new(EGO_DIM, cfg.ego_hidden, device),
            partner: Mlp2::new(PARTNER_DIM, cfg.partner_hidden, device),
            road: Mlp2::new(ROAD_DIM, cfg.road_hidden, device),
            trunk: Mlp2::new(fused, cfg.trunk_hidden, device),
            actor,
            critic: LinearConfig::new(cfg.trunk_hidden, 1).init(device),
        }
    }

    /// Shared per-entity MLP on the packed valid entries, then a max-pool per row within
    /// each bucket: `[n, d] → [B, H]`. A zero row appended after the MLP stands in for
    /// padding. `k` picks the bucket's pad width (partners or road points).
    fn pooled(
        mlp: &Mlp2,
        packed: Tensor<2>,
        index: Vec<Tensor<1, Int>>,
        buckets: &[Bucket],
        k: fn(&Bucket) -> usize,
    ) -> Tensor<2> {
        let h = mlp.forward(packed); // [n, H], ≥ 0
        let width = h.dims()[1];
        let zero = Tensor::<2>::zeros([1, width], &h.device());
        let h = Tensor::cat(vec![h, zero], 0);
        let parts = buckets
            .iter()
            .zip(index)
            .map(|(bk, idx)| {
                let pooled: Tensor<3> = h
                    .clone()
                    .select(0, idx)
                    .reshape([bk.len, k(bk), width])
                    .max_dim(1); // [len, 1, H]
                pooled.reshape([bk.len, width])
            })
            .collect();
        Tensor::cat(parts, 0)
    }

    /// Every linear layer, for global-norm gradient clipping and weight fingerprints.
    pub(crate) fn linears(&self) -> Vec<&Linear> {
        let mut v = Vec::with_capacity(10);
        for m in [&self.ego, &self.partner, &self.road, &self.trunk] {
            v.push(&m.l1);
            v.push(&m.l2);
        }
        v.push(&self.actor);
        v.push(&self.critic);
        v
    }

    /// Outputs are in the batch's row order (`DenseBatch::order`), not the caller's.
    pub fn forward(&self, x: BatchTensors) -> PolicyOutput {
        let b = x.ego.dims()[0];
        let ego = self.ego.forward(x.ego);
        let partners = Self::pooled(
            &self.partner,
            x.partners,
            x.partner_index,
            &x.buckets,
            |bk| bk.kp,
        );
        let road = Self::pooled(&self.road, x.road, x.road_index, &x.buckets, |bk| bk.kr);
        let h = self
            .trunk
            .forward(Tensor::cat(vec![ego, partners, road], 1));
        let logits = self.actor.forward(h.clone());
        let value = self.critic.forward(h).reshape([b]);
        PolicyOutput { logits, value }
    }
}
