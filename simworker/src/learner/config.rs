//! Every learner hyperparameter in one place, with the defaults of SPEC §5 (the paper's
//! Table 2 "ablation" column, which fits one small machine).
//!
//! The struct is printed at the start of a run and saved as JSON next to the results, so
//! a run's numbers can always be traced back to the exact settings that produced them.

use serde::{Deserialize, Serialize};

/// Self-play PPO hyperparameters. One source of defaults: `Default` below; the CLI only
/// overrides fields, it never restates a default.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct PpoConfig {
    /// Agent-steps collected between two policy updates (`batch_size`, paper's policy
    /// update interval). Default 131,072.
    pub batch_size: usize,
    /// Agent-steps per gradient step. Default 8,192.
    pub minibatch_size: usize,
    /// Passes over each batch. Default 4.
    pub update_epochs: usize,
    /// Adam learning rate, constant (paper: `anneal_lr = false`). Default 3e-4.
    pub learning_rate: f64,
    /// Adam epsilon (CleanRL / PufferLib value). Default 1e-5.
    pub adam_epsilon: f32,
    /// Discount γ. Default 0.99.
    pub gamma: f32,
    /// GAE λ. Default 0.95.
    pub gae_lambda: f32,
    /// PPO ratio clip ε. Default 0.2.
    pub clip_coef: f32,
    /// Entropy bonus weight. Default 1e-4.
    pub ent_coef: f32,
    /// Value-loss weight. Default 0.3.
    pub vf_coef: f32,
    /// Clip the global L2 norm of all gradients to this (PyTorch `clip_grad_norm_`
    /// semantics: one norm over every parameter, not one per tensor). Default 0.5.
    pub max_grad_norm: f32,
    /// Normalise advantages per minibatch to zero mean, unit std. Default true.
    pub norm_adv: bool,
    /// Standardise observation features with running statistics (see
    /// `learner::normalize` for why). Not in the paper's table; default true.
    pub normalize_obs: bool,
    /// Rows per forward/backward pass inside a minibatch; gradients of the passes are
    /// summed (weighted) before one optimizer step, so the result equals one pass over
    /// the whole minibatch. A speed knob only: smaller tensors per op. Default 1,024.
    pub micro_batch_size: usize,
    /// Network sizes.
    pub network: NetworkConfig,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            batch_size: 131_072,
            minibatch_size: 8_192,
            update_epochs: 4,
            learning_rate: 3e-4,
            adam_epsilon: 1e-5,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_coef: 0.2,
            ent_coef: 1e-4,
            vf_coef: 0.3,
            max_grad_norm: 0.5,
            norm_adv: true,
            normalize_obs: true,
            micro_batch_size: 1_024,
            network: NetworkConfig::default(),
        }
    }
}

/// Widths of the late-fusion network. The paper's GPU network (Cornelisse et al. 2025)
/// uses 128-wide encoders; on two CPU cores a per-road-point MLP of that width over up
/// to 200 points per agent costs ~6.5 MFLOP per agent-step forward, far over budget,
/// so the defaults here are narrower. Each encoder is a two-layer MLP (Linear–ReLU–
/// Linear–ReLU) so its output is non-negative and padding can be zeroed before the
/// max-pool without changing the pooled value.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct NetworkConfig {
    /// Width of the ego-state MLP. Default 64.
    pub ego_hidden: usize,
    /// Width of the shared per-partner MLP (max-pooled). Default 32.
    pub partner_hidden: usize,
    /// Width of the shared per-road-point MLP (max-pooled). Default 32.
    pub road_hidden: usize,
    /// Width of the shared trunk (two layers) feeding the actor and critic. Default 128.
    pub trunk_hidden: usize,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            ego_hidden: 64,
            partner_hidden: 32,
            road_hidden: 32,
            trunk_hidden: 128,
        }
    }
}

impl PpoConfig {
    /// Checks the relations the update relies on; the message says what to change.
    pub fn validate(&self) -> Result<(), String> {
        if self.minibatch_size == 0 || self.batch_size == 0 || self.update_epochs == 0 {
            return Err("batch_size, minibatch_size and update_epochs must be positive".into());
        }
        if self.minibatch_size > self.batch_size {
            return Err(format!(
                "minibatch_size ({}) must not exceed batch_size ({})",
                self.minibatch_size, self.batch_size
            ));
        }
        let unit = |x: f32| (0.0..=1.0).contains(&x);
        if !unit(self.gamma) || !unit(self.gae_lambda) {
            return Err(format!(
                "gamma ({}) and gae_lambda ({}) must lie in [0, 1]",
                self.gamma, self.gae_lambda
            ));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(format!(
                "learning_rate must be positive and finite, got {}",
                self.learning_rate
            ));
        }
        let n = &self.network;
        if n.ego_hidden == 0 || n.partner_hidden == 0 || n.road_hidden == 0 || n.trunk_hidden == 0 {
            return Err("every network width must be positive".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_spec_table() {
        let c = PpoConfig::default();
        assert_eq!(
            (c.batch_size, c.minibatch_size, c.update_epochs),
            (131_072, 8_192, 4)
        );
        assert_eq!((c.gamma, c.gae_lambda, c.clip_coef), (0.99, 0.95, 0.2));
        assert_eq!((c.ent_coef, c.vf_coef, c.max_grad_norm), (1e-4, 0.3, 0.5));
        assert!(c.norm_adv);
        c.validate().unwrap();
    }

    #[test]
    fn json_round_trip_and_partial_json_fills_defaults() {
        let c = PpoConfig::default();
        let back: PpoConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let partial: PpoConfig =
            serde_json::from_str(r#"{"batch_size": 1024, "minibatch_size": 256}"#).unwrap();
        assert_eq!(partial.batch_size, 1024);
        assert_eq!(partial.update_epochs, 4);
    }

    #[test]
    fn minibatch_larger_than_batch_is_rejected() {
        let c = PpoConfig {
            minibatch_size: 10,
            batch_size: 5,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().contains("minibatch_size"));
    }
}
