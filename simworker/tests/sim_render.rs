//! Rendering: a scenario and a rollout produce a decodable PNG showing the
//! road edges and coloured agent trajectories.

use std::sync::Arc;

use cl4ad_simworker::sim::procedural::generate;
use cl4ad_simworker::sim::render::{Driver, record_rollout, render_png};
use cl4ad_simworker::sim::{LOG_LEN, SimConfig};

fn decode(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    assert_eq!(info.color_type, png::ColorType::Rgb);
    (info.width, info.height, buf)
}

#[test]
fn scenario_and_rollout_render_to_png() {
    let dir = std::env::temp_dir().join(format!("cl4ad-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Find a scene with several agents.
    let s = Arc::new(
        (0..40)
            .map(|i| generate(0, i))
            .find(|s| s.attributes.controlled_agents >= 4)
            .unwrap(),
    );

    let logs = dir.join("logs.png");
    render_png(&s, None, 2.0, 600, &logs).unwrap();
    let (w, h, px) = decode(&logs);
    assert!(
        (600..=601).contains(&w.max(h)),
        "longer side is `size` pixels, got {w}x{h}"
    );
    let dark = px.chunks(3).filter(|p| p.iter().all(|&c| c < 40)).count();
    let coloured = px
        .chunks(3)
        .filter(|p| p.iter().max().unwrap() - p.iter().min().unwrap() > 80)
        .count();
    assert!(dark > 100, "road edges are drawn ({dark} dark pixels)");
    assert!(
        coloured > 100,
        "agents are drawn in colour ({coloured} pixels)"
    );

    let ro = record_rollout(s.clone(), SimConfig::default(), Driver::Expert);
    assert!(ro.frames.len() > 10 && ro.frames.len() <= LOG_LEN);
    let stats = ro.stats.as_ref().unwrap();
    assert!(
        stats.agents.iter().all(|a| a.goal_reached),
        "the expert reaches every goal"
    );
    let random = record_rollout(s.clone(), SimConfig::default(), Driver::Random(3));
    let path = dir.join("random.png");
    render_png(&s, Some(&random), 2.0, 600, &path).unwrap();
    assert!(
        decode(&path).2 != px,
        "a random rollout looks different from the logs"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
