//! `drogue synth`: synthetic datasets with exact ground truth.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_geometry::LandmarkScheme;
use drogue_synth::{
    DatasetSpec, DatasetSummary, Existing, Framing, SampleOptions, Scenario, SequenceRun,
    SequenceSpec, write_dataset, write_sequence,
};
use indicatif::{ProgressBar, ProgressStyle};

/// Render a synthetic dataset: images and COCO keypoint annotations with exact labels.
///
/// Sample i depends only on (--seed, i): the same command gives the same files, on any
/// number of threads. The output is DIR/images/NNNNNN.png, DIR/annotations.json (DESIGN
/// §6) and DIR/synth.json (the settings, for --resume). Presets: flight (refuelling, 3–30 m,
/// sky and tanker clutter), platform (the paper's two-robot bench, 1/3-scale drogue at
/// 0.8–3 m, indoors), hard (heavy occlusion, glare, strong tilt, small scale); see
/// --print-preset for every range.
///
/// --sequence renders an approach as a time series instead (full frames, image NNNNNN =
/// frame NNNNNN, each image with its `timestamp` and `frame`): the receiver closing in to
/// contact, the drogue swinging in turbulence and jumping under the bow wave, the probe
/// entering the view; see --print-sequence for the trajectory's parameters.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// A built-in scenario: flight, platform or hard.
    #[arg(long, conflicts_with = "config", required_unless_present_any = ["config", "print_preset", "print_sequence"])]
    preset: Option<String>,

    /// A scenario file (JSON, the format --print-preset prints) instead of a preset.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,

    /// Print a preset's scenario as JSON (a starting point for --config) and exit.
    #[arg(long, value_name = "NAME", exclusive = true)]
    print_preset: Option<String>,

    /// Number of samples, at most 10 000 000 [default with --platform-sequence: 67, the
    /// paper's].
    #[arg(long, required_unless_present_any = ["print_preset", "platform_sequence", "sequence", "print_sequence"], value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    count: Option<u64>,

    /// Render an approach sequence (full frames in time order, with timestamps): the
    /// sequence preset of the scenario's name (flight, hard, platform) unless
    /// --sequence-config is given.
    #[arg(long, conflicts_with_all = ["platform_sequence", "count", "crop", "margin"])]
    sequence: bool,

    /// Number of frames of the sequence (the approach is fitted into them) [default: the
    /// sequence's, 300 for flight].
    #[arg(long, value_name = "N", requires = "sequence", value_parser = clap::value_parser!(u64).range(1..))]
    frames: Option<u64>,

    /// Frames per second of the sequence [default: the sequence's, 30].
    #[arg(long, value_name = "F", requires = "sequence")]
    fps: Option<f64>,

    /// A sequence file (JSON, the format --print-sequence prints) instead of the preset.
    #[arg(long, value_name = "FILE", requires = "sequence")]
    sequence_config: Option<PathBuf>,

    /// Print a sequence preset as JSON (a starting point for --sequence-config) and exit.
    #[arg(long, value_name = "NAME", exclusive = true)]
    print_sequence: Option<String>,

    /// Make the platform experiment's measurement sequence (section VI-B: head-on, tilted,
    /// self-occluded and illumination-changed views of one drogue held by robot 1, seen from
    /// robot 2's flange), with each image's reference position from the robots' transforms
    /// (equations 18–19). Full frames unless --crop is given.
    #[arg(long)]
    platform_sequence: bool,

    /// Hand-eye calibration error of the platform sequence's reference: rotation, degrees.
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.2,
        requires = "platform_sequence"
    )]
    hand_eye_rotation: f64,

    /// Hand-eye calibration error of the platform sequence's reference: translation, mm.
    #[arg(
        long,
        value_name = "MM",
        default_value_t = 1.0,
        requires = "platform_sequence"
    )]
    hand_eye_translation: f64,

    /// Seed of the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,

    /// Output folder; refused if it exists and is not empty (see --force, --resume).
    #[arg(long, value_name = "DIR", required_unless_present_any = ["print_preset", "print_sequence"])]
    out: Option<PathBuf>,

    /// Side of the square training crops, pixels [default: 96].
    #[arg(long, value_name = "PX", conflicts_with = "full_frame")]
    crop: Option<u32>,

    /// Margin of a crop on each side of the rim box, as a fraction of the box's larger side.
    #[arg(long, default_value_t = 0.25, conflicts_with = "full_frame")]
    margin: f64,

    /// Store whole camera frames instead of crops.
    #[arg(long)]
    full_frame: bool,

    /// Drogue-free whole frames (the detector's negatives): each sample's scene with the
    /// drogue and hose turned out of view, the sky, tanker, probe or room as drawn; the
    /// images get no annotation.
    #[arg(long, requires = "full_frame", conflicts_with_all = ["platform_sequence", "sequence"])]
    no_drogue: bool,

    /// Landmark scheme of the labels: major-axis (the paper's) or image-axis.
    #[arg(long, default_value = "major-axis", value_parser = parse_scheme)]
    scheme: LandmarkScheme,

    /// Store 8-bit grey images instead of RGB.
    #[arg(long)]
    grey: bool,

    /// Sub-samples per axis where the surface under a pixel changes (antialiasing).
    #[arg(long, value_name = "K", default_value_t = 3)]
    supersampling: u32,

    /// Write into a non-empty folder: this run's files are replaced, nothing else is touched.
    #[arg(long, conflicts_with = "resume")]
    force: bool,

    /// Continue an interrupted run with the same settings, keeping images already written.
    #[arg(long)]
    resume: bool,

    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
}

fn parse_scheme(s: &str) -> std::result::Result<LandmarkScheme, String> {
    s.parse::<LandmarkScheme>().map_err(|e| e.to_string())
}

/// Run `drogue synth`.
pub fn run(args: &SynthArgs) -> Result<ExitCode> {
    if let Some(name) = &args.print_preset {
        outln!(
            "{}",
            serde_json::to_string_pretty(&Scenario::preset(name)?)?
        );
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(name) = &args.print_sequence {
        outln!(
            "{}",
            serde_json::to_string_pretty(&SequenceSpec::preset(name)?)?
        );
        return Ok(ExitCode::SUCCESS);
    }
    let scenario = match (&args.preset, &args.config) {
        (Some(name), _) => Scenario::preset(name)?,
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            let scenario: Scenario = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a valid scenario", path.display()))?;
            scenario
                .validate()
                .with_context(|| format!("{}", path.display()))?;
            scenario
        }
        (None, None) => bail!("give --preset or --config"),
    };
    if args.sequence {
        return run_sequence(args, scenario);
    }
    let count = match (args.count, args.platform_sequence) {
        (Some(c), _) => c,
        (None, true) => 67,
        (None, false) => bail!("--count is required"),
    };
    let Some(out) = &args.out else {
        bail!("--out is required");
    };
    if args.platform_sequence
        && !(args.hand_eye_rotation.is_finite()
            && args.hand_eye_rotation >= 0.0
            && args.hand_eye_translation.is_finite()
            && args.hand_eye_translation >= 0.0)
    {
        bail!("--hand-eye-rotation and --hand-eye-translation must be finite and ≥ 0");
    }
    let full_frame = args.full_frame || (args.platform_sequence && args.crop.is_none());
    let spec = DatasetSpec {
        scenario,
        count,
        seed: args.seed,
        options: SampleOptions {
            framing: if full_frame {
                Framing::FullFrame
            } else {
                Framing::Crop {
                    size: args.crop.unwrap_or(96),
                    margin: args.margin,
                }
            },
            scheme: args.scheme,
            grey: args.grey,
            supersampling: args.supersampling,
        },
        platform: args
            .platform_sequence
            .then_some(drogue_synth::HandEyeError {
                rotation_deg: args.hand_eye_rotation,
                translation_mm: args.hand_eye_translation,
            }),
        drogue_free: args.no_drogue,
    };
    // One writer at a time: a second run into the folder is refused while this one runs.
    let _lock = lock_output(out)?;
    let bar = progress_bar(count, "samples", &spec.scenario.name)?;
    let pool = thread_pool(args)?;
    let start = std::time::Instant::now();
    let summary =
        pool.install(|| write_dataset(&spec, out, existing(args), |n| bar.set_position(n)))?;
    bar.finish_and_clear();
    Ok(report(&summary, "samples", out, start))
}

/// The output folder's lock ([`drogue_data::FolderLock`]); none for a path that is a file
/// (the writer refuses it, saying so).
fn lock_output(out: &std::path::Path) -> Result<Option<drogue_data::FolderLock>> {
    if out.is_file() {
        return Ok(None);
    }
    Ok(Some(drogue_data::FolderLock::acquire(out)?))
}

fn existing(args: &SynthArgs) -> Existing {
    if args.resume {
        Existing::Resume
    } else if args.force {
        Existing::Force
    } else {
        Existing::Refuse
    }
}

fn progress_bar(count: u64, unit: &str, name: &str) -> Result<ProgressBar> {
    let bar = ProgressBar::new(count);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{prefix}} [{{bar:40}}] {{pos}}/{{len}} {unit}, {{per_sec}}, eta {{eta}}"
        ))
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("synth {name}"));
    Ok(bar)
}

fn thread_pool(args: &SynthArgs) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("starting worker threads")
}

fn report(
    summary: &DatasetSummary,
    unit: &str,
    out: &std::path::Path,
    start: std::time::Instant,
) -> ExitCode {
    let seconds = start.elapsed().as_secs_f64();
    eprintln!(
        "wrote {} {unit} to {} in {seconds:.1} s ({:.0} {unit}/s){}",
        summary.written,
        out.display(),
        (summary.written - summary.resumed) as f64 / seconds.max(1e-9),
        if summary.resumed > 0 {
            format!(", {} kept from the interrupted run", summary.resumed)
        } else {
            String::new()
        }
    );
    if summary.unannotated > 0 {
        eprintln!(
            "note: {} {unit} show no drogue (wholly outside the image) and have no annotation",
            summary.unannotated
        );
    }
    for (index, why) in &summary.failures {
        eprintln!("error: {} {index}: {why}", unit.trim_end_matches('s'));
    }
    if summary.failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// `drogue synth --sequence`.
fn run_sequence(args: &SynthArgs, scenario: Scenario) -> Result<ExitCode> {
    let Some(out) = &args.out else {
        bail!("--out is required");
    };
    let mut sequence = match &args.sequence_config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            serde_json::from_str::<SequenceSpec>(&text)
                .with_context(|| format!("{}: not a valid sequence", path.display()))?
        }
        None => SequenceSpec::preset(&scenario.name).with_context(|| {
            format!(
                "no sequence preset for scenario `{}`: give --sequence-config FILE (see --print-sequence flight)",
                scenario.name
            )
        })?,
    };
    if let Some(frames) = args.frames {
        sequence.frames = frames;
    }
    if let Some(fps) = args.fps {
        sequence.fps = fps;
    }
    let source = args
        .sequence_config
        .as_ref()
        .map_or_else(|| "--sequence".to_string(), |p| p.display().to_string());
    sequence.validate().with_context(|| source.clone())?;
    let run = SequenceRun {
        scenario,
        sequence,
        seed: args.seed,
        options: SampleOptions {
            framing: Framing::FullFrame,
            scheme: args.scheme,
            grey: args.grey,
            supersampling: args.supersampling,
        },
    };
    // One writer at a time: a second run into the folder is refused while this one runs.
    let _lock = lock_output(out)?;
    let bar = progress_bar(run.sequence.frames, "frames", &run.scenario.name)?;
    let pool = thread_pool(args)?;
    let start = std::time::Instant::now();
    let summary =
        pool.install(|| write_sequence(&run, out, existing(args), |n| bar.set_position(n)))?;
    bar.finish_and_clear();
    Ok(report(&summary, "frames", out, start))
}
