//! # hiball_eval — probes, figure printers and benchmarks
//!
//! The evaluation layer, on top of everything (it uses the `hiball` facade, the simulator as the
//! scorer included); nothing depends on it. Its programs are `examples/` (probes and figure
//! printers, `cargo run --release -p hiball-eval --example NAME`), `benches/` (criterion,
//! `cargo bench -p hiball-eval --bench NAME`) and the ignored figure tests in `tests/`
//! (`cargo test --release -p hiball-eval --test NAME -- --ignored --nocapture`). The library
//! itself holds only the set-ups the benchmarks share ([`setups`]) and what the real-time probes
//! share ([`realtime`]).

pub mod realtime;
pub mod setups;
