//! On-disk curriculum state: one file per curriculum, replaced atomically.
//!
//! A snapshot is written to `<name>.cl4ad.tmp`, fsynced, renamed over
//! `<name>.cl4ad`, and the directory is fsynced, so a crash leaves either the old
//! or the new snapshot, never a torn one. The file is a magic header, a format
//! version, and the postcard encoding of [`PersistedCurriculum`].
//!
//! Snapshots are periodic (see `ServerConfig::snapshot_interval_secs`) and final at
//! graceful shutdown: a crash loses at most one interval of reports. Workers hold
//! summaries only until acknowledged, so those are not re-sent; this is the known
//! gap a write-ahead log would close.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::engine::EngineSnapshot;

const MAGIC: &[u8; 8] = b"CL4ADv1\n";

/// Ingestion counters kept with the state so they survive restarts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    pub applied: u64,
    pub duplicated: u64,
    pub rejected: u64,
}

/// Everything about one curriculum that must survive a restart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PersistedCurriculum {
    pub name: String,
    pub engine: EngineSnapshot,
    /// Highest applied seq per worker_id (exactly-once in effect across restarts).
    pub high_water: BTreeMap<String, u64>,
    pub counters: Counters,
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a cl4ad snapshot (bad magic header)")]
    BadMagic { path: PathBuf },
    #[error("{path}: corrupt snapshot: {source}")]
    Decode { path: PathBuf, source: postcard::Error },
}

#[derive(Clone, Debug)]
pub struct Store {
    dir: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io { path: path.to_path_buf(), source }
}

impl Store {
    pub fn open(dir: impl Into<PathBuf>) -> Result<Store, StoreError> {
        let dir = dir.into();
        fs::create_dir_all(&dir).map_err(io(&dir))?;
        Ok(Store { dir })
    }

    fn path_of(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.cl4ad"))
    }

    pub fn save(&self, c: &PersistedCurriculum) -> Result<(), StoreError> {
        let path = self.path_of(&c.name);
        let tmp = self.dir.join(format!("{}.cl4ad.tmp", c.name));
        let body = postcard::to_stdvec(c).expect("snapshot types serialise");
        {
            let mut f = File::create(&tmp).map_err(io(&tmp))?;
            f.write_all(MAGIC).map_err(io(&tmp))?;
            f.write_all(&body).map_err(io(&tmp))?;
            f.sync_all().map_err(io(&tmp))?;
        }
        fs::rename(&tmp, &path).map_err(io(&path))?;
        File::open(&self.dir).and_then(|d| d.sync_all()).map_err(io(&self.dir))?;
        Ok(())
    }

    pub fn delete(&self, name: &str) -> Result<(), StoreError> {
        let path = self.path_of(name);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(StoreError::Io { path, source: e }),
        }
    }

    /// Every snapshot in the directory, by name. Leftover `.tmp` files (a crash
    /// mid-write) are ignored: the previous snapshot is intact.
    pub fn load_all(&self) -> Result<Vec<PersistedCurriculum>, StoreError> {
        let mut out = Vec::new();
        let mut paths: Vec<PathBuf> = fs::read_dir(&self.dir)
            .map_err(io(&self.dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "cl4ad"))
            .collect();
        paths.sort();
        for path in paths {
            let bytes = fs::read(&path).map_err(io(&path))?;
            let body = bytes.strip_prefix(MAGIC.as_slice()).ok_or_else(|| StoreError::BadMagic { path: path.clone() })?;
            let c: PersistedCurriculum =
                postcard::from_bytes(body).map_err(|source| StoreError::Decode { path: path.clone(), source })?;
            out.push(c);
        }
        Ok(out)
    }
}
