//! cl4ad simworker: a batched multi-agent driving simulator with GPUDrive-compatible
//! semantics, a self-play PPO learner, and the worker loop that connects both to a
//! curriculum server.
//!
//! # Layout
//! - [`sim`]: scenarios (GPUDrive JSON loader/exporter, procedural generator),
//!   the batched simulator stepping `W` worlds into caller-owned buffers,
//!   observations, episode statistics, rendering.
//! - [`learner`]: the late-fusion policy network and self-play PPO.
//! - [`worker`]: Algorithm 1 of the paper: sample scenarios, roll out, report
//!   episode summaries, update the policy, evaluate.
//! - [`cmd`]: one module per `simworker` subcommand; `main.rs` only dispatches.

pub mod cmd;
pub mod learner;
pub mod sim;
pub mod worker;
