//! `simworker train`: flags → [`TrainOptions`] + [`PpoConfig`] → [`worker::train`].
//!
//! PPO defaults are read from `PpoConfig::default()` (SPEC §5), so `--help` shows the
//! same numbers the learner uses and no default is written twice.

use std::path::PathBuf;

use crate::learner::{NetworkConfig, PpoConfig};
use crate::worker::curriculum::{CurriculumOptions, StrategyArg, UtilityArg};
use crate::worker::eval::EvalMode;
use crate::worker::{self, TrainOptions, metrics};

/// Real GPUDrive (processed WOMD) scenarios shipped with the workspace, for transfer.
const GPUDRIVE_EXAMPLES: &str = "../shared/data/gpudrive-examples";

fn d() -> PpoConfig {
    PpoConfig::default()
}
fn n() -> NetworkConfig {
    NetworkConfig::default()
}

/// Train one shared self-play PPO policy against a curriculum.
///
/// Without `--server` an in-process curriculum server is started on 127.0.0.1 and the
/// worker still talks gRPC to it. Results go to `--out`: config.json, train.csv,
/// eval.csv, plots/*.png, checkpoints/latest/, summary.json.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Training budget in agent-steps (one step of one controlled agent). The default
    /// takes ~80 minutes at the ~3,200 agent-steps/s measured on 2 cores.
    #[arg(long, default_value_t = 15_000_000)]
    pub total_steps: u64,
    /// Concurrent worlds W, one scenario each.
    #[arg(long, default_value_t = 100)]
    pub num_worlds: usize,
    /// Agent-steps between two SampleScenarios(count = W) calls.
    #[arg(long, default_value_t = 2_000_000)]
    pub scenario_sampling_interval: u64,
    /// Training scenarios: `procedural:N[:seed=S]`, a .json file or a directory of them.
    #[arg(long, default_value = "procedural:1000")]
    pub train_set: String,
    /// Held-out evaluation scenarios (another generator seed: no overlap with training).
    #[arg(long, default_value = "procedural:100:seed=1")]
    pub test_set: String,
    /// Extra evaluation set (repeatable), e.g. a directory of GPUDrive JSON files.
    /// Without one, ../shared/data/gpudrive-examples is used when it exists.
    #[arg(long = "extra-test-set")]
    pub extra_test_sets: Vec<String>,
    /// Do not add ../shared/data/gpudrive-examples as an extra evaluation set.
    #[arg(long)]
    pub no_gpudrive_examples: bool,
    /// Agent-steps between evaluations (also at start and end; 0 = end only).
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_interval: u64,
    /// Evaluation actions: deterministic (argmax), sampled, or both. Both by default: the
    /// argmax of a young, high-entropy policy jumps between near-constant actions.
    #[arg(long, value_enum, default_value_t = EvalMode::Both)]
    pub eval_mode: EvalMode,
    /// Policy updates between checkpoints (0 = end only).
    #[arg(long, default_value_t = 10)]
    pub checkpoint_interval: u64,
    /// Run directory (default: runs/<strategy>-seed<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Resume from a checkpoint directory (e.g. <out>/checkpoints/latest).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Seed of weights, action sampling, minibatch order and the curriculum sampler.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,

    /// Remote curriculum server, e.g. http://127.0.0.1:50051 (default: embedded).
    #[arg(long)]
    pub server: Option<String>,
    /// Curriculum name; workers and jobs using the same name share one curriculum.
    #[arg(long, default_value = "main")]
    pub curriculum: String,
    /// Worker id for summary streams (default: simworker-<pid>-<unix time>).
    #[arg(long)]
    pub worker_id: Option<String>,
    /// Scenario sampling strategy.
    #[arg(long, value_enum, default_value_t = StrategyArg::Plr)]
    pub strategy: StrategyArg,
    /// PLR utility function.
    #[arg(long, value_enum, default_value_t = UtilityArg::Maxmc)]
    pub utility: UtilityArg,
    /// Seconds the final flush keeps re-sending unacknowledged summaries.
    #[arg(long, default_value_t = 10.0)]
    pub flush_timeout_s: f64,

    /// Agent-steps per PPO update.
    #[arg(long, default_value_t = d().batch_size)]
    pub batch_size: usize,
    /// Agent-steps per gradient step.
    #[arg(long, default_value_t = d().minibatch_size)]
    pub minibatch_size: usize,
    /// Epochs over each batch.
    #[arg(long, default_value_t = d().update_epochs)]
    pub update_epochs: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = d().learning_rate)]
    pub learning_rate: f64,
    /// Discount γ.
    #[arg(long, default_value_t = d().gamma)]
    pub gamma: f32,
    /// GAE λ.
    #[arg(long, default_value_t = d().gae_lambda)]
    pub gae_lambda: f32,
    /// PPO clip ε.
    #[arg(long, default_value_t = d().clip_coef)]
    pub clip_coef: f32,
    /// Entropy coefficient.
    #[arg(long, default_value_t = d().ent_coef)]
    pub ent_coef: f32,
    /// Value-loss coefficient.
    #[arg(long, default_value_t = d().vf_coef)]
    pub vf_coef: f32,
    /// Global gradient-norm clip.
    #[arg(long, default_value_t = d().max_grad_norm)]
    pub max_grad_norm: f32,
    /// Rows per forward/backward pass inside a minibatch (gradients summed; a speed knob
    /// that does not change the update).
    #[arg(long, default_value_t = d().micro_batch_size)]
    pub micro_batch_size: usize,
    /// Feed raw observations (no running per-feature standardisation).
    #[arg(long)]
    pub no_normalize_obs: bool,
    /// Disable per-minibatch advantage normalisation.
    #[arg(long)]
    pub no_norm_adv: bool,
    /// Ego MLP width.
    #[arg(long, default_value_t = n().ego_hidden)]
    pub ego_hidden: usize,
    /// Per-partner MLP width.
    #[arg(long, default_value_t = n().partner_hidden)]
    pub partner_hidden: usize,
    /// Per-road-point MLP width.
    #[arg(long, default_value_t = n().road_hidden)]
    pub road_hidden: usize,
    /// Trunk width.
    #[arg(long, default_value_t = n().trunk_hidden)]
    pub trunk_hidden: usize,

    /// Throughput measurement: no evaluation, checkpoints, CSV or plots; prints SPS and
    /// where time went (rollout / update / curriculum) as JSON.
    #[arg(long)]
    pub bench: bool,
    /// Overlay this run's held-out success with these runs' (repeatable) into
    /// <out>/plots/compare_success.png and report steps to common success levels.
    #[arg(long = "compare-with")]
    pub compare_with: Vec<PathBuf>,
    /// Do not train: redraw <out>'s plots from its CSVs (and the comparison, if asked).
    #[arg(long)]
    pub plot_only: bool,
    /// Progress line every N updates when stderr is not a terminal (0 = never).
    #[arg(long, default_value_t = 1)]
    pub log_every: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let strategy = match args.strategy {
        StrategyArg::Plr => "plr",
        StrategyArg::Dr => "dr",
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/{strategy}-seed{}", args.seed)));
    if args.plot_only {
        for p in metrics::plot_run(&out)? {
            println!("{}", p.display());
        }
        return compare(&out, &args.compare_with);
    }
    let ppo = PpoConfig {
        batch_size: args.batch_size,
        minibatch_size: args.minibatch_size,
        update_epochs: args.update_epochs,
        learning_rate: args.learning_rate,
        gamma: args.gamma,
        gae_lambda: args.gae_lambda,
        clip_coef: args.clip_coef,
        ent_coef: args.ent_coef,
        vf_coef: args.vf_coef,
        max_grad_norm: args.max_grad_norm,
        norm_adv: !args.no_norm_adv,
        micro_batch_size: args.micro_batch_size,
        normalize_obs: !args.no_normalize_obs,
        network: NetworkConfig {
            ego_hidden: args.ego_hidden,
            partner_hidden: args.partner_hidden,
            road_hidden: args.road_hidden,
            trunk_hidden: args.trunk_hidden,
        },
        ..PpoConfig::default()
    };
    let worker_id = args.worker_id.clone().unwrap_or_else(|| {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        format!("simworker-{}-{t}", std::process::id())
    });
    let mut extra_test_sets = args.extra_test_sets.clone();
    if extra_test_sets.is_empty()
        && !args.no_gpudrive_examples
        && std::path::Path::new(GPUDRIVE_EXAMPLES).is_dir()
    {
        eprintln!("evaluating also on the logged WOMD scenarios in {GPUDRIVE_EXAMPLES}");
        extra_test_sets.push(GPUDRIVE_EXAMPLES.to_string());
    }
    let opts = TrainOptions {
        total_steps: args.total_steps,
        num_worlds: args.num_worlds,
        scenario_sampling_interval: args.scenario_sampling_interval,
        train_set: args.train_set.clone(),
        test_set: args.test_set.clone(),
        extra_test_sets,
        eval_interval: args.eval_interval,
        eval_mode: args.eval_mode,
        checkpoint_interval: args.checkpoint_interval,
        out_dir: out.clone(),
        resume: args.resume.clone(),
        seed: args.seed,
        curriculum: CurriculumOptions {
            server: args.server.clone(),
            curriculum: args.curriculum.clone(),
            worker_id,
            strategy: args.strategy,
            utility: args.utility,
            seed: args.seed,
            shutdown_timeout: std::time::Duration::from_secs_f64(args.flush_timeout_s),
        },
        bench: args.bench,
        log_every: args.log_every,
    };
    let report = worker::train(opts, ppo)?;
    if args.bench {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "agent_steps": report.agent_steps,
                "updates": report.updates,
                "sps": report.sps,
                "profile": report.profile,
                "mean_valid_partners": report.mean_partners,
                "mean_valid_road_points": report.mean_road_points,
            }))?
        );
    }
    println!("{}", worker::summary_table(&report));
    compare(&out, &args.compare_with)
}

fn compare(out: &std::path::Path, others: &[PathBuf]) -> anyhow::Result<()> {
    if others.is_empty() {
        return Ok(());
    }
    let mut runs = vec![out.to_path_buf()];
    runs.extend(others.iter().cloned());
    std::fs::create_dir_all(out.join("plots"))?;
    let cmp = metrics::compare_runs(&runs, &out.join("plots").join("compare_success.png"))?;
    println!("held-out success comparison: {}", cmp.plot.display());
    for (level, steps) in &cmp.steps_to_level {
        let cells: Vec<String> = cmp
            .labels
            .iter()
            .zip(steps)
            .map(|(l, s)| {
                format!(
                    "{l}: {}",
                    s.map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into())
                )
            })
            .collect();
        println!(
            "  first agent-step count reaching {} success >= {level:.3}: {}",
            cmp.mode,
            cells.join(" | ")
        );
    }
    Ok(())
}
