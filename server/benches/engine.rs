//! Engine time of SampleScenarios and of score updates (no gRPC, no clock in the
//! engine): `cargo bench -p cl4ad-server --bench engine`.
//!
//! - `sample_w800/N`: one SampleScenarios(count = 800) on a full PLR buffer of N
//!   scored scenarios (every draw a replay: the expensive path). Target ≤ 1 ms at
//!   N = 1M; the paper's Python PLR took 0.66 ms per call at N = 1k.
//! - `cycle_w800/N`: the steady state of a training job: 800 episode reports
//!   (maxmc, 8 agents each) plus the next SampleScenarios(800), which folds them.
//! - `score_updates/N`: 10,000 reports on random scenarios and the fold that
//!   re-ranks them; throughput is in score updates per second.

use std::hint::black_box;

use cl4ad_server::engine::rng::Rng;
use cl4ad_server::engine::{CurriculumConfig, Engine, EpisodeView, Sample, Utility};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

const AGENTS: usize = 8;

struct Arrays {
    ret: Vec<f32>,
    val: Vec<f32>,
    zeros: Vec<f32>,
    flags: Vec<bool>,
}

impl Arrays {
    fn new() -> Self {
        Arrays { ret: vec![0.0; AGENTS], val: vec![0.0; AGENTS], zeros: vec![0.0; AGENTS], flags: vec![false; AGENTS] }
    }
    fn report(&mut self, e: &mut Engine, id: u32, rng: &mut Rng) {
        for a in 0..AGENTS {
            self.ret[a] = rng.next_f64() as f32;
            self.val[a] = rng.next_f64() as f32 * 0.5;
        }
        let v = EpisodeView {
            scenario_id: id,
            discounted_return: &self.ret,
            mean_value: &self.val,
            mean_abs_gae: &self.zeros,
            mean_pos_gae: &self.zeros,
            goal_reached: &self.flags,
            collided: &self.flags,
            offroad: &self.flags,
            ade: &self.zeros,
            act_mae: &self.zeros,
        };
        e.report(&v).expect("valid episode");
    }
}

/// A PLR engine (maxmc) whose N scenarios are all sampled and scored.
fn full_engine(n: u32) -> Engine {
    let config = CurriculumConfig { utilities: vec![Utility::Maxmc], ..Default::default() };
    let mut e = Engine::new(n, config, None).unwrap();
    let mut out = Sample::default();
    let mut rng = Rng::seed_from(1);
    let mut arrays = Arrays::new();
    while e.unseen_count() > 0 {
        e.sample(65_536.min(e.unseen_count() as u32), &mut out).unwrap();
        for &id in &out.scenario_ids {
            arrays.report(&mut e, id, &mut rng);
        }
    }
    e.sample(1, &mut out).unwrap(); // fold
    assert_eq!(e.buffer_size(), n as usize);
    e
}

fn benches(c: &mut Criterion) {
    let sizes = [1_000u32, 100_000, 1_000_000];
    let mut g = c.benchmark_group("sample_w800");
    for &n in &sizes {
        let mut e = full_engine(n);
        let mut out = Sample::default();
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                e.sample(800, &mut out).unwrap();
                black_box(&out);
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("cycle_w800");
    for &n in &sizes {
        let mut e = full_engine(n);
        let mut out = Sample::default();
        let mut rng = Rng::seed_from(2);
        let mut arrays = Arrays::new();
        e.sample(800, &mut out).unwrap();
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                for i in 0..out.scenario_ids.len() {
                    let id = out.scenario_ids[i];
                    arrays.report(&mut e, id, &mut rng);
                }
                e.sample(800, &mut out).unwrap();
                black_box(&out);
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("score_updates");
    const UPDATES: u64 = 10_000;
    g.throughput(Throughput::Elements(UPDATES));
    for &n in &sizes {
        let mut e = full_engine(n);
        let mut out = Sample::default();
        let mut rng = Rng::seed_from(3);
        let mut arrays = Arrays::new();
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                for _ in 0..UPDATES {
                    let id = rng.below(n as u64) as u32;
                    arrays.report(&mut e, id, &mut rng);
                }
                e.sample(1, &mut out).unwrap();
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = engine;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = benches
}
criterion_main!(engine);
