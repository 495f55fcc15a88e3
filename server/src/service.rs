//! The tonic implementation of `cl4ad.v1.Curriculum`. Each handler converts at the
//! boundary (`convert`), delegates to the [`Registry`], and records metrics;
//! `tonic::Status` is produced only by [`status`].

use std::collections::{BTreeSet, HashMap};
use std::sync::Arc;
use std::time::Instant;

use cl4ad_proto::pb;
use metrics::{counter, histogram};
use tonic::{Request, Response, Status, Streaming};

use crate::convert;
use crate::metrics::{EPISODES_APPLIED, EPISODES_DUPLICATED, EPISODES_REJECTED, SAMPLE_LATENCY};
use crate::registry::{Curriculum, Registry, ReportOutcome, ServiceError};

/// Rejections listed in one ReportEpisodesResponse; the count covers all.
const MAX_LISTED_REJECTIONS: usize = 100;

/// The single mapping from domain errors to gRPC status codes.
pub fn status(e: ServiceError) -> Status {
    match &e {
        ServiceError::InvalidArgument { .. } => Status::invalid_argument(e.to_string()),
        ServiceError::NotFound(_) => Status::not_found(e.to_string()),
        ServiceError::AlreadyExists(_) => Status::already_exists(e.to_string()),
        ServiceError::Store(_) => Status::internal(e.to_string()),
    }
}

fn code_name(e: &ServiceError) -> &'static str {
    match e {
        ServiceError::InvalidArgument { .. } => "INVALID_ARGUMENT",
        ServiceError::NotFound(_) => "NOT_FOUND",
        ServiceError::AlreadyExists(_) => "ALREADY_EXISTS",
        ServiceError::Store(_) => "INTERNAL",
    }
}

#[derive(Clone, Debug)]
pub struct CurriculumService {
    registry: Arc<Registry>,
}

impl CurriculumService {
    pub fn new(registry: Arc<Registry>) -> Self {
        CurriculumService { registry }
    }
}

#[tonic::async_trait]
impl pb::curriculum_server::Curriculum for CurriculumService {
    async fn create_curriculum(
        &self,
        request: Request<pb::CreateCurriculumRequest>,
    ) -> Result<Response<pb::CurriculumInfo>, Status> {
        let r = request.into_inner();
        let config = convert::config_from_pb(r.config).map_err(status)?;
        let attributes = convert::attributes_from_pb(r.attributes);
        let c = self
            .registry
            .create(&r.name, r.num_scenarios, config, attributes, r.if_not_exists)
            .map_err(status)?;
        let info = convert::info_to_pb(&c.name, &c.lock());
        tracing::info!(curriculum = %c.name, n = info.num_scenarios, "curriculum ready");
        Ok(Response::new(info))
    }

    async fn get_curriculum(&self, request: Request<pb::GetCurriculumRequest>) -> Result<Response<pb::CurriculumInfo>, Status> {
        let c = self.registry.get(&request.into_inner().name).map_err(status)?;
        Ok(Response::new(convert::info_to_pb(&c.name, &c.lock())))
    }

    async fn list_curricula(
        &self,
        _request: Request<pb::ListCurriculaRequest>,
    ) -> Result<Response<pb::ListCurriculaResponse>, Status> {
        let curricula = self.registry.list().iter().map(|c| convert::info_to_pb(&c.name, &c.lock())).collect();
        Ok(Response::new(pb::ListCurriculaResponse { curricula }))
    }

    async fn delete_curriculum(
        &self,
        request: Request<pb::DeleteCurriculumRequest>,
    ) -> Result<Response<pb::DeleteCurriculumResponse>, Status> {
        let name = request.into_inner().name;
        self.registry.delete(&name).map_err(status)?;
        tracing::info!(curriculum = %name, "curriculum deleted");
        Ok(Response::new(pb::DeleteCurriculumResponse {}))
    }

    async fn sample_scenarios(
        &self,
        request: Request<pb::SampleScenariosRequest>,
    ) -> Result<Response<pb::SampleScenariosResponse>, Status> {
        let r = request.into_inner();
        let start = Instant::now();
        let sample = self.registry.sample(&r.curriculum, r.count).map_err(status)?;
        histogram!(SAMPLE_LATENCY, "curriculum" => r.curriculum.clone()).record(start.elapsed().as_secs_f64());
        tracing::debug!(curriculum = %r.curriculum, worker = %r.worker_id, count = r.count, iteration = sample.iteration, "sampled");
        Ok(Response::new(pb::SampleScenariosResponse {
            scenario_ids: sample.scenario_ids,
            sampling_iteration: sample.iteration,
            replayed: sample.replayed,
        }))
    }

    async fn report_episodes(
        &self,
        request: Request<Streaming<pb::EpisodeSummary>>,
    ) -> Result<Response<pb::ReportEpisodesResponse>, Status> {
        let mut stream = request.into_inner();
        let mut resp = pb::ReportEpisodesResponse::default();
        let mut handles: HashMap<String, Arc<Curriculum>> = HashMap::new();
        let mut seen_workers: BTreeSet<(String, String)> = BTreeSet::new();
        let mut per_curriculum: HashMap<String, [u64; 3]> = HashMap::new();
        // Every summary is applied as it arrives; if the stream breaks, what was
        // applied stays applied and the client's re-send is de-duplicated.
        let result = loop {
            let summary = match stream.message().await {
                Ok(Some(s)) => s,
                Ok(None) => break Ok(()),
                Err(e) => break Err(e),
            };
            let handle = match handles.get(&summary.curriculum) {
                Some(h) => Ok(h.clone()),
                None => self.registry.get(&summary.curriculum).inspect(|h| {
                    handles.insert(summary.curriculum.clone(), h.clone());
                }),
            };
            let outcome = match handle {
                Ok(c) => {
                    seen_workers.insert((summary.curriculum.clone(), summary.worker_id.clone()));
                    Registry::report(
                    &c,
                    &summary.worker_id,
                    summary.seq,
                    summary.sampling_iteration,
                    &convert::episode_view(&summary),
                    )
                }
                Err(e) => ReportOutcome::Rejected(e),
            };
            let slot = per_curriculum.entry(summary.curriculum.clone()).or_default();
            match outcome {
                ReportOutcome::Applied => {
                    resp.applied += 1;
                    slot[0] += 1;
                }
                ReportOutcome::Duplicate => {
                    resp.duplicated += 1;
                    slot[1] += 1;
                }
                ReportOutcome::Rejected(e) => {
                    resp.rejected += 1;
                    slot[2] += 1;
                    tracing::warn!(curriculum = %summary.curriculum, worker = %summary.worker_id, seq = summary.seq, error = %e, "episode summary rejected");
                    if resp.rejections.len() < MAX_LISTED_REJECTIONS {
                        resp.rejections.push(pb::Rejection {
                            worker_id: summary.worker_id.clone(),
                            seq: summary.seq,
                            code: code_name(&e).to_string(),
                            message: e.to_string(),
                        });
                    }
                }
            }
        };
        for (name, [a, d, r]) in per_curriculum {
            // Unknown curricula are not given a label of their own.
            if !handles.contains_key(&name) {
                continue;
            }
            counter!(EPISODES_APPLIED, "curriculum" => name.clone()).increment(a);
            counter!(EPISODES_DUPLICATED, "curriculum" => name.clone()).increment(d);
            counter!(EPISODES_REJECTED, "curriculum" => name).increment(r);
        }
        result?;
        // The server's own high-water mark for every worker in this stream (also
        // those whose summaries were all duplicates), so a re-sending client
        // learns where the server stands.
        for (curriculum, worker_id) in seen_workers {
            let hw = handles[&curriculum].lock().high_water.get(&worker_id).copied();
            if let Some(seq) = hw {
                resp.high_water.push(pb::WorkerHighWater { curriculum, worker_id, seq });
            }
        }
        Ok(Response::new(resp))
    }

    async fn get_buffer_state(&self, request: Request<pb::GetBufferStateRequest>) -> Result<Response<pb::BufferState>, Status> {
        let r = request.into_inner();
        if r.top_k > 10_000 {
            return Err(status(ServiceError::InvalidArgument {
                field: "top_k".into(),
                message: format!("{} is outside [0, 10000]", r.top_k),
            }));
        }
        let view = self.registry.view(&r.curriculum, r.top_k as usize, r.include_distribution).map_err(status)?;
        Ok(Response::new(convert::buffer_state_to_pb(&r.curriculum, view)))
    }
}
