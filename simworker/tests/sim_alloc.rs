//! `observe` and `step` allocate nothing (an episode's end pushes its one
//! `EpisodeStats` record, which is the only allocation in `step`). Counted with
//! a global allocator, on a single-thread rayon pool so that only the calls
//! under test run while counting.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use cl4ad_simworker::sim::procedural::generate;
use cl4ad_simworker::sim::{BatchSim, OBS_DIM, RoadSelection, SimConfig};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_and_observe_do_not_allocate() {
    for selection in [RoadSelection::RoadOrder, RoadSelection::NearestFirst] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            let worlds: Vec<_> = (0..8)
                .map(|i| (Arc::new(generate(1, i)), i as u32))
                .collect();
            let config = SimConfig {
                road_selection: selection,
                ..SimConfig::default()
            };
            let mut sim = BatchSim::new(config, worlds);
            let n = sim.num_slots();
            let mut obs = vec![0f32; n * OBS_DIM];
            let (mut r, mut d) = (vec![0f32; n], vec![0u8; n]);
            let actions = vec![45u8; n];
            // Warm-up: per-thread scratch is sized on first use.
            sim.observe(&mut obs);
            let mut observe_allocs = 0;
            let mut step_allocs = 0;
            let mut episodes = 0;
            let mut finished = Vec::with_capacity(64);
            for _ in 0..60 {
                let a0 = ALLOCS.load(Ordering::Relaxed);
                sim.observe(&mut obs);
                let a1 = ALLOCS.load(Ordering::Relaxed);
                sim.step(&actions, &mut r, &mut d);
                let a2 = ALLOCS.load(Ordering::Relaxed);
                sim.drain_finished(&mut finished);
                observe_allocs += a1 - a0;
                // Each finished episode allocates its record (Vec<AgentStats>)
                // and possibly grows the world's `finished` list once.
                step_allocs += (a2 - a1).saturating_sub(2 * finished.len());
                episodes += finished.len();
                finished.clear();
            }
            assert_eq!(observe_allocs, 0, "observe allocated ({selection:?})");
            assert_eq!(
                step_allocs, 0,
                "step allocated outside episode ends ({selection:?}, {episodes} episodes)"
            );
        });
    }
}
