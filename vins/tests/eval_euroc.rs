//! Real data: the rpg_trajectory_evaluation example estimates on EuRoC against OpenVINS' ground
//! truth reproduce evo 1.38.1's ATE (`evo_ape tum GT EST -a` / `-as`, default association) as
//! listed in `../shared/data/vio/REFERENCE.md` §2d.

use vins::eval::{evaluate, read_trajectory, AlignmentMethod, EvaluationOptions};

/// (sequence, ground-truth file, evo SE(3) ATE RMSE (m), evo Sim(3) ATE RMSE (m)) from
/// REFERENCE.md §2d (4 decimals).
const EVO_ATE: [(&str, &str, f64, f64); 6] = [
    ("MH_01", "MH_01_easy", 0.2041, 0.1191),
    ("MH_03", "MH_03_medium", 0.1440, 0.1363),
    ("MH_05", "MH_05_difficult", 0.2073, 0.1802),
    ("V2_01", "V2_01_easy", 0.0848, 0.0837),
    ("V2_02", "V2_02_medium", 0.1025, 0.1011),
    ("V2_03", "V2_03_difficult", 0.6258, 0.5800),
];

fn paths(sequence: &str, ground_truth: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let gt = factorgraph::testing::shared_data(&format!(
        "vio/euroc_groundtruth_openvins/ov_data/euroc_mav/{ground_truth}.txt"
    ));
    let est = factorgraph::testing::shared_data(&format!(
        "vio/rpg_trajectory_evaluation_examples/results/euroc_mono_stereo/laptop/vio_mono/laptop_vio_mono_{sequence}/stamped_traj_estimate.txt"
    ));
    (gt, est)
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn reproduces_every_evo_ate_of_the_reference_table() {
    for (sequence, ground_truth, evo_se3, evo_sim3) in EVO_ATE {
        let (gt_path, est_path) = paths(sequence, ground_truth);
        let reference = read_trajectory(&gt_path, None).unwrap_or_else(|e| panic!("{e}"));
        let estimate = read_trajectory(&est_path, None).unwrap_or_else(|e| panic!("{e}"));
        for (method, evo) in [
            (AlignmentMethod::Se3, evo_se3),
            (AlignmentMethod::Sim3, evo_sim3),
        ] {
            let mut options = EvaluationOptions::default();
            options.alignment.method = method;
            let result =
                evaluate(&reference, &estimate, &options).unwrap_or_else(|e| panic!("{e}"));
            let rmse = result.ate.translation.rmse;
            println!(
                "{sequence} {method}: ATE {rmse:.6} m (evo {evo}), matched {}/{}, scale {:.6}",
                result.association.matched(),
                estimate.len(),
                result.alignment.scale
            );
            // The table has 4 decimals: allow the rounding (5e-5) plus 1e-4.
            assert!(
                (rmse - evo).abs() <= 1e-4,
                "{sequence} {method}: {rmse} vs evo {evo}"
            );
        }
    }
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn association_counts_match_evo() {
    // REFERENCE: 3,638/3,660 poses matched on MH_01 and 1,880/1,905 on V2_03.
    for (sequence, ground_truth, matched, total) in [
        ("MH_01", "MH_01_easy", 3638, 3660),
        ("V2_03", "V2_03_difficult", 1880, 1905),
    ] {
        let (gt_path, est_path) = paths(sequence, ground_truth);
        let reference = read_trajectory(&gt_path, None).unwrap_or_else(|e| panic!("{e}"));
        let estimate = read_trajectory(&est_path, None).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(estimate.len(), total);
        let result = evaluate(&reference, &estimate, &EvaluationOptions::default())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(result.association.matched(), matched, "{sequence}");
    }
}
