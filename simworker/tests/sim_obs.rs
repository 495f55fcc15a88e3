//! The observation, pinned value by value on a hand-built scene (SPEC §4 table).

use std::f32::consts::FRAC_PI_2;
use std::sync::Arc;

use cl4ad_simworker::sim::{
    BatchSim, MAX_AGENTS, OBS_DIM, Object, ObjectType, PARTNER_DIM, PARTNER_OFFSET, ROAD_DIM,
    ROAD_OFFSET, Road, RoadSelection, RoadType, Scenario, SimConfig, Trajectory,
};

fn still(x: f32, y: f32, yaw: f32, speed: f32) -> Trajectory {
    let (s, c) = yaw.sin_cos();
    Trajectory {
        position: vec![[x, y]; 91],
        z: vec![0.0; 91],
        velocity: vec![[speed * c, speed * s]; 91],
        heading: vec![yaw; 91],
        valid: vec![true; 91],
    }
}

#[allow(clippy::too_many_arguments)] // a fixture reads best as one call per object
fn vehicle(
    x: f32,
    y: f32,
    yaw: f32,
    speed: f32,
    length: f32,
    width: f32,
    goal: [f32; 2],
    expert: bool,
) -> Object {
    Object {
        id: None,
        kind: ObjectType::Vehicle,
        length,
        width,
        height: 1.5,
        goal,
        goal_z: 0.0,
        mark_as_expert: expert,
        log: still(x, y, yaw, speed),
    }
}

fn road(kind: RoadType, pts: &[[f32; 2]]) -> Road {
    Road {
        kind,
        geometry: pts.to_vec(),
        z: vec![0.0; pts.len()],
        map_element_id: None,
        id: None,
    }
}

/// Ego at the origin facing +y (so ego-frame x = world y, ego-frame y = −world x),
/// one partner within 50 m, one beyond, a road edge, a stop sign, a far lane.
fn scene() -> Scenario {
    Scenario::new(
        "hand-built".into(),
        String::new(),
        vec![
            road(RoadType::RoadEdge, &[[-10.0, 5.0], [10.0, 5.0]]),
            road(RoadType::StopSign, &[[-2.0, 1.0]]),
            road(RoadType::Lane, &[[500.0, 500.0], [510.0, 500.0]]),
        ],
        vec![
            vehicle(0.0, 0.0, FRAC_PI_2, 10.0, 4.0, 2.0, [0.0, 30.0], false),
            vehicle(3.0, 4.0, 0.0, 5.0, 5.0, 2.0, [50.0, 4.0], true),
            vehicle(100.0, 0.0, 0.0, 0.0, 4.0, 2.0, [100.0, 0.0], true),
        ],
        "test",
    )
}

fn observe(config: SimConfig) -> Vec<f32> {
    let sim = BatchSim::new(config, vec![(Arc::new(scene()), 0)]);
    assert_eq!(sim.active()[..2], [true, false]);
    let mut obs = vec![f32::NAN; MAX_AGENTS * OBS_DIM];
    sim.observe(&mut obs);
    // Inactive rows are left untouched.
    assert!(obs[OBS_DIM..].iter().all(|x| x.is_nan()));
    obs.truncate(OBS_DIM);
    obs
}

fn close(got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() < 1e-6,
            "feature {i}: got {g}, want {w} (row {got:?})"
        );
    }
}

#[test]
fn observation_features_match_the_spec_table() {
    let o = observe(SimConfig::default());
    // Ego: speed/100, 0.7·length/30, 0.7·width/15, goal (30 m ahead) /1000, collided.
    close(
        &o[..6],
        &[0.1, 0.7 * 4.0 / 30.0, 0.7 * 2.0 / 15.0, 0.03, 0.0, 0.0],
    );
    // Partner (3, 4) facing +x: 4 m ahead, 3 m to the right; rel yaw −π/2 → −0.25.
    close(
        &o[PARTNER_OFFSET..PARTNER_OFFSET + PARTNER_DIM],
        &[
            0.05,
            0.004,
            -0.003,
            -0.25,
            0.7 * 5.0 / 30.0,
            0.7 * 2.0 / 15.0,
        ],
    );
    // The object 100 m away is not observed; the other 62 partner rows are zero.
    assert!(
        o[PARTNER_OFFSET + PARTNER_DIM..ROAD_OFFSET]
            .iter()
            .all(|&x| x == 0.0)
    );
    // Road rows in road order: the edge segment (midpoint 5 m ahead, half-length
    // 10 m, 0.1 × 0.1 box, yaw −π/2), then the stop sign (0.2 × 0.2 × 0.5 box).
    let mut edge = vec![0.005, 0.0, 0.1, 0.001, 0.001, -0.25];
    edge.extend([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    close(&o[ROAD_OFFSET..ROAD_OFFSET + ROAD_DIM], &edge);
    let mut stop = vec![0.001, 0.002, 0.002, 0.002, 0.005, -0.25];
    stop.extend([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    close(
        &o[ROAD_OFFSET + ROAD_DIM..ROAD_OFFSET + 2 * ROAD_DIM],
        &stop,
    );
    // The far lane is not observed.
    assert!(o[ROAD_OFFSET + 2 * ROAD_DIM..].iter().all(|&x| x == 0.0));
}

#[test]
fn nearest_first_orders_road_rows_by_distance() {
    let o = observe(SimConfig {
        road_selection: RoadSelection::NearestFirst,
        ..SimConfig::default()
    });
    // The stop sign (√5 m) comes before the edge midpoint (5 m).
    assert_eq!(
        o[ROAD_OFFSET + 6 + 6],
        1.0,
        "first row should be the stop sign"
    );
    assert_eq!(
        o[ROAD_OFFSET + ROAD_DIM + 6 + 1],
        1.0,
        "second row should be the road edge"
    );
}

#[test]
fn the_collided_feature_reports_the_last_step() {
    // Put the partner on top of the ego: after one step the ego is in contact.
    let mut s = scene();
    s.objects[1].log = still(0.0, 1.0, 0.0, 0.0);
    let mut sim = BatchSim::new(SimConfig::default(), vec![(Arc::new(s), 0)]);
    let mut obs = vec![0f32; MAX_AGENTS * OBS_DIM];
    sim.observe(&mut obs);
    assert_eq!(obs[5], 0.0, "no contact before the first step");
    let (mut r, mut d) = (vec![0f32; MAX_AGENTS], vec![0u8; MAX_AGENTS]);
    sim.step(&[3 * 13 + 6; MAX_AGENTS], &mut r, &mut d);
    sim.observe(&mut obs);
    assert_eq!(obs[5], 1.0);
    assert_eq!(r[0], -0.75);
}
