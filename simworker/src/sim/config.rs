//! [`SimConfig`]: the one source of the simulator's defaults (SPEC §4).

/// How the ≤ 200 road segments of an observation are chosen among those whose
/// midpoint lies within the observation radius.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoadSelection {
    /// The first segments in road order (GPUDrive's default "linear" selection).
    RoadOrder,
    /// The nearest segments, nearest first (GPUDrive's k-nearest option).
    NearestFirst,
}

/// Simulator configuration. `Default` is GPUDrive's setting as SPEC §4 states it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SimConfig {
    /// Seconds per step. Default 0.1.
    pub dt: f32,
    /// Steps per episode; the world is reset after this many steps. Default 91.
    pub episode_len: u32,
    /// Acceleration grid (m/s²). Default linspace(-4, 4, 7).
    pub accel_grid: Vec<f32>,
    /// Steering grid (rad). Default linspace(-1.57, 1.57, 13) (GPUDrive's `max_steer_angle`).
    pub steer_grid: Vec<f32>,
    /// An agent within this distance (m) of its goal is done and removed. Default 2.0.
    pub goal_radius: f32,
    /// Reward on the step the goal is reached. Default 1.0.
    pub goal_reward: f32,
    /// Added on every step in contact with another object. Default -0.75.
    pub collision_penalty: f32,
    /// Added on every step in contact with a road edge. Default -0.75.
    pub offroad_penalty: f32,
    /// Collision boxes are the object's length × width scaled by this. Default 0.7.
    pub collision_box_scale: f32,
    /// Half the width (m) of the box around each road-edge segment. Default 0.1 (0.2 m wide).
    pub road_edge_half_width: f32,
    /// Partners and road segments farther than this (m) are not observed. Default 50.
    pub obs_radius: f32,
    /// Which road segments fill the 200 road rows. Default `road_order`.
    pub road_selection: RoadSelection,
}

/// `linspace(lo, hi, n)` in f32, computed the same way everywhere (the
/// procedural driver relies on bit-identical grid values).
pub fn linspace(lo: f32, hi: f32, n: usize) -> Vec<f32> {
    if n == 1 {
        return vec![lo];
    }
    (0..n)
        .map(|i| lo + (hi - lo) * i as f32 / (n - 1) as f32)
        .collect()
}

/// The default acceleration grid, linspace(-4, 4, 7).
pub fn default_accel_grid() -> Vec<f32> {
    linspace(-4.0, 4.0, 7)
}

/// The default steering grid, linspace(-1.57, 1.57, 13).
pub fn default_steer_grid() -> Vec<f32> {
    linspace(-1.57, 1.57, 13)
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 0.1,
            episode_len: 91,
            accel_grid: default_accel_grid(),
            steer_grid: default_steer_grid(),
            goal_radius: 2.0,
            goal_reward: 1.0,
            collision_penalty: -0.75,
            offroad_penalty: -0.75,
            collision_box_scale: 0.7,
            road_edge_half_width: 0.1,
            obs_radius: 50.0,
            road_selection: RoadSelection::RoadOrder,
        }
    }
}

impl SimConfig {
    /// Number of discrete actions, `accel_grid.len() * steer_grid.len()`.
    pub fn num_actions(&self) -> usize {
        self.accel_grid.len() * self.steer_grid.len()
    }

    /// (acceleration, steering) of an action index `accel_i * steer_n + steer_i`.
    #[inline]
    pub fn action(&self, a: u8) -> (f32, f32) {
        let n = self.steer_grid.len();
        let a = (a as usize).min(self.num_actions() - 1);
        (self.accel_grid[a / n], self.steer_grid[a % n])
    }

    /// Checks the invariants the simulator relies on.
    pub fn validate(&self) -> Result<(), String> {
        if self.dt.is_nan() || self.dt <= 0.0 {
            return Err(format!("dt must be > 0, found {}", self.dt));
        }
        if self.episode_len == 0 {
            return Err("episode_len must be ≥ 1".into());
        }
        if self.accel_grid.is_empty() || self.steer_grid.is_empty() {
            return Err("accel_grid and steer_grid must be non-empty".into());
        }
        if self.num_actions() > 256 {
            return Err(format!(
                "{} actions do not fit the u8 action index",
                self.num_actions()
            ));
        }
        for g in [&self.accel_grid, &self.steer_grid] {
            if g.iter().any(|x| !x.is_finite()) || g.windows(2).any(|w| w[0] >= w[1]) {
                return Err("action grids must be finite and strictly increasing".into());
            }
        }
        Ok(())
    }
}
