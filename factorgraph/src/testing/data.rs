//! Where tests and benchmarks find their data.
//!
//! - [`bundled_data`]: the small files committed under `data/` in the workspace (always there).
//! - [`shared_data`]: the public datasets in `../shared/data` beside the workspace (BAL problems,
//!   g2o pose graphs, EuRoC excerpts), which a checkout may not have.
//!
//! Tests that need the shared data are marked so that the runner reports them as *ignored*
//! when it is absent, and fail loudly when it is present but a file is missing:
//!
//! ```ignore
//! #[test]
//! #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
//! fn solves_a_real_problem() {
//!     let path = factorgraph::testing::shared_data("bal/problem-21-11315-pre.txt");
//!     // …
//! }
//! ```
//!
//! `cfg(shared_data)` is set by the workspace's build script (`build/shared_data.rs`) of every
//! crate when `../shared/data` exists.

use std::path::{Path, PathBuf};

/// The workspace root (the folder holding the workspace `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The root of the shared public datasets: `../shared/data` beside the workspace.
pub fn shared_data_root() -> PathBuf {
    workspace_root().join("../shared/data")
}

/// Whether the shared public datasets are present on this machine.
pub fn shared_data_available() -> bool {
    shared_data_root().is_dir()
}

/// The path of `relative` under the shared datasets (`../shared/data/<relative>`).
///
/// # Panics
/// When the shared data folder exists but the file does not: a data-driven test must not pass
/// silently on a machine that has the data. Call it only from tests marked
/// `#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]`.
pub fn shared_data(relative: &str) -> PathBuf {
    let path = shared_data_root().join(relative);
    if !path.exists() {
        panic!(
            "test data {} is missing (the shared data folder {} {})",
            path.display(),
            shared_data_root().display(),
            if shared_data_available() {
                "exists, so this is an error"
            } else {
                "is absent: mark the test #[cfg_attr(not(shared_data), ignore)]"
            }
        );
    }
    path
}

/// The path of `relative` under the workspace's committed `data/` folder.
///
/// # Panics
/// When the file does not exist (the bundled data is part of the repository).
pub fn bundled_data(relative: &str) -> PathBuf {
    let path = workspace_root().join("data").join(relative);
    if !path.exists() {
        panic!("bundled data file {} is missing", path.display());
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_data_is_found() {
        assert!(bundled_data("SOURCES.md").is_file());
    }

    #[test]
    fn shared_data_flag_matches_the_folder() {
        assert_eq!(cfg!(shared_data), shared_data_available());
    }
}
