//! Shared helpers of the command-line runners, examples and benches.
#![warn(missing_docs)]

pub mod demos;
