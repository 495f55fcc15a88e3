//! Prometheus metrics of every curriculum (SPEC §6), served over HTTP in the text
//! exposition format.
//!
//! Counters and the sample-latency histogram are recorded as events happen (in
//! `service`). Buffer gauges (size, unseen, in flight, score quantiles, replay
//! entropy, top-10 share, staleness) are computed from the engines at scrape
//! time: they cost O(N) per curriculum, which belongs on the 15 s scrape path,
//! not on every SampleScenarios call.
//!
//! The `metrics` facade has one global recorder per process, so every server in a
//! process (tests start several) shares one exporter; series are labelled by
//! curriculum, so they do not collide.

use std::convert::Infallible;
use std::sync::{Arc, OnceLock};

use http_body_util::Full;
use hyper::body::Bytes;
use hyper::{Request, Response, StatusCode};
use hyper_util::rt::TokioIo;
use metrics::{describe_counter, describe_gauge, describe_histogram, gauge, Unit};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use tokio::net::TcpListener;
use tokio::sync::watch;

use crate::registry::Registry;

pub const SAMPLE_LATENCY: &str = "cl4ad_sample_latency_seconds";
pub const EPISODES_APPLIED: &str = "cl4ad_episodes_applied_total";
pub const EPISODES_DUPLICATED: &str = "cl4ad_episodes_duplicated_total";
pub const EPISODES_REJECTED: &str = "cl4ad_episodes_rejected_total";

/// Score quantiles exported per curriculum (0 = lowest score in the buffer).
const QUANTILES: [(f64, &str); 5] = [(0.0, "0"), (0.1, "0.1"), (0.5, "0.5"), (0.9, "0.9"), (1.0, "1")];

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

fn builder() -> PrometheusBuilder {
    PrometheusBuilder::new()
        .set_buckets_for_metric(
            Matcher::Full(SAMPLE_LATENCY.to_string()),
            &[1e-5, 2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 5e-2, 0.25],
        )
        .expect("non-empty bucket list")
}

/// The process's exporter handle, installing the global recorder on first use.
pub fn handle() -> &'static PrometheusHandle {
    HANDLE.get_or_init(|| match builder().install_recorder() {
        Ok(h) => {
            describe();
            h
        }
        Err(e) => {
            // Someone else installed a recorder first (an embedding application);
            // keep serving our format, even if it stays empty of facade events.
            tracing::warn!(error = %e, "a metrics recorder is already installed; /metrics will only show buffer gauges recorded elsewhere");
            builder().build_recorder().handle()
        }
    })
}

fn describe() {
    describe_histogram!(SAMPLE_LATENCY, Unit::Seconds, "Engine time of one SampleScenarios call.");
    describe_counter!(EPISODES_APPLIED, "Episode summaries applied to the curriculum.");
    describe_counter!(EPISODES_DUPLICATED, "Re-sent episode summaries acknowledged without applying (worker_id, seq seen).");
    describe_counter!(EPISODES_REJECTED, "Episode summaries rejected as invalid.");
    describe_gauge!("cl4ad_curricula", "Curricula held by this server.");
    describe_gauge!("cl4ad_num_scenarios", "Training-set size N.");
    describe_gauge!("cl4ad_sampling_iteration", "SampleScenarios calls so far (l).");
    describe_gauge!("cl4ad_buffer_size", "Scored scenarios in the ranked buffer.");
    describe_gauge!("cl4ad_unseen", "Scenarios not yet sampled (or returned by eviction / in-flight expiry).");
    describe_gauge!("cl4ad_in_flight", "Scenarios sampled and not yet scored.");
    describe_gauge!("cl4ad_pending", "Scenarios with reported episodes not yet folded into scores.");
    describe_gauge!("cl4ad_score", "Buffer score at a quantile (label quantile; 0 = lowest).");
    describe_gauge!("cl4ad_replay_entropy_nats", Unit::Count, "Entropy of the replay distribution P_replay.");
    describe_gauge!("cl4ad_replay_top10_share", "Probability mass of the 10 best-ranked scenarios under P_replay.");
    describe_gauge!("cl4ad_mean_staleness", "Mean (l - l_i) over the buffer, in sampling iterations.");
}

/// Recomputes every curriculum's buffer gauges.
pub fn refresh_gauges(registry: &Registry) {
    let all = registry.list();
    gauge!("cl4ad_curricula").set(all.len() as f64);
    for c in all {
        let s = c.lock();
        let view = s.engine.view(0, false);
        let quantiles = s.engine.score_quantiles(&QUANTILES.map(|q| q.0));
        drop(s);
        let name = c.name.clone();
        gauge!("cl4ad_num_scenarios", "curriculum" => name.clone()).set(view.num_scenarios as f64);
        gauge!("cl4ad_sampling_iteration", "curriculum" => name.clone()).set(view.iteration as f64);
        gauge!("cl4ad_buffer_size", "curriculum" => name.clone()).set(view.buffer_size as f64);
        gauge!("cl4ad_unseen", "curriculum" => name.clone()).set(view.unseen as f64);
        gauge!("cl4ad_in_flight", "curriculum" => name.clone()).set(view.in_flight as f64);
        gauge!("cl4ad_pending", "curriculum" => name.clone()).set(view.pending as f64);
        gauge!("cl4ad_replay_entropy_nats", "curriculum" => name.clone()).set(view.replay_entropy);
        gauge!("cl4ad_replay_top10_share", "curriculum" => name.clone()).set(view.top10_share);
        gauge!("cl4ad_mean_staleness", "curriculum" => name.clone()).set(view.mean_staleness);
        if let Some(q) = quantiles {
            for ((_, label), v) in QUANTILES.iter().zip(q) {
                gauge!("cl4ad_score", "curriculum" => name.clone(), "quantile" => *label).set(v);
            }
        }
    }
}

/// The text a scrape returns: fresh gauges, then the whole exporter.
pub fn render(registry: &Registry) -> String {
    let h = handle();
    refresh_gauges(registry);
    h.render()
}

async fn respond(req: Request<hyper::body::Incoming>, registry: Arc<Registry>) -> Result<Response<Full<Bytes>>, Infallible> {
    let (status, ctype, body) = match req.uri().path() {
        "/metrics" => (StatusCode::OK, "text/plain; version=0.0.4; charset=utf-8", render(&registry)),
        "/health" | "/healthz" => (StatusCode::OK, "text/plain; charset=utf-8", "OK\n".to_string()),
        other => (StatusCode::NOT_FOUND, "text/plain; charset=utf-8", format!("no such path {other:?}; try /metrics\n")),
    };
    Ok(Response::builder()
        .status(status)
        .header("content-type", ctype)
        .body(Full::new(Bytes::from(body)))
        .expect("static headers are valid"))
}

/// Serves `/metrics` (and `/health`) until `shutdown` flips to true.
pub async fn serve(listener: TcpListener, registry: Arc<Registry>, mut shutdown: watch::Receiver<bool>) {
    handle();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                let registry = registry.clone();
                tokio::spawn(async move {
                    let svc = hyper::service::service_fn(move |req| respond(req, registry.clone()));
                    if let Err(e) = hyper::server::conn::http1::Builder::new().serve_connection(TokioIo::new(stream), svc).await {
                        tracing::debug!(error = %e, "metrics connection ended with an error");
                    }
                });
            }
            _ = shutdown.changed() => break,
        }
    }
}
