//! Top-down PNG of a scenario or a rollout: road edges (black), lanes and road
//! lines (grey), crosswalks / speed bumps / driveways (light boxes), stop signs
//! (red dots), every trajectory as a polyline coloured by agent (logged objects
//! in grey), goals as circles of the goal radius, vehicles as boxes at t = 0
//! (filled) and at their last step (outlined).
//!
//! A small scanline rasterizer into an RGB buffer, written with the `png`
//! crate: rendering is a debugging aid and does not justify a plotting stack.

use std::path::Path;
use std::sync::Arc;

use super::batch::{BatchSim, EpisodeStats, ObjectPose};
use super::config::SimConfig;
use super::geometry::Obb;
use super::scenario::{RoadType, Scenario};
use super::{MAX_AGENTS, OBS_DIM};

type Rgb = [u8; 3];

/// An RGB image with a world → pixel transform (y up in the world, down in pixels).
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
    x0: f32,
    y1: f32,
    scale: f32,
}

impl Canvas {
    /// A canvas covering `bounds` = [xmin, ymin, xmax, ymax] plus a margin,
    /// `size` pixels along its longer side.
    pub fn new(bounds: [f32; 4], size: usize) -> Canvas {
        let margin = 5.0;
        let (x0, y0, x1, y1) = (
            bounds[0] - margin,
            bounds[1] - margin,
            bounds[2] + margin,
            bounds[3] + margin,
        );
        let span = (x1 - x0).max(y1 - y0).max(1.0);
        let scale = size as f32 / span;
        let width = (((x1 - x0) * scale).ceil() as usize).clamp(16, 8192);
        let height = (((y1 - y0) * scale).ceil() as usize).clamp(16, 8192);
        Canvas {
            width,
            height,
            pixels: vec![248; width * height * 3],
            x0,
            y1,
            scale,
        }
    }

    #[inline]
    fn to_px(&self, p: [f32; 2]) -> (f32, f32) {
        ((p[0] - self.x0) * self.scale, (self.y1 - p[1]) * self.scale)
    }

    #[inline]
    fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let k = (y as usize * self.width + x as usize) * 3;
            self.pixels[k..k + 3].copy_from_slice(&c);
        }
    }

    fn disc_px(&mut self, cx: f32, cy: f32, r: f32, c: Rgb) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f32 <= r * r + 0.25 {
                    self.put(cx.round() as i64 + dx, cy.round() as i64 + dy, c);
                }
            }
        }
    }

    /// A line `thickness` pixels wide (stamped discs along the segment).
    pub fn line(&mut self, a: [f32; 2], b: [f32; 2], thickness: f32, c: Rgb) {
        let (ax, ay) = self.to_px(a);
        let (bx, by) = self.to_px(b);
        let n = ((bx - ax).abs().max((by - ay).abs()).ceil() as usize).clamp(1, 100_000);
        for i in 0..=n {
            let t = i as f32 / n as f32;
            self.disc_px(ax + (bx - ax) * t, ay + (by - ay) * t, thickness / 2.0, c);
        }
    }

    pub fn polyline(&mut self, pts: &[[f32; 2]], thickness: f32, c: Rgb) {
        if pts.len() == 1 {
            let (x, y) = self.to_px(pts[0]);
            self.disc_px(x, y, thickness / 2.0, c);
        }
        for w in pts.windows(2) {
            self.line(w[0], w[1], thickness, c);
        }
    }

    /// Fills a convex polygon by scanlines.
    pub fn fill_convex(&mut self, pts: &[[f32; 2]], c: Rgb) {
        let px: Vec<(f32, f32)> = pts.iter().map(|&p| self.to_px(p)).collect();
        let ymin = px
            .iter()
            .map(|p| p.1)
            .fold(f32::INFINITY, f32::min)
            .floor()
            .max(0.0) as i64;
        let ymax = px
            .iter()
            .map(|p| p.1)
            .fold(f32::NEG_INFINITY, f32::max)
            .ceil()
            .min(self.height as f32) as i64;
        for y in ymin..ymax {
            let yc = y as f32 + 0.5;
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for i in 0..px.len() {
                let (a, b) = (px[i], px[(i + 1) % px.len()]);
                if (a.1 <= yc && b.1 > yc) || (b.1 <= yc && a.1 > yc) {
                    let x = a.0 + (yc - a.1) / (b.1 - a.1) * (b.0 - a.0);
                    lo = lo.min(x);
                    hi = hi.max(x);
                }
            }
            if lo <= hi {
                for x in lo.round() as i64..=hi.round() as i64 {
                    self.put(x, y, c);
                }
            }
        }
    }

    pub fn circle(&mut self, centre: [f32; 2], radius: f32, thickness: f32, c: Rgb) {
        let n = 48;
        let pts: Vec<[f32; 2]> = (0..=n)
            .map(|i| {
                let a = i as f32 / n as f32 * std::f32::consts::TAU;
                [centre[0] + radius * a.cos(), centre[1] + radius * a.sin()]
            })
            .collect();
        self.polyline(&pts, thickness, c);
    }

    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let mut enc = png::Encoder::new(
            std::io::BufWriter::new(file),
            self.width as u32,
            self.height as u32,
        );
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(std::io::Error::other)?;
        w.write_image_data(&self.pixels)
            .map_err(std::io::Error::other)?;
        Ok(())
    }
}

/// Distinct, saturated colour for agent `k` (golden-ratio hue walk).
pub fn agent_colour(k: usize) -> Rgb {
    let h = (k as f32 * 0.618_034).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as i32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    let f = |v: f32| (40.0 + v * 190.0) as u8;
    [f(r), f(g), f(b)]
}

/// A recorded rollout: the world objects' poses at t = 0, 1, …, last step.
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    pub frames: Vec<Vec<ObjectPose>>,
    /// The episode's statistics, when the rollout ran to the end of an episode.
    pub stats: Option<EpisodeStats>,
}

/// Who drives the controlled agents in [`record_rollout`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Driver {
    /// The inverted-dynamics expert actions (grid indices).
    Expert,
    /// Uniform random actions from a fixed-seed generator.
    Random(u64),
}

/// Plays one episode of `scenario` in a single-world [`BatchSim`] and records it.
pub fn record_rollout(scenario: Arc<Scenario>, config: SimConfig, driver: Driver) -> Rollout {
    let num_actions = config.num_actions() as u64;
    let mut sim = BatchSim::new(config, vec![(scenario, 0)]);
    let mut frame = Vec::new();
    let mut rollout = Rollout::default();
    sim.object_poses(0, &mut frame);
    rollout.frames.push(frame.clone());
    let mut actions = vec![0u8; MAX_AGENTS];
    let mut rewards = vec![0f32; MAX_AGENTS];
    let mut dones = vec![0u8; MAX_AGENTS];
    let mut finished = Vec::new();
    let mut rng = match driver {
        Driver::Random(seed) => seed ^ 0x5DEE_CE66_D1CE_4E5B,
        Driver::Expert => 0,
    };
    let mut obs = vec![0f32; MAX_AGENTS * OBS_DIM];
    loop {
        // Observing is not needed to drive, but a rollout exercises the full step.
        sim.observe(&mut obs);
        match driver {
            Driver::Expert => sim.expert_actions(&mut actions),
            Driver::Random(_) => {
                for a in actions.iter_mut() {
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    *a = (rng % num_actions) as u8;
                }
            }
        }
        sim.step(&actions, &mut rewards, &mut dones);
        sim.drain_finished(&mut finished);
        if let Some(stats) = finished.pop() {
            // `step` has already reset the world, so the ending step's poses
            // are not recorded: the last frame is the one before it.
            rollout.stats = Some(stats);
            break;
        }
        sim.object_poses(0, &mut frame);
        rollout.frames.push(frame.clone());
    }
    rollout
}

/// Renders a scenario (logs only) or a rollout of it to a PNG of `size` pixels
/// along the longer side. Without a rollout, the logged trajectories are drawn.
pub fn render_png(
    scenario: &Scenario,
    rollout: Option<&Rollout>,
    goal_radius: f32,
    size: usize,
    path: &Path,
) -> std::io::Result<()> {
    let ix = scenario.index();
    let mut canvas = Canvas::new(ix.bounds, size);
    let px_per_m = canvas.scale;
    for r in &scenario.roads {
        match r.kind {
            RoadType::Lane => canvas.polyline(&r.geometry, 1.0, [205, 205, 205]),
            RoadType::RoadLine => canvas.polyline(&r.geometry, 1.0, [150, 150, 150]),
            RoadType::RoadEdge => canvas.polyline(&r.geometry, 2.0, [20, 20, 20]),
            RoadType::StopSign => {
                canvas.polyline(&r.geometry[..1], (1.5 * px_per_m).max(4.0), [210, 30, 30])
            }
            RoadType::Crosswalk | RoadType::SpeedBump | RoadType::Driveway => {
                let c = match r.kind {
                    RoadType::Crosswalk => [225, 225, 170],
                    RoadType::SpeedBump => [230, 190, 140],
                    _ => [220, 220, 235],
                };
                if r.geometry.len() >= 3 {
                    canvas.fill_convex(&r.geometry, c);
                } else {
                    canvas.polyline(&r.geometry, 2.0, c);
                }
            }
        }
    }
    let agents = scenario.controlled_agents();
    let colour_of = |obj: usize| {
        agents
            .iter()
            .position(|&a| a == obj)
            .map(agent_colour)
            .unwrap_or([140, 140, 140])
    };
    // Trajectories: from the rollout, or the logs.
    // (object, polyline, first pose, last pose)
    type Pose = Option<(f32, f32, f32)>;
    let mut tracks: Vec<(usize, Vec<[f32; 2]>, Pose, Pose)> = Vec::new();
    match rollout {
        Some(ro) if !ro.frames.is_empty() => {
            for (j, p0) in ro.frames[0].iter().enumerate() {
                let pts: Vec<[f32; 2]> = ro
                    .frames
                    .iter()
                    .filter(|f| f[j].present)
                    .map(|f| [f[j].x, f[j].y])
                    .collect();
                let first = Some((p0.x, p0.y, p0.yaw));
                let last = ro
                    .frames
                    .iter()
                    .rev()
                    .find(|f| f[j].present)
                    .map(|f| (f[j].x, f[j].y, f[j].yaw));
                tracks.push((p0.object, pts, first, last));
            }
        }
        _ => {
            for oi in scenario.world_objects() {
                let log = &scenario.objects[oi].log;
                let steps: Vec<usize> = (0..log.len()).filter(|&t| log.valid[t]).collect();
                let pts = steps.iter().map(|&t| log.position[t]).collect();
                let pose = |t: usize| (log.position[t][0], log.position[t][1], log.heading[t]);
                tracks.push((
                    oi,
                    pts,
                    steps.first().map(|&t| pose(t)),
                    steps.last().map(|&t| pose(t)),
                ));
            }
        }
    }
    // Logged objects first so that agents are drawn on top.
    tracks.sort_by_key(|t| agents.contains(&t.0));
    for (obj, pts, first, last) in &tracks {
        let c = colour_of(*obj);
        canvas.polyline(pts, 1.5, c);
        let o = &scenario.objects[*obj];
        if let Some((x, y, yaw)) = first {
            canvas.fill_convex(
                &Obb::new(*x, *y, *yaw, o.length / 2.0, o.width / 2.0).corners(),
                c,
            );
        }
        if let Some((x, y, yaw)) = last {
            let corners = Obb::new(*x, *y, *yaw, o.length / 2.0, o.width / 2.0).corners();
            let mut ring = corners.to_vec();
            ring.push(corners[0]);
            canvas.polyline(&ring, 1.0, c);
        }
        if agents.contains(obj) {
            canvas.circle(o.goal, goal_radius, 1.5, c);
        }
    }
    canvas.write_png(path)
}
