//! End-to-end smoke test of `simworker train` with a tiny budget: the embedded
//! curriculum server receives and applies episode summaries, the policy changes,
//! metrics, plots and a checkpoint are written, and a resumed run continues the step
//! count. Seconds of training; the real runs are documented in LEARNER.md, not here.

use std::path::PathBuf;

use cl4ad_simworker::learner::{NetworkConfig, PpoConfig};
use cl4ad_simworker::worker::curriculum::{CurriculumOptions, StrategyArg, UtilityArg};
use cl4ad_simworker::worker::eval::EvalMode;
use cl4ad_simworker::worker::{TrainOptions, train};

fn tiny(
    out: PathBuf,
    total_steps: u64,
    resume: Option<PathBuf>,
    strategy: StrategyArg,
) -> (TrainOptions, PpoConfig) {
    let opts = TrainOptions {
        total_steps,
        num_worlds: 4,
        scenario_sampling_interval: 2_000,
        train_set: "procedural:8".into(),
        test_set: "procedural:3:seed=1".into(),
        extra_test_sets: vec![],
        eval_interval: 4_000,
        eval_mode: EvalMode::Both,
        checkpoint_interval: 1,
        out_dir: out,
        resume,
        seed: 7,
        curriculum: CurriculumOptions {
            server: None,
            curriculum: "smoke".into(),
            worker_id: "smoke-worker".into(),
            strategy,
            utility: UtilityArg::Maxmc,
            seed: 7,
            shutdown_timeout: std::time::Duration::from_secs(10),
        },
        bench: false,
        log_every: 1,
    };
    let ppo = PpoConfig {
        batch_size: 512,
        minibatch_size: 256,
        update_epochs: 2,
        network: NetworkConfig {
            ego_hidden: 16,
            partner_hidden: 8,
            road_hidden: 8,
            trunk_hidden: 32,
        },
        ..PpoConfig::default()
    };
    (opts, ppo)
}

fn rows(path: &std::path::Path) -> usize {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .count()
        .saturating_sub(1)
}

#[test]
fn tiny_training_run_reports_to_the_curriculum_learns_and_writes_metrics() {
    let out = std::env::temp_dir().join(format!("cl4ad-train-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let (opts, ppo) = tiny(out.clone(), 8_000, None, StrategyArg::Plr);
    let r = train(opts, ppo).expect("training run");

    assert!(r.agent_steps >= 8_000);
    assert!(r.updates >= 2, "at least two PPO updates ({})", r.updates);
    assert!(r.weights_changed, "the policy changed");
    assert!(r.summaries_reported > 0, "episode summaries were built");
    let rep = r.reporter.as_ref().expect("reporter flushed at shutdown");
    assert!(
        rep.applied > 0,
        "summaries reached and were applied by the server: {rep:?}"
    );
    assert_eq!(rep.rejected, 0, "no summary was rejected: {rep:?}");

    assert!(out.join("config.json").exists());
    assert!(rows(&out.join("train.csv")) >= 2);
    // start + at least one periodic + final, two modes each
    assert!(
        rows(&out.join("eval.csv")) >= 4,
        "eval rows: {}",
        rows(&out.join("eval.csv"))
    );
    assert!(out.join("plots").join("eval_success.png").exists());
    assert!(out.join("checkpoints/latest/model.bpk").exists());
    assert!(out.join("checkpoints/latest/optimizer.bpk").exists());

    // Resume: the step count continues from the checkpoint; the same run dir appends.
    let (opts, ppo) = tiny(
        out.clone(),
        r.agent_steps + 600,
        Some(out.join("checkpoints/latest")),
        StrategyArg::Dr,
    );
    let r2 = train(opts, ppo).expect("resumed run");
    assert!(r2.agent_steps >= r.agent_steps + 600);
    assert!(
        r2.updates > r.updates,
        "update count continues ({} -> {})",
        r.updates,
        r2.updates
    );
    std::fs::remove_dir_all(&out).ok();
}
