//! GPUDrive JSON: every example file loads exactly as written, the polyline
//! simplification matches GPUDrive's rule, malformed files get errors that
//! name the field and the object (pinned), and export round-trips.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use cl4ad_simworker::sim::json::{load_json_file, scenario_from_json, simplify_polyline};
use cl4ad_simworker::sim::procedural::generate;
use cl4ad_simworker::sim::{
    BatchSim, LoadOptions, MAX_AGENTS, RoadType, SimConfig, load_scenarios, scenario_to_json,
};
use serde_json::{Value, json};

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/gpudrive-examples")
}

fn raw(name: &str) -> Value {
    serde_json::from_slice(&std::fs::read(examples().join(name)).unwrap()).unwrap()
}

const NO_SIMPLIFY: LoadOptions = LoadOptions {
    polyline_reduction_threshold: 0.0,
};

#[test]
fn every_example_file_loads_exactly_as_written() {
    let mut files: Vec<_> = std::fs::read_dir(examples())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert_eq!(files.len(), 4, "expected the four example files");
    for f in &files {
        let s = load_json_file(f, &NO_SIMPLIFY).unwrap_or_else(|e| panic!("{e}"));
        let v: Value = serde_json::from_slice(&std::fs::read(f).unwrap()).unwrap();
        assert_eq!(s.name, v["name"].as_str().unwrap());
        assert_eq!(s.objects.len(), v["objects"].as_array().unwrap().len());
        assert_eq!(s.roads.len(), v["roads"].as_array().unwrap().len());
        for (o, ov) in s.objects.iter().zip(v["objects"].as_array().unwrap()) {
            let n = ov["position"].as_array().unwrap().len().min(91);
            assert_eq!(o.log.len(), n);
            for t in 0..n {
                assert_eq!(
                    o.log.position[t][0],
                    ov["position"][t]["x"].as_f64().unwrap() as f32
                );
                assert_eq!(
                    o.log.position[t][1],
                    ov["position"][t]["y"].as_f64().unwrap() as f32
                );
                assert_eq!(o.log.heading[t], ov["heading"][t].as_f64().unwrap() as f32);
                assert_eq!(
                    o.log.velocity[t][1],
                    ov["velocity"][t]["y"].as_f64().unwrap() as f32
                );
                assert_eq!(o.log.valid[t], ov["valid"][t].as_bool().unwrap());
            }
            assert_eq!(o.length, ov["length"].as_f64().unwrap() as f32);
            assert_eq!(o.goal[0], ov["goalPosition"]["x"].as_f64().unwrap() as f32);
            assert_eq!(
                o.mark_as_expert,
                ov.get("mark_as_expert")
                    .and_then(Value::as_bool)
                    .unwrap_or(false)
            );
        }
        for (r, rv) in s.roads.iter().zip(v["roads"].as_array().unwrap()) {
            assert_eq!(r.kind.as_str(), rv["type"].as_str().unwrap());
            assert_eq!(r.geometry.len(), rv["geometry"].as_array().unwrap().len());
        }
    }
    // The real WOMD file: 81 objects (52 valid at t = 0, 41 marked expert), 102 roads.
    let s = load_json_file(
        &examples().join("tfrecord-00000-of-01000_4.json"),
        &LoadOptions::default(),
    )
    .unwrap();
    assert_eq!((s.objects.len(), s.roads.len()), (81, 102));
    assert_eq!(s.world_objects().len(), 52);
    assert_eq!(s.objects.iter().filter(|o| o.mark_as_expert).count(), 41);
    assert!(
        s.attributes.controlled_agents >= 1
            && s.attributes.controlled_agents as usize <= MAX_AGENTS
    );
    assert_eq!(s.attributes.family, "womd");
    assert!(
        s.roads.iter().any(|r| r.kind == RoadType::StopSign)
            && s.roads.iter().any(|r| r.kind == RoadType::Driveway)
    );
}

#[test]
fn a_directory_source_is_sorted_by_file_name() {
    let all = load_scenarios(examples().to_str().unwrap()).unwrap();
    assert_eq!(all.len(), 4);
    // File names sort "agent-agent…" < "agent-road…" < "tfrecord-00000…" < "tfrecord-00002…".
    assert_eq!(all[2].name, "tfrecord-00000-of-01000_4.json");
    assert_eq!(all[3].objects.len(), 15);
}

#[test]
fn simplification_is_gpudrives_rule() {
    // Collinear points of a ≥ 10-segment polyline collapse to the endpoints.
    let line: Vec<[f32; 2]> = (0..12).map(|i| [i as f32, 0.0]).collect();
    assert_eq!(simplify_polyline(&line, 0.1), vec![0, 11]);
    // Fewer than 10 segments: untouched, whatever the area.
    let short: Vec<[f32; 2]> = (0..10).map(|i| [i as f32, 0.0]).collect();
    assert_eq!(simplify_polyline(&short, 0.1).len(), 10);
    // A zig-zag whose triangles are big keeps every point.
    let zig: Vec<[f32; 2]> = (0..12).map(|i| [i as f32, (i % 2) as f32]).collect();
    assert_eq!(simplify_polyline(&zig, 0.1).len(), 12);
    // On a real file: polylines shrink, endpoints stay, other types are untouched.
    let f = examples().join("tfrecord-00000-of-01000_4.json");
    let full = load_json_file(&f, &NO_SIMPLIFY).unwrap();
    let simp = load_json_file(&f, &LoadOptions::default()).unwrap();
    let count = |s: &cl4ad_simworker::sim::Scenario| {
        s.roads.iter().map(|r| r.geometry.len()).sum::<usize>()
    };
    assert!(
        count(&simp) * 2 < count(&full),
        "{} -> {}",
        count(&full),
        count(&simp)
    );
    for (a, b) in full.roads.iter().zip(&simp.roads) {
        assert_eq!(a.geometry[0], b.geometry[0]);
        assert_eq!(a.geometry.last(), b.geometry.last());
        if !a.kind.is_polyline() || a.geometry.len() < 11 {
            assert_eq!(a.geometry, b.geometry);
        }
    }
}

fn error_of(v: Value) -> String {
    scenario_from_json(&v, "bad.json", &LoadOptions::default())
        .unwrap_err()
        .to_string()
}

fn one_object() -> Value {
    json!({
        "name": "bad",
        "objects": [{
            "position": [{"x": 0, "y": 0}, {"x": 1, "y": 0}],
            "velocity": [{"x": 10, "y": 0}, {"x": 10, "y": 0}],
            "heading": [0, 0], "valid": [true, true],
            "width": 2, "length": 4, "goalPosition": {"x": 30, "y": 0}, "type": "vehicle"
        }],
        "roads": [{"geometry": [{"x": 0, "y": 5}, {"x": 10, "y": 5}], "type": "road_edge"}],
        "tl_states": {}
    })
}

#[test]
fn malformed_files_name_the_field_and_the_object() {
    assert!(scenario_from_json(&one_object(), "ok.json", &LoadOptions::default()).is_ok());

    let mut v = one_object();
    v["objects"][0].as_object_mut().unwrap().remove("width");
    assert_eq!(
        error_of(v),
        "bad.json: field `objects[0].width`: expected a value, found nothing (missing)"
    );

    let mut v = one_object();
    v["objects"][0]["position"][1]["x"] = json!("a");
    assert_eq!(
        error_of(v),
        "bad.json: field `objects[0].position[1].x`: expected a number, found string \"a\""
    );

    let mut v = one_object();
    v["objects"][0]["heading"] = json!([0]);
    assert_eq!(
        error_of(v),
        "bad.json: object 0: `position` has 2 steps but `heading` has 1; all four logs must have equal length"
    );

    let mut v = one_object();
    v["objects"][0]["valid"][0] = json!(1);
    assert_eq!(
        error_of(v),
        "bad.json: field `objects[0].valid[0]`: expected a boolean, found number 1"
    );

    let mut v = one_object();
    v["roads"][0]["type"] = json!("river");
    assert_eq!(
        error_of(v),
        "bad.json: field `roads[0].type`: expected one of lane, road_line, road_edge, stop_sign, crosswalk, speed_bump, driveway, found string \"river\""
    );

    let mut v = one_object();
    v["objects"][0]["type"] = json!("bus");
    assert_eq!(
        error_of(v),
        "bad.json: field `objects[0].type`: expected one of \"vehicle\", \"pedestrian\", \"cyclist\", found string \"bus\""
    );

    let mut v = one_object();
    v["objects"][0]["length"] = json!(0);
    assert_eq!(
        error_of(v),
        "bad.json: object 0: size must be positive, found length 0, width 2"
    );

    let mut v = one_object();
    v.as_object_mut().unwrap().remove("roads");
    assert_eq!(
        error_of(v),
        "bad.json: field `.roads`: expected a value, found nothing (missing)"
    );

    let dir = std::env::temp_dir().join(format!("cl4ad-json-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let broken = dir.join("broken.json");
    std::fs::write(&broken, "{\"name\": ").unwrap();
    let e = load_scenarios(broken.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with(&format!("{}: not valid JSON: EOF", broken.display())),
        "{e}"
    );
    let e = load_scenarios(dir.join("missing.json").to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("cannot read ") && e.contains("missing.json"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn export_round_trips_procedural_and_real_scenarios() {
    for i in 0..20 {
        let s = generate(0, i);
        let back = scenario_from_json(&scenario_to_json(&s), "export", &NO_SIMPLIFY).unwrap();
        assert_eq!(back, s, "procedural scenario {i} does not round-trip");
        // Through text as well (f32 → JSON number → f32 is exact).
        let text = serde_json::to_string(&scenario_to_json(&s)).unwrap();
        let back = scenario_from_json(
            &serde_json::from_str(&text).unwrap(),
            "export",
            &NO_SIMPLIFY,
        )
        .unwrap();
        assert_eq!(back, s);
    }
    let real = load_json_file(
        &examples().join("tfrecord-00002-of-01000_407.json"),
        &LoadOptions::default(),
    )
    .unwrap();
    let back = scenario_from_json(&scenario_to_json(&real), "export", &NO_SIMPLIFY).unwrap();
    assert_eq!(back, real);
    // The export keeps GPUDrive's field names.
    let v = scenario_to_json(&real);
    let o = &v["objects"][0];
    for key in [
        "position",
        "velocity",
        "heading",
        "valid",
        "width",
        "length",
        "height",
        "goalPosition",
        "type",
        "id",
        "mark_as_expert",
    ] {
        assert!(o.get(key).is_some(), "exported object lacks `{key}`");
    }
    assert_eq!(
        v["metadata"],
        raw("tfrecord-00002-of-01000_407.json")["metadata"]
    );
}

#[test]
fn the_small_collision_files_collide() {
    // agent-road-edge-collision: the vehicle sits across the diagonal road edge.
    let s = Arc::new(
        load_json_file(
            &examples().join("agent-road-edge-collision.json"),
            &LoadOptions::default(),
        )
        .unwrap(),
    );
    assert_eq!(s.attributes.controlled_agents, 1);
    let mut sim = BatchSim::new(SimConfig::default(), vec![(s, 0)]);
    let (mut r, mut d) = (vec![0f32; MAX_AGENTS], vec![0u8; MAX_AGENTS]);
    sim.step(&[45u8; MAX_AGENTS], &mut r, &mut d);
    assert_eq!(r[0], -0.75, "offroad penalty on the first step");

    // agent-agent-collision: two 1 m vehicles 5 m apart; both are controlled.
    // Driving the first straight at the second (heading +y) makes them touch.
    let s = load_json_file(
        &examples().join("agent-agent-collision.json"),
        &LoadOptions::default(),
    )
    .unwrap();
    assert_eq!(s.attributes.controlled_agents, 2);
    let mut s = s;
    s.objects[0].log.heading[0] = std::f32::consts::FRAC_PI_2;
    let mut sim = BatchSim::new(SimConfig::default(), vec![(Arc::new(s), 0)]);
    let mut hit = false;
    for _ in 0..80 {
        sim.step(&[45u8; MAX_AGENTS], &mut r, &mut d);
        hit |= r[0] == -0.75 && r[1] == -0.75;
    }
    assert!(hit, "the agents never collided");
}
