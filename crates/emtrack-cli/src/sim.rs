//! The simulation helpers (emtrack-sim) under the path the streaming modules use.

pub use emtrack_sim::{Noise, demo_pose, demo_trajectory, simulate};
