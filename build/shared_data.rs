//! Build script shared by every crate of the workspace (`build = "../build/shared_data.rs"`).
//!
//! Sets `cfg(shared_data)` when the public data folder `../shared/data` (beside the workspace)
//! exists, so that data-driven tests are marked
//! `#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]`: the test runner then lists
//! them as *ignored* where the data is absent instead of passing silently, and runs them (and
//! fails on a missing file) where it is present.
use std::path::Path;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(shared_data)");
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default();
    let data = Path::new(&manifest).join("../../shared/data");
    println!("cargo::rerun-if-changed={}", data.display());
    if data.is_dir() {
        println!("cargo::rustc-cfg=shared_data");
    }
}
