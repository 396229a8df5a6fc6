//! `bal_scaling` end to end on tiny sizes, with a stand-in for the Ceres peer (a script that
//! prints a `bal_ceres`-shaped JSON line), so that the peer columns, files and plots are checked
//! without Ceres installed.
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::os::unix::fs::PermissionsExt;
use std::process::Command;

#[test]
fn sweep_with_a_peer_writes_both_columns_and_plots() {
    let dir = std::env::temp_dir().join(format!("bal_scaling_test_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let peer = dir.join("fake_ceres.sh");
    // The problem file must exist when the peer runs; the peer reports 3 iterations plus
    // Ceres' iteration 0.
    std::fs::write(
        &peer,
        "#!/bin/sh\ntest -s \"$1\" || exit 3\necho '{\"iterations\":4,\"total_time_s\":0.5,\"minimizer_time_s\":0.3,\"final_cost\":1.5,\"peak_memory_mb\":12.0,\"termination\":\"NO_CONVERGENCE\"}'\n",
    )
    .unwrap();
    std::fs::set_permissions(&peer, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bal_scaling"))
        .args([
            "--cameras",
            "4,8",
            "--points-per-camera",
            "20",
            "--max-iterations",
            "2",
        ])
        .args(["--threads", "1", "--out-dir"])
        .arg(&dir)
        .arg("--ceres")
        .arg(&peer)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("bal_scaling.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(lines[0].ends_with("ceres_peak_memory_mb,ceres_termination"));
    for line in &lines[1..] {
        // 3 iterations (iteration 0 not counted), 0.3 s / 3 per iteration.
        let peer: Vec<&str> = line.split(',').rev().take(6).collect();
        let number = |k: usize| peer[k].parse::<f64>().unwrap();
        assert_eq!(peer[0], "NO_CONVERGENCE", "{line}");
        assert_eq!(number(1), 12.0, "{line}");
        assert_eq!(number(3), 0.5, "{line}");
        assert!((number(4) - 0.1).abs() < 1e-12, "{line}");
        assert_eq!(number(5), 3.0, "{line}");
    }
    for plot in ["bal_scaling.svg", "bal_scaling_memory.svg"] {
        let svg = std::fs::read_to_string(dir.join(plot)).unwrap();
        assert!(svg.contains("Ceres") && svg.contains("ours"), "{plot}");
    }
    // The generated problem files are removed after the peer ran.
    assert!(!dir.join("synthetic-4.bal").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
