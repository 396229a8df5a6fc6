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

/// MH_01 against evo 1.38.1 beyond the reference table, computed by hand with
/// `evo_ape tum GT EST ARGS` / `evo_rpe tum GT EST ARGS` (values as printed, 6 decimals), and
/// against rpg_trajectory_evaluation's relative-error formula (its `compute_relative_error`,
/// raw estimate, on evo's associated poses) for the sub-trajectory lengths.
#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn mh01_matches_evo_rpe_and_association_options() {
    use vins::eval::{AssociationOptions, DeltaUnit, RpeOptions, SubTrajectoryOptions};
    let (gt_path, est_path) = paths("MH_01", "MH_01_easy");
    let reference = read_trajectory(&gt_path, None).unwrap_or_else(|e| panic!("{e}"));
    let estimate = read_trajectory(&est_path, None).unwrap_or_else(|e| panic!("{e}"));
    let run = |o: &EvaluationOptions| {
        evaluate(&reference, &estimate, o).unwrap_or_else(|e| panic!("{e}"))
    };
    let close = |what: &str, ours: f64, evo: f64| {
        assert!((ours - evo).abs() <= 1e-6, "{what}: {ours} vs {evo}");
    };

    // evo_ape -a (statistics), -a -r angle_deg, evo_rpe -a and evo_rpe -a -r angle_deg.
    let se3 = run(&EvaluationOptions::default());
    let t = se3.ate.translation;
    for (what, ours, evo) in [
        ("ate max", t.max, 0.298779),
        ("ate mean", t.mean, 0.180380),
        ("ate median", t.median, 0.193892),
        ("ate min", t.min, 0.005902),
        ("ate std", t.std, 0.095485),
        ("ate sse", t.sse, 151.539167),
        ("ate rot rmse", se3.ate.rotation.rmse, 1.406690),
        ("ate rot max", se3.ate.rotation.max, 2.673816),
        ("ate rot median", se3.ate.rotation.median, 1.288089),
    ] {
        close(what, ours, evo);
    }
    let rpe = se3.rpe.as_ref().unwrap_or_else(|| panic!("rpe"));
    close("rpe rmse", rpe.translation.rmse, 0.003666);
    close("rpe max", rpe.translation.max, 0.029953);
    close("rpe median", rpe.translation.median, 0.001548);
    close("rpe rot rmse", rpe.rotation.rmse, 0.040469);
    close("rpe rot max", rpe.rotation.max, 1.778941);

    // evo_rpe -as --delta 10 --delta_unit m; evo_rpe -a --delta 5 --delta_unit m --all_pairs.
    let mut o = EvaluationOptions::default();
    o.alignment.method = AlignmentMethod::Sim3;
    o.rpe = RpeOptions {
        delta: 10.0,
        unit: DeltaUnit::Meters,
        ..Default::default()
    };
    let r = run(&o).rpe.unwrap_or_else(|| panic!("rpe"));
    close("rpe 10 m rmse", r.translation.rmse, 0.201023);
    close("rpe 10 m max", r.translation.max, 0.376497);
    close("rpe 10 m min", r.translation.min, 0.016392);
    let o = EvaluationOptions {
        rpe: RpeOptions {
            delta: 5.0,
            unit: DeltaUnit::Meters,
            all_pairs: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let r = run(&o).rpe.unwrap_or_else(|| panic!("rpe"));
    close("rpe 5 m all rmse", r.translation.rmse, 0.173735);
    close("rpe 5 m all median", r.translation.median, 0.103120);
    close("rpe 5 m all max", r.translation.max, 0.369169);

    // evo_ape -a --n_to_align 500; --align_origin; -a --t_offset 0.02 --t_max_diff 0.005;
    // -a --sync_method interpolation.
    let mut o = EvaluationOptions::default();
    o.alignment.num_poses = Some(500);
    close("n_to_align 500", run(&o).ate.translation.rmse, 0.365573);
    let mut o = EvaluationOptions::default();
    o.alignment.method = AlignmentMethod::FirstPose;
    close("align_origin", run(&o).ate.translation.rmse, 0.367751);
    let o = EvaluationOptions {
        association: AssociationOptions {
            max_time_difference: 0.005,
            time_offset: 0.02,
            interpolate: false,
        },
        ..Default::default()
    };
    close("t_offset", run(&o).ate.translation.rmse, 0.203639);
    let mut o = EvaluationOptions::default();
    o.association.interpolate = true;
    close("interpolation", run(&o).ate.translation.rmse, 0.204095);

    // rpg's relative error (raw estimate) at 10 m and 40 m: pairs, medians of the translation,
    // rotation, yaw and gravity errors, translation RMSE.
    let mut o = EvaluationOptions::default();
    o.alignment.method = AlignmentMethod::None;
    o.sub_trajectories = SubTrajectoryOptions {
        distances: vec![10.0, 40.0],
        ..Default::default()
    };
    let sub = run(&o).sub_trajectories;
    for (s, (pairs, trans_med, trans_rmse, rot_med, yaw_med, grav_med)) in sub.iter().zip([
        (3255, 0.142866, 0.282372, 0.622439, 0.402467, 0.379706),
        (2238, 0.317263, 0.395352, 1.254533, 1.015785, 0.489277),
    ]) {
        let st = s.statistics();
        assert_eq!(st.pairs, pairs, "{} m", s.distance_m);
        let get = |x: Option<vins::eval::Statistics>| x.unwrap_or_else(|| panic!("stats"));
        close("rpg trans median", get(st.translation_m).median, trans_med);
        close("rpg trans rmse", get(st.translation_m).rmse, trans_rmse);
        close("rpg rot median", get(st.rotation_deg).median, rot_med);
        close("rpg yaw median", get(st.yaw_deg).median, yaw_med);
        close("rpg gravity median", get(st.gravity_deg).median, grav_med);
    }
}

/// The same V1_01 ground truth as EuRoC csv (ns, `q_wxyz`) and as TUM text agree, with the
/// path length OpenVINS' `ov_eval` prints (58.35 m, per the data folder's README); KITTI 00's
/// poses file reads as an index-stamped trajectory.
#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn euroc_csv_tum_and_kitti_files_read_consistently() {
    use vins::eval::TrajectoryFormat;
    let dir = "vio/euroc_groundtruth_openvins/ov_data/euroc_mav";
    let csv = read_trajectory(
        &factorgraph::testing::shared_data(&format!("{dir}/V1_01_easy.csv")),
        None,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let txt = read_trajectory(
        &factorgraph::testing::shared_data(&format!("{dir}/V1_01_easy.txt")),
        None,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(csv.len(), 2895);
    let mut o = EvaluationOptions::default();
    o.alignment.method = AlignmentMethod::None;
    let result = evaluate(&txt, &csv, &o).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(result.association.matched(), 2895);
    // The TUM file rounds positions to 1e-6 m and stamps to 1e-5 s.
    assert!(
        result.ate.translation.max < 1e-5,
        "{}",
        result.ate.translation.max
    );
    assert!(
        (result.path_length_m - 58.35).abs() < 0.01,
        "{}",
        result.path_length_m
    );
    let kitti_path =
        factorgraph::testing::shared_data("vio/kitti_odometry_00_excerpt/poses/00.txt");
    let kitti = read_trajectory(&kitti_path, None).unwrap_or_else(|e| panic!("{e}"));
    assert!(kitti.indexed);
    assert_eq!(kitti.len(), 4541);
    let forced = read_trajectory(&kitti_path, Some(TrajectoryFormat::Kitti))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(forced, kitti);
}
