//! The named curricula a server holds, and the per-curriculum bookkeeping around
//! the pure engine: (worker_id, seq) de-duplication, ingestion counters and
//! persistence.
//!
//! Each curriculum sits behind its own `std::sync::Mutex`: different curricula
//! never contend, and no lock is held across an `.await` (every critical section
//! is a few engine calls), so a Tokio mutex would only add overhead.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use dashmap::DashMap;

use crate::engine::{
    CurriculumConfig, Engine, EngineError, EpisodeView, Sample, ScenarioAttributes, BufferView,
};
use crate::store::{Counters, PersistedCurriculum, Store, StoreError};

/// Errors a caller can act on; mapped to gRPC status codes in `service::status`.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("{field}: {message}")]
    InvalidArgument { field: String, message: String },
    #[error("curriculum {0:?} not found")]
    NotFound(String),
    #[error("curriculum {0:?} already exists with a different size or config")]
    AlreadyExists(String),
    #[error("persisting curriculum state failed: {0}")]
    Store(#[from] StoreError),
}

impl From<EngineError> for ServiceError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::InvalidArgument { field, message } => ServiceError::InvalidArgument { field, message },
        }
    }
}

fn invalid(field: &str, message: impl Into<String>) -> ServiceError {
    ServiceError::InvalidArgument { field: field.to_string(), message: message.into() }
}

/// State of one curriculum besides its engine.
#[derive(Debug)]
pub struct CurriculumState {
    pub engine: Engine,
    pub high_water: BTreeMap<String, u64>,
    pub counters: Counters,
    /// Changed since the last snapshot.
    pub dirty: bool,
}

#[derive(Debug)]
pub struct Curriculum {
    pub name: String,
    state: Mutex<CurriculumState>,
}

impl Curriculum {
    pub fn lock(&self) -> MutexGuard<'_, CurriculumState> {
        // A panic while holding the lock would leave a half-applied engine call;
        // engine methods validate before mutating, so the state is still coherent.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn persisted(&self) -> PersistedCurriculum {
        let s = self.lock();
        PersistedCurriculum {
            name: self.name.clone(),
            engine: s.engine.snapshot(),
            high_water: s.high_water.clone(),
            counters: s.counters,
        }
    }
}

/// What happened to one reported summary.
#[derive(Debug)]
pub enum ReportOutcome {
    Applied,
    Duplicate,
    Rejected(ServiceError),
}

/// Curriculum names: 1–128 of `[A-Za-z0-9_.-]` (they are file names on disk and
/// Prometheus label values).
pub fn validate_name(field: &str, name: &str) -> Result<(), ServiceError> {
    if name.is_empty() || name.len() > 128 {
        return Err(invalid(field, format!("{name:?} must be 1 to 128 characters")));
    }
    if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-'))) {
        return Err(invalid(field, format!("{name:?} contains {c:?}; allowed: A-Z a-z 0-9 _ . -")));
    }
    if name.starts_with('.') {
        return Err(invalid(field, format!("{name:?} must not start with '.'")));
    }
    Ok(())
}

#[derive(Debug, Default)]
pub struct Registry {
    curricula: DashMap<String, Arc<Curriculum>>,
    store: Option<Store>,
}

impl Registry {
    /// A registry backed by `store` (if any), with every curriculum it holds loaded.
    pub fn open(store: Option<Store>) -> Result<Registry, ServiceError> {
        let reg = Registry { curricula: DashMap::new(), store };
        if let Some(store) = &reg.store {
            for p in store.load_all()? {
                let engine = Engine::restore(p.engine)?;
                tracing::info!(curriculum = %p.name, n = engine.num_scenarios(), iteration = engine.iteration(), "restored");
                let state = CurriculumState { engine, high_water: p.high_water, counters: p.counters, dirty: false };
                reg.curricula.insert(p.name.clone(), Arc::new(Curriculum { name: p.name, state: Mutex::new(state) }));
            }
        }
        Ok(reg)
    }

    pub fn get(&self, name: &str) -> Result<Arc<Curriculum>, ServiceError> {
        self.curricula.get(name).map(|c| c.clone()).ok_or_else(|| ServiceError::NotFound(name.to_string()))
    }

    /// Creates a curriculum; with `if_not_exists`, an existing one with the same N,
    /// config and attributes is returned instead of an error.
    pub fn create(
        &self,
        name: &str,
        n: u32,
        config: CurriculumConfig,
        attributes: Option<Vec<ScenarioAttributes>>,
        if_not_exists: bool,
    ) -> Result<Arc<Curriculum>, ServiceError> {
        validate_name("name", name)?;
        let engine = Engine::new(n, config, attributes)?;
        match self.curricula.entry(name.to_string()) {
            dashmap::Entry::Occupied(existing) => {
                let c = existing.get().clone();
                let same = {
                    let s = c.lock();
                    s.engine.num_scenarios() == n
                        && s.engine.config() == engine.config()
                        && s.engine.attributes() == engine.attributes()
                };
                if if_not_exists && same {
                    Ok(c)
                } else {
                    Err(ServiceError::AlreadyExists(name.to_string()))
                }
            }
            dashmap::Entry::Vacant(slot) => {
                let state = CurriculumState { engine, high_water: BTreeMap::new(), counters: Counters::default(), dirty: true };
                let c = Arc::new(Curriculum { name: name.to_string(), state: Mutex::new(state) });
                slot.insert(c.clone());
                // A failed first snapshot is logged and left dirty: the periodic
                // snapshot retries it, and the curriculum is usable meanwhile.
                self.persist(&c).ok();
                Ok(c)
            }
        }
    }

    pub fn delete(&self, name: &str) -> Result<(), ServiceError> {
        self.curricula.remove(name).ok_or_else(|| ServiceError::NotFound(name.to_string()))?;
        if let Some(store) = &self.store {
            store.delete(name)?;
        }
        Ok(())
    }

    /// All curricula, by name.
    pub fn list(&self) -> Vec<Arc<Curriculum>> {
        let mut v: Vec<Arc<Curriculum>> = self.curricula.iter().map(|e| e.value().clone()).collect();
        v.sort_by(|a, b| a.name.cmp(&b.name));
        v
    }

    pub fn sample(&self, name: &str, count: u32) -> Result<Sample, ServiceError> {
        let c = self.get(name)?;
        let mut out = Sample::default();
        let mut s = c.lock();
        s.engine.sample(count, &mut out)?;
        s.dirty = true;
        Ok(out)
    }

    /// Applies one summary to `c` unless its (worker_id, seq) was applied already.
    /// A rejected summary changes nothing but the rejected counter.
    pub fn report(c: &Curriculum, worker_id: &str, seq: u64, sampling_iteration: u64, ep: &EpisodeView<'_>) -> ReportOutcome {
        let mut s = c.lock();
        if s.high_water.get(worker_id).is_some_and(|&hw| seq <= hw) {
            s.counters.duplicated += 1;
            return ReportOutcome::Duplicate;
        }
        let checked = if worker_id.is_empty() {
            Err(invalid("worker_id", "must not be empty"))
        } else if sampling_iteration > s.engine.iteration() {
            Err(invalid(
                "sampling_iteration",
                format!("{sampling_iteration} is ahead of the curriculum's {} sampling iterations", s.engine.iteration()),
            ))
        } else {
            s.engine.report(ep).map_err(ServiceError::from)
        };
        match checked {
            Ok(()) => {
                s.high_water.insert(worker_id.to_string(), seq);
                s.counters.applied += 1;
                s.dirty = true;
                ReportOutcome::Applied
            }
            Err(e) => {
                s.counters.rejected += 1;
                s.dirty = true;
                ReportOutcome::Rejected(e)
            }
        }
    }

    pub fn view(&self, name: &str, top_k: usize, include_distribution: bool) -> Result<BufferView, ServiceError> {
        let c = self.get(name)?;
        let s = c.lock();
        Ok(s.engine.view(top_k, include_distribution))
    }

    /// Writes one curriculum's snapshot if a store is configured.
    fn persist(&self, c: &Curriculum) -> Result<(), ServiceError> {
        let Some(store) = &self.store else {
            return Ok(());
        };
        // Clear dirty before copying: a report racing in after the copy marks it
        // dirty again and is caught by the next snapshot.
        c.lock().dirty = false;
        let p = c.persisted();
        if let Err(e) = store.save(&p) {
            c.lock().dirty = true;
            tracing::error!(curriculum = %c.name, error = %e, "snapshot failed");
            return Err(e.into());
        }
        Ok(())
    }

    /// Snapshots every curriculum changed since its last snapshot; returns how many.
    pub fn persist_dirty(&self) -> usize {
        if self.store.is_none() {
            return 0;
        }
        let mut saved = 0;
        for c in self.list() {
            if c.lock().dirty && self.persist(&c).is_ok() {
                saved += 1;
            }
        }
        saved
    }
}
