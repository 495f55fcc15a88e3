//! `simworker`: flags → config → the library's command. Nothing else lives here.

use clap::{Parser, Subcommand};

/// burn's CPU backend allocates a fresh buffer for nearly every tensor op (tens of MB
/// each at minibatch 8,192); with glibc these large blocks are mmapped and unmapped per
/// op, and a profile of the PPO update showed ~45% of its time in page faults and
/// zeroing. mimalloc reuses the freed segments. Set here, in the binary, so the library
/// (and its tests, such as the simulator's allocation test) keep the system allocator.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
use cl4ad_simworker::cmd;

#[derive(Parser)]
#[command(name = "simworker", version, about = "cl4ad batched driving simulator and self-play PPO worker")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a self-play PPO policy against a curriculum (embedded server unless --server).
    Train(cmd::train::Args),
    /// Measure simulator throughput (agent-steps/s) with pre-generated random actions.
    BenchSim(cmd::bench_sim::Args),
    /// Render a scenario, or a rollout of it, to a top-down PNG.
    Render(cmd::render::Args),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Train(args) => cmd::train::run(args),
        Command::BenchSim(args) => cmd::bench_sim::run(args),
        Command::Render(args) => cmd::render::run(args),
    }
}
