//! One module per `simworker` subcommand: an `Args` (clap) and a `run(args)`.

pub mod bench_sim;
pub mod render;
pub mod train;
