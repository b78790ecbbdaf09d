//! The integration tests of this crate in one test binary (one link instead of one per
//! file: a shorter `cargo test` build). Run one file's tests with
//! `cargo test --test core <module>::`.

mod batch;
mod calibration;
mod characterized_speed;
mod coil_fit;
mod coils;
mod degenerate;
mod eigen;
mod field_gradient;
mod filter;
mod pivot;
mod polar;
mod receiver_rule;
mod reference;
mod refine;
mod registration;
mod round_trip;
mod tools;
mod windings;
