//! Small math shared by the simulator, the procedural driver and the expert
//! inversion: the classic bicycle step, its inverse, oriented-box overlap.
//! The driver and the simulator call the very same [`bicycle_step`], which is
//! what makes procedural logs reproducible bit for bit from their grid actions.

use std::f32::consts::PI;

/// Wraps an angle to [-π, π].
#[inline]
pub fn wrap_angle(a: f32) -> f32 {
    // Inputs are almost always within one turn of the range (differences of
    // wrapped angles), so two compares beat `fmod`.
    if a > PI {
        if a <= 3.0 * PI {
            return a - 2.0 * PI;
        }
    } else if a < -PI {
        if a >= -3.0 * PI {
            return a + 2.0 * PI;
        }
    } else {
        return a;
    }
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// Pose and speed of a vehicle under the bicycle model.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct VehicleState {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    /// Signed speed along the heading (m/s).
    pub speed: f32,
}

/// GPUDrive's classic bicycle model (SPEC §4): the position advances with the
/// average speed v + ½a·dt along yaw + β, β = atan(½ tan δ); the yaw rate is
/// v_avg·cos β·tan δ / length; the new speed is v + a·dt.
#[inline]
pub fn bicycle_step(s: VehicleState, accel: f32, steer: f32, length: f32, dt: f32) -> VehicleState {
    let v = s.speed + 0.5 * accel * dt;
    let tan_d = steer.tan();
    let beta = (0.5 * tan_d).atan();
    let (sb, cb) = (s.yaw + beta).sin_cos();
    let w = v * beta.cos() * tan_d / length;
    VehicleState {
        x: s.x + v * cb * dt,
        y: s.y + v * sb * dt,
        yaw: wrap_angle(s.yaw + w * dt),
        speed: s.speed + accel * dt,
    }
}

/// Inverts [`bicycle_step`] on two consecutive logged states: the
/// acceleration from the speed change and the steering angle from the yaw
/// change. Returns (accel, steer) unclipped; steering is 0 when the average
/// speed is too small to identify it (it then has no effect on the state).
#[inline]
pub fn invert_bicycle(
    speed0: f32,
    yaw0: f32,
    speed1: f32,
    yaw1: f32,
    length: f32,
    dt: f32,
) -> (f32, f32) {
    let accel = (speed1 - speed0) / dt;
    let v = 0.5 * (speed0 + speed1);
    if v.abs() < 1e-3 {
        return (accel, 0.0);
    }
    let w = wrap_angle(yaw1 - yaw0) / dt;
    // w = v·tanδ / (L·sqrt(1 + tan²δ/4))  ⇒  tanδ = k / sqrt(1 - k²/4), k = wL/v.
    let k = (w * length / v).clamp(-1.999, 1.999);
    let tan_d = k / (1.0 - 0.25 * k * k).sqrt();
    (accel, tan_d.atan())
}

/// Index of the grid value nearest to `x` (grid sorted ascending).
#[inline]
pub fn nearest_index(grid: &[f32], x: f32) -> usize {
    let mut best = 0;
    let mut bd = f32::INFINITY;
    for (i, &g) in grid.iter().enumerate() {
        let d = (g - x).abs();
        if d < bd {
            bd = d;
            best = i;
        }
    }
    best
}

/// An oriented box: centre, unit axis (cos, sin) of its length, half extents.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Obb {
    pub cx: f32,
    pub cy: f32,
    pub c: f32,
    pub s: f32,
    pub hl: f32,
    pub hw: f32,
}

impl Obb {
    #[inline]
    pub fn new(cx: f32, cy: f32, yaw: f32, hl: f32, hw: f32) -> Obb {
        let (s, c) = yaw.sin_cos();
        Obb {
            cx,
            cy,
            c,
            s,
            hl,
            hw,
        }
    }
    /// Radius of the circumscribed circle, for cheap rejection.
    #[inline]
    pub fn radius(&self) -> f32 {
        (self.hl * self.hl + self.hw * self.hw).sqrt()
    }
    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [[f32; 2]; 4] {
        let (ax, ay) = (self.c * self.hl, self.s * self.hl);
        let (bx, by) = (-self.s * self.hw, self.c * self.hw);
        [
            [self.cx + ax + bx, self.cy + ay + by],
            [self.cx - ax + bx, self.cy - ay + by],
            [self.cx - ax - bx, self.cy - ay - by],
            [self.cx + ax - bx, self.cy + ay - by],
        ]
    }
}

/// Separating-axis test of two oriented boxes (touching counts as overlap).
#[inline]
pub fn obb_overlap(a: &Obb, b: &Obb) -> bool {
    let dx = b.cx - a.cx;
    let dy = b.cy - a.cy;
    // |cos| / |sin| of the relative rotation in a's frame.
    let c = (a.c * b.c + a.s * b.s).abs();
    let s = (a.c * b.s - a.s * b.c).abs();
    // Axes of a.
    let pa0 = (dx * a.c + dy * a.s).abs();
    if pa0 > a.hl + b.hl * c + b.hw * s {
        return false;
    }
    let pa1 = (-dx * a.s + dy * a.c).abs();
    if pa1 > a.hw + b.hl * s + b.hw * c {
        return false;
    }
    // Axes of b.
    let pb0 = (dx * b.c + dy * b.s).abs();
    if pb0 > b.hl + a.hl * c + a.hw * s {
        return false;
    }
    let pb1 = (-dx * b.s + dy * b.c).abs();
    pb1 <= b.hw + a.hl * s + a.hw * c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inversion_recovers_the_bicycle_action() {
        let s0 = VehicleState {
            x: 3.0,
            y: -2.0,
            yaw: 0.4,
            speed: 7.0,
        };
        for &(a, d) in &[(1.0f32, 0.2f32), (-4.0, -0.5), (0.0, 1.2), (2.5, -1.3)] {
            let s1 = bicycle_step(s0, a, d, 4.5, 0.1);
            let (ia, id) = invert_bicycle(s0.speed, s0.yaw, s1.speed, s1.yaw, 4.5, 0.1);
            assert!((ia - a).abs() < 1e-3, "accel {a} -> {ia}");
            assert!((id - d).abs() < 1e-3, "steer {d} -> {id}");
        }
    }

    #[test]
    fn obb_overlap_separates_on_every_axis() {
        let a = Obb::new(0.0, 0.0, 0.0, 2.0, 1.0);
        assert!(obb_overlap(&a, &Obb::new(3.9, 0.0, 0.0, 2.0, 1.0)));
        assert!(!obb_overlap(&a, &Obb::new(4.1, 0.0, 0.0, 2.0, 1.0)));
        // A crossing "T" whose circumscribed circles overlap but whose boxes do not.
        let thin = Obb::new(0.0, 0.0, 0.0, 2.0, 0.2);
        let up = std::f32::consts::FRAC_PI_2;
        assert!(!obb_overlap(&thin, &Obb::new(0.0, 2.3, up, 2.0, 0.2)));
        assert!(obb_overlap(&thin, &Obb::new(0.0, 2.1, up, 2.0, 0.2)));
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        for k in -20..20 {
            let a = wrap_angle(k as f32 * 0.77);
            assert!((-PI..=PI).contains(&a));
        }
    }
}
