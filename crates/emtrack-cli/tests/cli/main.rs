//! The integration tests of this crate in one test binary: one link instead of one
//! per file, which is most of `cargo test`'s build time. Run one file's tests with
//! `cargo test --test cli <module>::`.

#[path = "../common/mod.rs"]
mod common;
mod calibrate;
mod cli;
mod coils;
mod inputs;
mod track;
