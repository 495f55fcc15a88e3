//! `simworker render`: a top-down PNG of one scenario (its logs) or of a
//! rollout of it (expert or random actions), so a person can look at what the
//! curriculum picks.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;

use crate::sim::render::{Driver, record_rollout, render_png};
use crate::sim::{SimConfig, load_scenarios};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RolloutKind {
    /// The inverted-dynamics expert actions.
    Expert,
    /// Uniform random actions (seeded by --seed).
    Random,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario source: `procedural:N[:seed=S]`, a GPUDrive .json file, or a directory of them.
    #[arg(long, default_value = "procedural:10")]
    pub scenario: String,
    /// Index of the scenario within the source.
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// Output PNG path.
    #[arg(long, default_value = "scenario.png")]
    pub out: PathBuf,
    /// Draw a rollout instead of the logs (no value: the logs).
    #[arg(long, value_enum)]
    pub rollout: Option<RolloutKind>,
    /// Seed of the random rollout.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Pixels along the longer side of the image.
    #[arg(long, default_value_t = 1200)]
    pub size: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut all =
        load_scenarios(&args.scenario).with_context(|| format!("loading {}", args.scenario))?;
    anyhow::ensure!(
        args.index < all.len(),
        "--index {} but {} holds {} scenarios",
        args.index,
        args.scenario,
        all.len()
    );
    let scenario = Arc::new(all.swap_remove(args.index));
    let config = SimConfig::default();
    let rollout = args.rollout.map(|k| {
        let driver = match k {
            RolloutKind::Expert => Driver::Expert,
            RolloutKind::Random => Driver::Random(args.seed),
        };
        record_rollout(scenario.clone(), config.clone(), driver)
    });
    render_png(
        &scenario,
        rollout.as_ref(),
        config.goal_radius,
        args.size,
        &args.out,
    )
    .with_context(|| format!("writing {}", args.out.display()))?;
    let a = &scenario.attributes;
    println!(
        "{}: {} ({} family, {} objects, {} controlled agents, mean speed {:.1} m/s)",
        args.out.display(),
        scenario.name,
        a.family,
        scenario.objects.len(),
        a.controlled_agents,
        a.mean_speed
    );
    if let Some(stats) = rollout.as_ref().and_then(|r| r.stats.as_ref()) {
        let n = stats.agents.len().max(1) as f32;
        let frac = |f: &dyn Fn(&crate::sim::AgentStats) -> bool| {
            stats.agents.iter().filter(|a| f(a)).count() as f32 / n
        };
        println!(
            "rollout: {} steps, goal {:.2}, collided {:.2}, offroad {:.2}",
            stats.steps,
            frac(&|a| a.goal_reached),
            frac(&|a| a.collided),
            frac(&|a| a.offroad)
        );
    }
    Ok(())
}
