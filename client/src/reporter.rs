//! The worker-side summary pipeline: batching, retries, idempotent re-send.
//!
//! `report()` is synchronous and never blocks (the simulator loop calls it); it
//! stamps `worker_id` and the next `seq` and hands the summary to a background
//! task over an unbounded channel. The task keeps every summary until the server
//! acknowledges the stream that carried it. A failed stream is retried with
//! exponential backoff; because the server de-duplicates on (worker_id, seq), a
//! stream that failed half-way can simply be sent again.
//!
//! Memory is bounded by `max_buffered`: a server that stays away for very long
//! makes the oldest unacknowledged summaries drop (counted in `dropped`), so a
//! worker keeps training instead of growing without bound.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;

use crate::{pb, CurriculumClient};

#[derive(Clone, Debug)]
pub struct ReporterConfig {
    /// Server URL, e.g. `http://127.0.0.1:50051`.
    pub endpoint: String,
    /// Stamped on every summary; one reporter per worker_id.
    pub worker_id: String,
    /// Summaries per ReportEpisodes stream, at most. Default 512.
    pub batch_size: usize,
    /// Longest a summary waits for a batch to fill. Default 250 ms.
    pub flush_interval: Duration,
    /// Unacknowledged summaries kept at most; the oldest drop beyond. Default 1,000,000.
    pub max_buffered: usize,
    /// First retry delay; doubles up to `max_backoff`. Default 100 ms.
    pub initial_backoff: Duration,
    /// Default 5 s.
    pub max_backoff: Duration,
    /// seq of the first summary. Default: microseconds since the Unix epoch, so a
    /// restarted worker with the same worker_id continues above its old seqs.
    pub first_seq: u64,
    /// How long `shutdown` keeps retrying what is still unacknowledged. Default 10 s.
    pub shutdown_timeout: Duration,
}

impl ReporterConfig {
    pub fn new(endpoint: impl Into<String>, worker_id: impl Into<String>) -> Self {
        let micros = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(1);
        ReporterConfig {
            endpoint: endpoint.into(),
            worker_id: worker_id.into(),
            batch_size: 512,
            flush_interval: Duration::from_millis(250),
            max_buffered: 1_000_000,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
            first_seq: micros,
            shutdown_timeout: Duration::from_secs(10),
        }
    }
}

/// Totals since the reporter started.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReporterStats {
    /// Summaries handed to `report()`.
    pub queued: u64,
    /// Summaries in acknowledged streams.
    pub acknowledged: u64,
    pub applied: u64,
    pub duplicated: u64,
    pub rejected: u64,
    /// Dropped unsent because `max_buffered` was exceeded or shutdown timed out.
    pub dropped: u64,
    /// Streams that failed and were retried.
    pub retries: u64,
    /// Queued and not yet acknowledged (or dropped).
    pub pending: u64,
    /// The last error seen (transport or rejection), for logs and progress bars.
    pub last_error: Option<String>,
}

#[derive(Default)]
struct Shared {
    queued: AtomicU64,
    acknowledged: AtomicU64,
    applied: AtomicU64,
    duplicated: AtomicU64,
    rejected: AtomicU64,
    dropped: AtomicU64,
    retries: AtomicU64,
    last_error: Mutex<Option<String>>,
}

impl Shared {
    fn snapshot(&self) -> ReporterStats {
        let queued = self.queued.load(Ordering::Relaxed);
        let acknowledged = self.acknowledged.load(Ordering::Relaxed);
        let dropped = self.dropped.load(Ordering::Relaxed);
        ReporterStats {
            queued,
            acknowledged,
            applied: self.applied.load(Ordering::Relaxed),
            duplicated: self.duplicated.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            dropped,
            retries: self.retries.load(Ordering::Relaxed),
            pending: queued.saturating_sub(acknowledged + dropped),
            last_error: self.last_error.lock().unwrap_or_else(|p| p.into_inner()).clone(),
        }
    }

    fn set_error(&self, e: String) {
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
    }
}

enum Msg {
    Summary(Box<pb::EpisodeSummary>),
    Flush(oneshot::Sender<()>),
}

pub struct Reporter {
    tx: mpsc::UnboundedSender<Msg>,
    next_seq: AtomicU64,
    worker_id: String,
    shared: Arc<Shared>,
    task: JoinHandle<()>,
}

impl Reporter {
    /// Starts the background task on the current Tokio runtime (call inside one,
    /// e.g. under `Runtime::enter`). Connecting is lazy: a server that is not up
    /// yet is retried like one that went away.
    pub fn spawn(config: ReporterConfig) -> Reporter {
        let (tx, rx) = mpsc::unbounded_channel();
        let shared = Arc::new(Shared::default());
        let next_seq = AtomicU64::new(config.first_seq);
        let worker_id = config.worker_id.clone();
        let task = tokio::spawn(run(config, rx, shared.clone()));
        Reporter { tx, next_seq, worker_id, shared, task }
    }

    /// Queues one summary; sets its `worker_id` and `seq`. Never blocks.
    pub fn report(&self, mut summary: pb::EpisodeSummary) {
        summary.worker_id.clone_from(&self.worker_id);
        summary.seq = self.next_seq.fetch_add(1, Ordering::Relaxed);
        self.shared.queued.fetch_add(1, Ordering::Relaxed);
        if self.tx.send(Msg::Summary(Box::new(summary))).is_err() {
            // The task only ends after shutdown(); count rather than panic.
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn stats(&self) -> ReporterStats {
        self.shared.snapshot()
    }

    /// Resolves once everything queued before the call has been acknowledged (it
    /// waits through outages; combine with a timeout if that matters).
    pub async fn flush(&self) {
        let (ack, done) = oneshot::channel();
        if self.tx.send(Msg::Flush(ack)).is_ok() {
            done.await.ok();
        }
    }

    /// Sends what is still queued (retrying up to `shutdown_timeout`) and stops.
    pub async fn shutdown(self) -> ReporterStats {
        drop(self.tx);
        self.task.await.ok();
        self.shared.snapshot()
    }
}

fn jitter(d: Duration) -> Duration {
    use std::hash::{BuildHasher, Hasher};
    let r = std::collections::hash_map::RandomState::new().build_hasher().finish();
    // ±20 %, so many workers that lost one server do not retry in lockstep.
    let f = 0.8 + 0.4 * (r % 1000) as f64 / 1000.0;
    d.mul_f64(f)
}

/// The task's queue: unacknowledged summaries, oldest first, and flush waiters.
struct Queue {
    unacked: VecDeque<pb::EpisodeSummary>,
    /// (summaries received when flush was called, waiter)
    flush_waiters: Vec<(u64, oneshot::Sender<()>)>,
    /// Summaries received from the channel so far.
    received: u64,
    /// Summaries acknowledged or dropped so far; they leave `unacked` in order.
    released: u64,
    max_buffered: usize,
}

impl Queue {
    fn accept(&mut self, m: Msg, shared: &Shared) {
        match m {
            Msg::Summary(s) => {
                self.received += 1;
                self.unacked.push_back(*s);
                if self.unacked.len() > self.max_buffered {
                    self.unacked.pop_front();
                    self.released += 1;
                    shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Msg::Flush(w) => self.flush_waiters.push((self.received, w)),
        }
    }

    fn release(&mut self, n: usize) {
        self.unacked.drain(..n);
        self.released += n as u64;
        // Dropping a waiter's sender wakes its `flush()`.
        let released = self.released;
        self.flush_waiters.retain(|(upto, _)| *upto > released);
    }
}

async fn run(config: ReporterConfig, mut rx: mpsc::UnboundedReceiver<Msg>, shared: Arc<Shared>) {
    let mut q = Queue {
        unacked: VecDeque::new(),
        flush_waiters: Vec::new(),
        received: 0,
        released: 0,
        max_buffered: config.max_buffered,
    };
    let mut backoff = config.initial_backoff;
    let mut closed = false;
    let mut shutdown_deadline: Option<tokio::time::Instant> = None;
    let client = match CurriculumClient::connect_lazy(&config.endpoint) {
        Ok(c) => Some(c),
        Err(e) => {
            tracing::error!(error = %e, "reporter cannot use its endpoint; summaries will be dropped");
            shared.set_error(e.to_string());
            None
        }
    };
    loop {
        // 1. Collect: when idle, wait for the next message; then fill the batch
        //    until it is full, a flush is requested, or the interval elapses.
        if !closed {
            if q.unacked.is_empty() && q.flush_waiters.is_empty() {
                match rx.recv().await {
                    Some(m) => q.accept(m, &shared),
                    None => closed = true,
                }
            }
            let deadline = tokio::time::Instant::now() + config.flush_interval;
            while !closed && q.unacked.len() < config.batch_size && q.flush_waiters.is_empty() {
                match tokio::time::timeout_at(deadline, rx.recv()).await {
                    Ok(Some(m)) => q.accept(m, &shared),
                    Ok(None) => closed = true,
                    Err(_) => break,
                }
            }
            // Take everything else already queued, so that during an outage the
            // channel stays empty and `max_buffered` is what bounds memory.
            while !closed {
                match rx.try_recv() {
                    Ok(m) => q.accept(m, &shared),
                    Err(mpsc::error::TryRecvError::Empty) => break,
                    Err(mpsc::error::TryRecvError::Disconnected) => closed = true,
                }
            }
        }
        if closed && shutdown_deadline.is_none() {
            shutdown_deadline = Some(tokio::time::Instant::now() + config.shutdown_timeout);
        }

        // 2. Send the oldest batch; on success forget it, on failure back off.
        let n = q.unacked.len().min(config.batch_size);
        if n > 0 {
            let Some(client) = &client else {
                shared.dropped.fetch_add(q.unacked.len() as u64, Ordering::Relaxed);
                q.release(q.unacked.len());
                continue;
            };
            let batch: Vec<pb::EpisodeSummary> = q.unacked.iter().take(n).cloned().collect();
            match client.report_episodes(batch).await {
                Ok(resp) => {
                    backoff = config.initial_backoff;
                    shared.acknowledged.fetch_add(n as u64, Ordering::Relaxed);
                    shared.applied.fetch_add(resp.applied, Ordering::Relaxed);
                    shared.duplicated.fetch_add(resp.duplicated, Ordering::Relaxed);
                    shared.rejected.fetch_add(resp.rejected, Ordering::Relaxed);
                    if let Some(r) = resp.rejections.first() {
                        let msg = format!("seq {} rejected ({}): {}", r.seq, r.code, r.message);
                        tracing::warn!(rejected = resp.rejected, first = %msg, "server rejected episode summaries");
                        shared.set_error(msg);
                    }
                    // Counters first: releasing wakes flush() callers, who read them.
                    q.release(n);
                }
                Err(e) => {
                    shared.retries.fetch_add(1, Ordering::Relaxed);
                    shared.set_error(e.to_string());
                    if shutdown_deadline.is_some_and(|d| tokio::time::Instant::now() >= d) {
                        let left = q.unacked.len();
                        tracing::error!(left, error = %e, "shutdown timeout: dropping unacknowledged episode summaries");
                        shared.dropped.fetch_add(left as u64, Ordering::Relaxed);
                        q.release(left);
                    } else {
                        tracing::warn!(error = %e, pending = q.unacked.len(), retry_in = ?backoff, "reporting episodes failed; will retry");
                        tokio::time::sleep(jitter(backoff)).await;
                        backoff = (backoff * 2).min(config.max_backoff);
                    }
                }
            }
        } else {
            q.release(0);
        }
        if closed && q.unacked.is_empty() {
            break;
        }
    }
}
