//! `render`: photo-realistic test sequences with exact ground truth.
//!
//! ```text
//! cargo run --release -p benchmarks --bin render -- --out DIR
//!     [--trajectory sim | GROUND_TRUTH_FILE] [--start S] [--duration S] [--textures EUROC_FOLDER]
//!     [--noise SIGMA] [--blur N] [--exposure AMPLITUDE] [--boxes N] [--seed N] [--parallel]
//! cargo run --release -p benchmarks --bin render -- --score DIR --tracks TRACKS.csv [--json FILE]
//! ```
//!
//! Renders a textured room (real EuRoC frames as textures) along the simulator's figure-eight
//! or a ground-truth trajectory file (TUM / EuRoC / OpenVINS formats, via
//! `vins::eval::read_trajectory`), at 752×480 and 20 Hz through the EuRoC `cam0` model, with
//! the IMU synthesised along the same curve (EuRoC noise and bias walk), and writes an ASL
//! folder (`mav0/cam0/data/*.png`, `cam0/data.csv`, `imu0`, ground truth, sensor files) plus
//! `render.json` with the settings. `--score` rebuilds the scene from `render.json` and
//! scores a track file (`frame, id, u, v` or the `track` runner's csv) against the exact
//! projections of the 3-D points hit at each track's first pixel.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use factorgraph::lie::Se3;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use vins::camera::Camera;
use vins::image::GrayImage;
use vins::render::{
    exact_track, render_image_into, synthesize_sequence, write_rendered_euroc, PoseSpline,
    RayTable, RenderOptions, RenderWorkspace, Scene, SynthesisOptions,
};

#[derive(Parser, Debug)]
#[command(
    name = "render",
    about = "Render a textured-room EuRoC-layout sequence with exact ground truth, or score tracks against it."
)]
struct Args {
    /// Output ASL folder.
    #[arg(long)]
    out: Option<PathBuf>,
    /// `sim` (the simulator's figure-eight) or a ground-truth trajectory file.
    #[arg(long, default_value = "sim")]
    trajectory: String,
    /// Start time on the trajectory (s, relative to its first pose).
    #[arg(long, default_value_t = 0.0)]
    start: f64,
    /// Length (s).
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// EuRoC folder whose cam0 images are the textures.
    #[arg(long, default_value = "../shared/data/vio/euroc_V1_01_easy_micro")]
    textures: PathBuf,
    /// Pixel noise σ (grey levels).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Motion-blur samples over a 5 ms exposure (1 = none).
    #[arg(long, default_value_t = 1)]
    blur: usize,
    /// Relative exposure change amplitude (gain = 1 + A·sin(2π t / 4 s)).
    #[arg(long, default_value_t = 0.0)]
    exposure: f64,
    /// Boxes in the room.
    #[arg(long, default_value_t = 6)]
    boxes: usize,
    /// Seed (scene and IMU noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Render the tile rows of each image in parallel (rayon; same images).
    #[arg(long)]
    parallel: bool,
    /// Score a rendered folder instead of rendering.
    #[arg(long)]
    score: Option<PathBuf>,
    /// Tracks to score.
    #[arg(long)]
    tracks: Option<PathBuf>,
    /// Summary as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// What `render.json` records (enough to rebuild the scene and the poses).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RenderConfig {
    trajectory: String,
    start: f64,
    duration: f64,
    textures: PathBuf,
    noise: f64,
    blur: usize,
    exposure: f64,
    boxes: usize,
    seed: u64,
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

struct Setup {
    scene: Scene,
    camera: Camera,
    sequence: vins::dataset::Sequence,
    /// `T_wc` at every frame time (the centre of the exposure).
    t_wc: Vec<Se3>,
    spline_pose: Box<dyn Fn(f64) -> Se3>,
}

fn setup(c: &RenderConfig) -> Result<Setup, String> {
    let (camera, calib) = vins::render::euroc_cam0().map_err(err)?;
    let t_bc = calib.t_bc;
    let opts = SynthesisOptions {
        duration: c.duration,
        seed: c.seed,
        ..SynthesisOptions::default()
    };
    let (sequence, spline_pose): (_, Box<dyn Fn(f64) -> Se3>) = if c.trajectory == "sim" {
        let fig = vins::sim::FigureEight::default();
        let o = SynthesisOptions {
            start: c.start,
            ..opts
        };
        let seq = synthesize_sequence(|t| fig.at(t), &o, Some(calib));
        let start = c.start;
        (
            seq,
            Box::new(move |t| {
                let x = fig.at(start + t);
                Se3::new(x.q_wb, x.p_wb)
            }),
        )
    } else {
        let traj = vins::eval::read_trajectory(Path::new(&c.trajectory), None).map_err(err)?;
        let spline =
            PoseSpline::from_trajectory(&traj).ok_or("trajectory needs ≥ 3 increasing stamps")?;
        let start = spline.start() + c.start;
        let o = SynthesisOptions { start, ..opts };
        let seq = synthesize_sequence(|t| spline.at(t), &o, Some(calib));
        (seq, Box::new(move |t| spline.pose(start + t)))
    };
    let positions: Vec<Vector3<f64>> = sequence
        .ground_truth
        .iter()
        .map(|g| g.state.t_wb.translation)
        .collect();
    let cam_dir = c.textures.join("mav0/cam0/data");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&cam_dir)
        .map_err(|e| format!("{}: {e}", cam_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let picks = [0usize, files.len() / 2, files.len().saturating_sub(1)];
    let mut textures = Vec::new();
    for &k in &picks {
        if let Some(f) = files.get(k) {
            let img = GrayImage::load(f).map_err(err)?;
            // The image and its mirror: six textures from three frames.
            let (w, h) = (img.width(), img.height());
            let mirrored: Vec<u8> = (0..h)
                .flat_map(|y| img.row(y).iter().rev().copied().collect::<Vec<_>>())
                .collect();
            textures.push(img);
            textures.push(GrayImage::from_raw(w, h, mirrored).map_err(err)?);
        }
    }
    if textures.is_empty() {
        return Err(format!("no texture images in {}", cam_dir.display()));
    }
    let scene = Scene::room_around(&positions, &textures, 2.5, c.boxes, c.seed);
    let t_wc = sequence
        .frame_times
        .iter()
        .map(|&t| spline_pose(t).compose(&t_bc))
        .collect();
    Ok(Setup {
        scene,
        camera,
        sequence,
        t_wc,
        spline_pose,
    })
}

#[derive(Debug, Serialize)]
struct RenderSummary {
    frames: usize,
    /// Wall time of the rendering per frame (ms; PNG writing excluded).
    ms_per_frame: f64,
    /// CPU time of this thread per frame (ms; `None` without `/proc/thread-self/schedstat`):
    /// load-independent unless the cache is shared, and without `--parallel` it is what
    /// one core spends.
    cpu_ms_per_frame: Option<f64>,
    room_min: [f64; 3],
    room_max: [f64; 3],
    boxes: usize,
}

fn render(args: &Args, out: &Path) -> Result<RenderSummary, String> {
    let c = RenderConfig {
        trajectory: args.trajectory.clone(),
        start: args.start,
        duration: args.duration,
        textures: args.textures.clone(),
        noise: args.noise,
        blur: args.blur.max(1),
        exposure: args.exposure,
        boxes: args.boxes,
        seed: args.seed,
    };
    let s = setup(&c)?;
    let rays = RayTable::new(&s.camera);
    let t_bc = s.sequence.camera.map(|c| c.t_bc).unwrap_or_default();
    let start = Instant::now();
    let cpu_start = thread_cpu_seconds();
    let mut workspace = RenderWorkspace::default();
    let mut images = Vec::with_capacity(s.t_wc.len());
    for (k, &t) in s.sequence.frame_times.iter().enumerate() {
        let poses: Vec<Se3> = if c.blur <= 1 {
            vec![s.t_wc[k]]
        } else {
            (0..c.blur)
                .map(|j| {
                    let dt = 0.005 * (j as f64 / (c.blur - 1) as f64 - 0.5);
                    (s.spline_pose)(t + dt).compose(&t_bc)
                })
                .collect()
        };
        let options = RenderOptions {
            gain: 1.0 + c.exposure * (std::f64::consts::TAU * t / 4.0).sin(),
            noise_sigma: c.noise,
            seed: c.seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
            parallel: args.parallel,
        };
        let mut image = GrayImage::default();
        render_image_into(
            &s.scene,
            &rays,
            &poses,
            &options,
            &mut workspace,
            &mut image,
        );
        images.push(image);
    }
    let frames = images.len().max(1) as f64;
    let ms = start.elapsed().as_secs_f64() * 1e3 / frames;
    let cpu_ms = cpu_start
        .zip(thread_cpu_seconds())
        .map(|(a, b)| (b - a) * 1e3 / frames);
    write_rendered_euroc(out, &s.sequence, &images).map_err(err)?;
    let cfg_path = out.join("render.json");
    std::fs::write(&cfg_path, serde_json::to_string_pretty(&c).map_err(err)?)
        .map_err(|e| format!("{}: {e}", cfg_path.display()))?;
    Ok(RenderSummary {
        frames: images.len(),
        ms_per_frame: ms,
        cpu_ms_per_frame: cpu_ms,
        room_min: s.scene.room_min,
        room_max: s.scene.room_max,
        boxes: s.scene.boxes.len(),
    })
}

/// CPU time of the calling thread (s): the first field of `/proc/thread-self/schedstat`
/// (time on the CPU, ns); `None` where that file does not exist.
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

#[derive(Debug, Serialize)]
struct ScoreSummary {
    /// Steps scored: the tracked pixel at a track's observation against the exact projection
    /// of the point behind its previous observation (the previous image, or the previous
    /// published image when only those are listed).
    step_points: usize,
    step_median_px: f64,
    step_p90_px: f64,
    points: usize,
    tracks: usize,
    median_px: f64,
    p90_px: f64,
    mean_px: f64,
    fraction_within_1px: f64,
}

/// Tracks as `image index → [(id, uv)]`: `image index,id,u,v` rows, or `timestamp_ns,id,u,v,...`
/// rows (the `track` runner's csv) whose stamps are those of the images in `stamps` (the
/// folder's `cam0/data/<ns>.png`), so that only published images may be listed.
fn read_tracks(
    path: &Path,
    image_stamps: &[i64],
) -> Result<Vec<(usize, u64, Vector2<f64>)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut rows = Vec::new();
    for line in text.lines() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let v: Vec<&str> = line.split(',').collect();
        if v.len() < 4 {
            continue;
        }
        let key: i64 = v[0].trim().parse().map_err(err)?;
        let id: u64 = v[1].trim().parse::<f64>().map_err(err)? as u64;
        let u: f64 = v[2].trim().parse().map_err(err)?;
        let w: f64 = v[3].trim().parse().map_err(err)?;
        rows.push((key, id, Vector2::new(u, w)));
    }
    let ns = rows.first().is_some_and(|r| r.0 > 1_000_000_000);
    rows.into_iter()
        .map(|(key, id, uv)| {
            let frame = if ns {
                image_stamps.binary_search(&key).map_err(|_| {
                    format!("{}: stamp {key} is no image of the folder", path.display())
                })?
            } else {
                usize::try_from(key).map_err(err)?
            };
            Ok((frame, id, uv))
        })
        .collect()
}

fn score(dir: &Path, tracks: &Path) -> Result<ScoreSummary, String> {
    let path = dir.join("render.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let c: RenderConfig = serde_json::from_str(&text).map_err(err)?;
    let s = setup(&c)?;
    let stamps: Vec<i64> = vins::frontend::euroc_image_files(dir, "cam0")
        .map_err(err)?
        .into_iter()
        .map(|(ns, _)| ns)
        .collect();
    let rows = read_tracks(tracks, &stamps)?;
    let mut first: HashMap<u64, (usize, Vector2<f64>)> = HashMap::new();
    let mut last: HashMap<u64, (usize, Vector2<f64>)> = HashMap::new();
    let mut errors = Vec::new();
    let mut steps = Vec::new();
    for (frame, id, uv) in rows {
        if let Some((fp, uvp)) = last.insert(id, (frame, uv)) {
            if fp < frame && frame < s.t_wc.len() {
                if let Some(t) = exact_track(&s.scene, &s.camera, &s.t_wc[fp], &uvp, &s.t_wc[frame])
                {
                    steps.push((uv - t).norm());
                }
            }
        }
        let (f0, uv0) = *first.entry(id).or_insert((frame, uv));
        if f0 == frame || frame >= s.t_wc.len() {
            continue;
        }
        if let Some(truth) = exact_track(&s.scene, &s.camera, &s.t_wc[f0], &uv0, &s.t_wc[frame]) {
            errors.push((uv - truth).norm());
        }
    }
    errors.sort_by(f64::total_cmp);
    let n = errors.len();
    if n == 0 {
        return Err("no scorable track points".into());
    }
    steps.sort_by(f64::total_cmp);
    let ns = steps.len().max(1);
    Ok(ScoreSummary {
        step_points: steps.len(),
        step_median_px: steps.get(steps.len() / 2).copied().unwrap_or(f64::NAN),
        step_p90_px: steps.get((ns * 9) / 10).copied().unwrap_or(f64::NAN),
        points: n,
        tracks: first.len(),
        median_px: errors[n / 2],
        p90_px: errors[(n * 9) / 10],
        mean_px: errors.iter().sum::<f64>() / n as f64,
        fraction_within_1px: errors.iter().filter(|&&e| e <= 1.0).count() as f64 / n as f64,
    })
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = match (&args.score, &args.out) {
        (Some(dir), _) => match &args.tracks {
            Some(t) => score(dir, t).and_then(|s| serde_json::to_string_pretty(&s).map_err(err)),
            None => Err("--score needs --tracks".into()),
        },
        (None, Some(out)) => {
            render(&args, out).and_then(|s| serde_json::to_string_pretty(&s).map_err(err))
        }
        _ => Err("give --out DIR (render) or --score DIR --tracks FILE".into()),
    };
    match result {
        Ok(json) => {
            println!("{json}");
            if let Some(p) = &args.json {
                if let Err(e) = std::fs::write(p, &json) {
                    eprintln!("{}: {e}", p.display());
                    return ExitCode::FAILURE;
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("render: {e}");
            ExitCode::FAILURE
        }
    }
}
