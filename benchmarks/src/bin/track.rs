//! `track`: VINS-Mono's feature tracker on a folder of images.
//!
//! ```text
//! cargo run --release -p benchmarks --bin track -- <EuRoC folder> [--camera cam0|cam1]
//!     [--config FILE] [--out features.csv] [--debug-images DIR] [--json FILE] [--klt-only]
//!     [--publish-rate HZ]
//! cargo run --release -p benchmarks --bin track -- --images DIR --intrinsics fx,fy,cx,cy[,k1,k2,p1,p2[,k3]]
//!     [--rate HZ] [--out features.csv] [--json FILE]
//! ```
//!
//! Every image is tracked; the published ones (VINS-Mono's `freq`,
//! `TrackerOptions::publish_rate_hz`, 10 Hz by default) are written in EuRoC
//! `features0/data.csv` layout (`timestamp [ns], id, u, v, x, y, vx, vy`: pixel, undistorted
//! normalised point and its velocity). Reports features per published frame, track lengths
//! and the tracking time per image and per published frame (image decoding excluded).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use serde::Serialize;
use vins::camera::{read_euroc_sensor_yaml, Camera, PinholeRadtan};
use vins::frontend::{FeatureTracker, TrackerOptions};
use vins::image::{ClaheOptions, GrayImage};

#[derive(Parser, Debug)]
#[command(
    name = "track",
    about = "Track Shi-Tomasi corners with pyramidal KLT through a EuRoC camera folder (or a plain \
             image folder) as VINS-Mono's feature tracker does; write features0/data.csv-style \
             tracks and report features per frame, track lengths and ms per frame."
)]
struct Args {
    /// EuRoC folder (containing `mav0/`).
    folder: Option<PathBuf>,
    /// Camera of the EuRoC folder.
    #[arg(long, default_value = "cam0")]
    camera: String,
    /// Tracker options: a JSON `TrackerOptions` file, or a VINS-Mono YAML config (keys
    /// max_cnt, min_dist, freq, F_threshold, equalize, flow_back).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output tracks (features0/data.csv layout).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Folder for debug images (tracks coloured by age).
    #[arg(long)]
    debug_images: Option<PathBuf>,
    /// Summary as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// A plain folder of images (sorted by name) instead of a EuRoC folder.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Pinhole intrinsics for `--images`: `fx,fy,cx,cy[,k1,k2,p1,p2[,k3]]`.
    #[arg(long)]
    intrinsics: Option<String>,
    /// Frame rate for `--images` when the names are not nanosecond stamps (Hz).
    #[arg(long, default_value_t = 20.0)]
    rate: f64,
    /// Only the first N images.
    #[arg(long)]
    max_frames: Option<usize>,
    /// Repeat the tracking this many times and report the median time (the tracks of the
    /// last run are written).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Frame-to-frame KLT only (OpenCV/VINS-Mono semantics), without the default refinement
    /// of every track against its first-appearance template (`TrackerOptions::template`).
    #[arg(long)]
    klt_only: bool,
    /// Publish rate (Hz), overriding the options' `publish_rate_hz` (VINS-Mono `freq`);
    /// 0 publishes every image.
    #[arg(long)]
    publish_rate: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Summary {
    /// Images tracked.
    frames: usize,
    /// Images published (written to `--out`).
    published_frames: usize,
    /// Features per published frame.
    mean_features: f64,
    /// Published observations per track.
    mean_track_length: f64,
    /// Tracking time per image (ms), median over the repeats.
    ms_per_frame: f64,
    /// Tracking time per published frame (ms): all images' time over the published ones.
    ms_per_published_frame: f64,
    median_ms_per_frame: f64,
    decode_ms_per_frame: f64,
    tracks: usize,
    mean_new_per_frame: f64,
    repeat_ms_per_frame: Vec<f64>,
    /// CPU time of the tracking thread per frame (ms), median over the repeats; `None`
    /// without `/proc/thread-self/schedstat`. Less load-dependent than the wall times.
    cpu_ms_per_frame: Option<f64>,
    /// CPU time per published frame (ms).
    cpu_ms_per_published_frame: Option<f64>,
    options: TrackerOptions,
}

#[derive(Debug, thiserror::Error)]
enum TrackError {
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Camera(#[from] vins::camera::CameraError),
    #[error(transparent)]
    Image(#[from] vins::image::ImageError),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> TrackError {
    TrackError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn read_options(path: &Path) -> Result<TrackerOptions, TrackError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    let yaml = path.extension().is_some_and(|e| e == "yaml" || e == "yml");
    if !yaml {
        return serde_json::from_str(&text).map_err(|e| file_err(path, e));
    }
    let doc = vins::camera::yaml::parse(&text).map_err(|e| file_err(path, e))?;
    let mut o = TrackerOptions::default();
    let num = |k: &str| doc.get(k).and_then(|n| n.as_f64().ok());
    if let Some(v) = num("max_cnt") {
        o.max_features = v as usize;
    }
    if let Some(v) = num("min_dist") {
        o.min_distance = v;
    }
    if let Some(v) = num("F_threshold") {
        o.f_threshold = v;
    }
    if let Some(v) = num("equalize") {
        o.clahe = (v != 0.0).then(ClaheOptions::default);
    }
    if let Some(v) = num("flow_back") {
        o.flow_back = v != 0.0;
    }
    if let Some(v) = num("freq") {
        // VINS-Mono: `freq: 0` publishes every image.
        o.publish_rate_hz = v.max(0.0);
    }
    Ok(o)
}

/// `(time (s), path)` of the images, sorted.
fn list_images(dir: &Path, rate: f64) -> Result<Vec<(i64, PathBuf)>, TrackError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| file_err(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e == "png" || e == "jpg" || e == "jpeg")
        })
        .collect();
    files.sort();
    let stamps: Option<Vec<i64>> = files
        .iter()
        .map(|p| p.file_stem()?.to_str()?.parse::<i64>().ok())
        .collect();
    let ns_names = stamps
        .as_ref()
        .is_some_and(|s| s.first().is_some_and(|&v| v > 1_000_000_000_000));
    Ok(files
        .into_iter()
        .enumerate()
        .map(|(k, p)| {
            let t = match (&stamps, ns_names) {
                (Some(s), true) => s[k],
                _ => (k as f64 / rate * 1e9).round() as i64,
            };
            (t, p)
        })
        .collect())
}

fn camera_from_intrinsics(s: &str, size: (u32, u32)) -> Result<Camera, TrackError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| TrackError::Usage(format!("--intrinsics: {e}")))?;
    if v.len() < 4 {
        return Err(TrackError::Usage(
            "--intrinsics needs fx,fy,cx,cy[,k1,k2,p1,p2[,k3]]".into(),
        ));
    }
    let mut d = [0.0; 5];
    for (k, x) in v[4..].iter().take(5).enumerate() {
        d[k] = *x;
    }
    Ok(Camera::PinholeRadtan(PinholeRadtan::new(
        v[0], v[1], v[2], v[3], d, size,
    )?))
}

fn run(args: &Args) -> Result<Summary, TrackError> {
    let mut options = match &args.config {
        Some(p) => read_options(p)?,
        None => TrackerOptions::default(),
    };
    if args.klt_only {
        options.template = None;
    }
    if let Some(r) = args.publish_rate {
        options.publish_rate_hz = r;
    }
    let (mut images, camera): (Vec<(i64, PathBuf)>, Option<Camera>) =
        match (&args.folder, &args.images) {
            (Some(root), None) => {
                let cam_dir = root.join("mav0").join(&args.camera);
                let sensor = read_euroc_sensor_yaml(cam_dir.join("sensor.yaml"))?;
                (
                    list_images(&cam_dir.join("data"), args.rate)?,
                    Some(sensor.camera),
                )
            }
            (None, Some(dir)) => (list_images(dir, args.rate)?, None),
            _ => {
                return Err(TrackError::Usage(
                    "give either a EuRoC folder or --images DIR".into(),
                ))
            }
        };
    if let Some(n) = args.max_frames {
        images.truncate(n);
    }
    if images.is_empty() {
        return Err(TrackError::Usage("no images found".into()));
    }
    let t_decode = Instant::now();
    let decoded: Vec<GrayImage> = images
        .iter()
        .map(|(_, p)| GrayImage::load(p))
        .collect::<Result<_, _>>()?;
    let decode_ms = t_decode.elapsed().as_secs_f64() * 1e3 / decoded.len() as f64;
    let size = (decoded[0].width() as u32, decoded[0].height() as u32);
    let camera = match camera {
        Some(c) => c,
        None => camera_from_intrinsics(
            args.intrinsics
                .as_deref()
                .ok_or_else(|| TrackError::Usage("--images needs --intrinsics".into()))?,
            size,
        )?,
    };
    if let Some(dir) = &args.debug_images {
        std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
    }
    let t0 = images[0].0;
    let mut repeat_ms = Vec::new();
    let mut frames = Vec::new();
    let mut new_total = 0usize;
    let mut cpu_ms = Vec::new();
    for rep in 0..args.repeat.max(1) {
        let cpu_start = thread_cpu_seconds();
        let mut tracker = FeatureTracker::new(camera.clone(), options);
        let mut per_frame = Vec::with_capacity(decoded.len());
        frames.clear();
        new_total = 0;
        for ((t_ns, _), img) in images.iter().zip(&decoded) {
            let t = (t_ns - t0) as f64 * 1e-9;
            let start = Instant::now();
            let published = tracker.track(t, img);
            per_frame.push(start.elapsed().as_secs_f64() * 1e3);
            new_total += tracker.last_stats().new;
            if rep + 1 == args.repeat.max(1) {
                if let Some(dir) = &args.debug_images {
                    if let Some(d) = tracker.debug_image() {
                        d.save_png(dir.join(format!("{t_ns}.png")))?;
                    }
                }
            }
            if let Some(frame) = published {
                frames.push((*t_ns, frame));
            }
        }
        if let (Some(a), Some(b)) = (cpu_start, thread_cpu_seconds()) {
            cpu_ms.push((b - a) * 1e3 / per_frame.len().max(1) as f64);
        }
        repeat_ms.push(per_frame.iter().sum::<f64>() / per_frame.len() as f64);
        if rep + 1 == args.repeat.max(1) {
            let mut sorted = per_frame.clone();
            sorted.sort_by(f64::total_cmp);
            repeat_ms.push(sorted[sorted.len() / 2]);
        }
    }
    let median_frame_ms = repeat_ms.pop().unwrap_or(0.0);
    let mut sorted = repeat_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let ms_per_frame = sorted[sorted.len() / 2];
    let mut lengths: HashMap<u64, usize> = HashMap::new();
    let mut total_features = 0usize;
    let mut csv = String::from("#timestamp [ns],id,u [px],v [px],x,y,vx [1/s],vy [1/s]\n");
    for (t_ns, f) in &frames {
        total_features += f.observations.len();
        for o in &f.observations {
            *lengths.entry(o.feature_id).or_default() += 1;
            let _ = writeln!(
                csv,
                "{t_ns},{},{:.6},{:.6},{:.9},{:.9},{:.9},{:.9}",
                o.feature_id, o.uv.x, o.uv.y, o.point.x, o.point.y, o.velocity.x, o.velocity.y
            );
        }
    }
    if let Some(out) = &args.out {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
        }
        std::fs::write(out, csv).map_err(|e| file_err(out, e))?;
    }
    let n = frames.len().max(1);
    let published_share = frames.len() as f64 / decoded.len() as f64;
    cpu_ms.sort_by(f64::total_cmp);
    let cpu_ms_per_frame = cpu_ms.get(cpu_ms.len() / 2).copied();
    Ok(Summary {
        frames: decoded.len(),
        published_frames: frames.len(),
        ms_per_published_frame: ms_per_frame / published_share.max(f64::MIN_POSITIVE),
        cpu_ms_per_published_frame: cpu_ms_per_frame
            .map(|c| c / published_share.max(f64::MIN_POSITIVE)),
        mean_features: total_features as f64 / n as f64,
        mean_track_length: lengths.values().sum::<usize>() as f64 / lengths.len().max(1) as f64,
        ms_per_frame,
        median_ms_per_frame: median_frame_ms,
        decode_ms_per_frame: decode_ms,
        tracks: lengths.len(),
        mean_new_per_frame: new_total as f64 / n as f64,
        repeat_ms_per_frame: repeat_ms,
        cpu_ms_per_frame,
        options,
    })
}

/// CPU time of the calling thread (s): the first field of `/proc/thread-self/schedstat`
/// (time on the CPU, ns); `None` where that file does not exist.
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(s) => {
            println!(
                "{} images, {} published, {:.1} features/published frame, mean track length \
                 {:.1} published frames, {} tracks, {:.3} ms/image tracking (median image \
                 {:.3} ms, {:.3} ms per published frame), {:.2} ms/image decoding",
                s.frames,
                s.published_frames,
                s.mean_features,
                s.mean_track_length,
                s.tracks,
                s.ms_per_frame,
                s.median_ms_per_frame,
                s.ms_per_published_frame,
                s.decode_ms_per_frame
            );
            if let Some(path) = &args.json {
                let text = serde_json::to_string_pretty(&s).unwrap_or_default();
                if let Err(e) = std::fs::write(path, text) {
                    eprintln!("{}: {e}", path.display());
                    return ExitCode::FAILURE;
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("track: {e}");
            ExitCode::FAILURE
        }
    }
}
