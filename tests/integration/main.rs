//! Workspace integration tests: every test starts a real server in-process on
//! 127.0.0.1:0 and talks to it over real gRPC / HTTP sockets.
//!
//! Modules:
//! - `lifecycle`: create / get / list / delete, if_not_exists, health.
//! - `errors`: every error a user can hit, with the field named, nothing lost.
//! - `episodes`: de-duplication, concurrent clients, scores driving sampling.
//! - `reporter`: the client's batching, reconnect and re-send.
//! - `metrics`: a Prometheus scrape whose gauges and counters move.
//! - `persistence`: state survives a restart on the same data_dir.

mod episodes;
mod errors;
mod lifecycle;
mod metrics;
mod persistence;
mod reporter;
