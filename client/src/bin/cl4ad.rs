//! `cl4ad`: create and inspect curricula on a cl4ad server.
//! Exit codes: 0 success, 1 the server refused or could not be reached, 2 bad flags.

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use cl4ad_client::{pb, CurriculumClient};

#[derive(Parser)]
#[command(name = "cl4ad", version, about = "Create and inspect curricula on a cl4ad curriculum server")]
struct Cli {
    /// Server URL
    #[arg(long, env = "CL4AD_SERVER", default_value = "http://127.0.0.1:50051", global = true)]
    server: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum StrategyArg {
    Plr,
    Dr,
    Heuristic,
}

#[derive(Clone, Copy, ValueEnum)]
enum UtilityArg {
    Amgae,
    Pvl,
    Maxmc,
    Learnability,
    LearnabilityHard,
    GcAde,
    ActMae,
}

#[derive(Clone, Copy, ValueEnum)]
enum HeuristicArg {
    Dense,
    Sparse,
    Fast,
    Far,
}

#[derive(Subcommand)]
enum Command {
    /// Create a curriculum over scenario ids 0..N (unset options take the server's defaults)
    Create {
        name: String,
        /// Training-set size N
        #[arg(long)]
        num_scenarios: u32,
        /// Sampling strategy [default: plr]
        #[arg(long, value_enum)]
        strategy: Option<StrategyArg>,
        /// Utility; repeat to combine several by averaged rank [default: maxmc]
        #[arg(long = "utility", value_enum)]
        utilities: Vec<UtilityArg>,
        /// Attribute ordering for --strategy heuristic (needs attributes; use the API)
        #[arg(long, value_enum)]
        heuristic: Option<HeuristicArg>,
        /// Replay rate d [default: 0.5]
        #[arg(long)]
        replay_rate: Option<f64>,
        /// Staleness coefficient rho [default: 0.3]
        #[arg(long)]
        staleness_coef: Option<f64>,
        /// Rank temperature beta [default: 2.0]
        #[arg(long)]
        temperature: Option<f64>,
        /// Max scored scenarios B_max [default: N]
        #[arg(long)]
        buffer_max: Option<u32>,
        /// Score moving-average alpha [default: 1.0]
        #[arg(long)]
        score_ema: Option<f64>,
        /// One replay decision per world instead of per call
        #[arg(long)]
        per_world: bool,
        /// RNG seed [default: 0]
        #[arg(long)]
        seed: Option<u64>,
        /// Sampling iterations before an unreported scenario returns to unseen [default: 8]
        #[arg(long)]
        in_flight_ttl: Option<u32>,
        /// Succeed if an identical curriculum already exists
        #[arg(long)]
        if_not_exists: bool,
    },
    /// Show one curriculum's config and counters
    Get { name: String },
    /// List all curricula
    List,
    /// Delete a curriculum and its persisted state
    Delete { name: String },
    /// Show the buffer: counts, replay entropy, the top-ranked scenarios
    State {
        name: String,
        /// Top-ranked scenarios to list
        #[arg(long, default_value_t = 10)]
        top_k: u32,
    },
    /// Draw scenarios (advances the curriculum's sampling iteration)
    Sample {
        name: String,
        #[arg(long, default_value_t = 1)]
        count: u32,
        #[arg(long, default_value = "cl4ad-cli")]
        worker_id: String,
    },
}

fn print_info(i: &pb::CurriculumInfo) {
    let c = i.config.clone().unwrap_or_default();
    let names = |v: &[i32]| -> String {
        v.iter()
            .map(|&u| pb::Utility::try_from(u).map(|u| u.as_str_name().trim_start_matches("UTILITY_").to_lowercase()).unwrap_or_default())
            .collect::<Vec<_>>()
            .join(",")
    };
    println!("{}", i.name);
    println!("  num_scenarios       {}", i.num_scenarios);
    println!("  strategy            {}", pb::Strategy::try_from(c.strategy).map(|s| s.as_str_name()).unwrap_or("?"));
    println!("  utilities           {}", names(&c.utilities));
    println!("  heuristic           {}", pb::Heuristic::try_from(c.heuristic).map(|s| s.as_str_name()).unwrap_or("?"));
    println!("  replay_rate         {}", c.replay_rate.unwrap_or_default());
    println!("  staleness_coef      {}", c.staleness_coef.unwrap_or_default());
    println!("  temperature         {}", c.temperature.unwrap_or_default());
    println!("  buffer_max          {}", c.buffer_max.unwrap_or_default());
    println!("  score_ema           {}", c.score_ema.unwrap_or_default());
    println!("  replay_decision     {}", pb::ReplayDecision::try_from(c.replay_decision).map(|s| s.as_str_name()).unwrap_or("?"));
    println!("  seed                {}", c.seed.unwrap_or_default());
    println!("  in_flight_ttl       {}", c.in_flight_ttl.unwrap_or_default());
    println!("  has_attributes      {}", i.has_attributes);
    println!("  sampling_iteration  {}", i.sampling_iteration);
    println!("  episodes            applied {} / duplicated {} / rejected {}", i.episodes_applied, i.episodes_duplicated, i.episodes_rejected);
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    let client = CurriculumClient::connect(cli.server.clone()).await?;
    match cli.command {
        Command::Create {
            name,
            num_scenarios,
            strategy,
            utilities,
            heuristic,
            replay_rate,
            staleness_coef,
            temperature,
            buffer_max,
            score_ema,
            per_world,
            seed,
            in_flight_ttl,
            if_not_exists,
        } => {
            let config = pb::CurriculumConfig {
                strategy: match strategy {
                    None => pb::Strategy::Unspecified,
                    Some(StrategyArg::Plr) => pb::Strategy::Plr,
                    Some(StrategyArg::Dr) => pb::Strategy::DomainRandomization,
                    Some(StrategyArg::Heuristic) => pb::Strategy::Heuristic,
                } as i32,
                utilities: utilities
                    .into_iter()
                    .map(|u| {
                        (match u {
                            UtilityArg::Amgae => pb::Utility::Amgae,
                            UtilityArg::Pvl => pb::Utility::Pvl,
                            UtilityArg::Maxmc => pb::Utility::Maxmc,
                            UtilityArg::Learnability => pb::Utility::Learnability,
                            UtilityArg::LearnabilityHard => pb::Utility::LearnabilityHard,
                            UtilityArg::GcAde => pb::Utility::GcAde,
                            UtilityArg::ActMae => pb::Utility::ActMae,
                        }) as i32
                    })
                    .collect(),
                heuristic: match heuristic {
                    None => pb::Heuristic::Unspecified,
                    Some(HeuristicArg::Dense) => pb::Heuristic::Dense,
                    Some(HeuristicArg::Sparse) => pb::Heuristic::Sparse,
                    Some(HeuristicArg::Fast) => pb::Heuristic::Fast,
                    Some(HeuristicArg::Far) => pb::Heuristic::Far,
                } as i32,
                replay_rate,
                staleness_coef,
                temperature,
                buffer_max,
                score_ema,
                replay_decision: if per_world { pb::ReplayDecision::PerWorld } else { pb::ReplayDecision::Unspecified } as i32,
                seed,
                in_flight_ttl,
            };
            let info = client
                .create_curriculum(pb::CreateCurriculumRequest { name, num_scenarios, config: Some(config), attributes: vec![], if_not_exists })
                .await?;
            print_info(&info);
        }
        Command::Get { name } => print_info(&client.get_curriculum(&name).await?),
        Command::List => {
            for i in client.list_curricula().await? {
                println!("{}\tN={}\titeration={}\tapplied={}", i.name, i.num_scenarios, i.sampling_iteration, i.episodes_applied);
            }
        }
        Command::Delete { name } => {
            client.delete_curriculum(&name).await?;
            println!("deleted {name}");
        }
        Command::State { name, top_k } => {
            let s = client.buffer_state(&name, top_k, false).await?;
            println!("{} at sampling iteration {}", s.curriculum, s.sampling_iteration);
            println!("  scenarios {}  buffer {}  unseen {}  in flight {}  pending {}", s.num_scenarios, s.buffer_size, s.unseen, s.in_flight, s.pending);
            println!("  replay entropy {:.4} nats  top-10 share {:.4}  mean staleness {:.2}", s.replay_entropy, s.top10_share, s.mean_staleness);
            println!("  {:>6} {:>10} {:>14} {:>10} {:>12}", "rank", "scenario", "score", "P_replay", "last_sampled");
            for e in s.top {
                println!("  {:>6} {:>10} {:>14.6} {:>10.6} {:>12}", e.rank, e.scenario_id, e.score, e.p_replay, e.last_sampled);
            }
        }
        Command::Sample { name, count, worker_id } => {
            let r = client.sample_scenarios(&name, &worker_id, count).await?;
            println!("sampling iteration {}", r.sampling_iteration);
            for (id, rep) in r.scenario_ids.iter().zip(r.replayed) {
                println!("{id}\t{}", if rep { "replay" } else { "new" });
            }
        }
    }
    Ok(())
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt().with_env_filter("warn").init();
    let cli = Cli::parse();
    let server = cli.server.clone();
    match run(cli).await.with_context(|| format!("server {server}")) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}
