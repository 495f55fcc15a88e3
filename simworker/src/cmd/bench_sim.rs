//! `simworker bench-sim`: simulator throughput in agent-steps per second, with
//! pre-generated random actions and full observations (PufferLib's way of
//! measuring: only the env is timed). Step and observe are timed separately,
//! which is the profile the issue asks for (where the time goes).

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;

use crate::sim::{BatchSim, EpisodeStats, OBS_DIM, Scenario, SimConfig, load_scenarios};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario sources to measure, comma-separated (`procedural:N[:seed=S]`, a
    /// GPUDrive .json file, or a directory of them).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "procedural:1000,../shared/data/gpudrive-examples"
    )]
    pub sources: Vec<String>,
    /// World counts W to measure, comma-separated. World i plays scenario i mod N.
    #[arg(long, value_delimiter = ',', default_value = "100,800")]
    pub worlds: Vec<usize>,
    /// Thread counts to measure, comma-separated; 0 means all cores.
    #[arg(long, value_delimiter = ',', default_value = "1,0")]
    pub threads: Vec<usize>,
    /// Timed steps per measurement (after the warm-up).
    #[arg(long, default_value_t = 300)]
    pub steps: usize,
    /// Untimed warm-up steps (fault in the observation buffer, fill caches).
    #[arg(long, default_value_t = 30)]
    pub warmup: usize,
    /// Skip `observe` (dynamics, collisions and rewards only).
    #[arg(long, default_value_t = false)]
    pub no_obs: bool,
    /// Seed of the pre-generated random actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Keep only scenarios with at least this many controlled agents (to
    /// measure how throughput scales with agents per world).
    #[arg(long, default_value_t = 0)]
    pub min_agents: u32,
    /// Keep only scenarios with at most this many controlled agents.
    #[arg(long, default_value_t = 64)]
    pub max_agents: u32,
}

/// What one configuration measured.
#[derive(Clone, Debug)]
pub struct Measured {
    pub agent_steps: u64,
    pub step_time: Duration,
    pub observe_time: Duration,
    /// CPU time of the process over the timed steps (all threads, Linux only).
    /// On a shared machine wall time includes waiting for a core; CPU time
    /// does not, so agent-steps per CPU-second is the contention-robust figure.
    pub cpu_time: Option<Duration>,
    pub episodes: usize,
}

impl Measured {
    pub fn agent_steps_per_s(&self) -> f64 {
        self.agent_steps as f64 / (self.step_time + self.observe_time).as_secs_f64()
    }
}

/// User + system CPU time of this process, from `/proc/self/stat` (10 ms ticks).
fn process_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

/// Measures one configuration on the current rayon pool.
pub fn measure(
    scenarios: &[Arc<Scenario>],
    worlds: usize,
    steps: usize,
    warmup: usize,
    observe: bool,
    seed: u64,
) -> Measured {
    let config = SimConfig::default();
    let num_actions = config.num_actions() as u64;
    let assign = (0..worlds)
        .map(|i| (scenarios[i % scenarios.len()].clone(), i as u32))
        .collect();
    let mut sim = BatchSim::new(config, assign);
    let n = sim.num_slots();
    let pool = random_action_pool(n, num_actions, seed);
    let mut obs = vec![0f32; if observe { n * OBS_DIM } else { 0 }];
    let (mut rewards, mut dones) = (vec![0f32; n], vec![0u8; n]);
    let mut finished: Vec<EpisodeStats> = Vec::new();
    let mut m = Measured {
        agent_steps: 0,
        step_time: Duration::ZERO,
        observe_time: Duration::ZERO,
        cpu_time: None,
        episodes: 0,
    };
    let mut cpu0 = None;
    for i in 0..warmup + steps {
        let timed = i >= warmup;
        if i == warmup {
            cpu0 = process_cpu_time();
        }
        if observe {
            let t0 = Instant::now();
            sim.observe(&mut obs);
            if timed {
                m.observe_time += t0.elapsed();
            }
        }
        let active = sim.active().iter().filter(|&&a| a).count() as u64;
        let t0 = Instant::now();
        sim.step(&pool[i % pool.len()], &mut rewards, &mut dones);
        if timed {
            m.step_time += t0.elapsed();
            m.agent_steps += active;
        }
        sim.drain_finished(&mut finished);
        m.episodes += finished.len();
        finished.clear();
    }
    m.cpu_time = match (cpu0, process_cpu_time()) {
        (Some(a), Some(b)) => Some(b.saturating_sub(a)),
        _ => None,
    };
    m
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    println!(
        "bench-sim: {} timed steps after {} warm-up, random actions, observations {} ({} floats/agent), {} cores",
        args.steps,
        args.warmup,
        if args.no_obs { "off" } else { "on" },
        OBS_DIM,
        cores
    );
    println!(
        "{:<36} {:>4} {:>3} {:>6} {:>13} {:>13} {:>9} {:>9} {:>6} {:>6}",
        "source",
        "W",
        "thr",
        "ag/W",
        "agent-steps/s",
        "per CPU-s",
        "step ns/a",
        "obs ns/a",
        "obs %",
        "eps"
    );
    for source in &args.sources {
        let scenarios: Vec<Arc<Scenario>> = load_scenarios(source)
            .with_context(|| format!("loading {source}"))?
            .into_iter()
            .filter(|s| {
                (args.min_agents..=args.max_agents).contains(&s.attributes.controlled_agents)
            })
            .map(Arc::new)
            .collect();
        anyhow::ensure!(
            !scenarios.is_empty(),
            "{source}: no scenario with {}..={} controlled agents",
            args.min_agents,
            args.max_agents
        );
        // Build the per-scenario indexes outside the timed region.
        for s in &scenarios {
            s.index();
        }
        for &w in &args.worlds {
            for &t in &args.threads {
                let threads = if t == 0 { cores } else { t };
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()?;
                let m = pool.install(|| {
                    measure(
                        &scenarios,
                        w,
                        args.steps,
                        args.warmup,
                        !args.no_obs,
                        args.seed,
                    )
                });
                let per = |d: Duration| d.as_secs_f64() * 1e9 / m.agent_steps.max(1) as f64;
                let per_cpu = m
                    .cpu_time
                    .filter(|c| !c.is_zero())
                    .map(|c| format!("{:.0}", m.agent_steps as f64 / c.as_secs_f64()))
                    .unwrap_or_else(|| "-".into());
                let total = m.step_time + m.observe_time;
                println!(
                    "{:<36} {:>4} {:>3} {:>6.1} {:>13.0} {:>13} {:>9.0} {:>9.0} {:>5.1}% {:>6}",
                    source,
                    w,
                    threads,
                    m.agent_steps as f64 / (w * args.steps) as f64,
                    m.agent_steps_per_s(),
                    per_cpu,
                    per(m.step_time),
                    per(m.observe_time),
                    100.0 * m.observe_time.as_secs_f64() / total.as_secs_f64(),
                    m.episodes
                );
            }
        }
    }
    Ok(())
}

/// Eight batches of uniformly random actions (xorshift64) for `num_slots` slots,
/// cycled by the benchmarks: generating actions is not the simulator's cost.
pub fn random_action_pool(num_slots: usize, num_actions: u64, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..8)
        .map(|_| {
            (0..num_slots)
                .map(|_| {
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    (rng % num_actions) as u8
                })
                .collect()
        })
        .collect()
}
