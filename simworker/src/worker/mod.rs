//! The worker loop: Algorithm 1 of the paper, top to bottom in [`train`].
//!
//! ```text
//! every scenario_sampling_interval agent-steps: SampleScenarios(count = W) → worlds
//! each step:   observe all worlds → one batched policy forward → step all worlds
//!              record (o, a, log π, V, r, done) per active agent
//!              world episode ended → EpisodeSummary → curriculum (streamed)
//! every batch_size agent-steps: PPO update (GAE over the batch), log, maybe evaluate
//! ```
//!
//! # Layout
//! - [`curriculum`]: the only module that talks gRPC (client, reporter, embedded server).
//! - [`episodes`]: per-episode traces → `EpisodeSummary` when a world's episode ends.
//! - [`eval`]: held-out evaluation (deterministic or sampled actions).
//! - [`metrics`]: CSV logs and the plots drawn from them, run comparison.
//! - [`plot`]: the PNG line-chart rasterizer.

pub mod curriculum;
pub mod episodes;
pub mod eval;
pub mod metrics;
pub mod plot;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use cl4ad_client::ReporterStats;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::learner::{Learner, ObsStore, PpoConfig, Rollout, default_device};
use crate::sim::{BatchSim, EpisodeStats, OBS_DIM, Scenario, SimConfig, load_scenarios};
use curriculum::{CurriculumLink, CurriculumOptions};
use episodes::{Assignment, EpisodeTracker, OutcomeCounts};
use eval::{EvalMode, EvalResult, evaluate};
use metrics::{CsvLog, EVAL_HEADER, TRAIN_HEADER};

/// Everything about a training run except the PPO hyperparameters. Saved with them in
/// `<out>/config.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Stop after this many training agent-steps.
    pub total_steps: u64,
    /// Concurrent worlds W (one scenario each).
    pub num_worlds: usize,
    /// Agent-steps between two SampleScenarios calls (paper: 2,000,000).
    pub scenario_sampling_interval: u64,
    /// Training scenarios (`load_scenarios` source); ids 0..N in the curriculum.
    pub train_set: String,
    /// Held-out scenarios for periodic evaluation (CSV `set = heldout`).
    pub test_set: String,
    /// Extra evaluation sets, e.g. a directory of GPUDrive JSON files (`set = name`).
    pub extra_test_sets: Vec<String>,
    /// Agent-steps between evaluations (also evaluated at start and end). 0 = only at the end.
    pub eval_interval: u64,
    pub eval_mode: EvalMode,
    /// Updates between checkpoints (and one at the end). 0 = only at the end.
    pub checkpoint_interval: u64,
    /// Run directory: config, CSVs, plots, checkpoints.
    pub out_dir: PathBuf,
    /// Continue from `<checkpoint>/` (weights, optimizer, step count).
    pub resume: Option<PathBuf>,
    /// Seed of network initialisation, action sampling and minibatch shuffles.
    pub seed: u64,
    pub curriculum: CurriculumOptions,
    /// Skip evaluation, checkpoints and plots: measure throughput only.
    pub bench: bool,
    /// Print a progress line every this many updates when stderr is not a terminal.
    pub log_every: u64,
}

/// Where time went, in seconds of the training thread.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Profile {
    pub wall_s: f64,
    /// Observe, policy forward, simulator step, bookkeeping.
    pub rollout_s: f64,
    /// Of `rollout_s`: the simulator (`observe` + `step`) alone.
    pub sim_s: f64,
    /// Of `rollout_s`: the policy forward and action choice alone.
    pub act_s: f64,
    /// PPO updates (GAE, epochs × minibatches).
    pub update_s: f64,
    /// SampleScenarios calls and summary hand-off on this thread.
    pub curriculum_s: f64,
    pub eval_s: f64,
    pub setup_s: f64,
}

/// What a run produced.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    pub agent_steps: u64,
    pub updates: u64,
    /// Training agent-steps per second of wall time spent outside evaluation and setup.
    pub sps: f64,
    pub profile: Profile,
    pub final_eval: Vec<(String, String, EvalResult)>,
    pub summaries_reported: u64,
    /// Reporter counters at the end of the run (sent to and applied by the server).
    pub reporter: Option<ReporterStats>,
    pub weights_changed: bool,
    pub curriculum: Option<CurriculumSnapshot>,
    pub out_dir: PathBuf,
    pub plots: Vec<PathBuf>,
    pub mean_partners: f64,
    pub mean_road_points: f64,
}

/// The curriculum's state at the end of the run (GetBufferState).
#[derive(Clone, Debug, Serialize)]
pub struct CurriculumSnapshot {
    pub sampling_iteration: u64,
    pub buffer_size: u32,
    pub unseen: u32,
    pub in_flight: u32,
    /// Nats, of P_replay over the buffer.
    pub replay_entropy: f64,
    pub top10_share: f64,
    pub top_scenarios: Vec<u32>,
}

fn load_set(source: &str) -> anyhow::Result<Vec<Arc<Scenario>>> {
    let v = load_scenarios(source).with_context(|| format!("loading scenarios from {source:?}"))?;
    anyhow::ensure!(
        !v.is_empty(),
        "scenario source {source:?} holds no scenarios"
    );
    Ok(v.into_iter().map(Arc::new).collect())
}

/// Short name of an evaluation set for the CSV `set` column.
fn set_name(source: &str) -> String {
    let p = Path::new(source);
    if p.exists() {
        p.file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| source.to_string())
    } else {
        source.replace([':', '=', ','], "_")
    }
}

/// Trains one shared policy with self-play PPO against a curriculum (Algorithm 1).
pub fn train(opts: TrainOptions, ppo: PpoConfig) -> anyhow::Result<TrainReport> {
    let t_start = Instant::now();
    ppo.validate().map_err(anyhow::Error::msg)?;
    anyhow::ensure!(opts.num_worlds > 0, "num_worlds must be positive");
    std::fs::create_dir_all(&opts.out_dir)
        .with_context(|| format!("creating {}", opts.out_dir.display()))?;
    let config_json = serde_json::json!({ "train": &opts, "ppo": &ppo, "sim": format!("{:?}", SimConfig::default()) });
    let config_text = serde_json::to_string_pretty(&config_json)?;
    eprintln!("cl4ad simworker train: configuration\n{config_text}");
    std::fs::write(opts.out_dir.join("config.json"), &config_text)?;

    let train_set = load_set(&opts.train_set)?;
    let mut eval_sets: Vec<(String, Vec<Arc<Scenario>>)> = Vec::new();
    if !opts.bench {
        eval_sets.push(("heldout".into(), load_set(&opts.test_set)?));
        for s in &opts.extra_test_sets {
            eval_sets.push((set_name(s), load_set(s)?));
        }
    }
    let sim_config = SimConfig::default();
    let mut learner = Learner::new(ppo.clone(), default_device(), opts.seed)?;
    let mut agent_steps = 0u64;
    if let Some(dir) = &opts.resume {
        agent_steps = learner.load_checkpoint(dir)?;
        eprintln!(
            "resumed from {} at {agent_steps} agent-steps, {} updates",
            dir.display(),
            learner.updates
        );
    }
    let fingerprint0 = learner.weight_fingerprint();
    let start_steps = agent_steps;

    let mut link = CurriculumLink::connect(&opts.curriculum, &train_set)?;
    eprintln!(
        "curriculum {:?} on {} ({} training scenarios)",
        link.curriculum,
        link.endpoint,
        train_set.len()
    );

    // Algorithm 1, line 3: the first sampling iteration assigns every world.
    let w = opts.num_worlds;
    let (ids, iteration) = link.sample(w)?;
    let scenario = |id: u32| -> anyhow::Result<Arc<Scenario>> {
        train_set.get(id as usize).cloned().with_context(|| {
            format!(
                "server sampled id {id} outside the training set of {}",
                train_set.len()
            )
        })
    };
    let worlds = ids
        .iter()
        .map(|&id| Ok((scenario(id)?, id)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut sim = BatchSim::new(sim_config.clone(), worlds);
    let mut current: Vec<Assignment> = ids
        .iter()
        .map(|&id| Assignment {
            scenario_id: id,
            sampling_iteration: iteration,
        })
        .collect();
    let mut pending = current.clone();
    let mut last_iteration = iteration;
    let mut next_sample = agent_steps + opts.scenario_sampling_interval;

    let slots = sim.num_slots();
    let mut obs = vec![0.0f32; slots * OBS_DIM];
    let mut actions = vec![0u8; slots];
    let mut rewards = vec![0.0f32; slots];
    let mut dones = vec![0u8; slots];
    let mut step_obs = ObsStore::new();
    let mut active_slots: Vec<usize> = Vec::with_capacity(slots);
    let mut rollout = Rollout::new(slots);
    let mut tracker = EpisodeTracker::new(slots, ppo.gamma, ppo.gae_lambda);
    let mut drained: Vec<EpisodeStats> = Vec::new();
    let mut window = OutcomeCounts::default();
    let mut last_rates = (0.0, 0.0, 0.0);
    let mut summaries = 0u64;
    let mut bootstrap = vec![0.0f32; slots];

    let (mut train_csv, mut eval_csv) = if opts.bench {
        (None, None)
    } else {
        (
            Some(CsvLog::open(
                &opts.out_dir.join("train.csv"),
                &TRAIN_HEADER,
            )?),
            Some(CsvLog::open(&opts.out_dir.join("eval.csv"), &EVAL_HEADER)?),
        )
    };
    let mut prof = Profile {
        setup_s: t_start.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let mut last_eval_at: Option<u64> = None;
    let mut final_eval = Vec::new();

    let bar = ProgressBar::with_draw_target(
        Some(opts.total_steps),
        ProgressDrawTarget::stderr_with_hz(4),
    );
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {human_pos}/{human_len} agent-steps  {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_position(agent_steps);
    let eval_now = |learner: &mut Learner,
                    agent_steps: u64,
                    prof: &mut Profile,
                    final_eval: &mut Vec<(String, String, EvalResult)>,
                    csv: &mut Option<CsvLog>|
     -> anyhow::Result<String> {
        let t0 = Instant::now();
        let mut line = String::new();
        final_eval.clear();
        for (name, set) in &eval_sets {
            for det in opts.eval_mode.modes() {
                let r = evaluate(learner, set, det, &sim_config);
                let mode = if det { "deterministic" } else { "sampled" };
                if let Some(csv) = csv.as_mut() {
                    csv.row(&[
                        agent_steps.to_string(),
                        learner.updates.to_string(),
                        format!("{:.1}", t_start.elapsed().as_secs_f64()),
                        name.clone(),
                        mode.to_string(),
                        r.episodes.to_string(),
                        r.agents.to_string(),
                        format!("{:.5}", r.discounted_return),
                        format!("{:.5}", r.success),
                        format!("{:.5}", r.collision),
                        format!("{:.5}", r.offroad),
                        format!("{:.4}", r.gc_ade),
                        format!("{:.5}", r.act_mae),
                    ])?;
                }
                line += &format!(
                    "  {name}/{mode}: success {:.3} collision {:.3} offroad {:.3} return {:.3}",
                    r.success, r.collision, r.offroad, r.discounted_return
                );
                final_eval.push((name.clone(), mode.to_string(), r));
            }
        }
        prof.eval_s += t0.elapsed().as_secs_f64();
        Ok(line)
    };
    let say = |bar: &ProgressBar, s: String| {
        if bar.is_hidden() {
            eprintln!("{s}")
        } else {
            bar.println(s)
        }
    };

    if !opts.bench && opts.eval_interval > 0 {
        let line = eval_now(
            &mut learner,
            agent_steps,
            &mut prof,
            &mut final_eval,
            &mut eval_csv,
        )?;
        say(&bar, format!("eval @ {agent_steps}:{line}"));
        last_eval_at = Some(agent_steps);
    }
    let t_loop = Instant::now();
    let mut steps_at_last_log = agent_steps;
    let mut time_at_last_log = Instant::now();
    let mut excluded = Duration::ZERO; // eval + checkpoint time inside the loop

    while agent_steps < opts.total_steps {
        // Algorithm 1, lines 3–5: a new sampling iteration every interval.
        // A worker that cannot reach the server keeps its current assignment and tries
        // again at the next interval; the reporter re-sends summaries meanwhile.
        if agent_steps >= next_sample {
            match link.sample(w) {
                Ok((ids, it)) => {
                    for (world, &id) in ids.iter().enumerate() {
                        sim.set_scenario(world, scenario(id)?, id);
                        pending[world] = Assignment {
                            scenario_id: id,
                            sampling_iteration: it,
                        };
                    }
                    last_iteration = it;
                }
                Err(e) => say(
                    &bar,
                    format!("SampleScenarios failed, keeping the current scenarios: {e:#}"),
                ),
            }
            next_sample += opts.scenario_sampling_interval;
        }

        let t_roll = Instant::now();
        let t_sim = Instant::now();
        sim.observe(&mut obs);
        let mut sim_s = t_sim.elapsed().as_secs_f64();
        active_slots.clear();
        step_obs.clear();
        for (s, &a) in sim.active().iter().enumerate() {
            if a {
                active_slots.push(s);
                step_obs.push_row(&obs[s * OBS_DIM..(s + 1) * OBS_DIM]);
            }
        }

        // Algorithm 1, lines 10–11: update every batch_size agent-steps; the current
        // observations bootstrap the trajectories the batch cut.
        if rollout.len() >= ppo.batch_size {
            prof.rollout_s += t_roll.elapsed().as_secs_f64();
            prof.sim_s += sim_s;
            sim_s = 0.0;
            let t_up = Instant::now();
            let (_, values) = learner.evaluate(&step_obs);
            for (k, &s) in active_slots.iter().enumerate() {
                bootstrap[s] = values[k];
            }
            let st = learner.update(&rollout, |s| bootstrap[s]);
            rollout.clear();
            prof.update_s += t_up.elapsed().as_secs_f64();

            let now = Instant::now();
            let sps = (agent_steps - steps_at_last_log) as f64
                / (now - time_at_last_log).as_secs_f64().max(1e-9);
            steps_at_last_log = agent_steps;
            time_at_last_log = now;
            // Worlds share the 91-step horizon, so episodes end in waves and many
            // batches see none: the CSV leaves those cells empty, the bar keeps the
            // last wave's rates.
            let (succ, coll, off) = window.rates();
            let rate = |x: f64| {
                if window.episodes > 0 {
                    format!("{x:.4}")
                } else {
                    String::new()
                }
            };
            if window.episodes > 0 {
                last_rates = (succ, coll, off);
            }
            if let Some(csv) = train_csv.as_mut() {
                csv.row(&[
                    agent_steps.to_string(),
                    learner.updates.to_string(),
                    format!("{:.1}", t_start.elapsed().as_secs_f64()),
                    format!("{sps:.0}"),
                    format!("{:.5}", st.policy_loss),
                    format!("{:.5}", st.value_loss),
                    format!("{:.5}", st.entropy),
                    format!("{:.5}", st.approx_kl),
                    format!("{:.4}", st.clip_frac),
                    format!("{:.4}", st.grad_norm),
                    format!("{:.4}", st.explained_variance),
                    window.episodes.to_string(),
                    rate(succ),
                    rate(coll),
                    rate(off),
                    format!("{:.2}", prof.rollout_s),
                    format!("{:.2}", prof.update_s),
                    format!("{:.3}", link.time_spent.as_secs_f64()),
                    last_iteration.to_string(),
                ])?;
            }
            let (succ, coll, off) = last_rates;
            bar.set_message(format!(
                "SPS {sps:.0}  success {succ:.3}  collision {coll:.3}  offroad {off:.3}  update {}",
                learner.updates
            ));
            if bar.is_hidden() && opts.log_every > 0 && learner.updates % opts.log_every == 0 {
                eprintln!(
                    "update {} @ {agent_steps} agent-steps: SPS {sps:.0} train success {succ:.3} collision {coll:.3} offroad {off:.3} entropy {:.3} value_loss {:.4} kl {:.4}",
                    learner.updates, st.entropy, st.value_loss, st.approx_kl
                );
            }
            window = OutcomeCounts::default();

            let t_x = Instant::now();
            if !opts.bench
                && opts.checkpoint_interval > 0
                && learner.updates % opts.checkpoint_interval == 0
            {
                learner.save_checkpoint(
                    &opts.out_dir.join("checkpoints").join("latest"),
                    agent_steps,
                )?;
            }
            if !opts.bench
                && opts.eval_interval > 0
                && last_eval_at.is_none_or(|at| agent_steps >= at + opts.eval_interval)
            {
                let line = eval_now(
                    &mut learner,
                    agent_steps,
                    &mut prof,
                    &mut final_eval,
                    &mut eval_csv,
                )?;
                say(&bar, format!("eval @ {agent_steps}:{line}"));
                last_eval_at = Some(agent_steps);
            }
            excluded += t_x.elapsed();
            time_at_last_log += t_x.elapsed();
            continue; // re-observe with the new policy (observations are unchanged)
        }

        let t_act = Instant::now();
        let act = learner.act(&step_obs, false);
        prof.act_s += t_act.elapsed().as_secs_f64();
        for (k, &s) in active_slots.iter().enumerate() {
            actions[s] = act.actions[k];
        }
        let t_sim = Instant::now();
        sim.step(&actions, &mut rewards, &mut dones);
        sim_s += t_sim.elapsed().as_secs_f64();
        for (k, &s) in active_slots.iter().enumerate() {
            rollout.push(
                s,
                &step_obs,
                k,
                act.actions[k],
                act.logp[k],
                act.value[k],
                rewards[s],
                dones[s] != 0,
            );
            tracker.record(s, act.value[k], rewards[s]);
        }
        agent_steps += active_slots.len() as u64;
        prof.sim_s += sim_s;
        prof.rollout_s += t_roll.elapsed().as_secs_f64();

        // Algorithm 1, line 8: finished episodes update the curriculum.
        drained.clear();
        sim.drain_finished(&mut drained);
        for st in &drained {
            window.add(st);
            let mut a = current[st.world];
            if a.scenario_id != st.tag {
                // The world reset into a scenario other than the one we recorded: trust
                // the simulator's tag, keep the iteration it was assigned in.
                a = Assignment {
                    scenario_id: st.tag,
                    sampling_iteration: pending[st.world].sampling_iteration,
                };
            }
            let summary = tracker.finish(st, a, learner.updates);
            if !summary.goal_reached.is_empty() {
                link.report(summary);
                summaries += 1;
            }
            current[st.world] = pending[st.world];
        }
        bar.set_position(agent_steps.min(opts.total_steps));
        if active_slots.is_empty() && drained.is_empty() {
            // Every world is between episodes without a controlled agent: cannot happen
            // with valid scenarios (each has ≥ 1 controlled agent); guard the loop anyway.
            anyhow::ensure!(
                sim.active().iter().any(|&a| a),
                "no controlled agent is active in any world"
            );
        }
    }
    bar.finish_and_clear();

    let loop_s = t_loop.elapsed();
    prof.curriculum_s = link.time_spent.as_secs_f64();
    prof.wall_s = t_start.elapsed().as_secs_f64();
    let train_wall = (loop_s - excluded).as_secs_f64().max(1e-9);
    let trained_steps = agent_steps - start_steps;
    let mut plots = Vec::new();
    if !opts.bench {
        learner.save_checkpoint(
            &opts.out_dir.join("checkpoints").join("latest"),
            agent_steps,
        )?;
        if last_eval_at != Some(agent_steps) || final_eval.is_empty() {
            let line = eval_now(
                &mut learner,
                agent_steps,
                &mut prof,
                &mut final_eval,
                &mut eval_csv,
            )?;
            eprintln!("final eval @ {agent_steps}:{line}");
        }
    }
    let (mean_partners, mean_road_points) = rollout.obs.mean_counts();
    let weights_changed = (learner.weight_fingerprint() - fingerprint0).abs() > 1e-9;
    let buffer = match link.buffer_state(10) {
        Ok(b) => Some(CurriculumSnapshot {
            sampling_iteration: b.sampling_iteration,
            buffer_size: b.buffer_size,
            unseen: b.unseen,
            in_flight: b.in_flight,
            replay_entropy: b.replay_entropy,
            top10_share: b.top10_share,
            top_scenarios: b.top.iter().map(|t| t.scenario_id).collect(),
        }),
        Err(e) => {
            eprintln!("could not read the curriculum's buffer state: {e:#}");
            None
        }
    };
    if !opts.bench && !link.history.snapshots.is_empty() {
        let agents: Vec<f64> = train_set.iter().map(|s| s.attributes.controlled_agents as f64).collect();
        link.history
            .write_csv(&opts.out_dir, 100, Some(&agents))
            .context("writing rankings.csv / ranking_analysis.csv")?;
    }
    let stats = link.shutdown()?;
    if !opts.bench {
        plots = metrics::plot_run(&opts.out_dir)?;
    }
    let report = TrainReport {
        agent_steps,
        updates: learner.updates,
        sps: trained_steps as f64 / train_wall,
        profile: prof,
        final_eval,
        summaries_reported: summaries,
        reporter: stats,
        weights_changed,
        curriculum: buffer,
        out_dir: opts.out_dir.clone(),
        plots,
        mean_partners,
        mean_road_points,
    };
    std::fs::write(
        opts.out_dir.join("summary.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    Ok(report)
}

/// The closing table of a run, printed by `simworker train`.
pub fn summary_table(r: &TrainReport) -> String {
    let p = &r.profile;
    let loop_s = (p.rollout_s + p.update_s).max(1e-9);
    let mut s = String::new();
    s += &format!(
        "agent-steps        {}\nupdates            {}\nwall time          {:.1} s\n",
        r.agent_steps, r.updates, p.wall_s
    );
    s += &format!(
        "training SPS       {:.0} (agent-steps/s, rollout + update + curriculum; eval excluded)\n",
        r.sps
    );
    s += &format!(
        "time split         rollout {:.1} s ({:.0}%: sim {:.1} s, policy forward {:.1} s) | update {:.1} s ({:.0}%) | curriculum {:.2} s ({:.2}%) | eval {:.1} s\n",
        p.rollout_s,
        100.0 * p.rollout_s / loop_s,
        p.sim_s,
        p.act_s,
        p.update_s,
        100.0 * p.update_s / loop_s,
        p.curriculum_s,
        100.0 * p.curriculum_s / (p.rollout_s + p.update_s + p.curriculum_s).max(1e-9),
        p.eval_s
    );
    s += &format!("summaries reported {}", r.summaries_reported);
    if let Some(rep) = &r.reporter {
        s += &format!(
            " (server applied {}, duplicated {}, rejected {}; dropped {}, stream retries {})",
            rep.applied, rep.duplicated, rep.rejected, rep.dropped, rep.retries
        );
    }
    s += "\n";
    if let Some(c) = &r.curriculum {
        s += &format!(
            "curriculum         {} sampling iterations, buffer {} scored / {} unseen / {} in flight, replay entropy {:.2} nats, top-10 share {:.3}, top {:?}\n",
            c.sampling_iteration,
            c.buffer_size,
            c.unseen,
            c.in_flight,
            c.replay_entropy,
            c.top10_share,
            c.top_scenarios
        );
    }
    if !r.final_eval.is_empty() {
        s += "\nset                mode           episodes agents  success collision offroad  return  gc_ade\n";
        for (name, mode, e) in &r.final_eval {
            s += &format!(
                "{:<18} {:<14} {:>8} {:>6} {:>8.3} {:>9.3} {:>7.3} {:>7.3} {:>7.2}\n",
                name,
                mode,
                e.episodes,
                e.agents,
                e.success,
                e.collision,
                e.offroad,
                e.discounted_return,
                e.gc_ade
            );
        }
    }
    if !r.plots.is_empty() {
        s += "\nplots:\n";
        for p in &r.plots {
            s += &format!("  {}\n", p.display());
        }
    }
    s
}
