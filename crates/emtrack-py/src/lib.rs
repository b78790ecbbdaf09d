//! # emtrack-py
//!
//! The Python package `emtrack` (`import emtrack`): emtrack's solver, models, signal
//! chain, calibrations and file formats on numpy arrays (docs/reference.md §7,
//! docs/design.md "Python").
//!
//! Two layers:
//! * always built, tested by `cargo test` without Python: the batch layer ([`batch`],
//!   [`columns`]) that solves `N` signal matrices into one flat array per field, in
//!   parallel, with the same records as `emtrack solve`;
//! * with the `python` feature (maturin turns it on, `pyproject.toml`): the PyO3
//!   module `emtrack._emtrack` over it, wrapped by the pure-Python package in
//!   `python/emtrack` (argument checks, the result class, type hints).
#![warn(missing_docs)]

pub mod batch;
pub mod columns;

#[cfg(feature = "python")]
mod py;
