//! [`BatchSim`]: `W` worlds stepped together, writing observations, rewards and
//! dones into caller-owned, batch-wide buffers (PufferLib style).
//!
//! Slot layout: `slot = world * MAX_AGENTS + agent`, `agent` = index in the
//! scenario's controlled-agent order. Per-world state is struct-of-arrays of
//! fixed capacity ([`MAX_OBJECTS`] objects, [`MAX_AGENTS`] agents), allocated
//! once: `step` and `observe` allocate nothing, except the one
//! [`EpisodeStats`] record pushed when a world's episode ends.
//!
//! Within a step, in this order: controlled agents move by the bicycle model,
//! the other objects take their logged state, contacts and penalties are
//! evaluated on the new poses, agents within the goal radius collect the goal
//! reward and leave the scene, and the horizon ends the episode of every agent
//! still in it. A world whose agents are all done, or that reached the horizon,
//! is then reset (to its pending scenario if one was set).

use std::cell::RefCell;
use std::f32::consts::TAU;
use std::sync::Arc;

use rayon::prelude::*;

use super::config::{RoadSelection, SimConfig};
use super::geometry::{
    Obb, VehicleState, bicycle_step, invert_bicycle, nearest_index, obb_overlap, wrap_angle,
};
use super::index::ScenarioIndex;
use super::scenario::Scenario;
use super::{
    EGO_DIM, LOG_LEN, MAX_AGENTS, MAX_OBJECTS, MAX_PARTNERS, MAX_ROAD_POINTS, OBS_DIM, PARTNER_DIM,
    PARTNER_OFFSET, ROAD_DIM, ROAD_OFFSET,
};

/// Normalisers of GPUDrive's `constants.py`.
const MAX_SPEED: f32 = 100.0;
const MAX_VEH_LEN: f32 = 30.0;
const MAX_VEH_WIDTH: f32 = 15.0;
const MAX_REL_COORD: f32 = 1000.0;
const INV_REL_COORD: f32 = 1.0 / MAX_REL_COORD;
const INV_TAU: f32 = 1.0 / TAU;

/// Statistics of one controlled agent over one episode (SPEC §3).
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct AgentStats {
    /// Reached its goal at some step.
    pub goal_reached: bool,
    /// In contact with another object at any step.
    pub collided: bool,
    /// In contact with a road edge at any step.
    pub offroad: bool,
    /// Mean distance (m) to the logged position over the steps (t ≥ 1) where
    /// the log is valid and the agent is still in the scene; 0 if there were none.
    pub ade: f32,
    /// Mean over the steps with a defined expert action (log valid at t and
    /// t + 1) of ½(|a − â|/accel range + |δ − δ̂|/steer range), the expert
    /// action inverted from the log and clipped to the grid range; in [0, 1].
    pub act_mae: f32,
}

/// One finished world-episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    pub world: usize,
    /// The tag given with the scenario (e.g. the curriculum scenario id).
    pub tag: u32,
    /// Steps the episode lasted.
    pub steps: u32,
    /// In controlled-agent order: index = slot − world · MAX_AGENTS.
    pub agents: Vec<AgentStats>,
}

/// Pose of one world object, for rendering and tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectPose {
    /// Index into `Scenario::objects`.
    pub object: usize,
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    pub speed: f32,
    /// In the scene at this step (log valid, or a controlled agent not yet at its goal).
    pub present: bool,
    /// Controlled-agent number, if controlled.
    pub agent: Option<usize>,
}

/// One world: its scenario and the state of its objects and agents.
struct World {
    scenario: Arc<Scenario>,
    ix: Arc<ScenarioIndex>,
    tag: u32,
    pending: Option<(Arc<Scenario>, u32)>,
    /// Steps taken in the current episode.
    t: u32,
    n_obj: usize,
    n_agents: usize,
    // Per world object (index < n_obj).
    x: [f32; MAX_OBJECTS],
    y: [f32; MAX_OBJECTS],
    yaw: [f32; MAX_OBJECTS],
    speed: [f32; MAX_OBJECTS],
    /// cos / sin of `yaw`, refreshed whenever a pose changes (collision boxes
    /// and observations need them for every pair).
    cos: [f32; MAX_OBJECTS],
    sin: [f32; MAX_OBJECTS],
    present: [bool; MAX_OBJECTS],
    // Per controlled agent (index < n_agents).
    contact: [bool; MAX_AGENTS],
    goal: [bool; MAX_AGENTS],
    collided: [bool; MAX_AGENTS],
    offroad: [bool; MAX_AGENTS],
    ade_sum: [f32; MAX_AGENTS],
    ade_n: [u16; MAX_AGENTS],
    mae_sum: [f32; MAX_AGENTS],
    mae_n: [u16; MAX_AGENTS],
    finished: Vec<EpisodeStats>,
}

impl World {
    fn new(scenario: Arc<Scenario>, tag: u32) -> World {
        let ix = scenario.index().clone();
        let mut w = World {
            scenario,
            ix,
            tag,
            pending: None,
            t: 0,
            n_obj: 0,
            n_agents: 0,
            x: [0.0; MAX_OBJECTS],
            y: [0.0; MAX_OBJECTS],
            yaw: [0.0; MAX_OBJECTS],
            speed: [0.0; MAX_OBJECTS],
            cos: [1.0; MAX_OBJECTS],
            sin: [0.0; MAX_OBJECTS],
            present: [false; MAX_OBJECTS],
            contact: [false; MAX_AGENTS],
            goal: [false; MAX_AGENTS],
            collided: [false; MAX_AGENTS],
            offroad: [false; MAX_AGENTS],
            ade_sum: [0.0; MAX_AGENTS],
            ade_n: [0; MAX_AGENTS],
            mae_sum: [0.0; MAX_AGENTS],
            mae_n: [0; MAX_AGENTS],
            finished: Vec::new(),
        };
        w.reset_state();
        w
    }

    /// Restores t = 0 of the current scenario.
    fn reset_state(&mut self) {
        let ix = &self.ix;
        self.t = 0;
        self.n_obj = ix.num_objects();
        self.n_agents = ix.agents.len();
        for j in 0..self.n_obj {
            let k = ix.log_at(j, 0);
            self.x[j] = ix.log_x[k];
            self.y[j] = ix.log_y[k];
            self.yaw[j] = ix.log_yaw[k];
            self.speed[j] = ix.log_speed[k];
            (self.sin[j], self.cos[j]) = self.yaw[j].sin_cos();
            self.present[j] = true;
        }
        for k in 0..self.n_agents {
            self.contact[k] = false;
            self.goal[k] = false;
            self.collided[k] = false;
            self.offroad[k] = false;
            self.ade_sum[k] = 0.0;
            self.ade_n[k] = 0;
            self.mae_sum[k] = 0.0;
            self.mae_n[k] = 0;
        }
    }

    /// Swaps in the pending scenario, if any, and resets.
    fn reset(&mut self, active: &mut [bool]) {
        if let Some((s, tag)) = self.pending.take() {
            self.ix = s.index().clone();
            self.scenario = s;
            self.tag = tag;
        }
        self.reset_state();
        for (k, a) in active.iter_mut().enumerate() {
            *a = k < self.n_agents;
        }
    }

    fn finish_episode(&mut self) {
        let agents = (0..self.n_agents)
            .map(|k| AgentStats {
                goal_reached: self.goal[k],
                collided: self.collided[k],
                offroad: self.offroad[k],
                ade: if self.ade_n[k] > 0 {
                    self.ade_sum[k] / self.ade_n[k] as f32
                } else {
                    0.0
                },
                act_mae: if self.mae_n[k] > 0 {
                    self.mae_sum[k] / self.mae_n[k] as f32
                } else {
                    0.0
                },
            })
            .collect();
        // `world` is filled by the caller, which knows this world's index.
        self.finished.push(EpisodeStats {
            world: 0,
            tag: self.tag,
            steps: self.t,
            agents,
        });
    }

    #[inline]
    fn agent_box(&self, j: usize, scale: f32) -> Obb {
        Obb {
            cx: self.x[j],
            cy: self.y[j],
            c: self.cos[j],
            s: self.sin[j],
            hl: 0.5 * scale * self.ix.length[j],
            hw: 0.5 * scale * self.ix.width[j],
        }
    }

    /// Expert (accel, steer) of agent `k` at its log step `t`, clipped to the grid range.
    #[inline]
    fn expert(&self, cfg: &SimConfig, k: usize, t: usize) -> Option<(f32, f32)> {
        if t + 1 >= LOG_LEN {
            return None;
        }
        let ix = &self.ix;
        let j = ix.agents[k] as usize;
        let (b, b1) = (ix.log_at(j, t), ix.log_at(j, t + 1));
        if !(ix.log_valid[b] && ix.log_valid[b1]) {
            return None;
        }
        let (a, d) = invert_bicycle(
            ix.log_speed[b],
            ix.log_yaw[b],
            ix.log_speed[b1],
            ix.log_yaw[b1],
            ix.length[j],
            cfg.dt,
        );
        let (ag, sg) = (&cfg.accel_grid, &cfg.steer_grid);
        Some((
            a.clamp(ag[0], ag[ag.len() - 1]),
            d.clamp(sg[0], sg[sg.len() - 1]),
        ))
    }

    fn step(&mut self, world: usize, cfg: &SimConfig, slots: Slots<'_>) {
        let Slots {
            actions,
            rewards,
            dones,
            truncated,
            active,
        } = slots;
        rewards.fill(0.0);
        dones.fill(0);
        truncated.fill(0);
        let t = self.t as usize;
        let t1 = t + 1;
        let ix = self.ix.clone();
        let accel_range =
            (cfg.accel_grid[cfg.accel_grid.len() - 1] - cfg.accel_grid[0]).max(f32::EPSILON);
        let steer_range =
            (cfg.steer_grid[cfg.steer_grid.len() - 1] - cfg.steer_grid[0]).max(f32::EPSILON);

        // 1. Controlled agents move.
        for k in 0..self.n_agents {
            if !active[k] {
                continue;
            }
            let (a, d) = cfg.action(actions[k]);
            if let Some((ea, ed)) = self.expert(cfg, k, t) {
                self.mae_sum[k] +=
                    0.5 * ((a - ea).abs() / accel_range + (d - ed).abs() / steer_range);
                self.mae_n[k] += 1;
            }
            let j = ix.agents[k] as usize;
            let s = VehicleState {
                x: self.x[j],
                y: self.y[j],
                yaw: self.yaw[j],
                speed: self.speed[j],
            };
            let s = bicycle_step(s, a, d, ix.length[j], cfg.dt);
            self.x[j] = s.x;
            self.y[j] = s.y;
            self.yaw[j] = s.yaw;
            self.speed[j] = s.speed;
            (self.sin[j], self.cos[j]) = s.yaw.sin_cos();
        }
        // 2. Everything else replays its log; beyond the log it leaves the scene.
        for j in 0..self.n_obj {
            if ix.agent_of[j] >= 0 {
                continue;
            }
            let valid = t1 < LOG_LEN && ix.log_valid[ix.log_at(j, t1)];
            let b = if valid { ix.log_at(j, t1) } else { 0 };
            self.present[j] = valid;
            if valid {
                self.x[j] = ix.log_x[b];
                self.y[j] = ix.log_y[b];
                if self.yaw[j] != ix.log_yaw[b] {
                    (self.sin[j], self.cos[j]) = ix.log_yaw[b].sin_cos();
                }
                self.yaw[j] = ix.log_yaw[b];
                self.speed[j] = ix.log_speed[b];
            }
        }
        // 3. Contacts on the new poses, 4. ADE, 5. goals.
        let scale = cfg.collision_box_scale;
        for k in 0..self.n_agents {
            if !active[k] {
                continue;
            }
            let j = ix.agents[k] as usize;
            let me = self.agent_box(j, scale);
            let r = me.radius();
            let mut hit = false;
            for o in 0..self.n_obj {
                if o == j || !self.present[o] {
                    continue;
                }
                let (dx, dy) = (self.x[o] - me.cx, self.y[o] - me.cy);
                let other = self.agent_box(o, scale);
                let reach = r + other.radius();
                if dx * dx + dy * dy > reach * reach {
                    continue;
                }
                if obb_overlap(&me, &other) {
                    hit = true;
                    break;
                }
            }
            let off = ix.touches_edge(&me, cfg.road_edge_half_width);
            self.contact[k] = hit || off;
            if hit {
                rewards[k] += cfg.collision_penalty;
                self.collided[k] = true;
            }
            if off {
                rewards[k] += cfg.offroad_penalty;
                self.offroad[k] = true;
            }
            if t1 < LOG_LEN && ix.log_valid[ix.log_at(j, t1)] {
                let b = ix.log_at(j, t1);
                let (dx, dy) = (self.x[j] - ix.log_x[b], self.y[j] - ix.log_y[b]);
                self.ade_sum[k] += (dx * dx + dy * dy).sqrt();
                self.ade_n[k] += 1;
            }
            let [gx, gy] = ix.goal[j];
            let (dx, dy) = (gx - self.x[j], gy - self.y[j]);
            if dx * dx + dy * dy <= cfg.goal_radius * cfg.goal_radius {
                if !self.goal[k] {
                    rewards[k] += cfg.goal_reward;
                    self.goal[k] = true;
                }
                dones[k] = 1;
                active[k] = false;
                self.present[j] = false;
            }
        }
        self.t += 1;
        // 6. Horizon.
        let horizon = self.t >= cfg.episode_len;
        let mut any_active = false;
        for k in 0..self.n_agents {
            if active[k] {
                if horizon {
                    dones[k] = 1;
                    truncated[k] = 1;
                    active[k] = false;
                } else {
                    any_active = true;
                }
            }
        }
        // 7. Reset. A world without controlled agents plays to the horizon, so
        // that it reports one (empty) episode per horizon, not one per step.
        if horizon || (self.n_agents > 0 && !any_active) {
            self.finish_episode();
            if let Some(e) = self.finished.last_mut() {
                e.world = world;
            }
            self.reset(active);
        }
    }

    /// Writes the observation rows of the active agents into `obs`
    /// (`MAX_AGENTS * OBS_DIM` floats for this world).
    fn observe(&self, cfg: &SimConfig, active: &[bool], obs: &mut [f32], scratch: &mut Scratch) {
        let Scratch { bits: bits_buf, cand, sel } = scratch;
        let ix = &*self.ix;
        let r2 = cfg.obs_radius * cfg.obs_radius;
        for k in 0..self.n_agents {
            if !active[k] {
                continue;
            }
            // Written in place. (Building the row in a cache-resident buffer and
            // streaming it out with non-temporal stores was tried: 2–3× slower at
            // W = 100, whose rows stay in this machine's large L3, and no gain at
            // W = 800.)
            let row = &mut obs[k * OBS_DIM..(k + 1) * OBS_DIM];
            let j = ix.agents[k] as usize;
            let (px, py, yaw) = (self.x[j], self.y[j], self.yaw[j]);
            let (sn, cs) = (self.sin[j], self.cos[j]);
            // Ego frame: x forward, y left.
            let to_ego = |dx: f32, dy: f32| (dx * cs + dy * sn, -dx * sn + dy * cs);
            let scale = cfg.collision_box_scale;
            let [gx, gy] = ix.goal[j];
            let (ex, ey) = to_ego(gx - px, gy - py);
            row[0] = self.speed[j] / MAX_SPEED;
            row[1] = scale * ix.length[j] / MAX_VEH_LEN;
            row[2] = scale * ix.width[j] / MAX_VEH_WIDTH;
            row[3] = (ex / MAX_REL_COORD).clamp(-1.0, 1.0);
            row[4] = (ey / MAX_REL_COORD).clamp(-1.0, 1.0);
            row[5] = self.contact[k] as u8 as f32;

            // Partners: object order, within the radius, zero-padded.
            let partners = &mut row[PARTNER_OFFSET..ROAD_OFFSET];
            let mut n = 0;
            for o in 0..self.n_obj {
                if o == j || !self.present[o] {
                    continue;
                }
                let (dx, dy) = (self.x[o] - px, self.y[o] - py);
                if dx * dx + dy * dy > r2 {
                    continue;
                }
                let (rx, ry) = to_ego(dx, dy);
                let p = &mut partners[n * PARTNER_DIM..(n + 1) * PARTNER_DIM];
                p[0] = self.speed[o] / MAX_SPEED;
                p[1] = (rx / MAX_REL_COORD).clamp(-1.0, 1.0);
                p[2] = (ry / MAX_REL_COORD).clamp(-1.0, 1.0);
                p[3] = wrap_angle(self.yaw[o] - yaw) / TAU;
                p[4] = scale * ix.length[o] / MAX_VEH_LEN;
                p[5] = scale * ix.width[o] / MAX_VEH_WIDTH;
                n += 1;
                if n == MAX_PARTNERS {
                    break;
                }
            }
            partners[n * PARTNER_DIM..].fill(0.0);

            // Road: select up to 200 segment ids (midpoint within the radius),
            // then write their rows in one tight loop.
            let mut n = 0usize;
            let g = &ix.seg_grid;
            let rad = cfg.obs_radius;
            let (ax, ay) = g.cell_of(px - rad, py - rad);
            let (bx, by) = g.cell_of(px + rad, py + rad);
            match cfg.road_selection {
                RoadSelection::RoadOrder => {
                    // Mark candidates in a bitset over segment ids, then read it in
                    // id order: road order without sorting. Branch-free marking.
                    let words = ix.seg_x.len().div_ceil(64);
                    if bits_buf.len() < words {
                        bits_buf.resize(words, 0);
                    }
                    let bits = &mut bits_buf[..words];
                    let (mut lo, mut hi) = (usize::MAX, 0usize);
                    for cy in ay..=by {
                        let y0 = g.y0 + cy as f32 * g.cell;
                        let ddy = (y0 - py).max(py - (y0 + g.cell)).max(0.0);
                        for cx in ax..=bx {
                            let x0 = g.x0 + cx as f32 * g.cell;
                            let ddx = (x0 - px).max(px - (x0 + g.cell)).max(0.0);
                            let range = g.range(cx, cy);
                            if range.is_empty() || ddx * ddx + ddy * ddy > r2 {
                                continue;
                            }
                            // Ids within a cell are ascending: its first and last bound the words touched.
                            lo = lo.min(g.ids[range.start] as usize >> 6);
                            hi = hi.max(g.ids[range.end - 1] as usize >> 6);
                            for (&s, p) in g.ids[range.clone()].iter().zip(&ix.cell_pts[range]) {
                                let (dx, dy) = (p[0] - px, p[1] - py);
                                let inside = (dx * dx + dy * dy <= r2) as u64;
                                bits[s as usize >> 6] |= inside << (s & 63);
                            }
                        }
                    }
                    if lo <= hi {
                        'scan: for (w, &word) in bits.iter().enumerate().take(hi + 1).skip(lo) {
                            let mut b = word;
                            while b != 0 {
                                if n == MAX_ROAD_POINTS {
                                    break 'scan;
                                }
                                sel[n] = ((w << 6) | b.trailing_zeros() as usize) as u32;
                                n += 1;
                                b &= b - 1;
                            }
                        }
                        bits[lo..=hi].fill(0);
                    }
                }
                RoadSelection::NearestFirst => {
                    cand.clear();
                    for cy in ay..=by {
                        for cx in ax..=bx {
                            let range = g.range(cx, cy);
                            for (&s, p) in g.ids[range.clone()].iter().zip(&ix.cell_pts[range]) {
                                let (dx, dy) = (p[0] - px, p[1] - py);
                                let d2 = dx * dx + dy * dy;
                                if d2 <= r2 {
                                    cand.push((d2, s));
                                }
                            }
                        }
                    }
                    let by_dist =
                        |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
                    if cand.len() > MAX_ROAD_POINTS {
                        cand.select_nth_unstable_by(MAX_ROAD_POINTS, by_dist);
                        cand.truncate(MAX_ROAD_POINTS);
                    }
                    cand.sort_unstable_by(by_dist);
                    for (i, c) in cand.iter().enumerate() {
                        sel[i] = c.1;
                    }
                    n = cand.len();
                }
            }
            // Within the radius, relative coordinates are ≤ obs_radius, so the
            // [-1, 1] clip of the /1000 scaling only matters for radii > 1000 m.
            let clip = cfg.obs_radius > MAX_REL_COORD;
            let road = &mut row[ROAD_OFFSET..];
            let (seg_row, seg_x, seg_y, seg_yaw) = (
                &ix.seg_row[..],
                &ix.seg_x[..],
                &ix.seg_y[..],
                &ix.seg_yaw[..],
            );
            for (&s, out) in sel[..n].iter().zip(road.chunks_exact_mut(ROAD_DIM)) {
                let s = s as usize;
                let mut r = seg_row[s];
                let (rx, ry) = to_ego(seg_x[s] - px, seg_y[s] - py);
                r[0] = rx * INV_REL_COORD;
                r[1] = ry * INV_REL_COORD;
                if clip {
                    r[0] = r[0].clamp(-1.0, 1.0);
                    r[1] = r[1].clamp(-1.0, 1.0);
                }
                r[5] = wrap_angle(seg_yaw[s] - yaw) * INV_TAU;
                out.copy_from_slice(&r);
            }
            road[n * ROAD_DIM..].fill(0.0);
            debug_assert_eq!(
                row.len(),
                EGO_DIM + MAX_PARTNERS * PARTNER_DIM + MAX_ROAD_POINTS * ROAD_DIM
            );
        }
    }
}

/// One world's 64-slot chunks of the batch buffers.
struct Slots<'a> {
    actions: &'a [u8],
    rewards: &'a mut [f32],
    dones: &'a mut [u8],
    truncated: &'a mut [u8],
    active: &'a mut [bool],
}

/// Per-thread observation scratch (bitset for road-order selection, candidate
/// list for nearest-first, the selected ids). Grown on first use, reused afterwards.
struct Scratch {
    bits: Vec<u64>,
    cand: Vec<(f32, u32)>,
    sel: [u32; MAX_ROAD_POINTS],
}

impl Default for Scratch {
    fn default() -> Self {
        Scratch {
            bits: Vec::new(),
            cand: Vec::new(),
            sel: [0; MAX_ROAD_POINTS],
        }
    }
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// `W` worlds stepped together; see the module docs.
pub struct BatchSim {
    config: SimConfig,
    worlds: Vec<World>,
    active: Vec<bool>,
    truncated: Vec<u8>,
}

impl BatchSim {
    /// One world per scenario given; W = scenarios.len(). All worlds are reset.
    /// Panics if the config is invalid (see [`SimConfig::validate`]).
    pub fn new(config: SimConfig, scenarios: Vec<(Arc<Scenario>, u32)>) -> Self {
        if let Err(e) = config.validate() {
            panic!("invalid SimConfig: {e}");
        }
        let w = scenarios.len();
        let worlds: Vec<World> = scenarios
            .into_par_iter()
            .map(|(s, tag)| World::new(s, tag))
            .collect();
        let mut active = vec![false; w * MAX_AGENTS];
        for (world, chunk) in worlds.iter().zip(active.chunks_mut(MAX_AGENTS)) {
            for (k, a) in chunk.iter_mut().enumerate() {
                *a = k < world.n_agents;
            }
        }
        BatchSim {
            config,
            worlds,
            active,
            truncated: vec![0; w * MAX_AGENTS],
        }
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn num_worlds(&self) -> usize {
        self.worlds.len()
    }

    /// `num_worlds * MAX_AGENTS`; slot = world · MAX_AGENTS + agent.
    pub fn num_slots(&self) -> usize {
        self.worlds.len() * MAX_AGENTS
    }

    /// The world keeps playing its current episode; the new scenario (and its
    /// tag) takes effect at that world's next reset. The scenario's index is
    /// built here, not inside `step`.
    pub fn set_scenario(&mut self, world: usize, scenario: Arc<Scenario>, tag: u32) {
        scenario.index();
        self.worlds[world].pending = Some((scenario, tag));
    }

    /// Resets one world now (to its pending scenario if one was set), dropping
    /// the current episode without reporting it.
    pub fn reset_world(&mut self, world: usize) {
        let chunk = &mut self.active[world * MAX_AGENTS..(world + 1) * MAX_AGENTS];
        self.worlds[world].reset(chunk);
    }

    /// Scenario and tag a world is playing now.
    pub fn scenario(&self, world: usize) -> (&Arc<Scenario>, u32) {
        (&self.worlds[world].scenario, self.worlds[world].tag)
    }

    /// Steps taken in a world's current episode.
    pub fn episode_step(&self, world: usize) -> u32 {
        self.worlds[world].t
    }

    /// Controlled agents of a world's current episode.
    pub fn num_agents(&self, world: usize) -> usize {
        self.worlds[world].n_agents
    }

    /// Per slot: a controlled agent still in its episode (the slots to act for).
    pub fn active(&self) -> &[bool] {
        &self.active
    }

    /// Per slot: 1 where the last step ended the agent's episode at the
    /// horizon (a truncation, to bootstrap from) rather than at its goal.
    pub fn truncated(&self) -> &[u8] {
        &self.truncated
    }

    /// Writes the observation row of every active slot. Rows of inactive slots
    /// are left untouched (they hold whatever was there; the policy must not
    /// read them). `obs.len()` must be `num_slots * OBS_DIM`. Parallel over worlds.
    pub fn observe(&self, obs: &mut [f32]) {
        assert_eq!(
            obs.len(),
            self.num_slots() * OBS_DIM,
            "obs buffer must hold num_slots * OBS_DIM floats"
        );
        let cfg = &self.config;
        obs.par_chunks_mut(MAX_AGENTS * OBS_DIM)
            .zip(self.worlds.par_iter())
            .zip(self.active.par_chunks(MAX_AGENTS))
            .for_each(|((o, w), a)| SCRATCH.with_borrow_mut(|s| w.observe(cfg, a, o, s)));
    }

    /// Advances every world by one step. `actions[slot]` in `0..num_actions`
    /// (ignored for inactive slots). Writes `rewards[slot]` and `dones[slot]`
    /// (1 = this agent's episode ended at this step: goal reached or horizon)
    /// for slots active before the step, 0 elsewhere. Worlds whose episode
    /// ended are reset inside, so `active()`/`observe()` then describe the new
    /// episode.
    pub fn step(&mut self, actions: &[u8], rewards: &mut [f32], dones: &mut [u8]) {
        let n = self.num_slots();
        assert!(
            actions.len() == n && rewards.len() == n && dones.len() == n,
            "actions, rewards and dones must each hold num_slots ({n}) entries"
        );
        let cfg = &self.config;
        self.worlds
            .par_iter_mut()
            .enumerate()
            .zip(actions.par_chunks(MAX_AGENTS))
            .zip(rewards.par_chunks_mut(MAX_AGENTS))
            .zip(dones.par_chunks_mut(MAX_AGENTS))
            .zip(self.truncated.par_chunks_mut(MAX_AGENTS))
            .zip(self.active.par_chunks_mut(MAX_AGENTS))
            .for_each(
                |((((((i, w), actions), rewards), dones), truncated), active)| {
                    w.step(
                        i,
                        cfg,
                        Slots {
                            actions,
                            rewards,
                            dones,
                            truncated,
                            active,
                        },
                    )
                },
            );
    }

    /// Episodes that ended since the last drain, one per world-episode, in
    /// world order (and time order within a world).
    pub fn drain_finished(&mut self, out: &mut Vec<EpisodeStats>) {
        for w in &mut self.worlds {
            out.append(&mut w.finished);
        }
    }

    /// The expert action (inverted from the log, snapped to the nearest grid
    /// values) of every active slot at its world's current step; slots without
    /// a defined expert action (log invalid at t or t + 1) get the action
    /// nearest to (0, 0). Inactive slots get 0.
    pub fn expert_actions(&self, out: &mut [u8]) {
        assert_eq!(out.len(), self.num_slots());
        let cfg = &self.config;
        let n = cfg.steer_grid.len();
        let idle =
            (nearest_index(&cfg.accel_grid, 0.0) * n + nearest_index(&cfg.steer_grid, 0.0)) as u8;
        for (wi, w) in self.worlds.iter().enumerate() {
            let o = &mut out[wi * MAX_AGENTS..(wi + 1) * MAX_AGENTS];
            o.fill(0);
            for (k, slot) in o.iter_mut().enumerate().take(w.n_agents) {
                if !self.active[wi * MAX_AGENTS + k] {
                    continue;
                }
                *slot = match w.expert(cfg, k, w.t as usize) {
                    Some((a, d)) => {
                        (nearest_index(&cfg.accel_grid, a) * n + nearest_index(&cfg.steer_grid, d))
                            as u8
                    }
                    None => idle,
                };
            }
        }
    }

    /// Poses of a world's objects now (world-object order).
    pub fn object_poses(&self, world: usize, out: &mut Vec<ObjectPose>) {
        out.clear();
        let w = &self.worlds[world];
        for j in 0..w.n_obj {
            let a = w.ix.agent_of[j];
            out.push(ObjectPose {
                object: w.ix.world_objects[j] as usize,
                x: w.x[j],
                y: w.y[j],
                yaw: w.yaw[j],
                speed: w.speed[j],
                present: w.present[j],
                agent: (a >= 0).then_some(a as usize),
            });
        }
    }
}
