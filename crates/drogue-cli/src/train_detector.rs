//! `drogue train-detector`: train the drogue detector, or its verifier, on full-frame
//! datasets.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_detect::{
    Detector, DetectorConfig, DetectorFrame, DetectorTrainConfig, RegionConfig, RegionSampling,
    load_detector_frames, load_region_frames, train_detector,
};
use drogue_landmarks::Split;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

/// Train the drogue detector on full-frame datasets (their train split; the validation
/// split reports progress and sets the score threshold; images without an annotation are
/// drogue-free frames). Checkpoints are written atomically; --resume continues an
/// interrupted run. The same seed gives the same detector.
#[derive(Debug, Args)]
pub struct TrainDetectorArgs {
    /// Full-frame dataset folders (repeat; frames of all are pooled).
    #[arg(long = "data", value_name = "DIR", required = true)]
    data: Vec<PathBuf>,

    /// Output folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,

    /// Steps.
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(1..))]
    iterations: u64,

    /// Windows per step (1–1024).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=1024))]
    batch: u64,

    /// Learning rate of Adam (a tenth for the last fifth of the run; a resumed run keeps
    /// the step where that happens).
    #[arg(long, value_name = "RATE", default_value_t = 1e-3)]
    lr: f32,

    /// Seed of the weights, the windows and the augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,

    /// Channels of the four convolutions, `c1,c2,c3,c4`.
    #[arg(long, value_name = "C1,C2,C3,C4", default_value = "12,24,32,32", value_parser = parse_channels)]
    channels: [usize; 4],

    /// Downscaled pixels of edge padding on each side of a frame, so that drogues at the
    /// frame's edges are covered by cells (0: none, as detectors before it) [default: 32;
    /// with --regions, 0 and nothing else].
    #[arg(long, value_name = "PX", value_parser = clap::value_parser!(u32).range(0..=256))]
    pad: Option<u32>,

    /// Train a verifier instead: a detector on square regions around candidate boxes (the
    /// true rim box, the hub's, and this whole-frame detector's best box, whose false
    /// alarms on drogue-free frames are the negatives that matter), resampled to
    /// --region-input pixels. `drogue detect --verifier OUT` then checks every detection
    /// with it.
    #[arg(long, value_name = "DETECTOR_DIR")]
    regions: Option<PathBuf>,

    /// With --regions: the region's side as a multiple of the candidate box's longer side.
    #[arg(long, value_name = "FACTOR", default_value_t = drogue_detect::RegionConfig::default().context, requires = "regions")]
    context: f64,

    /// With --regions: the side of the verifier's input, pixels (even, at least 76).
    #[arg(long, value_name = "PX", default_value_t = drogue_detect::RegionConfig::default().input, requires = "regions")]
    region_input: usize,

    /// Start from this trained detector's weights (same channels) instead of random ones.
    #[arg(long, value_name = "DIR")]
    init: Option<PathBuf>,

    /// Most false alarms allowed on the validation split's drogue-free frames when the
    /// score threshold is set (a share).
    #[arg(long, default_value_t = drogue_detect::DEFAULT_FALSE_ALARMS)]
    max_false_alarms: f64,

    /// Validate and checkpoint every this many steps.
    #[arg(long, value_name = "STEPS", default_value_t = 250)]
    validate_every: u64,

    /// Continue an interrupted run in OUT.
    #[arg(long, conflicts_with = "force")]
    resume: bool,

    /// Train into a non-empty OUT (its detector files are replaced).
    #[arg(long)]
    force: bool,
}

fn parse_channels(s: &str) -> std::result::Result<[usize; 4], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{p}` is not a whole number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v.as_slice() {
        [a, b, c, d] if v.iter().all(|c| (1..=512).contains(c)) => Ok([*a, *b, *c, *d]),
        [_, _, _, _] => Err("each channel count must be within 1–512".into()),
        _ => Err(format!("expected four channel counts, got {}", v.len())),
    }
}

/// Run `drogue train-detector`.
pub fn train(args: &TrainDetectorArgs) -> Result<ExitCode> {
    crate::train::refuse_non_empty(&args.out, args.resume, args.force)?;
    let _lock = drogue_data::FolderLock::acquire(&args.out)?;
    if !(0.0..1.0).contains(&args.max_false_alarms) {
        bail!(
            "--max-false-alarms {} must be within [0, 1)",
            args.max_false_alarms
        );
    }
    // With --regions: how the regions are drawn, and the detector whose boxes they are
    // drawn around.
    let regions = match &args.regions {
        None => None,
        Some(dir) => {
            if args.pad.is_some_and(|p| p != 0) {
                bail!("--regions: a verifier looks at its region as it is (--pad 0)");
            }
            let sampling = RegionSampling {
                region: RegionConfig {
                    context: args.context,
                    input: args.region_input,
                },
                ..Default::default()
            };
            sampling.validate().context("--context / --region-input")?;
            let mining = Detector::load(dir).with_context(|| {
                format!(
                    "--regions {}: the whole-frame detector whose boxes the regions are drawn around",
                    dir.display()
                )
            })?;
            Some((sampling, mining))
        }
    };
    let sampling = regions.as_ref().map(|r| r.0);
    let detector = DetectorConfig {
        seed: args.seed,
        channels: args.channels,
        pad: match sampling {
            Some(_) => 0,
            None => args.pad.unwrap_or(32),
        },
        downscale: match sampling {
            Some(_) => 1,
            None => DetectorConfig::default().downscale,
        },
        ..Default::default()
    };
    // A resumed run keeps the schedule it started with (the decay at four fifths of its
    // first --iterations), so that --iterations alone can extend it.
    let saved_decay = || -> Option<u64> {
        let text = std::fs::read_to_string(args.out.join("train.json")).ok()?;
        serde_json::from_str::<serde_json::Value>(&text)
            .ok()?
            .get("decay_step")?
            .as_u64()
    };
    let decay_step = args
        .resume
        .then(saved_decay)
        .flatten()
        .unwrap_or(args.iterations - args.iterations / 5);
    let config = DetectorTrainConfig {
        detector: detector.clone(),
        batch: args.batch as usize,
        learning_rate: args.lr,
        decay_step,
        iterations: args.iterations,
        validate_every: args.validate_every,
        checkpoint_every: args.validate_every,
        seed: args.seed,
        init: args.init.clone(),
        window: match sampling {
            Some(s) => [s.region.input, s.region.input],
            None => DetectorTrainConfig::default().window,
        },
        ..Default::default()
    };
    config.validate()?;
    let mut train_frames: Vec<DetectorFrame> = Vec::new();
    let mut validation: Vec<DetectorFrame> = Vec::new();
    for dir in &args.data {
        let loaded = match &regions {
            Some((s, det)) => load_region_frames(dir, det, s, args.seed),
            None => load_detector_frames(dir, detector.downscale),
        };
        let (frames, skipped) = loaded.with_context(|| format!("reading {}", dir.display()))?;
        for s in &skipped {
            eprintln!("warning: {}: skipped {s}", dir.display());
        }
        for f in frames {
            match Split::of(f.image_id) {
                Split::Train => train_frames.push(f),
                Split::Validation => validation.push(f),
                Split::Test => {}
            }
        }
    }
    let empty = |v: &[DetectorFrame]| v.iter().filter(|f| f.bbox.is_none()).count();
    eprintln!(
        "{} training {what} ({} drogue-free), {} validation {what} ({} drogue-free)",
        train_frames.len(),
        empty(&train_frames),
        validation.len(),
        empty(&validation),
        what = if sampling.is_some() {
            "regions"
        } else {
            "frames"
        }
    );
    if let Some(s) = &sampling {
        // Beside the weights from the start, so that a checkpoint is a usable verifier.
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        drogue_data::write_json_atomic(&args.out.join(drogue_detect::REGION_FILE), &s.region)?;
    }
    let bar = ProgressBar::new(args.iterations);
    bar.set_style(
        ProgressStyle::with_template(
            "detector [{bar:30}] {pos}/{len} steps, {per_sec}, eta {eta}  {msg}",
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let first_step = crate::train::FirstStep::default();
    let record_file = args.out.join("training.json");
    // A run killed after its last checkpoint and before its record: only the finishing
    // (threshold, record) is left to do.
    let finished = if args.resume && !record_file.is_file() {
        drogue_detect::finished_run(&args.out, &config)?
    } else {
        None
    };
    let state = match finished {
        Some(state) => state,
        None => train_detector(
            &config,
            &train_frames,
            &validation,
            &args.out,
            args.resume,
            |p| {
                first_step.saw(p.step, &bar);
                bar.set_message(format!(
                    "loss {:.4}{}",
                    p.loss,
                    p.validation
                        .map(|v| format!(
                            ", validation median IoU {:.3}, recall@0.5 {:.1} %",
                            v.median_iou,
                            100.0 * v.recall_50
                        ))
                        .unwrap_or_default()
                ));
            },
        )?,
    };
    bar.finish_and_clear();
    // The threshold for the requested false-alarm budget (train_detector uses the default).
    let mut trained = Detector::load(&args.out)?;
    if !validation.is_empty() {
        let best = drogue_detect::best_detections(&trained, &validation)?;
        let truth: Vec<_> = validation.iter().map(|f| f.frame_bbox).collect();
        if let Some(t) = drogue_detect::choose_threshold(&best, &truth, args.max_false_alarms) {
            trained.set_score_threshold(t)?;
            trained.save(&args.out)?;
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    let steps_this_run = first_step.steps_to(state.step);
    let last = state.validation.last().map(|v| v.1);
    let record = json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "data": args.data,
        "training_frames": train_frames.len(),
        "validation_frames": validation.len(),
        "iterations": args.iterations,
        "batch": args.batch,
        "learning_rate": args.lr,
        "score_threshold": trained.config().score_threshold,
        "final_validation": last,
        "steps_this_run": steps_this_run,
        "seconds_this_run": seconds,
    });
    if steps_this_run > 0 || !record_file.is_file() {
        drogue_data::write_json_atomic(&record_file, &record)?;
    }
    eprintln!(
        "detector: {} steps, threshold {:.3}; validation (coarse boxes): {} → {}",
        state.step,
        trained.config().score_threshold,
        last.map(|s| format!(
            "median IoU {:.3}, recall@0.5 {:.1} %, false alarms {:.1} %",
            s.median_iou,
            100.0 * s.recall_50,
            100.0 * s.false_alarms
        ))
        .unwrap_or_else(|| "no validation frames".into()),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
