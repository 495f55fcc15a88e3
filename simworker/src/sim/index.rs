//! [`ScenarioIndex`]: everything the simulator derives from a [`Scenario`],
//! built once per scenario (not per step, not per reset) and shared by all
//! worlds playing it through `Arc<Scenario>`.
//!
//! * Road entities as GPUDrive creates them: one box per polyline segment
//!   (midpoint, yaw, half-length, 0.1 × 0.1 scale), one box per crosswalk,
//!   speed bump or driveway polygon (from its first four points, longest side
//!   for the yaw), a 0.2 × 0.2 box per stop sign. Each carries its 13-float
//!   observation row as a template, so building an observation is a copy plus
//!   three stores.
//! * Two uniform grids in CSR form: road entities bucketed by midpoint (for
//!   observations, which select by midpoint distance) and road-edge segments
//!   bucketed by every cell their bounding box touches (for offroad tests).
//! * The world's objects (first 64 valid at t = 0) and their logs as flat
//!   struct-of-arrays, time-major `[t * num_objects + object]` and padded to
//!   [`LOG_LEN`] with invalid steps: a step of log replay reads one or two
//!   cache lines per array instead of one line per object (which made W = 800
//!   twice as slow per agent as W = 100).

use super::geometry::Obb;
use super::scenario::{RoadType, Scenario};
use super::{LOG_LEN, ROAD_DIM};

/// Cell size (m) of the observation grid. 20 m makes a 50 m query touch ≤ 36
/// cells: per-cell overhead dominated with 10 m cells (121 cells), while the
/// extra candidates of bigger cells cost one distance test each.
pub const OBS_CELL: f32 = 20.0;
/// Cell size (m) of the road-edge grid; its queries are a few metres wide.
pub const EDGE_CELL: f32 = 10.0;

/// A uniform grid of ids in compressed rows: ids of cell `c` are
/// `ids[start[c]..start[c + 1]]`, ascending.
#[derive(Debug, Default)]
pub struct Grid {
    pub x0: f32,
    pub y0: f32,
    pub cell: f32,
    pub nx: i32,
    pub ny: i32,
    pub start: Vec<u32>,
    pub ids: Vec<u32>,
}

impl Grid {
    /// Builds the grid from, for each id, the inclusive cell-coordinate box it covers.
    fn build(
        x0: f32,
        y0: f32,
        cell: f32,
        nx: i32,
        ny: i32,
        boxes: &[(i32, i32, i32, i32)],
    ) -> Grid {
        let ncell = (nx * ny) as usize;
        let mut count = vec![0u32; ncell + 1];
        for &(ax, ay, bx, by) in boxes {
            for cy in ay..=by {
                for cx in ax..=bx {
                    count[(cy * nx + cx) as usize + 1] += 1;
                }
            }
        }
        for c in 0..ncell {
            count[c + 1] += count[c];
        }
        let mut fill = count.clone();
        let mut ids = vec![0u32; count[ncell] as usize];
        // Ids are inserted in ascending order, so every cell's list is sorted.
        for (id, &(ax, ay, bx, by)) in boxes.iter().enumerate() {
            for cy in ay..=by {
                for cx in ax..=bx {
                    let c = (cy * nx + cx) as usize;
                    ids[fill[c] as usize] = id as u32;
                    fill[c] += 1;
                }
            }
        }
        Grid {
            x0,
            y0,
            cell,
            nx,
            ny,
            start: count,
            ids,
        }
    }

    #[inline]
    pub fn cell_of(&self, x: f32, y: f32) -> (i32, i32) {
        (
            (((x - self.x0) / self.cell).floor() as i32).clamp(0, self.nx - 1),
            (((y - self.y0) / self.cell).floor() as i32).clamp(0, self.ny - 1),
        )
    }

    #[inline]
    pub fn cell(&self, cx: i32, cy: i32) -> &[u32] {
        &self.ids[self.range(cx, cy)]
    }

    /// Index range of cell (cx, cy) within `ids`.
    #[inline]
    pub fn range(&self, cx: i32, cy: i32) -> std::ops::Range<usize> {
        let c = (cy * self.nx + cx) as usize;
        self.start[c] as usize..self.start[c + 1] as usize
    }
}

/// Derived simulation data of one scenario; see the module docs.
#[derive(Debug, Default)]
pub struct ScenarioIndex {
    /// Scenario object index of each world object (≤ 64).
    pub world_objects: Vec<u32>,
    /// World-object index of each controlled agent, in controlled-agent order.
    pub agents: Vec<u8>,
    /// Per world object: controlled-agent number or -1.
    pub agent_of: Vec<i8>,
    pub length: Vec<f32>,
    pub width: Vec<f32>,
    pub goal: Vec<[f32; 2]>,
    /// Logs, time-major: `[t * num_objects + world_object]` (see [`ScenarioIndex::log_at`]).
    pub log_x: Vec<f32>,
    pub log_y: Vec<f32>,
    pub log_yaw: Vec<f32>,
    pub log_speed: Vec<f32>,
    pub log_valid: Vec<bool>,
    /// Road entities: midpoint, yaw, and the observation row template
    /// (position and yaw slots zero; filled per observer).
    pub seg_x: Vec<f32>,
    pub seg_y: Vec<f32>,
    pub seg_yaw: Vec<f32>,
    pub seg_row: Vec<[f32; ROAD_DIM]>,
    /// Grid over road entities by midpoint.
    pub seg_grid: Grid,
    /// Midpoints in `seg_grid.ids` order, so the candidate scan reads memory
    /// sequentially instead of gathering through the ids.
    pub cell_pts: Vec<[f32; 2]>,
    /// Road-edge segments (centre, axis, half-length; half-width applied at query).
    pub edges: Vec<Obb>,
    pub edge_grid: Grid,
    /// Bounding box of roads and t = 0 objects, for rendering.
    pub bounds: [f32; 4],
}

fn push_entity(ix: &mut ScenarioIndex, x: f32, y: f32, yaw: f32, scale: [f32; 3], kind: RoadType) {
    let mut row = [0f32; ROAD_DIM];
    row[2] = scale[0] / 100.0;
    row[3] = scale[1] / 100.0;
    row[4] = scale[2] / 100.0;
    row[6 + kind.one_hot_index()] = 1.0;
    ix.seg_x.push(x);
    ix.seg_y.push(y);
    ix.seg_yaw.push(yaw);
    ix.seg_row.push(row);
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

impl ScenarioIndex {
    pub fn build(s: &Scenario) -> ScenarioIndex {
        let mut ix = ScenarioIndex::default();
        let wo = s.world_objects();
        let agents = s.controlled_agents();
        ix.world_objects = wo.iter().map(|&i| i as u32).collect();
        ix.agent_of = vec![-1; wo.len()];
        for (k, &a) in agents.iter().enumerate() {
            let w = wo
                .iter()
                .position(|&i| i == a)
                .expect("agents are world objects");
            ix.agents.push(w as u8);
            ix.agent_of[w] = k as i8;
        }
        let n = wo.len() * LOG_LEN;
        ix.log_x = vec![0.0; n];
        ix.log_y = vec![0.0; n];
        ix.log_yaw = vec![0.0; n];
        ix.log_speed = vec![0.0; n];
        ix.log_valid = vec![false; n];
        let mut bounds = [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ];
        let mut grow = |p: [f32; 2]| {
            bounds[0] = bounds[0].min(p[0]);
            bounds[1] = bounds[1].min(p[1]);
            bounds[2] = bounds[2].max(p[0]);
            bounds[3] = bounds[3].max(p[1]);
        };
        for (w, &oi) in wo.iter().enumerate() {
            let o = &s.objects[oi];
            ix.length.push(o.length);
            ix.width.push(o.width);
            ix.goal.push(o.goal);
            grow(o.log.position[0]);
            for t in 0..o.log.len().min(LOG_LEN) {
                let k = t * wo.len() + w;
                ix.log_valid[k] = o.log.valid[t];
                if o.log.valid[t] {
                    ix.log_x[k] = o.log.position[t][0];
                    ix.log_y[k] = o.log.position[t][1];
                    ix.log_yaw[k] = super::geometry::wrap_angle(o.log.heading[t]);
                    ix.log_speed[k] = o.log.signed_speed(t);
                }
            }
        }

        let mut edge_ends: Vec<([f32; 2], [f32; 2])> = Vec::new();
        for r in &s.roads {
            let g = &r.geometry;
            for p in g {
                grow(*p);
            }
            let polygon = matches!(
                r.kind,
                RoadType::Crosswalk | RoadType::SpeedBump | RoadType::Driveway
            );
            if r.kind == RoadType::StopSign {
                push_entity(&mut ix, g[0][0], g[0][1], 0.0, [0.2, 0.2, 0.5], r.kind);
            } else if polygon && g.len() >= 4 {
                // GPUDrive's makeSpeedBump: centre of the first four points, yaw of
                // the longest side, half the longest and shortest sides as scale.
                let sides = [
                    dist(g[0], g[1]),
                    dist(g[1], g[2]),
                    dist(g[2], g[3]),
                    dist(g[3], g[0]),
                ];
                let (mut imax, mut imin) = (0, 0);
                for i in 1..4 {
                    if sides[i] > sides[imax] {
                        imax = i;
                    }
                    if sides[i] < sides[imin] {
                        imin = i;
                    }
                }
                let (a, b) = (g[imax], g[(imax + 1) % 4]);
                let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
                let cx = (g[0][0] + g[1][0] + g[2][0] + g[3][0]) / 4.0;
                let cy = (g[0][1] + g[1][1] + g[2][1] + g[3][1]) / 4.0;
                push_entity(
                    &mut ix,
                    cx,
                    cy,
                    yaw,
                    [sides[imax] / 2.0, sides[imin] / 2.0, 0.1],
                    r.kind,
                );
            } else {
                for w in g.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
                    let hl = dist(a, b) / 2.0;
                    push_entity(
                        &mut ix,
                        (a[0] + b[0]) / 2.0,
                        (a[1] + b[1]) / 2.0,
                        yaw,
                        [hl, 0.1, 0.1],
                        r.kind,
                    );
                    if r.kind == RoadType::RoadEdge {
                        edge_ends.push((a, b));
                    }
                }
            }
        }
        if !bounds[0].is_finite() {
            bounds = [0.0, 0.0, 1.0, 1.0];
        }
        ix.bounds = bounds;

        // Grids cover the bounds plus a margin; queries outside clamp to the border cells.
        let grid = |cell: f32| {
            let (x0, y0) = (bounds[0] - cell, bounds[1] - cell);
            let nx = (((bounds[2] - x0) / cell).ceil() as i32 + 2).clamp(1, 4096);
            let ny = (((bounds[3] - y0) / cell).ceil() as i32 + 2).clamp(1, 4096);
            Grid {
                x0,
                y0,
                cell,
                nx,
                ny,
                start: Vec::new(),
                ids: Vec::new(),
            }
        };
        let probe = grid(OBS_CELL);
        let seg_boxes: Vec<_> = (0..ix.seg_x.len())
            .map(|i| {
                let (cx, cy) = probe.cell_of(ix.seg_x[i], ix.seg_y[i]);
                (cx, cy, cx, cy)
            })
            .collect();
        ix.seg_grid = Grid::build(probe.x0, probe.y0, OBS_CELL, probe.nx, probe.ny, &seg_boxes);
        ix.cell_pts = ix
            .seg_grid
            .ids
            .iter()
            .map(|&i| [ix.seg_x[i as usize], ix.seg_y[i as usize]])
            .collect();
        let probe = grid(EDGE_CELL);
        let edge_boxes: Vec<_> = edge_ends
            .iter()
            .map(|&(a, b)| {
                let (ax, ay) = probe.cell_of(a[0].min(b[0]), a[1].min(b[1]));
                let (bx, by) = probe.cell_of(a[0].max(b[0]), a[1].max(b[1]));
                (ax, ay, bx, by)
            })
            .collect();
        ix.edge_grid = Grid::build(
            probe.x0,
            probe.y0,
            EDGE_CELL,
            probe.nx,
            probe.ny,
            &edge_boxes,
        );
        ix.edges = edge_ends
            .iter()
            .map(|&(a, b)| {
                let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
                Obb::new(
                    (a[0] + b[0]) / 2.0,
                    (a[1] + b[1]) / 2.0,
                    yaw,
                    dist(a, b) / 2.0,
                    0.0,
                )
            })
            .collect();
        ix
    }

    pub fn num_objects(&self) -> usize {
        self.world_objects.len()
    }

    /// Index of (world object `j`, step `t`) in the log arrays; `t < LOG_LEN`.
    #[inline]
    pub fn log_at(&self, j: usize, t: usize) -> usize {
        t * self.world_objects.len() + j
    }

    /// Whether the box `b` touches any road edge widened to `half_width`.
    /// Edges are found through the grid, so the cost is independent of map size.
    #[inline]
    pub fn touches_edge(&self, b: &Obb, half_width: f32) -> bool {
        let r = b.radius() + half_width;
        let (ax, ay) = self.edge_grid.cell_of(b.cx - r, b.cy - r);
        let (bx, by) = self.edge_grid.cell_of(b.cx + r, b.cy + r);
        for cy in ay..=by {
            for cx in ax..=bx {
                for &e in self.edge_grid.cell(cx, cy) {
                    let mut e = self.edges[e as usize];
                    let (dx, dy) = (e.cx - b.cx, e.cy - b.cy);
                    let reach = r + e.hl;
                    if dx * dx + dy * dy > reach * reach {
                        continue;
                    }
                    e.hw = half_width;
                    if super::geometry::obb_overlap(b, &e) {
                        return true;
                    }
                }
            }
        }
        false
    }
}
