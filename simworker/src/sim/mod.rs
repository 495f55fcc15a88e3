//! The batched multi-agent driving simulator, GPUDrive-compatible (SPEC §4).
//!
//! # Layout
//! - [`scenario`]: the scenario model (roads, objects, logs, goals) and its attributes.
//! - [`json`]: GPUDrive JSON loader (with GPUDrive's polyline simplification),
//!   exporter, and [`load_scenarios`] for source strings.
//! - [`procedural`]: the embedded, deterministic scenario generator and its
//!   rule-based driver.
//! - [`config`]: [`SimConfig`], the one place holding the simulator's defaults.
//! - [`geometry`]: bicycle dynamics and their inverse, oriented-box overlap.
//! - [`index`]: per-scenario derived data (road entities, spatial grids, flat
//!   logs), built once and shared.
//! - [`batch`]: [`BatchSim`], `W` worlds stepped together into caller-owned
//!   buffers; observations; per-agent episode statistics.
//! - [`render`]: top-down PNG of a scenario or a rollout.
//!
//! See `simworker/SIMULATOR.md` for the semantics and the decisions taken where
//! SPEC is silent, and for measured throughput.

pub mod batch;
pub mod config;
pub mod geometry;
pub mod index;
pub mod json;
pub mod procedural;
pub mod render;
pub mod scenario;

pub use batch::{AgentStats, BatchSim, EpisodeStats, ObjectPose};
pub use config::{RoadSelection, SimConfig};
pub use json::{LoadOptions, ScenarioError, load_scenarios, load_scenarios_with, scenario_to_json};
pub use scenario::{Object, ObjectType, Road, RoadType, Scenario, ScenarioAttributes, Trajectory};

/// Objects per world: the first 64 valid at t = 0, in object order (GPUDrive).
pub const MAX_OBJECTS: usize = 64;
/// Controlled-agent slots per world.
pub const MAX_AGENTS: usize = 64;
/// Logged steps per trajectory (9.1 s at 10 Hz).
pub const LOG_LEN: usize = 91;
/// Ego features: speed, length, width, goal x, goal y, collided.
pub const EGO_DIM: usize = 6;
/// Partner features: speed, rel x, rel y, rel yaw, length, width.
pub const PARTNER_DIM: usize = 6;
pub const MAX_PARTNERS: usize = MAX_OBJECTS - 1;
/// Road features: midpoint x, y, half-length, scale x, scale y, rel yaw, 7-way type one-hot.
pub const ROAD_DIM: usize = 13;
pub const MAX_ROAD_POINTS: usize = 200;
/// One observation row: `[ego | partners (63×6) | road (200×13)]`.
pub const OBS_DIM: usize = EGO_DIM + MAX_PARTNERS * PARTNER_DIM + MAX_ROAD_POINTS * ROAD_DIM;
/// Offsets of the three parts within a row.
pub const PARTNER_OFFSET: usize = EGO_DIM;
pub const ROAD_OFFSET: usize = EGO_DIM + MAX_PARTNERS * PARTNER_DIM;
/// Actions with the default grids: index = accel_i · 13 + steer_i.
pub const NUM_ACTIONS: usize = 91;

const _: () = assert!(OBS_DIM == 2984);
