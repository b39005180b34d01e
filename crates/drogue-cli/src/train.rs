//! `drogue train`: train MPDCNN or a baseline on datasets, with the paper's three-step strategy.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_landmarks::{
    Arch, LabelledDrogue, NetConfig, Split, Start, TrainConfig, load_labelled, train,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

/// Train a landmark network on one or more datasets (their train split; the validation
/// split is used to report progress, the test split is left for `drogue eval`).
///
/// The three-step strategy of the paper (--three-step with --arch mpdcnn): train SC1 (hub)
/// and SC2 (rim) into OUT/steps/sc1 and OUT/steps/sc2, initialise MPDCNN's two branches
/// from them, then train MPDCNN with equation 1 into OUT. Checkpoints are written
/// atomically; --resume continues an interrupted run (each step of it). The same seed
/// gives the same model.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folders (repeat for several; samples of all are pooled).
    #[arg(long = "data", value_name = "DIR", required = true)]
    data: Vec<PathBuf>,

    /// Method: the networks mpdcnn, sc1, sc2, flownet, smnet, svnet, smcnet, tnet, sdn, the
    /// cascaded CNN cascnn, the cascaded FCN casfcn, or the non-deep LBF cascade lbf
    /// (docs/NETWORK.md).
    #[arg(long, default_value = "mpdcnn", value_parser = |s: &str| s.parse::<Method>())]
    arch: Method,

    /// The settings of LBF (--arch lbf) or of a cascade (--arch cascnn, casfcn): a JSON file
    /// naming only what it changes, e.g. {"stages": 6, "ridge": 0.1} or {"levels": [{"patch":
    /// 0.3, "shift": 0.05, "iterations": 2000}]}; fields and defaults in docs/NETWORK.md.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,

    /// Output folder (the model, its config, the optimiser state and the training record).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,

    /// Train SC1 and SC2 first and start MPDCNN's branches from them (the paper's strategy).
    #[arg(long)]
    three_step: bool,

    /// Steps (batches) to train [default: 6000; with --three-step each single network gets
    /// half as many]. Networks only.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    iterations: Option<u64>,

    /// Samples per step (1–4096) [default: 128]. Networks only.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    batch: Option<u64>,

    /// Initial learning rate of Adam [default: 0.001]. Networks only.
    #[arg(long, value_name = "RATE")]
    lr: Option<f32>,

    /// Multiply the learning rate by --gamma every this many steps [default: a third of the
    /// iterations; with --resume, the interrupted run's].
    #[arg(long, value_name = "STEPS")]
    step_every: Option<u64>,

    /// Factor of the step schedule [default: 0.1]. Networks only.
    #[arg(long)]
    gamma: Option<f32>,

    /// Side of the network's square input, pixels (16–256; the layer sizes scale with it).
    #[arg(long, value_name = "PX", default_value_t = 64, value_parser = clap::value_parser!(u64).range(16..=256))]
    input: u64,

    /// Seed of the initial weights, the batch order and the augmentation.
    #[arg(long, default_value_t = 0)]
    seed: u64,

    /// With --three-step, also start MPDCNN's heads from SC1's and SC2's heads (fc1 on their
    /// own branch's features, zero on the other's), not only the branches: MPDCNN then starts
    /// where the single networks ended.
    #[arg(long, requires = "three_step")]
    transfer_heads: bool,

    /// Start from a trained model of the same architecture (fine-tuning).
    #[arg(long, value_name = "DIR", conflicts_with = "three_step")]
    fine_tune: Option<PathBuf>,

    /// Box jitter of the augmentation: the box's centre moves by up to this share of its
    /// size and each side scales by up to this share. The default suits a given or
    /// refined box; a network that refines the detector's coarse box trains with ~0.3.
    #[arg(long, default_value_t = 0.05, value_parser = jitter_share)]
    jitter: f64,

    /// Validate (and write a checkpoint) every this many steps [default: 250]. Networks
    /// only (LBF validates and writes a checkpoint after every stage).
    #[arg(long, value_name = "STEPS")]
    validate_every: Option<u64>,

    /// Continue an interrupted run in OUT.
    #[arg(long, conflicts_with = "force")]
    resume: bool,

    /// Train into a non-empty OUT (its model files are replaced).
    #[arg(long)]
    force: bool,
}

/// What `--arch` names: a network architecture or LBF.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// A landmark network.
    Network(Arch),
    /// The LBF cascade.
    Lbf,
    /// The cascaded CNN or FCN.
    Cascade(drogue_landmarks::CascadeArch),
}

/// What a cascade is called in messages.
fn cascade_name(arch: drogue_landmarks::CascadeArch) -> &'static str {
    match arch {
        drogue_landmarks::CascadeArch::Cascnn => "the cascaded CNN",
        drogue_landmarks::CascadeArch::Casfcn => "the cascaded FCN",
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "lbf" {
            return Ok(Method::Lbf);
        }
        for cascade in drogue_landmarks::CascadeArch::ALL {
            if s == cascade.name() {
                return Ok(Method::Cascade(cascade));
            }
            if [cascade.level1(), cascade.refiner()]
                .map(|a| a.name())
                .contains(&s)
            {
                return Err(format!(
                    "`{s}` is a part of {}: train the cascade with --arch {}",
                    cascade_name(cascade),
                    cascade.name()
                ));
            }
        }
        s.parse::<Arch>()
            .map(Method::Network)
            .map_err(|e| format!("{e}, cascnn, casfcn or lbf"))
    }
}

impl TrainArgs {
    fn iterations(&self) -> u64 {
        self.iterations.unwrap_or(6000)
    }
    fn batch(&self) -> u64 {
        self.batch.unwrap_or(128)
    }
    fn lr(&self) -> f32 {
        self.lr.unwrap_or(1e-3)
    }
    fn gamma(&self) -> f32 {
        self.gamma.unwrap_or(0.1)
    }
    fn validate_every(&self) -> u64 {
        self.validate_every.unwrap_or(250)
    }
}

/// A progress bar of `len` units drawn with `template`, labelled `prefix`.
fn progress_bar(len: u64, template: &str, prefix: &str) -> Result<ProgressBar> {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(template)
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    Ok(bar)
}

/// A settings error, named by the --config file it came from.
fn in_settings(args: &TrainArgs, e: drogue_nn::NnError) -> anyhow::Error {
    match &args.config {
        Some(path) => anyhow::anyhow!("{}: {e}", path.display()),
        None => anyhow::anyhow!("{e}"),
    }
}

fn jitter_share(s: &str) -> std::result::Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..0.5).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be within [0, 0.5), got {v}"))
    }
}

fn network_config(
    arch: Arch,
    input: usize,
    seed: u64,
    scheme: drogue_geometry::LandmarkScheme,
) -> NetConfig {
    let mut c = NetConfig::preset(arch);
    if input != c.input {
        // Keep the layer structure, scale conv1's kernel with the input.
        c.convs[0].kernel = ((input as f64 / 64.0) * 5.0).round().clamp(2.0, 7.0) as usize;
        c.input = input;
    }
    c.seed = seed;
    c.scheme = scheme;
    c
}

fn run_one(
    args: &TrainArgs,
    arch: Arch,
    iterations: u64,
    out: &Path,
    start: &Start,
    train_set: &[LabelledDrogue],
    validation: &[LabelledDrogue],
) -> Result<f64> {
    let scheme = train_set.first().map(|d| d.scheme).unwrap_or_default();
    // A resumed run keeps the schedule it started with (a third of its first --iterations),
    // so that --iterations alone can extend it.
    let saved_step_every = || -> Option<u64> {
        let text = std::fs::read_to_string(out.join("train.json")).ok()?;
        serde_json::from_str::<serde_json::Value>(&text)
            .ok()?
            .get("step_every")?
            .as_u64()
    };
    let step_every = args
        .step_every
        .or_else(|| {
            if start.resume {
                saved_step_every()
            } else {
                None
            }
        })
        .unwrap_or((iterations / 3).max(1));
    let config = TrainConfig {
        batch: args.batch() as usize,
        learning_rate: args.lr(),
        step_every,
        gamma: args.gamma(),
        iterations,
        validate_every: args.validate_every(),
        checkpoint_every: args.validate_every(),
        seed: args.seed,
        ..TrainConfig::paper(network_config(arch, args.input as usize, args.seed, scheme))
    };
    let config = TrainConfig {
        augmentation: drogue_landmarks::Augmentation {
            jitter: args.jitter,
            ..config.augmentation
        },
        ..config
    };
    config.validate()?;
    let bar = progress_bar(
        iterations,
        "{prefix:>8} [{bar:30}] {pos}/{len} steps, {per_sec}, eta {eta}  {msg}",
        arch.name(),
    )?;
    let started = std::time::Instant::now();
    // The first step this process runs (later than 1 when resumed).
    let first_step = FirstStep::default();
    let state = train(&config, train_set, validation, out, start, |p| {
        first_step.saw(p.step, &bar);
        bar.set_message(format!(
            "loss {:.4}{}",
            p.loss,
            p.validation
                .map(|v| format!(", validation e {:.2} %", 100.0 * v))
                .unwrap_or_default()
        ));
    })?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let validation_error = state.validation.last().map(|v| v.1).unwrap_or(f64::NAN);
    let steps_this_run = first_step.steps_to(state.step);
    let record = json!({
        "arch": arch.name(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "data": args.data,
        "training_samples": train_set.len(),
        "validation_samples": validation.len(),
        "iterations": iterations,
        "batch": args.batch(),
        "learning_rate": args.lr(),
        "step_every": step_every,
        "gamma": args.gamma(),
        "final_validation_landmark_error": validation_error,
        "steps_this_run": steps_this_run,
        "resumed_at_step": first_step.resumed_at(),
        "seconds_this_run": seconds,
        "samples_per_second_this_run": (steps_this_run as f64 * args.batch() as f64) / seconds.max(1e-9),
    });
    // A resumed run that had nothing left to do keeps the record of the run that did it.
    let record_file = out.join("training.json");
    if steps_this_run > 0 || !record_file.is_file() {
        drogue_data::write_json_atomic(&record_file, &record)?;
    }
    eprintln!(
        "{}: {} steps, validation landmark error e = {:.2} % → {}",
        arch.name(),
        state.step,
        100.0 * validation_error,
        out.display()
    );
    Ok(validation_error)
}

/// The drogues labelled in one scheme: the fine-tuned model's (`fine_tune`), else the first
/// drogue's. Drogues labelled in another scheme get their landmarks regenerated from their
/// ellipses (said on stderr): a network trained on mixed orderings would learn their average.
fn in_one_scheme(
    train_set: Vec<LabelledDrogue>,
    validation: Vec<LabelledDrogue>,
    fine_tune: Option<&Path>,
) -> Result<(Vec<LabelledDrogue>, Vec<LabelledDrogue>)> {
    let scheme = match fine_tune {
        Some(dir) => {
            drogue_landmarks::load_config(dir)
                .with_context(|| format!("reading the model to fine-tune, {}", dir.display()))?
                .scheme
        }
        None => match train_set.first() {
            Some(d) => d.scheme,
            None => return Ok((train_set, validation)),
        },
    };
    let others = train_set
        .iter()
        .chain(&validation)
        .filter(|d| d.scheme != scheme)
        .count();
    if others > 0 {
        eprintln!(
            "note: {others} drogue(s) labelled in another scheme than {scheme}{}: their \
             landmarks are regenerated in {scheme} from their ellipses",
            if fine_tune.is_some() {
                " (the model's)"
            } else {
                ""
            }
        );
    }
    let relabel = |set: Vec<LabelledDrogue>| -> Vec<LabelledDrogue> {
        set.into_iter().map(|d| d.in_scheme(scheme)).collect()
    };
    Ok((relabel(train_set), relabel(validation)))
}

/// Refuse to train into a non-empty output folder unless resuming or forced.
pub fn refuse_non_empty(out: &Path, resume: bool, force: bool) -> Result<()> {
    if out.is_dir() && std::fs::read_dir(out)?.next().is_some() && !resume && !force {
        bail!(
            "{}: exists and is not empty (use --resume to continue a run or --force to replace it)",
            out.display()
        );
    }
    Ok(())
}

/// Whether `dir` holds a training state (a run begun there).
fn has_state(dir: &Path) -> bool {
    drogue_nn::has_checkpoint(dir)
}

/// The steps a training folder's checkpoint says were done.
fn steps_done(dir: &Path) -> Option<u64> {
    drogue_nn::checkpoint_step(dir)
}

/// Run `drogue train`.
pub fn run(args: &TrainArgs) -> Result<ExitCode> {
    refuse_non_empty(&args.out, args.resume, args.force)?;
    let _lock = drogue_data::FolderLock::acquire(&args.out)?;
    if args.resume {
        // Checkpoints interrupted while they replaced the last ones are finished first.
        for dir in [
            args.out.clone(),
            args.out.join("steps/sc1"),
            args.out.join("steps/sc2"),
        ] {
            if dir.is_dir() {
                drogue_nn::recover_checkpoint(&dir)?;
            }
        }
    }
    let arch = match args.arch {
        Method::Lbf | Method::Cascade(_) => None,
        Method::Network(arch) => Some(arch),
    };
    check_flags(args)?;
    if args.three_step && arch != Some(Arch::Mpdcnn) {
        bail!("--three-step trains MPDCNN (use --arch mpdcnn)");
    }
    let lbf_config = match args.arch {
        Method::Lbf => Some(lbf_config(args)?),
        _ => None,
    };
    let cascade_config = match args.arch {
        Method::Cascade(cascade) => Some(cascade_config(args, cascade)?),
        _ => None,
    };
    let mut train_set = Vec::new();
    let mut validation = Vec::new();
    for dir in &args.data {
        let (drogues, skipped) =
            load_labelled(dir).with_context(|| format!("reading {}", dir.display()))?;
        for s in &skipped {
            eprintln!("warning: {}: skipped {s}", dir.display());
        }
        for d in drogues {
            match Split::of(d.image_id) {
                Split::Train => train_set.push(d),
                Split::Validation => validation.push(d),
                Split::Test => {}
            }
        }
    }
    eprintln!(
        "{} training and {} validation samples from {} dataset(s)",
        train_set.len(),
        validation.len(),
        args.data.len()
    );
    let (train_set, validation) = in_one_scheme(train_set, validation, args.fine_tune.as_deref())?;
    let arch = match (arch, lbf_config, cascade_config) {
        (Some(arch), _, _) => arch,
        (None, Some(config), _) => return run_lbf(args, config, &train_set, &validation),
        (None, None, Some(config)) => return run_cascade(args, config, &train_set, &validation),
        (None, None, None) => bail!("no method to train"),
    };
    let (arch, start) = if args.three_step {
        let steps = args.out.join("steps");
        let single = (args.iterations() / 2).max(1);
        let sc1 = steps.join("sc1");
        let sc2 = steps.join("sc2");
        if args.resume && ![&sc1, &sc2, &args.out].iter().any(|d| has_state(d)) {
            bail!(
                "{}: --resume: nothing to resume (no training state in it or in its steps/):                  train without --resume",
                args.out.display()
            );
        }
        // On --resume, a finished step is kept as it is, an interrupted one continued, one
        // not yet begun started.
        for (arch, dir) in [(Arch::Sc1, &sc1), (Arch::Sc2, &sc2)] {
            if args.resume && steps_done(dir).is_some_and(|s| s >= single) {
                eprintln!(
                    "{}: finished earlier, kept → {}",
                    arch.name(),
                    dir.display()
                );
                continue;
            }
            let start = Start {
                resume: args.resume && has_state(dir),
                ..Default::default()
            };
            run_one(args, arch, single, dir, &start, &train_set, &validation)?;
        }
        let start = Start {
            resume: args.resume && has_state(&args.out),
            fine_tune: None,
            branches: vec![("inner".into(), sc1), ("outer".into(), sc2)],
            transfer_heads: args.transfer_heads,
        };
        (Arch::Mpdcnn, start)
    } else {
        let start = Start {
            resume: args.resume,
            fine_tune: args.fine_tune.clone(),
            branches: Vec::new(),
            transfer_heads: false,
        };
        (arch, start)
    };
    run_one(
        args,
        arch,
        args.iterations(),
        &args.out,
        &start,
        &train_set,
        &validation,
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Refuse flags the chosen method does not use, rather than ignore them.
fn check_flags(args: &TrainArgs) -> Result<()> {
    let given = |name: &str, set: bool| set.then(|| name.to_string());
    let network_only = [
        given("--iterations", args.iterations.is_some()),
        given("--batch", args.batch.is_some()),
        given("--lr", args.lr.is_some()),
        given("--step-every", args.step_every.is_some()),
        given("--gamma", args.gamma.is_some()),
        given("--validate-every", args.validate_every.is_some()),
        given("--three-step", args.three_step),
        given("--transfer-heads", args.transfer_heads),
        given("--fine-tune", args.fine_tune.is_some()),
    ];
    match args.arch {
        Method::Lbf | Method::Cascade(_) => {
            let used: Vec<String> = network_only.into_iter().flatten().collect();
            if !used.is_empty() {
                bail!(
                    "{} train networks: {} takes its settings from --config (docs/NETWORK.md)",
                    used.join(", "),
                    match args.arch {
                        Method::Cascade(cascade) => cascade_name(cascade),
                        _ => "LBF",
                    }
                );
            }
        }
        Method::Network(arch) => {
            if args.config.is_some() {
                bail!(
                    "--config holds the settings of LBF or a cascade (--arch lbf, cascnn, casfcn); {} takes flags",
                    arch.name()
                );
            }
        }
    }
    Ok(())
}

/// LBF's settings: the defaults, the --config file's changes, then --input, --seed and
/// --jitter.
fn lbf_config(args: &TrainArgs) -> Result<drogue_landmarks::LbfConfig> {
    let mut config: drogue_landmarks::LbfConfig = settings_file(args, "LBF")?;
    config.input = args.input as usize;
    config.seed = args.seed;
    config.augmentation.jitter = args.jitter;
    config.validate().map_err(|e| in_settings(args, e))?;
    Ok(config)
}

/// A `--config` settings file of type `T` over `T`'s defaults, its errors naming the file.
fn settings_file<T: serde::de::DeserializeOwned + Default>(
    args: &TrainArgs,
    what: &str,
) -> Result<T> {
    match &args.config {
        None => Ok(T::default()),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the {what} settings {}", path.display()))?;
            serde_json::from_str(&text).map_err(|e| {
                anyhow::anyhow!(
                    "{}: not {what} settings: {e} (fields and defaults: docs/NETWORK.md)",
                    path.display()
                )
            })
        }
    }
}

/// A cascade's settings: the defaults, the --config file's changes, then --arch, --input,
/// --seed and --jitter.
fn cascade_config(
    args: &TrainArgs,
    arch: drogue_landmarks::CascadeArch,
) -> Result<drogue_landmarks::CascadeConfig> {
    let mut config: drogue_landmarks::CascadeConfig =
        settings_file(args, &format!("{} cascade", arch.name()))?;
    // `arch` may be left out (--arch chooses) but must not name the other cascade.
    if let Some(path) = &args.config {
        let named = std::fs::read_to_string(path)
            .ok()
            .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
            .and_then(|v| v.get("arch").cloned());
        if named.is_some() && config.arch != arch {
            bail!(
                "{}: `arch` says {}, but --arch {} (leave `arch` out: --arch chooses the cascade)",
                path.display(),
                config.arch.name(),
                arch.name()
            );
        }
    }
    config.arch = arch;
    config.input = args.input as usize;
    config.seed = args.seed;
    config.jitter = args.jitter;
    config.validate().map_err(|e| in_settings(args, e))?;
    Ok(config)
}

/// Train a cascade (CNN or FCN) into `args.out`: its first level (a network run with its own
/// checkpoints in OUT/level1), then each refinement level (a checkpoint each).
fn run_cascade(
    args: &TrainArgs,
    config: drogue_landmarks::CascadeConfig,
    train_set: &[LabelledDrogue],
    validation: &[LabelledDrogue],
) -> Result<ExitCode> {
    let scheme = train_set.first().map(|d| d.scheme).unwrap_or_default();
    let config = drogue_landmarks::CascadeConfig { scheme, ..config };
    let total = config.level1_iterations + 48 * config.levels.len() as u64;
    let name = config.arch.name();
    let bar = progress_bar(total, "{prefix:>8} [{bar:30}] {msg}, eta {eta}", name)?;
    let started = std::time::Instant::now();
    let level1 = config.level1_iterations;
    let (cascade, state) = drogue_landmarks::train_cascade(
        &config,
        train_set,
        validation,
        &args.out,
        args.resume,
        |p| match p {
            drogue_landmarks::CascadeProgress::Level1(p) => {
                bar.set_position(p.step);
                bar.set_message(format!(
                    "level 1, step {}/{}{}",
                    p.step,
                    p.iterations,
                    p.validation
                        .map(|v| format!(", validation e {:.2} %", 100.0 * v))
                        .unwrap_or_default()
                ));
            }
            drogue_landmarks::CascadeProgress::Refiners {
                level,
                done,
                validation_error,
            } => {
                bar.set_position(level1 + 48 * (level as u64 - 2) + done as u64);
                bar.set_message(format!(
                    "level {level}, {done}/48 networks{}",
                    validation_error
                        .map(|v| format!(", validation e {:.2} %", 100.0 * v))
                        .unwrap_or_default()
                ));
            }
        },
    )?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let validation_error = state.validation.last().map(|e| e.1).unwrap_or(f64::NAN);
    let record = json!({
        "arch": name,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "data": args.data,
        "training_samples": train_set.len(),
        "validation_samples": validation.len(),
        "levels": 1 + cascade.config().levels.len(),
        "validation_by_level": state.validation,
        "level_seconds": state.level_seconds,
        "final_validation_landmark_error": validation_error,
        "seconds_this_run": seconds,
    });
    drogue_data::write_json_atomic(&args.out.join("training.json"), &record)?;
    eprintln!(
        "{name}: {} levels, validation landmark error e = {:.2} % → {}",
        1 + cascade.config().levels.len(),
        100.0 * validation_error,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Train LBF into `args.out`, a stage at a time (each stage a checkpoint).
fn run_lbf(
    args: &TrainArgs,
    config: drogue_landmarks::LbfConfig,
    train_set: &[LabelledDrogue],
    validation: &[LabelledDrogue],
) -> Result<ExitCode> {
    let scheme = train_set.first().map(|d| d.scheme).unwrap_or_default();
    if scheme != drogue_geometry::LandmarkScheme::ImageAxis {
        eprintln!(
            "warning: the labels are in the {scheme} scheme: LBF starts every crop from the mean \
             shape, which only means something in the image-axis scheme (drogue synth --scheme \
             image-axis, or relabel with drogue label)"
        );
    }
    let config = drogue_landmarks::LbfConfig { scheme, ..config };
    let bar = progress_bar(
        (config.stages * 48) as u64,
        "{prefix:>8} [{bar:30}] stage {msg}, eta {eta}",
        "lbf",
    )?;
    let started = std::time::Instant::now();
    let last = std::sync::Mutex::new(String::new());
    let (lbf, state) = drogue_landmarks::train_lbf(
        &config,
        train_set,
        validation,
        &args.out,
        args.resume,
        |p| {
            bar.set_position(((p.stage - 1) * 48 + p.forests_done) as u64);
            let mut text = last.lock().unwrap_or_else(|e| e.into_inner());
            if let (Some(t), Some(v)) = (p.train_error, p.validation_error) {
                *text = format!(
                    ", after stage {}: e {:.2} % training, {:.2} % validation",
                    p.stage,
                    100.0 * t,
                    100.0 * v
                );
            }
            bar.set_message(format!("{}/{}{}", p.stage, p.stages, text));
        },
    )?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let validation_error = state.errors.last().map(|e| e.2).unwrap_or(f64::NAN);
    let record = json!({
        "arch": "lbf",
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "data": args.data,
        "training_samples": train_set.len(),
        "training_rows": state.training_rows,
        "validation_samples": validation.len(),
        "stages": lbf.config().stages,
        "errors_by_stage": state.errors,
        "stage_seconds": state.stage_seconds,
        "final_validation_landmark_error": validation_error,
        "seconds_this_run": seconds,
    });
    drogue_data::write_json_atomic(&args.out.join("training.json"), &record)?;
    eprintln!(
        "lbf: {} stages, validation landmark error e = {:.2} % → {}",
        lbf.config().stages,
        100.0 * validation_error,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The first step a training process runs (later than 1 when resumed), seen from its
/// progress reports; shared by `train` and `train-detector` for their records.
#[derive(Debug, Default)]
pub(crate) struct FirstStep(std::cell::Cell<Option<u64>>);

impl FirstStep {
    /// A progress report of `step`: remembered if it is the first, and shown on `bar`.
    pub(crate) fn saw(&self, step: u64, bar: &indicatif::ProgressBar) {
        if self.0.get().is_none() {
            self.0.set(Some(step));
        }
        bar.set_position(step);
    }

    /// The steps this process ran, up to `last`.
    pub(crate) fn steps_to(&self, last: u64) -> u64 {
        self.0.get().map_or(0, |f| last + 1 - f)
    }

    /// The step the run resumed after, if it was resumed.
    pub(crate) fn resumed_at(&self) -> Option<u64> {
        self.0.get().filter(|&f| f > 1).map(|f| f - 1)
    }
}
