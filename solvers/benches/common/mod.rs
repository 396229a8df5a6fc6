//! Code shared by the benches.

pub mod window;
