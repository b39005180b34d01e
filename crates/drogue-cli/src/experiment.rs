//! `drogue experiment platform | threshold`: the paper's position experiments (section VI-B)
//! on the simulated two-robot platform, with reports (`landmarks` is in `landmarks.rs`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use drogue_geometry::{Camera, DrogueGeometry, MeasureConfig};
use drogue_pipeline::{
    CLOSE_RANGE_M, METHODS, Method, MethodErrors, Pipeline, PlatformRun, SequenceLandmarks,
    best_threshold_range, sequence_landmarks,
};
use drogue_report::{Figure, Page, Panel, Series, Table, colours, write_figure, write_table};
use drogue_synth::{DatasetSpec, Framing, HandEyeError, SampleOptions, Scenario};

/// The paper's experiments (section VI) on simulated data.
#[derive(Debug, Subcommand)]
pub enum Experiment {
    /// Tables II and III: landmark errors of MPDCNN and the baseline networks on held-out data.
    Landmarks(crate::landmarks::LandmarksArgs),
    /// The 67-measurement platform experiment: Fig. 8, Table IV and Fig. 9.
    Platform(PlatformArgs),
    /// Fig. 10: the average relative error as a function of the fusion threshold t.
    Threshold(PlatformArgs),
}

/// Settings shared by the platform experiments.
#[derive(Debug, Args, Clone)]
pub struct PlatformArgs {
    /// A platform sequence dataset (`drogue synth --preset platform --platform-sequence`)
    /// [default: made once with --seed into target/drogue/platform-sequence-SEED].
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,

    /// Seed of the generated sequence (without --data).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,

    /// The landmark model [default: the shipped platform fine-tune, models/mpdcnn-platform].
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,

    /// Fusion threshold t of equations 12–14, pixels.
    #[arg(long, value_name = "PX", default_value_t = 10.0)]
    pub threshold: f64,

    /// Weight of the axial-offset term when the coaxial pair of candidates is chosen.
    #[arg(long, value_name = "W", default_value_t = drogue_geometry::COAXIAL_OFFSET_WEIGHT)]
    pub coaxial_offset_weight: f64,

    /// Write figures (PNG, SVG), tables (Markdown, CSV) and index.html into this folder
    /// [default for the main job: target/drogue/report].
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,

    /// Write into a --report folder that holds files (the report's own are replaced).
    #[arg(long)]
    pub force: bool,

    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// The shipped platform model ([`crate::models`]).
pub fn default_platform_model() -> PathBuf {
    crate::models::shipped(crate::models::Shipped::Platform)
}

/// The platform sequence of `seed`, made (once) under target/drogue.
fn sequence_dataset(seed: u64) -> Result<PathBuf> {
    let dir = crate::models::work_dir().join(format!("platform-sequence-{seed}"));
    let spec = DatasetSpec {
        scenario: Scenario::preset("platform")?,
        count: 67,
        seed,
        options: SampleOptions {
            framing: Framing::FullFrame,
            grey: true,
            scheme: drogue_geometry::LandmarkScheme::ImageAxis,
            ..Default::default()
        },
        platform: Some(HandEyeError::default()),
        drogue_free: false,
    };
    crate::models::generated(
        &spec,
        &dir,
        &format!("the 67-measurement platform sequence (seed {seed})"),
    )?;
    Ok(dir)
}

fn pipeline(args: &PlatformArgs) -> Result<(Pipeline, PathBuf)> {
    let model = args.model.clone().unwrap_or_else(default_platform_model);
    let network = crate::eval::load_network(&model)?;
    let geometry = DrogueGeometry::default().scaled(1.0 / 3.0)?;
    let config = MeasureConfig {
        threshold_px: args.threshold,
        coaxial_offset_weight: args.coaxial_offset_weight,
        ..Default::default()
    };
    Ok((
        Pipeline::new(network, Camera::platform_default(), geometry, config)?,
        model,
    ))
}

fn pct(v: f64) -> String {
    format!("{:.2} %", 100.0 * v)
}

/// Table IV and its companions.
fn table_iv(run: &PlatformRun) -> Table {
    let find = |list: &[MethodErrors], m: Method| list.iter().find(|e| e.method == m).cloned();
    let mut rows = Vec::new();
    for m in METHODS {
        let (Some(r), Some(t), Some(x)) = (
            find(&run.against_reference, m),
            find(&run.tilted, m),
            find(&run.against_truth, m),
        ) else {
            continue;
        };
        let by_distance = |list: &[MethodErrors]| {
            find(list, m)
                .filter(|e| e.measurements > 0)
                .map_or("–".to_string(), |e| pct(e.average_relative_error))
        };
        rows.push(vec![
            m.label().to_string(),
            pct(r.average_relative_error),
            pct(t.average_relative_error),
            by_distance(&run.close),
            by_distance(&run.far),
            pct(r.relative[0]),
            pct(r.relative[1]),
            pct(r.relative[2]),
            format!(
                "{:.1}",
                (r.absolute_mm[0].powi(2) + r.absolute_mm[1].powi(2) + r.absolute_mm[2].powi(2))
                    .sqrt()
            ),
            pct(x.average_relative_error),
            r.measurements.to_string(),
        ]);
    }
    Table {
        title: format!(
            "Table IV: average relative errors against the bench's reference ({} measurements)",
            run.frames.len()
        ),
        header: [
            "method",
            "all",
            "tilted (≥ 10°)",
            &format!("Z < {CLOSE_RANGE_M} m"),
            &format!("Z ≥ {CLOSE_RANGE_M} m"),
            "X",
            "Y",
            "Z",
            "‖mean abs‖ mm",
            "vs exact truth",
            "measured",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

/// The paper's orderings (section VI-B), each with whether it holds here:
/// `(statement with the numbers, holds)`.
fn orderings(run: &PlatformRun) -> Vec<(String, bool)> {
    let get = |list: &[MethodErrors], m: Method| {
        list.iter()
            .find(|e| e.method == m)
            .map_or(f64::NAN, |e| e.average_relative_error)
    };
    let chain = |list: &[MethodErrors], methods: &[Method], set: &str| {
        let values: Vec<f64> = methods.iter().map(|m| get(list, *m)).collect();
        let holds = values.windows(2).all(|w| w[0] < w[1]);
        let text = methods
            .iter()
            .zip(&values)
            .map(|(m, v)| format!("{} {}", m.label(), pct(*v)))
            .collect::<Vec<_>>()
            .join(" < ");
        (format!("{set}: {text}"), holds)
    };
    vec![
        chain(
            &run.against_reference,
            &[Method::Fused, Method::OuterOnly, Method::InnerOnly],
            "all measurements",
        ),
        chain(
            &run.tilted,
            &[Method::Fused, Method::Martinez, Method::Yin],
            "tilted (≥ 10°)",
        ),
    ]
}

/// A line of a position figure: the bench's reference, or a method's positions.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Line {
    Reference,
    Of(Method),
}

fn series(
    run: &PlatformRun,
    line: Line,
    colour: (u8, u8, u8),
    value: impl Fn(&drogue_pipeline::PlatformFrame, [f64; 3]) -> f64,
) -> Series {
    Series {
        name: match line {
            Line::Reference => "reference".to_string(),
            Line::Of(m) => m.label().to_string(),
        },
        points: run
            .frames
            .iter()
            .map(|f| {
                let v = match line {
                    Line::Reference => Some(f.reference),
                    Line::Of(m) => f.positions.as_ref().ok().and_then(|p| p.get(m)),
                };
                (f.measurement as f64, v.map_or(f64::NAN, |v| value(f, v)))
            })
            .collect(),
        colour,
        markers: line != Line::Reference,
    }
}

/// What a figure plots on axis `a` for one frame and one method's position.
type AxisValue = dyn Fn(usize, &drogue_pipeline::PlatformFrame, [f64; 3]) -> f64;

fn position_figures(
    run: &PlatformRun,
    dir: &Path,
    name: &str,
    title: &str,
    methods: &[(Line, (u8, u8, u8))],
) -> Result<Vec<String>> {
    let axes = ["X", "Y", "Z"];
    let mut written = Vec::new();
    let kinds: [(&str, &str, Box<AxisValue>); 3] = [
        ("positions", "position (m)", Box::new(|a, _, v| v[a])),
        (
            "absolute",
            "absolute error (mm)",
            Box::new(|a, f, v| 1000.0 * (v[a] - f.reference[a]).abs()),
        ),
        (
            "relative",
            "relative error (%)",
            Box::new(|a, f, v| 100.0 * (v[a] - f.reference[a]).abs() / f.reference[2]),
        ),
    ];
    for (suffix, unit, value) in kinds.iter() {
        let panels = (0..3)
            .map(|a| Panel {
                title: format!(
                    "{} {}",
                    axes[a],
                    if *suffix == "positions" {
                        "position".to_string()
                    } else {
                        format!("{suffix} error")
                    }
                ),
                y_label: unit.to_string(),
                series: methods
                    .iter()
                    .filter(|(m, _)| *suffix == "positions" || *m != Line::Reference)
                    .map(|(m, c)| series(run, *m, *c, |f, v| value(a, f, v)))
                    .collect(),
                bands: Vec::new(),
            })
            .collect();
        let figure = Figure {
            title: format!("{title}: {suffix}"),
            x_label: "measurement".into(),
            panels,
        };
        let stem = dir.join(format!("{name}_{suffix}"));
        write_figure(&figure, &stem, 1000, 900)?;
        written.push(format!("{name}_{suffix}.png"));
    }
    Ok(written)
}

/// The first measurement of each kind, cropped around its box (25 % margin) and enlarged,
/// with the network's landmarks, the fitted ellipses, the box and the fused hub centre drawn.
fn annotated_frames(
    landmarks: &SequenceLandmarks,
    pipeline: &Pipeline,
    sequence: &Path,
    dir: &Path,
) -> Result<Vec<String>> {
    use drogue_geometry::nalgebra::{Matrix2, Point2, Vector2};
    let mut written = Vec::new();
    let mut kinds_done: Vec<&str> = Vec::new();
    for (frame, result) in &landmarks.frames {
        let Ok(drogue_pipeline::MeasuredFrame {
            landmarks: points,
            bbox,
            ..
        }) = result
        else {
            continue;
        };
        if kinds_done.contains(&frame.kind.as_str()) {
            continue;
        }
        kinds_done.push(&frame.kind);
        let path = sequence.join(&frame.file_name);
        let image = crate::images::open(&path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
            .to_rgb8();
        let m = drogue_geometry::measure(
            pipeline.camera(),
            pipeline.geometry(),
            pipeline.config(),
            points,
            bbox,
        )?;
        let margin = 0.25 * bbox.width.max(bbox.height);
        let x0 = (bbox.x - margin)
            .floor()
            .clamp(0.0, image.width() as f64 - 1.0);
        let y0 = (bbox.y - margin)
            .floor()
            .clamp(0.0, image.height() as f64 - 1.0);
        let x1 = (bbox.x + bbox.width + margin)
            .ceil()
            .clamp(x0 + 1.0, image.width() as f64);
        let y1 = (bbox.y + bbox.height + margin)
            .ceil()
            .clamp(y0 + 1.0, image.height() as f64);
        let crop = image::imageops::crop_imm(
            &image,
            x0 as u32,
            y0 as u32,
            (x1 - x0) as u32,
            (y1 - y0) as u32,
        )
        .to_image();
        let shift = |p: &Point2<f64>| Point2::new(p.x - x0, p.y - y0);
        let moved = |e: &drogue_geometry::Ellipse| {
            e.affine_transformed(&Matrix2::identity(), &Vector2::new(-x0, -y0))
                .ok()
        };
        let overlay = drogue_viz::Overlay {
            bbox: drogue_geometry::BoundingBox::new(
                bbox.x - x0,
                bbox.y - y0,
                bbox.width,
                bbox.height,
            )
            .ok(),
            inner: points.inner().iter().map(|p| (shift(p), 2)).collect(),
            outer: points.outer().iter().map(|p| (shift(p), 2)).collect(),
            inner_ellipse: m.inner.as_ref().ok().and_then(|c| moved(&c.fit.ellipse)),
            outer_ellipse: m.outer.as_ref().ok().and_then(|c| moved(&c.fit.ellipse)),
            marks: pipeline
                .camera()
                .project(&m.position)
                .map(|p| shift(&p))
                .into_iter()
                .collect(),
        };
        let zoom = (360 / crop.width().max(crop.height()).max(1)).clamp(1, 6);
        let drawn = drogue_viz::draw(&crop, &overlay, zoom)?;
        let name = format!("measurement_{:02}_{}.png", frame.measurement, frame.kind);
        drogue_report::write_png(&drawn, &dir.join(&name))?;
        written.push(name);
    }
    Ok(written)
}

fn write_report(
    run: &PlatformRun,
    sweep: Option<&[(f64, f64, [usize; 3])]>,
    examples: (&SequenceLandmarks, &Pipeline),
    dir: &Path,
    model: &Path,
    sequence: &Path,
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let annotated = annotated_frames(examples.0, examples.1, sequence, dir)?;
    let t4 = table_iv(run);
    write_table(&t4, &dir.join("table4"))?;
    let per_frame = Table {
        title: "Per measurement: positions (m) and which case of equation 11 fired".into(),
        header: [
            "#",
            "kind",
            "tilt °",
            "reference X",
            "Y",
            "Z",
            "fused X",
            "Y",
            "Z",
            "case",
            "e1 px",
            "e2 px",
        ]
        .map(String::from)
        .to_vec(),
        rows: run
            .frames
            .iter()
            .map(|f| {
                let mut r = vec![
                    f.measurement.to_string(),
                    f.kind.clone(),
                    format!("{:.1}", f.tilt_deg),
                ];
                r.extend(f.reference.iter().map(|v| format!("{v:.4}")));
                match &f.positions {
                    Ok(p) => {
                        r.extend(p.fused.iter().map(|v| format!("{v:.4}")));
                        r.push(p.fusion.name().to_string());
                        r.push(p.e1.map_or("-".into(), |v| format!("{v:.1}")));
                        r.push(p.e2.map_or("-".into(), |v| format!("{v:.1}")));
                    }
                    Err(e) => {
                        r.extend(["-", "-", "-"].map(String::from));
                        r.push(format!("failed: {e}"));
                        r.extend(["-", "-"].map(String::from));
                    }
                }
                r
            })
            .collect(),
    };
    write_table(&per_frame, &dir.join("measurements"))?;
    let fig8 = position_figures(
        run,
        dir,
        "fig8",
        "Fig. 8: Martinez, Yin and the fused method (and this project's joint fit)",
        &[
            (Line::Reference, colours::REFERENCE),
            (Line::Of(Method::Martinez), colours::MARTINEZ),
            (Line::Of(Method::Yin), colours::YIN),
            (Line::Of(Method::Fused), colours::FUSED),
            (Line::Of(Method::JointFit), colours::JOINT),
        ],
    )?;
    let fig9 = position_figures(
        run,
        dir,
        "fig9",
        "Fig. 9: inner ellipse, outer ellipse and both (and this project's joint fit)",
        &[
            (Line::Reference, colours::REFERENCE),
            (Line::Of(Method::InnerOnly), colours::INNER),
            (Line::Of(Method::OuterOnly), colours::OUTER),
            (Line::Of(Method::Fused), colours::FUSED),
            (Line::Of(Method::JointFit), colours::JOINT),
        ],
    )?;
    let order = Table {
        title: "The paper's orderings on this run".into(),
        header: ["ordering", "here"].map(String::from).to_vec(),
        rows: orderings(run)
            .into_iter()
            .map(|(t, h)| vec![t, if h { "holds" } else { "does not hold" }.to_string()])
            .collect(),
    };
    let mut sections = vec![
        ("Table IV".to_string(), vec![t4, order], Vec::new()),
        ("Fig. 8".to_string(), Vec::new(), fig8),
        ("Fig. 9".to_string(), Vec::new(), fig9),
    ];
    if let Some(sweep) = sweep {
        let figure = Figure {
            title: "Fig. 10: average relative error of the fused method against the threshold t"
                .into(),
            x_label: "threshold t (px)".into(),
            panels: vec![Panel {
                title: "fused, against the reference".into(),
                y_label: "average relative error (%)".into(),
                series: vec![Series {
                    name: "fused".into(),
                    points: sweep.iter().map(|(t, e, _)| (*t, 100.0 * e)).collect(),
                    colour: colours::FUSED,
                    markers: false,
                }],
                bands: Vec::new(),
            }],
        };
        write_figure(&figure, &dir.join("fig10_threshold"), 1000, 420)?;
        let table = threshold_table(sweep);
        write_table(&table, &dir.join("fig10_threshold"))?;
        sections.push((
            "Fig. 10".into(),
            vec![table],
            vec!["fig10_threshold.png".into()],
        ));
    }
    sections.push((
        "Annotated measurements (the first of each kind; hub cyan, rim magenta, fused centre as a cross)"
            .into(),
        Vec::new(),
        annotated,
    ));
    sections.push(("Every measurement".into(), vec![per_frame], Vec::new()));
    let page = Page {
        title: "Drogue position measurement on the simulated platform".into(),
        intro: vec![
            format!("Model: {}. Sequence: {}.", model.display(), sequence.display()),
            "Errors are against the bench's reference position (equations 18–19, with a perturbed hand-eye calibration), \
             relative errors over the reference Z, as in section VI-B; the last columns of Table IV compare with the exact \
             positions the images were rendered with."
                .into(),
        ],
        sections,
    };
    let index = dir.join("index.html");
    page.write(&index)?;
    Ok(index)
}

fn threshold_table(sweep: &[(f64, f64, [usize; 3])]) -> Table {
    Table {
        title: "Fig. 10: fused average relative error and fusion cases by threshold".into(),
        header: ["t (px)", "average relative error", "averaged", "hub", "rim"]
            .map(String::from)
            .to_vec(),
        rows: sweep
            .iter()
            .filter(|(t, _, _)| (t * 10.0).round() as i64 % 5 == 0)
            .map(|(t, e, c)| {
                vec![
                    format!("{t:.1}"),
                    pct(*e),
                    c[0].to_string(),
                    c[1].to_string(),
                    c[2].to_string(),
                ]
            })
            .collect(),
    }
}

fn prepare(args: &PlatformArgs) -> Result<(Pipeline, PathBuf, PathBuf, SequenceLandmarks)> {
    let (pipeline, model) = pipeline(args)?;
    let data = match &args.data {
        Some(d) => d.clone(),
        None => sequence_dataset(args.seed)?,
    };
    let landmarks = sequence_landmarks(&data, &pipeline)?;
    Ok((pipeline, model, data, landmarks))
}

fn thresholds() -> Vec<f64> {
    (0..=200).map(|i| i as f64 * 0.1).collect()
}

/// Run `drogue experiment …`.
pub fn run(experiment: &Experiment) -> Result<ExitCode> {
    match experiment {
        Experiment::Landmarks(args) => crate::landmarks::run(args),
        Experiment::Platform(args) => platform(args, false),
        Experiment::Threshold(args) => threshold(args),
    }
}

/// The platform experiment; `main_job` writes the report to target/drogue/report by default.
pub fn platform(args: &PlatformArgs, main_job: bool) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    // A user's folder is checked before the work; the main job's is the project's own.
    if let Some(dir) = &args.report {
        crate::output::OutputDir::create(dir, args.force)?;
    }
    let (pipeline, model, data, landmarks) = prepare(args)?;
    let run = landmarks.run(&pipeline, pipeline.config());
    let failures: Vec<&drogue_pipeline::PlatformFrame> =
        run.frames.iter().filter(|f| f.positions.is_err()).collect();
    let report = args
        .report
        .clone()
        .or_else(|| main_job.then(|| crate::models::work_dir().join("report")));
    let sweep = report
        .as_ref()
        .map(|_| landmarks.threshold_sweep(&pipeline, &thresholds()));
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        let map = |list: &[MethodErrors]| -> serde_json::Value {
            list.iter()
                .map(|m| {
                    (
                        m.method.name().to_string(),
                        serde_json::json!(m.average_relative_error),
                    )
                })
                .collect::<serde_json::Map<_, _>>()
                .into()
        };
        let value = serde_json::json!({
            "orderings": orderings(&run).into_iter().map(|(t, h)| serde_json::json!({"ordering": t, "holds": h})).collect::<Vec<_>>(),
            "average_relative_error": map(&run.against_reference),
            "tilted_average_relative_error": map(&run.tilted),
            "close_range_m": CLOSE_RANGE_M,
            "close_average_relative_error": map(&run.close),
            "far_average_relative_error": map(&run.far),
            "against_truth_average_relative_error": map(&run.against_truth),
            "methods": run.against_reference,
            "measurements": run.frames.len(),
            "failures": failures.len(),
            "frames": run.frames,
            "model": model,
            "data": data,
        });
        writeln!(out, "{}", serde_json::to_string(&value)?)?;
    } else {
        crate::landmarks::print_table(&mut out, &table_iv(&run))?;
        writeln!(
            out,
            "(The paper's bench: Martinez 2.46 %, Yin 5.25 %, inner 2.40 %, outer 2.29 %, fused 1.50 %.)"
        )?;
        writeln!(out)?;
        writeln!(out, "The paper's orderings, here:")?;
        for (text, holds) in orderings(&run) {
            writeln!(
                out,
                "  {text}: {}",
                if holds { "holds" } else { "does NOT hold" }
            )?;
        }
        for f in &failures {
            writeln!(
                out,
                "measurement {} ({}): not measured: {}",
                f.measurement,
                f.file_name,
                f.positions.as_ref().err().map(String::as_str).unwrap_or("")
            )?;
        }
    }
    if let Some(dir) = report {
        let index = write_report(
            &run,
            sweep.as_deref(),
            (&landmarks, &pipeline),
            &dir,
            &model,
            &data,
        )?;
        eprintln!(
            "report written to {} ({:.1} s)",
            index.display(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn threshold(args: &PlatformArgs) -> Result<ExitCode> {
    if let Some(dir) = &args.report {
        crate::output::OutputDir::create(dir, args.force)?;
    }
    let (pipeline, model, data, landmarks) = prepare(args)?;
    let sweep = landmarks.threshold_sweep(&pipeline, &thresholds());
    let best = best_threshold_range(&sweep);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        let value = serde_json::json!({
            "thresholds": sweep.iter().map(|s| s.0).collect::<Vec<_>>(),
            "average_relative_error": sweep.iter().map(|s| s.1).collect::<Vec<_>>(),
            "best": best.map(|(e, lo, hi)| serde_json::json!({"average_relative_error": e, "from": lo, "to": hi})),
            "model": model,
            "data": data,
        });
        writeln!(out, "{}", serde_json::to_string(&value)?)?;
    } else {
        let t = threshold_table(&sweep);
        writeln!(out, "{}", t.title)?;
        writeln!(
            out,
            "{:>7} {:>24} {:>9} {:>6} {:>6}",
            "t (px)", "average relative error", "averaged", "hub", "rim"
        )?;
        for r in t.rows.iter().filter(|r| r[0].ends_with(".0")) {
            writeln!(
                out,
                "{:>7} {:>24} {:>9} {:>6} {:>6}",
                r[0], r[1], r[2], r[3], r[4]
            )?;
        }
        if let Some((e, lo, hi)) = best {
            writeln!(
                out,
                "\nlowest: {} for t from {lo:.1} to {hi:.1} px (the paper: 1.50 % for 9.1–12.7 px)",
                pct(e)
            )?;
        }
    }
    if let Some(dir) = &args.report {
        let run = landmarks.run(&pipeline, pipeline.config());
        let index = write_report(
            &run,
            Some(&sweep),
            (&landmarks, &pipeline),
            dir,
            &model,
            &data,
        )?;
        eprintln!("report written to {}", index.display());
    }
    Ok(ExitCode::SUCCESS)
}
