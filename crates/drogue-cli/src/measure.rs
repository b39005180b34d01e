//! `drogue measure`: the drogue's position from landmark files.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use drogue_data::{
    DrogueTruth, ErrorRecord, MeasurementRecord, load_camera, load_geometry, read_landmark_lines,
};
use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{
    Camera, DrogueGeometry, FitMethod, MeasureConfig, PositionError, PositionErrorSummary,
    RansacConfig, axis_angle, baselines, measure,
};
use serde_json::Value;

/// How each contour's ellipse is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Fit {
    /// Direct least squares on all landmarks (Halíř–Flusser; the paper's).
    Direct,
    /// RANSAC over five-point subsets, then a direct refit on the inliers (occlusion).
    Ransac,
}

/// Measure the drogue's position from its landmarks (Algorithm 1 of the paper).
///
/// Reads JSON lines, one frame a line: {"id": …, "bbox": [x, y, w, h], "inner": [[u, v] ×
/// 16], "outer": [[u, v] × 32]}, pixels, optionally with ground truth "drogue":
/// {"position": [x, y, z], "axis": [x, y, z]}, in which case errors are reported too. A
/// line that cannot be read or measured is reported (FILE:LINE: why) and the others are
/// still measured; the exit status is then 1.
#[derive(Debug, Args)]
pub struct MeasureArgs {
    /// The landmark file (JSON lines); `-` reads standard input.
    #[arg(long, value_name = "FILE")]
    landmarks: PathBuf,

    /// Camera file: the project's JSON {"fx", "fy", "cx", "cy", "distortion": [k1, k2, p1,
    /// p2, k3]} or a ROS camera_info YAML (.yaml/.yml). Landmarks are undistorted before
    /// any geometry. [default: the paper's platform camera, f = 5 mm, 3.75 µm pixels,
    /// 1280×960: fx = fy = 1333.33, cx = 639.5, cy = 479.5, no distortion]
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,

    /// Drogue geometry file {"inner_radius", "outer_radius", "depth"} in metres.
    /// [default: r1 = 0.12, r2 = 0.30, d = 0.25, the full-size drogue]
    #[arg(long, value_name = "FILE")]
    geometry: Option<PathBuf>,

    /// Fusion threshold t of equations 12–14, pixels: both ellipse centres within t of the
    /// box centre average the two circles' results, otherwise the circle whose ellipse
    /// centre is nearer wins. The default lies in the paper's best range (9.1–12.7 px).
    #[arg(long, value_name = "PX", default_value_t = 10.0, value_parser = non_negative, allow_negative_numbers = true)]
    threshold: f64,

    /// Ellipse fitting method.
    #[arg(long, value_enum, default_value_t = Fit::Direct)]
    fit: Fit,

    /// RANSAC inlier distance, pixels (with --fit ransac).
    #[arg(long, value_name = "PX", default_value_t = 1.5, value_parser = positive, allow_negative_numbers = true)]
    ransac_threshold: f64,

    /// Seed of RANSAC's random subsets (with --fit ransac); the same seed gives the same
    /// result.
    #[arg(long, default_value_t = 0)]
    seed: u64,

    /// A contour whose fitted ellipse has a smaller semi-minor axis (pixels) is unusable
    /// and the other circle is used alone.
    #[arg(long, value_name = "PX", default_value_t = 2.0, value_parser = non_negative, allow_negative_numbers = true)]
    min_semi_minor: f64,

    /// Print one JSON object per frame (DESIGN §6) instead of a table; frames that fail
    /// give {"id", "line", "error"} records.
    #[arg(long)]
    json: bool,
}

fn parse_finite(s: &str) -> std::result::Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not finite"))
    }
}

fn non_negative(s: &str) -> std::result::Result<f64, String> {
    let v = parse_finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("must be ≥ 0, got {v}"))
    }
}

fn positive(s: &str) -> std::result::Result<f64, String> {
    let v = parse_finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be > 0, got {v}"))
    }
}

/// Errors of each method over the frames that have ground truth (Table IV's layout).
#[derive(Default)]
struct Summary {
    methods: BTreeMap<usize, (&'static str, PositionErrorSummary)>,
}

impl Summary {
    fn push(
        &mut self,
        order: usize,
        name: &'static str,
        estimate: Option<Vector3<f64>>,
        axis: Option<Vector3<f64>>,
        truth: &DrogueTruth,
    ) {
        let Some(estimate) = estimate else { return };
        let Ok(error) = PositionError::new(&estimate, &truth.position_vector()) else {
            return;
        };
        let angle = match (axis, truth.axis_vector()) {
            (Some(a), Some(t)) => Some(axis_angle(&a, &t)),
            _ => None,
        };
        self.methods
            .entry(order)
            .or_insert((name, PositionErrorSummary::default()))
            .1
            .push(&error, angle);
    }
}

fn display_id(id: &Value) -> String {
    match id {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Run `drogue measure`.
pub fn run(args: &MeasureArgs) -> Result<ExitCode> {
    let camera = match &args.camera {
        Some(path) => load_camera(path)?,
        None => Camera::platform_default(),
    };
    let geometry = match &args.geometry {
        Some(path) => load_geometry(path)?,
        None => DrogueGeometry::default(),
    };
    let config = MeasureConfig {
        threshold_px: args.threshold,
        min_semi_minor_px: args.min_semi_minor,
        fit: match args.fit {
            Fit::Direct => FitMethod::Direct,
            Fit::Ransac => FitMethod::Ransac {
                config: RansacConfig {
                    inlier_threshold: args.ransac_threshold,
                    ..Default::default()
                },
                seed: args.seed,
            },
        },
    };
    config.validate()?;
    let frames = read_landmark_lines(&args.landmarks)?;
    let id_width = frames
        .iter()
        .filter_map(|f| f.as_ref().ok())
        .map(|f| display_id(&f.id).chars().count())
        .max()
        .unwrap_or(0)
        .max(4);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut failures = 0usize;
    let mut measured = 0usize;
    let mut cases: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut summary = Summary::default();
    if !args.json {
        writeln!(
            out,
            "{:<id_width$} {:<15} {:>9} {:>9} {:>9}   {:<24} {:>7} {:>7} {:>9}",
            "id", "fusion", "X (m)", "Y (m)", "Z (m)", "axis", "e1 px", "e2 px", "error mm"
        )?;
    }
    for frame in frames {
        let frame = match frame {
            Ok(f) => f,
            Err(e) => {
                failures += 1;
                report(
                    &mut out,
                    args.json,
                    ErrorRecord {
                        id: e.id.clone(),
                        line: Some(e.line),
                        error: e.message.clone(),
                    },
                    &e.to_string(),
                )?;
                continue;
            }
        };
        let m = match measure(&camera, &geometry, &config, &frame.landmarks, &frame.bbox) {
            Ok(m) => m,
            Err(e) => {
                failures += 1;
                let message = format!(
                    "{}:{}: frame {}: {e}",
                    args.landmarks.display(),
                    frame.line,
                    display_id(&frame.id)
                );
                report(
                    &mut out,
                    args.json,
                    ErrorRecord {
                        id: Some(frame.id.clone()),
                        line: Some(frame.line),
                        error: e.to_string(),
                    },
                    &message,
                )?;
                continue;
            }
        };
        measured += 1;
        *cases.entry(m.case.name()).or_default() += 1;
        let base = baselines(&camera, &geometry, &m);
        let record = MeasurementRecord::new(frame.id.clone(), &m, &base, frame.truth.as_ref());
        if let Some(t) = &frame.truth {
            let inner = m.inner.as_ref().ok();
            let outer = m.outer.as_ref().ok();
            summary.push(0, "fused (eq. 11)", Some(m.position), Some(m.axis), t);
            summary.push(
                1,
                "inner only",
                inner.map(|c| c.pose.centre),
                inner.map(|c| c.pose.normal),
                t,
            );
            summary.push(
                2,
                "outer only (eq. 9)",
                m.inner_from_outer,
                outer.map(|c| c.pose.normal),
                t,
            );
            summary.push(3, "Martinez [3]", base.martinez, None, t);
            summary.push(4, "Yin [37]", base.yin, None, t);
        }
        if args.json {
            writeln!(out, "{}", serde_json::to_string(&record)?)?;
        } else {
            let fmt_opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
            let error = record.errors.as_ref().map(|e| e.fused.euclidean_mm);
            writeln!(
                out,
                "{:<id_width$} {:<15} {:>9.4} {:>9.4} {:>9.4}   ({:>6.3}, {:>6.3}, {:>6.3})  {:>7} {:>7} {:>9}",
                display_id(&frame.id),
                m.case.name(),
                m.position.x,
                m.position.y,
                m.position.z,
                m.axis.x,
                m.axis.y,
                m.axis.z,
                fmt_opt(m.e1),
                fmt_opt(m.e2),
                fmt_opt(error),
            )?;
            for note in &m.notes {
                writeln!(out, "{:<id_width$} note: {note}", "")?;
            }
        }
    }
    if !args.json {
        print_summary(&mut out, measured, failures, &cases, &summary)?;
    } else {
        eprintln!("measured {measured} of {} frames", measured + failures);
    }
    out.flush().context("writing the output")?;
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn report(out: &mut impl Write, json: bool, record: ErrorRecord, message: &str) -> Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string(&record)?)?;
    }
    eprintln!("error: {message}");
    Ok(())
}

fn print_summary(
    out: &mut impl Write,
    measured: usize,
    failures: usize,
    cases: &BTreeMap<&'static str, usize>,
    summary: &Summary,
) -> Result<()> {
    let cases: Vec<String> = cases.iter().map(|(k, v)| format!("{k} {v}")).collect();
    writeln!(out)?;
    writeln!(
        out,
        "measured {measured} of {} frames; fusion cases: {}",
        measured + failures,
        cases.join(", ")
    )?;
    if summary.methods.is_empty() {
        return Ok(());
    }
    writeln!(out)?;
    writeln!(
        out,
        "Errors against the ground truth (relative errors are over the reference Z, DESIGN §4)"
    )?;
    writeln!(
        out,
        "{:<20} {:>6} {:>12} {:>9} {:>9} {:>9} {:>11} {:>10}",
        "method", "frames", "avg rel. %", "X rel. %", "Y rel. %", "Z rel. %", "mean mm", "axis deg"
    )?;
    for (name, s) in summary.methods.values() {
        let r = s.mean_relative() * 100.0;
        writeln!(
            out,
            "{:<20} {:>6} {:>12.3} {:>9.3} {:>9.3} {:>9.3} {:>11.1} {:>10}",
            name,
            s.count(),
            s.average_relative() * 100.0,
            r.x,
            r.y,
            r.z,
            s.mean_euclidean() * 1000.0,
            s.mean_axis_angle()
                .map_or("-".into(), |a| format!("{:.2}", a.to_degrees())),
        )?;
    }
    Ok(())
}
