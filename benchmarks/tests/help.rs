//! Every runner's `--help` starts with what that runner does, not with the crate's description.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn first_line_of_help(exe: &str) -> String {
    let out = Command::new(exe)
        .arg("--help")
        .output()
        .expect("runner starts");
    assert!(out.status.success(), "{exe} --help failed");
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .next()
        .unwrap_or_default()
        .to_string()
}

#[test]
fn each_runner_describes_itself() {
    let crate_description = env!("CARGO_PKG_DESCRIPTION");
    let runners = [
        (env!("CARGO_BIN_EXE_bal"), "BAL"),
        (env!("CARGO_BIN_EXE_bal_generate"), "synthetic BAL"),
        (env!("CARGO_BIN_EXE_bal_scaling"), "synthetic BAL"),
        (env!("CARGO_BIN_EXE_pose-graph"), "pose graph"),
        (env!("CARGO_BIN_EXE_calibrate"), "camera"),
        (env!("CARGO_BIN_EXE_traj-eval"), "trajectory"),
    ];
    for (exe, topic) in runners {
        let line = first_line_of_help(exe);
        assert_ne!(line, crate_description, "{exe}");
        assert!(
            line.to_lowercase().contains(&topic.to_lowercase()),
            "{exe}: first help line {line:?} does not mention {topic:?}"
        );
    }
}
