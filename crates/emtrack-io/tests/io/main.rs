//! The integration tests of this crate in one test binary (one link instead of one per
//! file: a shorter `cargo test` build). Run one file's tests with
//! `cargo test --test io <module>::`.

mod fuzz_coils;
mod fuzz_parsers;
mod fuzz_wav;
mod sequence;
mod tracker_config;
