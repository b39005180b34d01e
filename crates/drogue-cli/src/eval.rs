//! `drogue eval`: landmark errors of trained networks (Tables II and III of the paper).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use drogue_landmarks::{
    Evaluation, LabelledDrogue, LandmarkModel, Split, load_labelled, load_model,
};

/// Which images of the datasets to evaluate on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// The test split (1 of 5 images, never trained or validated on).
    Test,
    /// The validation split.
    Validation,
    /// The training split.
    Train,
    /// Every image (for datasets of their own, e.g. a held-out seed).
    All,
}

/// Evaluate landmark networks on labelled datasets (Tables II and III of the paper).
///
/// Equations 16–17 per landmark (Table II's layout: 16 hub, 32
/// rim, mean), the scheme-free error (mean distance of the predicted points to the true
/// ellipses), a breakdown by condition (occlusion, self-occlusion, tilt, scale, glare, low
/// light), and the comparison of architectures (Table III's layout). Errors are fractions of
/// the box width, printed as %.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Dataset folders (repeat for several).
    #[arg(long = "data", value_name = "DIR", required = true)]
    data: Vec<PathBuf>,

    /// Model folders (repeat to compare) [default: the shipped MPDCNN, models/mpdcnn, or
    /// $DROGUE_MODEL].
    #[arg(long = "model", value_name = "DIR")]
    models: Vec<PathBuf>,

    /// Which images.
    #[arg(long, value_enum, default_value_t = Which::Test)]
    split: Which,

    /// Print the per-landmark table (Table II) too.
    #[arg(long)]
    per_landmark: bool,

    /// Print JSON instead of tables: `landmark_error` and `ellipse_error` of the first model,
    /// and every model's full evaluation under `models`.
    #[arg(long)]
    json: bool,
}

/// The shipped landmark model's folder, or `$DROGUE_MODEL` ([`crate::models`]).
pub fn default_model() -> PathBuf {
    crate::models::shipped(crate::models::Shipped::Landmarks)
}

/// Load a landmark network's folder, with an error that names it and says what to do.
pub fn load_network(dir: &Path) -> Result<drogue_landmarks::Network> {
    if drogue_landmarks::is_lbf(dir) {
        bail!(
            "{}: is an LBF model; this command runs a landmark network (LBF models are for \
             `drogue eval` and `drogue experiment landmarks`)",
            dir.display()
        );
    }
    load_model(dir).with_context(|| {
        format!(
            "loading the landmark model {} (train one with `drogue train`, or pass --model; {})",
            dir.display(),
            crate::models::searched(crate::models::Shipped::Landmarks)
        )
    })
}

/// Load a landmark model folder of any kind (a network or LBF), with an error that names
/// it and says what to do.
pub fn load_landmark_model(dir: &Path) -> Result<LandmarkModel> {
    LandmarkModel::load(dir).with_context(|| {
        format!(
            "loading the landmark model {} (train one with `drogue train`, or pass --model; {})",
            dir.display(),
            crate::models::searched(crate::models::Shipped::Landmarks)
        )
    })
}

fn pct(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |x| format!("{:.2}", 100.0 * x))
}

/// The drogues of `split` in the datasets `data`, and how many records were left out or
/// skipped (each is warned about, with its id).
pub fn load_drogues(data: &[PathBuf], split: Which) -> Result<(Vec<LabelledDrogue>, usize)> {
    let mut drogues = Vec::new();
    let mut left_out = 0;
    for dir in data {
        let (all, skipped) =
            load_labelled(dir).with_context(|| format!("reading {}", dir.display()))?;
        for s in &skipped {
            eprintln!("warning: {}: skipped {s}", dir.display());
        }
        left_out += skipped.len();
        drogues.extend(all.into_iter().filter(|d| match split {
            Which::All => true,
            Which::Test => Split::of(d.image_id) == Split::Test,
            Which::Validation => Split::of(d.image_id) == Split::Validation,
            Which::Train => Split::of(d.image_id) == Split::Train,
        }));
    }
    if drogues.is_empty() {
        bail!("no images in the {split:?} split of the datasets");
    }
    Ok((drogues, left_out))
}

/// Evaluate every model on `drogues`; where SC1 and SC2 are both among them, their
/// combination (the single-network baseline of all 48 landmarks) is appended.
pub fn evaluate_models(
    models: &[PathBuf],
    drogues: &[LabelledDrogue],
) -> Result<Vec<(PathBuf, Evaluation)>> {
    let mut evaluations: Vec<(PathBuf, Evaluation)> = Vec::new();
    for dir in models {
        let model = load_landmark_model(dir)?;
        let scheme = model.scheme();
        if drogues.iter().any(|d| d.scheme != scheme) {
            eprintln!(
                "warning: {} was trained on `{scheme}` labels, some images are labelled in another scheme: \
                 its landmark error counts that difference (the scheme-free error does not)",
                dir.display()
            );
        }
        evaluations.push((dir.clone(), model.evaluate(drogues)?));
    }
    let find = |arch: &str| {
        evaluations
            .iter()
            .find(|(_, e)| e.arch == arch)
            .map(|(_, e)| e)
    };
    let combined = match (find("sc1"), find("sc2")) {
        (Some(a), Some(b)) => {
            let mut per_landmark = a.per_landmark.clone();
            per_landmark[16..].copy_from_slice(&b.per_landmark[16..]);
            let values: Vec<f64> = per_landmark.iter().flatten().copied().collect();
            Some(Evaluation {
                arch: "sc1+sc2".into(),
                images: a.images,
                landmark_error: values.iter().sum::<f64>() / values.len().max(1) as f64,
                ellipse_error: (16.0 * a.ellipse_error + 32.0 * b.ellipse_error) / 48.0,
                inner_error: a.inner_error,
                outer_error: b.outer_error,
                per_landmark,
                by_condition: Vec::new(),
            })
        }
        _ => None,
    };
    if let Some(c) = combined {
        evaluations.push((PathBuf::from("(sc1 + sc2)"), c));
    }
    Ok(evaluations)
}

/// Run `drogue eval`.
pub fn run(args: &EvalArgs) -> Result<ExitCode> {
    let models = if args.models.is_empty() {
        vec![default_model()]
    } else {
        args.models.clone()
    };
    let (drogues, left_out) = load_drogues(&args.data, args.split)?;
    let evaluations = evaluate_models(&models, &drogues)?;
    // Scored without the records left out; the exit status says some were.
    let status = if left_out > 0 {
        eprintln!(
            "{left_out} record(s) left out (named above); the other {} drogue(s) were scored",
            drogues.len()
        );
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        let first = &evaluations[0].1;
        let value = serde_json::json!({
            "landmark_error": first.landmark_error,
            "ellipse_error": first.ellipse_error,
            "images": first.images,
            "left_out": left_out,
            "split": format!("{:?}", args.split).to_lowercase(),
            "models": evaluations.iter().map(|(p, e)| serde_json::json!({"model": p, "evaluation": e})).collect::<Vec<_>>(),
        });
        writeln!(out, "{}", serde_json::to_string(&value)?)?;
        return Ok(status);
    }
    writeln!(
        out,
        "Landmark errors, % of the box width ({} images, {:?} split)",
        drogues.len(),
        args.split
    )?;
    writeln!(out)?;
    writeln!(
        out,
        "{:<36} {:<8} {:>10} {:>8} {:>8} {:>12}",
        "model", "arch", "e (eq. 16)", "hub", "rim", "scheme-free"
    )?;
    for (path, e) in &evaluations {
        writeln!(
            out,
            "{:<36} {:<8} {:>10} {:>8} {:>8} {:>12}",
            path.display().to_string(),
            e.arch,
            pct(Some(e.landmark_error)),
            pct(e.inner_error),
            pct(e.outer_error),
            pct(Some(e.ellipse_error))
        )?;
    }
    if args.per_landmark {
        writeln!(out)?;
        write!(out, "{:<10}", "landmark")?;
        for (_, e) in &evaluations {
            write!(out, " {:>9}", e.arch)?;
        }
        writeln!(out)?;
        for i in 0..48 {
            let name = if i < 16 {
                format!("inner {:02}", i + 1)
            } else {
                format!("outer {:02}", i - 15)
            };
            write!(out, "{name:<10}")?;
            for (_, e) in &evaluations {
                write!(out, " {:>9}", pct(e.per_landmark[i]))?;
            }
            writeln!(out)?;
        }
    }
    let first = &evaluations[0];
    if !first.1.by_condition.is_empty() {
        writeln!(out)?;
        writeln!(out, "By condition ({}):", first.0.display())?;
        writeln!(
            out,
            "{:<16} {:<20} {:>7} {:>10} {:>12}",
            "condition", "group", "images", "e", "scheme-free"
        )?;
        for (c, g, v) in &first.1.by_condition {
            writeln!(
                out,
                "{c:<16} {g:<20} {:>7} {:>10} {:>12}",
                v.images,
                pct(Some(v.landmark_error)),
                pct(Some(v.ellipse_error))
            )?;
        }
    }
    Ok(status)
}
