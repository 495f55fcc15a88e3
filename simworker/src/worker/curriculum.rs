//! All curriculum traffic of a worker: the one place that knows about gRPC.
//!
//! The simworker loop is synchronous; this owns a small tokio runtime (one worker
//! thread, enough for a reporter task and, when embedded, the server) and `block_on`s
//! the rare `SampleScenarios` calls. Summaries go through [`cl4ad_client::Reporter`],
//! which batches, reconnects with backoff and re-sends unacknowledged summaries, so a
//! worker that loses the server keeps training on its current assignment.

use std::time::{Duration, Instant};

use anyhow::Context as _;
use cl4ad_client::analysis::RankingHistory;
use cl4ad_client::{CurriculumClient, Reporter, ReporterConfig, ReporterStats, pb};
use cl4ad_server::{EmbeddedServer, ServerConfig};
use serde::{Deserialize, Serialize};

use crate::sim::Scenario;

/// Longest a SampleScenarios call may block the training loop.
const SAMPLE_TIMEOUT: Duration = Duration::from_secs(10);

/// Which sampler the worker asks the server for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum StrategyArg {
    /// Prioritized Level Replay (paper eqs. 1–3).
    Plr,
    /// Domain randomization: uniform over the training set.
    Dr,
}

/// Utility function for PLR scores (SPEC §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum UtilityArg {
    Maxmc,
    Amgae,
    Pvl,
    Learnability,
    LearnabilityHard,
    GcAde,
    ActMae,
}

impl UtilityArg {
    fn pb(self) -> pb::Utility {
        match self {
            UtilityArg::Maxmc => pb::Utility::Maxmc,
            UtilityArg::Amgae => pb::Utility::Amgae,
            UtilityArg::Pvl => pb::Utility::Pvl,
            UtilityArg::Learnability => pb::Utility::Learnability,
            UtilityArg::LearnabilityHard => pb::Utility::LearnabilityHard,
            UtilityArg::GcAde => pb::Utility::GcAde,
            UtilityArg::ActMae => pb::Utility::ActMae,
        }
    }
}

/// How to reach the curriculum and which one to use.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CurriculumOptions {
    /// `None`: start an in-process server (still spoken to over gRPC on 127.0.0.1).
    pub server: Option<String>,
    pub curriculum: String,
    pub worker_id: String,
    pub strategy: StrategyArg,
    pub utility: UtilityArg,
    /// Sampler seed (SPEC §2 `seed`).
    pub seed: u64,
    /// How long the final flush may keep retrying unacknowledged summaries.
    #[serde(with = "secs")]
    pub shutdown_timeout: Duration,
}

mod secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;
    pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        Ok(Duration::from_secs_f64(f64::deserialize(d)?))
    }
}

/// A connected worker: client, reporter, and the embedded server when there is one.
pub struct CurriculumLink {
    rt: tokio::runtime::Runtime,
    client: CurriculumClient,
    reporter: Option<Reporter>,
    embedded: Option<EmbeddedServer>,
    pub curriculum: String,
    worker_id: String,
    pub endpoint: String,
    /// Wall time the training thread spent in curriculum work (sample calls, report
    /// hand-off); the denominator of the "curriculum share" figure.
    pub time_spent: Duration,
    pub sample_calls: u64,
    /// The curriculum's ranking after every SampleScenarios, for the analysis
    /// CSVs (Spearman rank persistence, top-10 churn; SPEC §6).
    pub history: RankingHistory,
}

impl CurriculumLink {
    /// Connects (starting the embedded server if needed) and creates the curriculum
    /// over `train` (`if_not_exists`, so several jobs can share it).
    pub fn connect(
        opts: &CurriculumOptions,
        train: &[std::sync::Arc<Scenario>],
    ) -> anyhow::Result<Self> {
        let t0 = Instant::now();
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("cl4ad-curriculum")
            .enable_all()
            .build()
            .context("starting the curriculum runtime")?;
        let (embedded, endpoint) = match &opts.server {
            Some(url) => (None, url.clone()),
            None => {
                let server = rt
                    .block_on(EmbeddedServer::start(ServerConfig::default()))
                    .context("starting the embedded curriculum server")?;
                let ep = server.endpoint();
                (Some(server), ep)
            }
        };
        let client = rt
            .block_on(CurriculumClient::connect(endpoint.clone()))
            .with_context(|| format!("connecting to the curriculum server at {endpoint}"))?;
        let strategy = match opts.strategy {
            StrategyArg::Plr => pb::Strategy::Plr,
            StrategyArg::Dr => pb::Strategy::DomainRandomization,
        };
        let config = pb::CurriculumConfig {
            strategy: strategy as i32,
            utilities: vec![opts.utility.pb() as i32],
            seed: Some(opts.seed),
            ..Default::default()
        };
        let attributes = train
            .iter()
            .map(|s| pb::ScenarioAttributes {
                controlled_agents: s.attributes.controlled_agents,
                mean_speed: finite(s.attributes.mean_speed),
                mean_pairwise_distance: finite(s.attributes.mean_pairwise_distance),
                family: s.attributes.family.clone(),
            })
            .collect();
        let req = pb::CreateCurriculumRequest {
            name: opts.curriculum.clone(),
            num_scenarios: train.len() as u32,
            config: Some(config),
            attributes,
            if_not_exists: true,
        };
        rt.block_on(client.create_curriculum(req))
            .with_context(|| format!("creating curriculum {:?} on {endpoint}", opts.curriculum))?;
        let reporter = {
            let _guard = rt.enter();
            let mut cfg = ReporterConfig::new(endpoint.clone(), opts.worker_id.clone());
            cfg.shutdown_timeout = opts.shutdown_timeout;
            Reporter::spawn(cfg)
        };
        Ok(Self {
            rt,
            client,
            reporter: Some(reporter),
            embedded,
            curriculum: opts.curriculum.clone(),
            worker_id: opts.worker_id.clone(),
            endpoint,
            time_spent: t0.elapsed(),
            sample_calls: 0,
            history: RankingHistory::default(),
        })
    }

    /// One `SampleScenarios(count)`: the ids and the sampling iteration they belong to.
    pub fn sample(&mut self, count: usize) -> anyhow::Result<(Vec<u32>, u64)> {
        let t0 = Instant::now();
        let call = self
            .client
            .sample_scenarios(&self.curriculum, &self.worker_id, count as u32);
        let r = match self
            .rt
            .block_on(async { tokio::time::timeout(SAMPLE_TIMEOUT, call).await })
        {
            Ok(r) => r.with_context(|| {
                format!(
                    "SampleScenarios on {:?} at {}",
                    self.curriculum, self.endpoint
                )
            }),
            Err(_) => Err(anyhow::anyhow!(
                "SampleScenarios on {:?} at {}: no answer within {SAMPLE_TIMEOUT:?}",
                self.curriculum,
                self.endpoint
            )),
        };
        self.time_spent += t0.elapsed();
        let r = r?;
        self.sample_calls += 1;
        // The ranking as this call left it (one small rpc per sampling iteration;
        // a failure only costs a row of the analysis).
        let t1 = Instant::now();
        match self.rt.block_on(self.client.buffer_state(&self.curriculum, 0, true)) {
            Ok(state) => self.history.push(&state),
            Err(e) => eprintln!("could not record the curriculum ranking: {e:#}"),
        }
        self.time_spent += t1.elapsed();
        anyhow::ensure!(
            r.scenario_ids.len() == count,
            "server returned {} ids for count {count}",
            r.scenario_ids.len()
        );
        Ok((r.scenario_ids, r.sampling_iteration))
    }

    /// Hands one summary to the reporter (non-blocking).
    pub fn report(&mut self, mut summary: pb::EpisodeSummary) {
        let t0 = Instant::now();
        summary.curriculum = self.curriculum.clone();
        if let Some(r) = &self.reporter {
            r.report(summary);
        }
        self.time_spent += t0.elapsed();
    }

    pub fn reporter_stats(&self) -> Option<ReporterStats> {
        self.reporter.as_ref().map(|r| r.stats())
    }

    /// The top of the PLR buffer, for the final table.
    pub fn buffer_state(&self, top_k: u32) -> anyhow::Result<pb::BufferState> {
        Ok(self
            .rt
            .block_on(self.client.buffer_state(&self.curriculum, top_k, false))?)
    }

    /// Flushes the reporter (it retries for `shutdown_timeout`) and stops the embedded
    /// server, in that order so the last summaries still reach it.
    pub fn shutdown(mut self) -> anyhow::Result<Option<ReporterStats>> {
        let t0 = Instant::now();
        let stats = self.reporter.take().map(|r| self.rt.block_on(r.shutdown()));
        if let Some(server) = self.embedded.take() {
            self.rt
                .block_on(server.shutdown())
                .context("stopping the embedded curriculum server")?;
        }
        self.time_spent += t0.elapsed();
        Ok(stats)
    }
}

fn finite(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}
