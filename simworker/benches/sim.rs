//! Criterion benchmark of one `observe` + `step` of W = 100 worlds with
//! pre-generated random actions, on the procedural set and on the GPUDrive
//! JSON examples; throughput is reported in agent-steps (elements) per second.
//! `simworker bench-sim` prints the same figure for more configurations.

use std::hint::black_box;
use std::sync::Arc;

use cl4ad_simworker::cmd::bench_sim::random_action_pool;
use cl4ad_simworker::sim::{BatchSim, OBS_DIM, SimConfig, load_scenarios};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench_source(c: &mut Criterion, label: &str, source: &str, worlds: usize) {
    let scenarios: Vec<_> = load_scenarios(source)
        .expect("scenarios")
        .into_iter()
        .map(Arc::new)
        .collect();
    let assign = (0..worlds)
        .map(|i| (scenarios[i % scenarios.len()].clone(), i as u32))
        .collect();
    let mut sim = BatchSim::new(SimConfig::default(), assign);
    let n = sim.num_slots();
    let pool = random_action_pool(n, 91, 0x2545_F491_4F6C_DD1D);
    let mut obs = vec![0f32; n * OBS_DIM];
    let (mut rew, mut done) = (vec![0f32; n], vec![0u8; n]);
    let mut finished = Vec::new();
    // Warm up and measure the mean number of active agents per step.
    let mut active = 0usize;
    for i in 0..100 {
        active += sim.active().iter().filter(|&&a| a).count();
        sim.observe(&mut obs);
        sim.step(&pool[i % 8], &mut rew, &mut done);
        sim.drain_finished(&mut finished);
        finished.clear();
    }
    let mut g = c.benchmark_group("sim");
    g.throughput(Throughput::Elements((active / 100) as u64));
    let mut i = 0;
    g.bench_function(format!("{label}/W{worlds}/observe+step"), |b| {
        b.iter(|| {
            sim.observe(black_box(&mut obs));
            sim.step(&pool[i % 8], &mut rew, &mut done);
            sim.drain_finished(&mut finished);
            finished.clear();
            i += 1;
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    bench_source(c, "procedural", "procedural:200", 100);
    let examples = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/gpudrive-examples"
    );
    bench_source(c, "gpudrive-examples", examples, 100);
}

criterion_group!(sim, benches);
criterion_main!(sim);
