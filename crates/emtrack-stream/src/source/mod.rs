//! Where signals come from: matrix files and standard input, raw captures (files,
//! standard input, memory; read on their own thread for streaming), and the built-in
//! demo trajectory, and recordings replayed ([`replay`]).

pub mod capture;
pub mod capture_thread;
pub mod demo;
pub mod matrices;
pub mod replay;
pub mod tools_demo;
