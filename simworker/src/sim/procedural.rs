//! The embedded procedural dataset: `procedural:N` always means the same N
//! scenarios, because scenario `i` of seed `s` is a pure function of
//! ([`GENERATOR_VERSION`], `s`, `i`).
//!
//! Families ([`FAMILIES`]): multi-lane straights (one- or two-way), curves,
//! 4-way and T intersections (with turning routes, crosswalks and stop signs),
//! and on-ramp merges; 1 to 64 vehicles; speeds 4–16 m/s; densities from one
//! car to bumper-to-bumper queues.
//!
//! Logs come from a rule-based driver: pure-pursuit lane following, IDM car
//! following, and yielding at conflict zones (priority to the major road at
//! merges, first-come-first-served by arrival ticket at intersections, never
//! to a vehicle that can no longer stop). The driver chooses its actions *from
//! the default 91-action grid* and integrates the simulator's own
//! [`bicycle_step`], so every procedural log is exactly reproducible by its
//! inverted expert actions: the expert's Act-MAE is 0 and replaying it reaches
//! every goal (goals are the final logged positions). After driving, every
//! pair of vehicles and every vehicle against the road edges is checked on
//! boxes 0.75× their size (a margin over the simulator's 0.7×); a vehicle
//! involved in a contact is removed and the scene is driven again, so the
//! logs are collision-free and on-road by construction.
//!
//! Floating-point results depend on the platform's `sin`/`cos`/`atan`; the
//! generator is deterministic on a given platform.

use super::config::{default_accel_grid, default_steer_grid};
use super::geometry::{Obb, VehicleState, bicycle_step, obb_overlap, wrap_angle};
use super::json::simplify_polyline;
use super::scenario::{Object, ObjectType, Road, RoadType, Scenario, Trajectory};
use super::{LOG_LEN, MAX_OBJECTS};

/// Bump when a change alters any generated scenario.
pub const GENERATOR_VERSION: u32 = 1;

/// The scenario families, in the order their index is drawn.
pub const FAMILIES: [&str; 5] = [
    "straight",
    "curve",
    "intersection4",
    "intersection_t",
    "merge",
];

const LANE_W: f32 = 3.7;
const DT: f32 = 0.1;
/// Scale of the boxes used to verify the logs (the simulator uses 0.7).
const VERIFY_SCALE: f32 = 0.75;

/// SplitMix64: tiny, fast, and fixed forever (the dataset depends on it).
struct Rng(u64);

impl Rng {
    fn new(seed: u64, index: u64) -> Rng {
        let mut r = Rng(0x9E37_79B9_7F4A_7C15 ^ ((GENERATOR_VERSION as u64) << 56));
        r.0 ^= seed.wrapping_mul(0xD1B5_4A32_D192_ED03);
        r.next();
        r.0 ^= index.wrapping_mul(0xA24B_AED4_963E_E407);
        r.next();
        r
    }
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn f(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn chance(&mut self, p: f32) -> bool {
        self.f() < p
    }
}

type P = [f32; 2];

fn add(a: P, b: P) -> P {
    [a[0] + b[0], a[1] + b[1]]
}
fn mul(a: P, k: f32) -> P {
    [a[0] * k, a[1] * k]
}
fn sub(a: P, b: P) -> P {
    [a[0] - b[0], a[1] - b[1]]
}
fn norm(a: P) -> f32 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}
fn rot90(a: P) -> P {
    [-a[1], a[0]]
}
fn dir(angle: f32) -> P {
    [angle.cos(), angle.sin()]
}

/// A path resampled at exactly 1 m, so that arc length maps to an index.
#[derive(Clone, Debug)]
struct Path {
    pts: Vec<P>,
    len: f32,
    /// Speed limit at each point: lateral acceleration ≤ 2 m/s² on the curves
    /// ahead, reachable with 2 m/s² of braking.
    v_limit: Vec<f32>,
}

impl Path {
    fn new(raw: &[P]) -> Path {
        let mut cum = vec![0.0f32];
        for w in raw.windows(2) {
            cum.push(cum.last().unwrap() + norm(sub(w[1], w[0])));
        }
        let len = *cum.last().unwrap();
        let n = len.floor() as usize;
        let mut pts = Vec::with_capacity(n + 2);
        let mut seg = 0;
        for k in 0..=n {
            let s = k as f32;
            while seg + 2 < cum.len() && cum[seg + 1] < s {
                seg += 1;
            }
            let l = (cum[seg + 1] - cum[seg]).max(1e-6);
            let u = ((s - cum[seg]) / l).clamp(0.0, 1.0);
            pts.push(add(raw[seg], mul(sub(raw[seg + 1], raw[seg]), u)));
        }
        if len - n as f32 > 1e-3 {
            pts.push(*raw.last().unwrap());
        }
        let mut p = Path {
            pts,
            len,
            v_limit: Vec::new(),
        };
        let m = p.pts.len();
        let curv: Vec<f32> = (0..m)
            .map(|k| {
                let (a, b) = (k.saturating_sub(2), (k + 2).min(m - 1));
                if b <= a + 1 {
                    return 0.0;
                }
                wrap_angle(p.heading((b - 1) as f32) - p.heading(a as f32)).abs()
                    / (b - 1 - a) as f32
            })
            .collect();
        let mut lim: Vec<f32> = curv
            .iter()
            .map(|&c| (2.0 / c.max(1e-4)).sqrt().min(40.0))
            .collect();
        for k in (0..m.saturating_sub(1)).rev() {
            lim[k] = lim[k].min((lim[k + 1] * lim[k + 1] + 2.0 * 2.0).sqrt());
        }
        p.v_limit = lim;
        p
    }
    fn speed_limit(&self, s: f32) -> f32 {
        self.v_limit[(s.max(0.0) as usize).min(self.v_limit.len() - 1)]
    }
    fn at(&self, s: f32) -> P {
        let s = s.clamp(0.0, self.len);
        let k = (s.floor() as usize).min(self.pts.len() - 2);
        let u = (s - k as f32).min(1.0);
        add(self.pts[k], mul(sub(self.pts[k + 1], self.pts[k]), u))
    }
    fn heading(&self, s: f32) -> f32 {
        let k = (s.max(0.0).floor() as usize).min(self.pts.len() - 2);
        let d = sub(self.pts[k + 1], self.pts[k]);
        d[1].atan2(d[0])
    }
    /// Nearest point among indices within [s0, s1]: (s, distance).
    fn project(&self, p: P, s0: f32, s1: f32) -> (f32, f32) {
        let a = (s0.max(0.0).floor() as usize).min(self.pts.len() - 1);
        let b = (s1.max(0.0).ceil() as usize).min(self.pts.len() - 1);
        let mut best = (a, f32::INFINITY);
        for k in a..=b {
            let d = sub(p, self.pts[k]);
            let d2 = d[0] * d[0] + d[1] * d[1];
            if d2 < best.1 {
                best = (k, d2);
            }
        }
        // Refine on the two adjacent segments.
        let k = best.0;
        let mut out = (k as f32, best.1.sqrt());
        for (i, j) in [
            (k.saturating_sub(1), k),
            (k, (k + 1).min(self.pts.len() - 1)),
        ] {
            if i == j {
                continue;
            }
            let e = sub(self.pts[j], self.pts[i]);
            let l2 = (e[0] * e[0] + e[1] * e[1]).max(1e-9);
            let u = (((p[0] - self.pts[i][0]) * e[0] + (p[1] - self.pts[i][1]) * e[1]) / l2)
                .clamp(0.0, 1.0);
            let q = add(self.pts[i], mul(e, u));
            let d = norm(sub(p, q));
            if d < out.1 {
                out = (i as f32 + u * l2.sqrt(), d);
            }
        }
        out
    }
}

fn offset(poly: &[P], off: f32) -> Vec<P> {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let a = poly[i.saturating_sub(1)];
            let b = poly[(i + 1).min(n - 1)];
            let d = sub(b, a);
            let l = norm(d).max(1e-9);
            add(poly[i], mul(rot90([d[0] / l, d[1] / l]), off))
        })
        .collect()
}

fn line(a: P, b: P) -> Vec<P> {
    let n = (norm(sub(b, a)) / 2.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| add(a, mul(sub(b, a), i as f32 / n as f32)))
        .collect()
}

fn arc(c: P, r: f32, a0: f32, a1: f32) -> Vec<P> {
    let n = ((a1 - a0).abs() * r / 1.0).ceil().max(2.0) as usize;
    (0..=n)
        .map(|i| add(c, mul(dir(a0 + (a1 - a0) * i as f32 / n as f32), r)))
        .collect()
}

fn bezier(p0: P, p1: P, p2: P, p3: P) -> Vec<P> {
    let n = (norm(sub(p3, p0)) * 1.5).ceil().max(4.0) as usize;
    (0..=n)
        .map(|i| {
            let t = i as f32 / n as f32;
            let u = 1.0 - t;
            let w = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
            [
                w[0] * p0[0] + w[1] * p1[0] + w[2] * p2[0] + w[3] * p3[0],
                w[0] * p0[1] + w[1] * p1[1] + w[2] * p2[1] + w[3] * p3[1],
            ]
        })
        .collect()
}

/// Concatenates polylines, dropping duplicated joints.
fn concat(parts: &[&[P]]) -> Vec<P> {
    let mut out: Vec<P> = Vec::new();
    for p in parts {
        for &q in p.iter() {
            if out.last().is_none_or(|l| norm(sub(*l, q)) > 1e-3) {
                out.push(q);
            }
        }
    }
    out
}

/// A route vehicles can follow, with its entry group (routes of one group
/// start on the same lane, so their vehicles queue instead of conflicting).
struct Route {
    path: Path,
    group: usize,
    /// Has right of way over minor routes (main road at a merge).
    major: bool,
}

/// A spawn lane: where vehicles are placed and which routes they may take.
struct Spawn {
    routes: Vec<usize>,
    /// Arc-length interval of the shared entry lane where vehicles may start.
    s_lo: f32,
    s_hi: f32,
}

struct Map {
    roads: Vec<Road>,
    routes: Vec<Route>,
    spawns: Vec<Spawn>,
    /// Conflicts are only searched within this circle (centre, radius).
    conflict_region: (P, f32),
    v_lo: f32,
    v_hi: f32,
}

impl Map {
    fn road(&mut self, kind: RoadType, pts: Vec<P>) {
        let pts = if kind.is_polyline() {
            let keep = simplify_polyline(&pts, 0.1);
            keep.iter().map(|&k| pts[k]).collect()
        } else {
            pts
        };
        let id = self.roads.len() as i64;
        self.roads.push(Road {
            kind,
            z: vec![0.0; pts.len()],
            geometry: pts,
            map_element_id: Some(id),
            id: Some(id),
        });
    }
}

/// Straight or curved multi-lane road along a reference polyline.
fn corridor(rng: &mut Rng, reference: Vec<P>, v_hi: f32) -> Map {
    let n_fwd = 1 + rng.below(3);
    let n_back = if rng.chance(0.6) { rng.below(3) } else { 0 };
    let mut m = Map {
        roads: Vec::new(),
        routes: Vec::new(),
        spawns: Vec::new(),
        conflict_region: ([0.0, 0.0], 0.0),
        v_lo: 4.0,
        v_hi,
    };
    let back_ref: Vec<P> = reference.iter().rev().copied().collect();
    for i in 0..n_fwd {
        let c = offset(&reference, -(i as f32 + 0.5) * LANE_W);
        m.routes.push(Route {
            path: Path::new(&c),
            group: m.routes.len(),
            major: true,
        });
        m.road(RoadType::Lane, c);
    }
    for i in 0..n_back {
        let c = offset(&back_ref, -(i as f32 + 0.5) * LANE_W);
        m.routes.push(Route {
            path: Path::new(&c),
            group: m.routes.len(),
            major: true,
        });
        m.road(RoadType::Lane, c);
    }
    for i in 1..n_fwd {
        m.road(RoadType::RoadLine, offset(&reference, -(i as f32) * LANE_W));
    }
    for i in 1..n_back {
        m.road(RoadType::RoadLine, offset(&reference, i as f32 * LANE_W));
    }
    if n_back > 0 {
        m.road(RoadType::RoadLine, reference.clone());
    }
    m.road(
        RoadType::RoadEdge,
        offset(&reference, -(n_fwd as f32) * LANE_W),
    );
    m.road(
        RoadType::RoadEdge,
        offset(&reference, n_back as f32 * LANE_W),
    );
    for r in 0..m.routes.len() {
        let len = m.routes[r].path.len;
        m.spawns.push(Spawn {
            routes: vec![r],
            s_lo: 2.0,
            s_hi: len * 0.7,
        });
    }
    m
}

fn straight(rng: &mut Rng) -> Map {
    let l = rng.range(220.0, 320.0);
    let v_hi = rng.range(10.0, 16.0);
    corridor(rng, line([0.0, 0.0], [l, 0.0]), v_hi)
}

fn curve(rng: &mut Rng) -> Map {
    let r = rng.range(35.0, 160.0);
    let sweep = (rng.range(120.0, 260.0) / r).min(std::f32::consts::PI);
    let lead = rng.range(20.0, 50.0);
    let left = rng.chance(0.5);
    // Lead-in straight along +x, then the arc turning left or right.
    let (c, a0, a1) = if left {
        (
            [lead, r],
            -std::f32::consts::FRAC_PI_2,
            -std::f32::consts::FRAC_PI_2 + sweep,
        )
    } else {
        (
            [lead, -r],
            std::f32::consts::FRAC_PI_2,
            std::f32::consts::FRAC_PI_2 - sweep,
        )
    };
    let reference = concat(&[&line([0.0, 0.0], [lead, 0.0]), &arc(c, r, a0, a1)]);
    // Comfortable lateral acceleration ≈ 2 m/s² on the tightest lane.
    let v_hi = (2.0 * (r - 2.0 * LANE_W).max(10.0)).sqrt().clamp(6.0, 16.0);
    corridor(rng, reference, v_hi)
}

/// 4-way (`missing = None`) or T intersection (`missing = Some(arm)`).
fn intersection(rng: &mut Rng, missing: Option<usize>) -> Map {
    let n = 1 + rng.below(2);
    let h = n as f32 * LANE_W;
    let rc = rng.range(6.0, 10.0);
    let b = h + rc;
    let arm_len = rng.range(50.0, 90.0);
    let rot = rng.range(-0.4, 0.4);
    let mut m = Map {
        roads: Vec::new(),
        routes: Vec::new(),
        spawns: Vec::new(),
        conflict_region: ([0.0, 0.0], b + 12.0),
        v_lo: 4.0,
        v_hi: rng.range(8.0, 13.0),
    };
    let arms: Vec<usize> = (0..4).filter(|&k| Some(k) != missing).collect();
    let u = |k: usize| dir(rot + k as f32 * std::f32::consts::FRAC_PI_2);
    let off = |i: usize| (i as f32 + 0.5) * LANE_W;
    // Lanes of each arm: incoming on the +normal side, outgoing on the −normal side.
    let incoming = |k: usize, i: usize| {
        let (uk, nk) = (u(k), rot90(u(k)));
        line(
            add(mul(uk, b + arm_len), mul(nk, off(i))),
            add(mul(uk, b), mul(nk, off(i))),
        )
    };
    let outgoing = |k: usize, i: usize| {
        let (uk, nk) = (u(k), rot90(u(k)));
        line(
            add(mul(uk, b), mul(nk, -off(i))),
            add(mul(uk, b + arm_len), mul(nk, -off(i))),
        )
    };
    for &k in &arms {
        let (uk, nk) = (u(k), rot90(u(k)));
        for i in 0..n {
            m.road(RoadType::Lane, incoming(k, i));
            m.road(RoadType::Lane, outgoing(k, i));
        }
        m.road(RoadType::RoadLine, line(mul(uk, b), mul(uk, b + arm_len)));
        for i in 1..n {
            m.road(
                RoadType::RoadLine,
                line(
                    add(mul(uk, b), mul(nk, i as f32 * LANE_W)),
                    add(mul(uk, b + arm_len), mul(nk, i as f32 * LANE_W)),
                ),
            );
            m.road(
                RoadType::RoadLine,
                line(
                    add(mul(uk, b), mul(nk, -(i as f32) * LANE_W)),
                    add(mul(uk, b + arm_len), mul(nk, -(i as f32) * LANE_W)),
                ),
            );
        }
        m.road(
            RoadType::RoadEdge,
            line(
                add(mul(uk, b), mul(nk, h)),
                add(mul(uk, b + arm_len), mul(nk, h)),
            ),
        );
        m.road(
            RoadType::RoadEdge,
            line(
                add(mul(uk, b), mul(nk, -h)),
                add(mul(uk, b + arm_len), mul(nk, -h)),
            ),
        );
        // A crosswalk across the arm just outside the box.
        let (c0, c1) = (b + 1.0, b + 4.0);
        m.road(
            RoadType::Crosswalk,
            vec![
                add(mul(uk, c0), mul(nk, h)),
                add(mul(uk, c0), mul(nk, -h)),
                add(mul(uk, c1), mul(nk, -h)),
                add(mul(uk, c1), mul(nk, h)),
            ],
        );
        if missing.is_some() {
            m.road(
                RoadType::StopSign,
                vec![add(mul(uk, b + 5.0), mul(nk, h + 1.0))],
            );
        }
    }
    // Corner curbs between neighbouring arms; a straight edge across a missing arm.
    for k in 0..4 {
        let k2 = (k + 1) % 4;
        if Some(k) == missing || Some(k2) == missing {
            continue;
        }
        let c = mul(add(u(k), u(k2)), h + rc);
        let a_start = (-u(k2)[1]).atan2(-u(k2)[0]);
        let mut a_end = (-u(k)[1]).atan2(-u(k)[0]);
        while a_end < a_start {
            a_end += std::f32::consts::TAU;
        }
        while a_end - a_start > std::f32::consts::PI {
            a_end -= std::f32::consts::TAU;
        }
        m.road(RoadType::RoadEdge, arc(c, rc, a_start, a_end));
    }
    if let Some(k) = missing {
        let (l, r) = ((k + 3) % 4, (k + 1) % 4);
        m.road(
            RoadType::RoadEdge,
            line(
                add(mul(u(l), b), mul(u(k), h)),
                add(mul(u(r), b), mul(u(k), h)),
            ),
        );
    }
    // Routes: in-lane → connector → out-lane; straight lane i → i, right from the
    // outer lane, left from the inner lane, no U-turns.
    for &a in &arms {
        for i in 0..n {
            let mut group_routes = Vec::new();
            let inc = incoming(a, i);
            let hin = mul(u(a), -1.0);
            for &c in &arms {
                if c == a {
                    continue;
                }
                let hout = u(c);
                let cross = hin[0] * hout[1] - hin[1] * hout[0];
                let dot = hin[0] * hout[0] + hin[1] * hout[1];
                let j = if dot > 0.5 {
                    i
                } else if cross < 0.0 {
                    if i != n - 1 {
                        continue;
                    }
                    n - 1
                } else {
                    if i != 0 {
                        continue;
                    }
                    0
                };
                let out = outgoing(c, j);
                let (p, q) = (*inc.last().unwrap(), out[0]);
                let d = norm(sub(q, p));
                let handle = if dot > 0.5 { d / 3.0 } else { 0.39 * d };
                let conn = bezier(p, add(p, mul(hin, handle)), sub(q, mul(hout, handle)), q);
                let path = concat(&[&inc, &conn, &out]);
                group_routes.push(m.routes.len());
                let group = a * 4 + i;
                m.routes.push(Route {
                    path: Path::new(&path),
                    group,
                    major: false,
                });
            }
            if !group_routes.is_empty() {
                m.spawns.push(Spawn {
                    routes: group_routes,
                    s_lo: 2.0,
                    s_hi: arm_len - 6.0,
                });
            }
        }
    }
    m
}

fn merge(rng: &mut Rng) -> Map {
    let n = 1 + rng.below(2);
    let len = rng.range(240.0, 300.0);
    let xj = rng.range(110.0, 150.0);
    let ramp_len = rng.range(80.0, 120.0);
    let drop = rng.range(14.0, 30.0);
    let mut m = Map {
        roads: Vec::new(),
        routes: Vec::new(),
        spawns: Vec::new(),
        conflict_region: ([xj, -(n as f32) * LANE_W], 45.0),
        v_lo: 4.0,
        v_hi: rng.range(10.0, 16.0),
    };
    let reference = line([0.0, 0.0], [len, 0.0]);
    let yr = -(n as f32 - 0.5) * LANE_W;
    for i in 0..n {
        let c = offset(&reference, -(i as f32 + 0.5) * LANE_W);
        m.routes.push(Route {
            path: Path::new(&c),
            group: i,
            major: true,
        });
        m.road(RoadType::Lane, c);
    }
    for i in 1..n {
        m.road(RoadType::RoadLine, offset(&reference, -(i as f32) * LANE_W));
    }
    m.road(RoadType::RoadEdge, reference.clone());
    let s = [xj - ramp_len, yr - drop];
    let j = [xj, yr];
    let ramp = bezier(
        s,
        add(s, [ramp_len * 0.5, 0.0]),
        sub(j, [ramp_len * 0.5, 0.0]),
        j,
    );
    let ramp_path = concat(&[&ramp, &line(j, [len, yr])]);
    m.routes.push(Route {
        path: Path::new(&ramp_path),
        group: n,
        major: false,
    });
    m.road(RoadType::Lane, ramp.clone());
    // Ramp edges: the outer one ends on the main road's lower edge at the join;
    // the inner one is cut where it meets that edge (the gore).
    let y_low = -(n as f32) * LANE_W;
    let outer = offset(&ramp, -LANE_W / 2.0);
    let inner_full = offset(&ramp, LANE_W / 2.0);
    let cut = inner_full
        .iter()
        .position(|p| p[1] >= y_low)
        .unwrap_or(inner_full.len());
    let mut inner: Vec<P> = inner_full[..cut].to_vec();
    let x_gore = if cut > 0 && cut < inner_full.len() {
        let (a, b) = (inner_full[cut - 1], inner_full[cut]);
        let u = (y_low - a[1]) / (b[1] - a[1]);
        let g = add(a, mul(sub(b, a), u));
        inner.push(g);
        g[0]
    } else {
        xj - 20.0
    };
    m.road(RoadType::RoadEdge, outer);
    if inner.len() >= 2 {
        m.road(RoadType::RoadEdge, inner);
    }
    m.road(RoadType::RoadEdge, line([0.0, y_low], [x_gore, y_low]));
    m.road(RoadType::RoadEdge, line([xj, y_low], [len, y_low]));
    for r in 0..n {
        m.spawns.push(Spawn {
            routes: vec![r],
            s_lo: 2.0,
            s_hi: len * 0.6,
        });
    }
    let ramp_route = m.routes.len() - 1;
    m.spawns.push(Spawn {
        routes: vec![ramp_route],
        s_lo: 2.0,
        s_hi: ramp_len * 0.8,
    });
    m
}

/// Conflict zone of route `a` with route `b`: (a_in, a_out, b_in, b_out) in arc length.
type Zone = (f32, f32, f32, f32);

fn conflict_zone(a: &Route, b: &Route, region: (P, f32)) -> Option<Zone> {
    if a.group == b.group || region.1 <= 0.0 {
        return None;
    }
    let inside = |p: P| norm(sub(p, region.0)) <= region.1;
    let (mut a_in, mut a_out, mut b_in, mut b_out) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    let hb: Vec<(usize, P)> = b
        .path
        .pts
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, p)| inside(*p))
        .collect();
    for (i, &p) in a.path.pts.iter().enumerate() {
        if !inside(p) {
            continue;
        }
        let ha = a.path.heading(i as f32);
        for &(j, q) in &hb {
            let d = sub(p, q);
            let d2 = d[0] * d[0] + d[1] * d[1];
            if d2 > 4.5 * 4.5 {
                continue;
            }
            // Close and crossing, or overlapping laterally while (nearly) parallel.
            let dh = wrap_angle(ha - b.path.heading(j as f32)).abs();
            if d2 < 2.6 * 2.6 || dh > 0.26 {
                a_in = a_in.min(i as f32);
                a_out = a_out.max(i as f32);
                b_in = b_in.min(j as f32);
                b_out = b_out.max(j as f32);
            }
        }
    }
    a_in.is_finite().then_some((a_in, a_out, b_in, b_out))
}

#[derive(Clone)]
struct Veh {
    route: usize,
    length: f32,
    width: f32,
    v0: f32,
    s: f32,
    ticket: u32,
    state: VehicleState,
}

/// Initial speeds are multiples of the grid's speed step (4/3 m/s² · 0.1 s) so
/// that a car can come to an exact stop with grid actions.
const SPEED_QUANTUM: f32 = 4.0 / 3.0 * DT;
const IDM_A: f32 = 2.0;
const IDM_B: f32 = 2.5;
const IDM_S0: f32 = 2.5;
const IDM_T: f32 = 1.2;

fn idm(v: f32, v0: f32, gap: Option<(f32, f32)>) -> f32 {
    if v0 <= 0.0 {
        return -4.0; // parked
    }
    let free = IDM_A * (1.0 - (v / v0.max(0.1)).powi(4));
    match gap {
        None => free,
        Some((g, vl)) => {
            let s_star =
                IDM_S0 + (v * IDM_T + v * (v - vl) / (2.0 * (IDM_A * IDM_B).sqrt())).max(0.0);
            free - IDM_A * (s_star / g.max(0.1)).powi(2)
        }
    }
}

/// Drives all vehicles for LOG_LEN − 1 steps; returns their states per step.
fn drive(map: &Map, zones: &[Vec<Option<Zone>>], init: &[Veh]) -> Vec<Vec<VehicleState>> {
    let accel = default_accel_grid();
    let steer = default_steer_grid();
    let mut vs: Vec<Veh> = init.to_vec();
    let mut traj: Vec<Vec<VehicleState>> = vs.iter().map(|v| vec![v.state]).collect();
    let mut next_ticket = 0u32;
    let n = vs.len();
    let mut actions = vec![(0.0f32, 0.0f32); n];
    for _t in 1..LOG_LEN {
        for i in 0..n {
            let me = &vs[i];
            let path = &map.routes[me.route].path;
            let v = me.state.speed;
            let front = me.s + me.length / 2.0;
            let mut gaps: Vec<(f32, f32)> = Vec::new();
            // Leader: the nearest vehicle whose centre lies on my path ahead.
            let mut lead: Option<(f32, f32)> = None;
            for (j, o) in vs.iter().enumerate() {
                if j == i {
                    continue;
                }
                let d = [o.state.x - me.state.x, o.state.y - me.state.y];
                if d[0] * d[0] + d[1] * d[1] > 60.0 * 60.0 {
                    continue;
                }
                let (sj, lat) = path.project([o.state.x, o.state.y], me.s - 2.0, me.s + 60.0);
                if lat > 2.5 || sj <= me.s {
                    continue;
                }
                let gap = sj - me.s - (me.length + o.length) / 2.0;
                let vl = o.state.speed * (o.state.yaw - path.heading(sj)).cos();
                if lead.is_none_or(|(g, _)| gap < g) {
                    lead = Some((gap, vl));
                }
            }
            if let Some(l) = lead {
                gaps.push(l);
            }
            // Yielding at conflict zones.
            let stop_dist = |v: f32| v * v / (2.0 * 3.5);
            for (j, o) in vs.iter().enumerate() {
                if j == i {
                    continue;
                }
                let Some((a_in, a_out, b_in, b_out)) = zones[me.route][o.route] else {
                    continue;
                };
                let clear_i = a_out.min(a_in + 8.0);
                let clear_j = b_out.min(b_in + 8.0);
                if me.s - me.length / 2.0 > clear_i || o.s - o.length / 2.0 > clear_j {
                    continue;
                }
                let o_front = o.s + o.length / 2.0;
                if b_in - o_front > 50.0 {
                    continue;
                }
                let i_committed = front > a_in - 1.0 || front + stop_dist(v) + 0.5 > a_in - 1.0;
                let j_committed =
                    o_front > b_in - 1.0 || o_front + stop_dist(o.state.speed) + 0.5 > b_in - 1.0;
                let mine = map.routes[me.route].major;
                let theirs = map.routes[o.route].major;
                let j_first = if j_committed != i_committed {
                    j_committed
                } else if mine != theirs {
                    theirs
                } else {
                    (o.ticket, j) < (me.ticket, i)
                };
                if j_first {
                    gaps.push((a_in - 1.0 - front, 0.0));
                }
            }
            // Stop before the end of the path.
            gaps.push((path.len - 1.0 - front, 0.0));
            // Desired speed: the car's own, capped by the curvature ahead of its front.
            let v0 = me.v0.min(path.speed_limit(front));
            let mut a = idm(v, v0, None);
            for &g in &gaps {
                a = a.min(idm(v, v0, Some(g)));
            }
            // Quantise to the grid: brake at least as hard as asked, never reverse.
            let mut ai = super::geometry::nearest_index(&accel, a.clamp(-4.0, 4.0));
            if a < -0.3 {
                ai = accel.iter().rposition(|&g| g <= a).unwrap_or(0);
            }
            while ai + 1 < accel.len() && v + accel[ai] * DT < -1e-3 {
                ai += 1;
            }
            let acc = accel[ai];
            // Stanley-style tracking: the path heading a little ahead, corrected
            // by the signed cross-track error; then the grid steer whose yaw rate
            // is closest to reaching that heading in 0.3 s. (Pure pursuit cuts
            // the tight intersection corners into the curb.)
            let v_avg = v + 0.5 * acc * DT;
            let here = path.at(me.s);
            let hp = path.heading(me.s);
            let e = hp.cos() * (me.state.y - here[1]) - hp.sin() * (me.state.x - here[0]);
            let psi_des = path.heading(me.s + (v.abs() * DT * 3.0).max(1.0))
                - (1.2 * e / v.abs().max(2.0)).atan();
            let w_des = wrap_angle(psi_des - me.state.yaw) / 0.3;
            let mut best = (6usize, f32::INFINITY);
            for (k, &d) in steer.iter().enumerate() {
                let t = d.tan();
                let beta = (0.5 * t).atan();
                let w = v_avg * beta.cos() * t / me.length;
                let e = (w - w_des).abs();
                if e < best.1 - 1e-6
                    || (e <= best.1 + 1e-6 && (k as i32 - 6).abs() < (best.0 as i32 - 6).abs())
                {
                    best = (k, e);
                }
            }
            actions[i] = (acc, steer[best.0]);
        }
        for i in 0..n {
            let (a, d) = actions[i];
            let v = &mut vs[i];
            v.state = bicycle_step(v.state, a, d, v.length, DT);
            let path = &map.routes[v.route].path;
            v.s = path.project([v.state.x, v.state.y], v.s - 3.0, v.s + 6.0).0;
            traj[i].push(v.state);
        }
        // Arrival tickets: first come (within 50 m of a conflict), first served.
        for i in 0..n {
            if vs[i].ticket != u32::MAX {
                continue;
            }
            let front = vs[i].s + vs[i].length / 2.0;
            let near = zones[vs[i].route]
                .iter()
                .flatten()
                .any(|z| z.0 - front < 50.0);
            if near {
                vs[i].ticket = next_ticket;
                next_ticket += 1;
            }
        }
    }
    traj
}

/// Index of the first vehicle involved in a contact (pair: the later one), if any.
fn first_violation(
    ix: &super::index::ScenarioIndex,
    vs: &[Veh],
    traj: &[Vec<VehicleState>],
) -> Option<usize> {
    for t in 0..LOG_LEN {
        let boxes: Vec<Obb> = vs
            .iter()
            .zip(traj)
            .map(|(v, tr)| {
                let s = tr[t];
                Obb::new(
                    s.x,
                    s.y,
                    s.yaw,
                    0.5 * VERIFY_SCALE * v.length,
                    0.5 * VERIFY_SCALE * v.width,
                )
            })
            .collect();
        for i in 0..boxes.len() {
            if ix.touches_edge(&boxes[i], 0.1) {
                return Some(i);
            }
            for j in 0..i {
                let (a, b) = (&boxes[i], &boxes[j]);
                let r = a.radius() + b.radius();
                if (a.cx - b.cx).powi(2) + (a.cy - b.cy).powi(2) <= r * r && obb_overlap(a, b) {
                    return Some(i);
                }
            }
        }
    }
    None
}

/// Scenario `index` of generator seed `seed`.
pub fn generate(seed: u64, index: u64) -> Scenario {
    let mut rng = Rng::new(seed, index);
    let family = FAMILIES[rng.below(FAMILIES.len())];
    let map = match family {
        "straight" => straight(&mut rng),
        "curve" => curve(&mut rng),
        "intersection4" => intersection(&mut rng, None),
        "intersection_t" => {
            let k = rng.below(4);
            intersection(&mut rng, Some(k))
        }
        _ => merge(&mut rng),
    };
    let zones: Vec<Vec<Option<Zone>>> = map
        .routes
        .iter()
        .map(|a| {
            map.routes
                .iter()
                .map(|b| conflict_zone(a, b, map.conflict_region))
                .collect()
        })
        .collect();

    // Vehicle count target skewed towards small scenes, 1..=64; spacing from density.
    let target = 1 + (63.0 * rng.f().powf(1.6)) as usize;
    let density = rng.f();
    let mut vehicles: Vec<Veh> = Vec::new();
    let mut order: Vec<usize> = (0..map.spawns.len()).collect();
    // Round-robin over spawn lanes so that small counts spread over the map.
    let mut cursor: Vec<f32> = map.spawns.iter().map(|sp| sp.s_hi).collect();
    for k in (1..order.len()).rev() {
        order.swap(k, rng.below(k + 1));
    }
    let mut progress = true;
    while vehicles.len() < target.min(MAX_OBJECTS) && progress {
        progress = false;
        for &sp_i in &order {
            if vehicles.len() >= target.min(MAX_OBJECTS) {
                break;
            }
            let sp = &map.spawns[sp_i];
            let length = rng.range(4.0, 5.4);
            let width = rng.range(1.8, 2.1);
            let s = cursor[sp_i];
            if s < sp.s_lo {
                continue;
            }
            let route = sp.routes[rng.below(sp.routes.len())];
            let path = &map.routes[route].path;
            let v0 = rng.range(map.v_lo, map.v_hi);
            let room = if vehicles.iter().any(|v| sp.routes.contains(&v.route)) {
                density
            } else {
                1.0
            };
            let v_init = (rng.range(0.3, 1.0) * v0 * (0.4 + 0.6 * room))
                .min((2.0 * 3.0 * (s - sp.s_lo + 10.0)).sqrt());
            let v_init = (v_init / SPEED_QUANTUM).round() * SPEED_QUANTUM;
            let p = path.at(s);
            vehicles.push(Veh {
                route,
                length,
                width,
                v0,
                s,
                ticket: u32::MAX,
                state: VehicleState {
                    x: p[0],
                    y: p[1],
                    yaw: path.heading(s),
                    speed: v_init,
                },
            });
            // Next car behind: bumper gap from tight queues to sparse traffic.
            let gap = IDM_S0 + 1.0 + (1.0 - density) * rng.range(5.0, 40.0) + v_init * IDM_T * 0.8;
            cursor[sp_i] = s - length - gap;
            progress = true;
        }
    }

    // Build the road-only index once for offroad checks, then drive, verify,
    // and drop offending vehicles until the logs are clean.
    let roads_only = Scenario::new(
        String::new(),
        String::new(),
        map.roads.clone(),
        Vec::new(),
        family,
    );
    let ix = roads_only.index().clone();
    let mut traj = drive(&map, &zones, &vehicles);
    while let Some(bad) = first_violation(&ix, &vehicles, &traj) {
        // A slower car usually fixes a cut corner or a tight gap; a car that
        // still fails is removed (the last one is parked instead: a scene
        // keeps at least one vehicle).
        let alone = vehicles.len() == 1;
        let v = &mut vehicles[bad];
        if v.v0 > 3.0 {
            v.v0 *= 0.5;
            v.state.speed = (v.state.speed * 0.5 / SPEED_QUANTUM).round() * SPEED_QUANTUM;
        } else if alone {
            v.v0 = 0.0;
            v.state.speed = 0.0;
        } else {
            vehicles.remove(bad);
        }
        traj = drive(&map, &zones, &vehicles);
        if vehicles.len() == 1 && vehicles[0].v0 == 0.0 {
            break;
        }
    }

    let objects: Vec<Object> = vehicles
        .iter()
        .zip(&traj)
        .enumerate()
        .map(|(k, (v, tr))| {
            let last = tr[LOG_LEN - 1];
            Object {
                id: Some(k as i64),
                kind: ObjectType::Vehicle,
                length: v.length,
                width: v.width,
                height: 1.6,
                goal: [last.x, last.y],
                goal_z: 0.0,
                mark_as_expert: false,
                log: Trajectory {
                    position: tr.iter().map(|s| [s.x, s.y]).collect(),
                    z: vec![0.0; LOG_LEN],
                    velocity: tr
                        .iter()
                        .map(|s| {
                            let (sn, cs) = s.yaw.sin_cos();
                            [s.speed * cs, s.speed * sn]
                        })
                        .collect(),
                    heading: tr.iter().map(|s| s.yaw).collect(),
                    valid: vec![true; LOG_LEN],
                },
            }
        })
        .collect();
    let name = format!("procedural-v{GENERATOR_VERSION}-seed{seed}-{index:06}");
    let mut s = Scenario::new(name.clone(), name, map.roads, objects, family);
    s.metadata = serde_json::json!({
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "index": index,
        "cl4ad_family": family,
    });
    s
}
