//! The self-play PPO learner: one shared policy for every controlled agent.
//!
//! # Layout
//! - [`config`]: [`PpoConfig`], every hyperparameter with SPEC §5 defaults.
//! - [`obs`]: packing observation rows without their padding, and padded batches.
//! - [`normalize`]: running per-feature observation standardisation.
//! - [`network`]: the late-fusion policy/value network (burn modules).
//! - [`ppo`]: rollout storage, GAE, the clipped PPO update, action choice, checkpoints.
//!
//! The tensor library is burn 0.22 on its `flex` CPU backend, chosen at run time by
//! [`default_device`]; `../shared/DEPENDENCIES.md` measured it ~2x faster than burn's
//! ndarray backend and ~3x faster than candle on this kind of machine.

pub mod config;
pub mod network;
pub mod normalize;
pub mod obs;
pub mod ppo;

pub use config::{NetworkConfig, PpoConfig};

pub use obs::ObsStore;
pub use ppo::{Learner, Rollout, UpdateStats, episode_gae};

/// The compute device the learner runs on: burn's pure-Rust `flex` CPU backend.
pub fn default_device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}
