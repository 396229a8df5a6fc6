//! `vocabulary`: train a bag-of-words vocabulary tree on the FAST + BRIEF descriptors of a
//! folder of images and write it (postcard file, see `vins::loop_closure::vocabulary`).
//!
//! ```text
//! cargo run --release -p benchmarks --bin vocabulary -- --out voc.bin DIR [DIR…]
//!     [--branching 10] [--depth 6] [--fast-threshold 20] [--max-per-image 1000]
//!     [--step 1] [--max-images 0] [--seed 0] [--pattern-seed 0 | --vins-pattern brief_pattern.yml]
//! ```

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use vins::image::GrayImage;
use vins::loop_closure::{
    fast9, BriefExtractor, BriefPattern, FastOptions, Vocabulary, VocabularyOptions,
};

#[derive(Parser, Debug)]
#[command(
    name = "vocabulary",
    about = "Train a BRIEF vocabulary tree on folders of images."
)]
struct Args {
    /// Folders of PNG/JPEG images (not recursive).
    #[arg(required = true)]
    folders: Vec<PathBuf>,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
    /// Branching factor k.
    #[arg(long, default_value_t = 10)]
    branching: usize,
    /// Depth L.
    #[arg(long, default_value_t = 6)]
    depth: usize,
    /// FAST threshold.
    #[arg(long, default_value_t = 20)]
    fast_threshold: u8,
    /// Strongest FAST corners kept per image (0 = all).
    #[arg(long, default_value_t = 1000)]
    max_per_image: usize,
    /// Use every n-th image.
    #[arg(long, default_value_t = 1)]
    step: usize,
    /// Stop after this many images (0 = all).
    #[arg(long, default_value_t = 0)]
    max_images: usize,
    /// k-means++ seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Seed of our generated BRIEF pattern (must match the detector's).
    #[arg(long, default_value_t = 0)]
    pattern_seed: u64,
    /// Use VINS-Mono's brief_pattern.yml instead of the generated pattern.
    #[arg(long)]
    vins_pattern: Option<PathBuf>,
}

fn images_in(folder: &Path) -> Result<Vec<PathBuf>, String> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(folder)
        .map_err(|e| format!("{}: {e}", folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    out.sort();
    Ok(out)
}

fn run(args: &Args) -> Result<(), String> {
    let pattern = match &args.vins_pattern {
        Some(p) => BriefPattern::read_vins_mono(p).map_err(|e| e.to_string())?,
        None => BriefPattern::generated(args.pattern_seed),
    };
    let extractor = BriefExtractor::new(pattern);
    let mut files = Vec::new();
    for f in &args.folders {
        files.extend(images_in(f)?);
    }
    let mut files: Vec<PathBuf> = files.into_iter().step_by(args.step.max(1)).collect();
    if args.max_images > 0 {
        files.truncate(args.max_images);
    }
    if files.is_empty() {
        return Err("no PNG/JPEG image in the given folders".into());
    }
    let fast = FastOptions {
        threshold: args.fast_threshold,
        nonmax_suppression: true,
    };
    let start = Instant::now();
    let mut descriptors = Vec::with_capacity(files.len());
    for f in &files {
        let img = GrayImage::load(f).map_err(|e| e.to_string())?;
        let mut corners = fast9(&img, &fast);
        if args.max_per_image > 0 && corners.len() > args.max_per_image {
            corners.sort_by_key(|k| std::cmp::Reverse(k.score));
            corners.truncate(args.max_per_image);
        }
        let kps: Vec<[f32; 2]> = corners.iter().map(|k| [k.x as f32, k.y as f32]).collect();
        descriptors.push(extractor.compute(&img, &kps));
    }
    let total: usize = descriptors.iter().map(Vec::len).sum();
    println!(
        "{} images, {} descriptors ({:.1} s)",
        files.len(),
        total,
        start.elapsed().as_secs_f64()
    );
    let options = VocabularyOptions {
        branching: args.branching,
        depth: args.depth,
        seed: args.seed,
        ..Default::default()
    };
    let start = Instant::now();
    let voc = Vocabulary::train(&descriptors, &options).map_err(|e| e.to_string())?;
    println!(
        "vocabulary k = {}, L = {}: {} words ({:.1} s)",
        voc.branching(),
        voc.depth(),
        voc.num_words(),
        start.elapsed().as_secs_f64()
    );
    voc.save(&args.out).map_err(|e| e.to_string())?;
    println!("wrote {}", args.out.display());
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vocabulary: {e}");
            ExitCode::FAILURE
        }
    }
}
