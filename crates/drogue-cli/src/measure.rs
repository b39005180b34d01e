//! `drogue measure`: the drogue's position from landmark files.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_data::{DrogueTruth, ErrorRecord, MeasurementRecord, load_camera, load_geometry};
use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{
    Camera, DrogueGeometry, MeasureConfig, PositionError, PositionErrorSummary, axis_angle,
    baselines, measure,
};
use serde_json::Value;

/// Measure the drogue's position: from landmark files, or from images with the landmark
/// network (Algorithm 1 of the paper).
///
/// With --landmarks, reads JSON lines, one frame a line: {"id": …, "bbox": [x, y, w, h], "inner": [[u, v] ×
/// 16], "outer": [[u, v] × 32]}, pixels, optionally with ground truth "drogue":
/// {"position": [x, y, z], "axis": [x, y, z]}, in which case errors are reported too. A
/// line that cannot be read or measured is reported (FILE:LINE: why) and the others are
/// still measured; the exit status is then 1. With --image (and --boxes) or --data, the
/// network finds the landmarks in each box first (--image without a box, or --data with
/// --detect: the learned detector finds the box, whose centre then feeds equation 10); an unreadable image, a box mostly
/// outside the image or of a few pixels, or a box with no drogue gives an error record for
/// that image.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).multiple(true).arg("print_config")))]
pub struct MeasureArgs {
    /// The landmark file (JSON lines); `-` reads standard input.
    #[arg(long, value_name = "FILE", group = "source", conflicts_with_all = ["images", "data", "boxes", "detect"])]
    landmarks: Option<PathBuf>,

    /// Images to measure (PNG or JPEG; colour is converted to grey), with --boxes, or
    /// without: the detector finds the drogue.
    #[arg(long = "image", value_name = "IMG", num_args = 1.., group = "source")]
    images: Vec<PathBuf>,

    /// A dataset folder (annotations.json and images): every annotated drogue, boxes from the
    /// annotations, cameras from the images' `camera` (else --camera), errors against the
    /// ground truth where the annotations carry it. A folder of PNG or JPEG frames without
    /// annotations.json, or a video file (MP4 / MOV with H.264, a raw .h264 stream), is
    /// measured with --detect.
    #[arg(long, value_name = "DIR|VIDEO", group = "source", conflicts_with_all = ["images", "boxes"])]
    data: Option<PathBuf>,

    /// Find each drogue with the detector in DIR (the shipped one, models/detector or
    /// $DROGUE_DETECTOR, when DIR is left out): with --data, instead of taking the
    /// annotations' boxes (every image measured once, errors against its annotation's
    /// truth); with --image, which detector finds the drogue where no box is given.
    #[arg(long, value_name = "DIR", num_args = 0..=1, conflicts_with = "boxes")]
    detect: Option<Option<PathBuf>>,

    /// With the detector: the box refiners.
    #[command(flatten)]
    refiners: crate::finder::RefinerArgs,

    /// Expert settings (`measurement`, `drogue_check`, `given_boxes.snap` for boxes from
    /// another detector, and the detector's).
    #[command(flatten)]
    settings: crate::config::ConfigArgs,

    /// The drogue's boxes: one box `X,Y,W,H` (pixels, top-left corner) for every
    /// --image, or a file of boxes per image, JSON lines `{"image": PATH, "bbox": [x, y,
    /// w, h]}` (paths relative to the file): every line is measured, or with --image only
    /// those images (an --image the file has no box for is an error record). A value of
    /// numbers and commas is a box (a file so named: `./1,2,3,4`).
    #[arg(long, value_name = "X,Y,W,H|FILE", value_parser = parse_boxes, group = "source")]
    boxes: Option<Boxes>,

    /// The landmark model for --image and --data [default: the shipped MPDCNN,
    /// models/mpdcnn, or $DROGUE_MODEL].
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,

    /// Draw the landmarks, ellipses, box and the measured hub centre over each image into
    /// this folder (for --image and --data; refused if it holds files, unless --force).
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,

    /// Write into a non-empty --annotate folder.
    #[arg(long)]
    force: bool,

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

    /// Print one JSON object per frame (DESIGN §6) instead of a table; frames that fail
    /// give {"id", "line", "error"} records.
    #[arg(long)]
    json: bool,
}

/// `--boxes`: one box for every image, or a file of boxes.
#[derive(Debug, Clone)]
enum Boxes {
    One([f64; 4]),
    File(PathBuf),
}

/// A value of numbers and commas is a box, and so is a value with commas that names no
/// file (`600,400,NaN,40` is a bad box, not a missing file); anything else a file.
fn parse_boxes(s: &str) -> std::result::Result<Boxes, String> {
    let numeric = |c: char| c.is_ascii_digit() || ".,+-eE ".contains(c);
    if s.contains(',') && (s.chars().all(numeric) || !Path::new(s).exists()) {
        parse_box(s).map(Boxes::One)
    } else {
        Ok(Boxes::File(PathBuf::from(s)))
    }
}

fn parse_box(s: &str) -> std::result::Result<[f64; 4], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|_| format!("`{p}` is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v.as_slice() {
        [x, y, w, h] if v.iter().all(|c| c.is_finite()) && *w > 0.0 && *h > 0.0 => {
            Ok([*x, *y, *w, *h])
        }
        [_, _, _, _] => Err("a box needs finite x, y and positive w, h".into()),
        _ => Err(format!("expected x,y,w,h (4 numbers), got {}", v.len())),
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
    if args.settings.print_config {
        outln!("{}", args.settings.load()?.to_json());
        return Ok(ExitCode::SUCCESS);
    }
    let camera = camera_or_default(args.camera.as_deref())?;
    let video = args
        .data
        .as_deref()
        .filter(|d| crate::sequence::is_video(d));
    if let (Some(video), None) = (video, &args.detect) {
        anyhow::bail!(
            "{}: a video's frames have no boxes to measure in; give --detect to find the drogue in each",
            video.display()
        );
    }
    let opened = match &args.data {
        Some(dir) if video.is_none() => Some(crate::images::open_data(dir)?),
        _ => None,
    };
    let dataset = opened.as_ref().map(|o| &o.dataset);
    let geometry = geometry_for(
        args.geometry.as_deref(),
        dataset,
        args.data.as_deref().unwrap_or(Path::new(".")),
    )?;
    if let (Some(d), Some(dir)) = (dataset, &args.data) {
        let without = d.coco.images.iter().filter(|i| i.camera.is_none()).count();
        if without > 0 {
            eprintln!(
                "note: {without} of {} image(s) in {} have no `camera`: they are measured with {}",
                d.coco.images.len(),
                dir.display(),
                match &args.camera {
                    Some(p) => format!("--camera {}", p.display()),
                    None => "the default camera (1280×960, f = 1333 px; give --camera)".into(),
                }
            );
        }
    }
    // The measurement's settings (fusion threshold, ellipse fit, …): --config's
    // `measurement`, checked when read.
    let config = args.settings.load()?.measurement;
    let mut annotate_dir: Option<crate::output::OutputDir> = None;
    // A landmarks file is read, measured and written a line at a time (memory stays flat
    // whatever its length); images are measured first, so that the table fits their ids.
    let (items, id_width): (Box<dyn Iterator<Item = Result<Item>>>, usize) = match &args.landmarks {
        Some(path) => {
            let (camera, geometry, path) = (camera, geometry, path.clone());
            let settings = args.settings.load()?;
            // A file's landmarks err as the network's do (the settings' `network_px`).
            let (joint_fit, systematic_px) = (settings.joint_fit, settings.covariance.network_px);
            let lines = drogue_data::landmark_lines(&path)?;
            let items = lines.map(move |frame| {
                Ok(landmark_item(
                    &path,
                    frame?,
                    &camera,
                    &geometry,
                    (&config, joint_fit.as_ref(), systematic_px),
                ))
            });
            (Box::new(items), 12)
        }
        None => {
            let items = collect_items(args, opened.as_ref(), &camera, &geometry, &config)?;
            if let Some(dir) = &args.annotate {
                let mut o = crate::output::OutputDir::create(dir, args.force)?;
                for f in &items {
                    if let Ok((measured, _)) = &f.result
                        && let Some(image) = &measured.image
                    {
                        o.protect(image);
                    }
                }
                annotate_dir = Some(o);
            }
            let width = items
                .iter()
                .map(|f| display_id(&f.id).chars().count())
                .max()
                .unwrap_or(0)
                .max(4);
            (Box::new(items.into_iter().map(Ok)), width)
        }
    };

    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    // The records the dataset left out count as failures (each was named on opening it).
    let left_out = opened.as_ref().map_or(0, |o| o.dataset.left_out.len());
    let mut failures = left_out;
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
    for frame in items {
        let frame = frame?;
        let (frame_result, camera) = match frame.result {
            Ok(m) => m,
            Err(message) => {
                failures += 1;
                let context = frame.context.clone();
                report(
                    &mut out,
                    args.json,
                    ErrorRecord {
                        id: Some(frame.id.clone()),
                        line: frame.line,
                        error: message.clone(),
                    },
                    &format!("{context}: {message}"),
                )?;
                continue;
            }
        };
        let m = &frame_result.measurement;
        measured += 1;
        *cases.entry(m.case.name()).or_default() += 1;
        let base = baselines(&camera, &geometry, m);
        let mut record = MeasurementRecord::new(frame.id.clone(), m, &base, frame.truth.as_ref());
        record.image_id = frame.image_id.map(Value::from);
        record.file_name = frame.file_name.clone();
        record.contours = frame_result
            .contours
            .as_ref()
            .map(drogue_pipeline::Contours::record);
        record.set_headline(
            &frame_result.headline,
            frame_result.joint.as_ref(),
            frame.truth.as_ref(),
        );
        if let (Some(dir), Some(image)) = (annotate_dir.as_mut(), &frame_result.image) {
            if let Err(e) = annotate(dir, image, &frame_result, &camera, &frame.id) {
                eprintln!("warning: {}: {e:#}", image.display());
            }
        }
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
            let joint = frame_result.joint.as_ref().filter(|j| j.converged);
            summary.push(
                5,
                "joint fit",
                joint.map(|j| j.position),
                joint.map(|j| j.axis),
                t,
            );
            let h = &frame_result.headline;
            summary.push(6, "reported (position)", Some(h.position), Some(h.axis), t);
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
    if measured + failures == 0 {
        bail!(
            "nothing to measure: {} gave no frame",
            args.data
                .as_deref()
                .or(args.landmarks.as_deref())
                .unwrap_or(Path::new("the input"))
                .display()
        );
    }
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// A measured frame: the measurement, the landmarks and box it came from, and its image.
struct Measured {
    measurement: drogue_geometry::DrogueMeasurement,
    landmarks: drogue_geometry::DrogueLandmarks,
    bbox: drogue_geometry::BoundingBox,
    image: Option<PathBuf>,
    /// The points each contour was measured from (images only).
    contours: Option<drogue_pipeline::Contours>,
    /// The joint fit, when it ran and succeeded.
    joint: Option<drogue_geometry::JointFit>,
    /// The position to report.
    headline: drogue_geometry::Headline,
}

/// One frame to report: its identity, its truth if known, and the measurement or why not.
struct Item {
    id: Value,
    line: Option<usize>,
    /// Where the frame came from, for error messages (`FILE:LINE` or the image path).
    context: String,
    image_id: Option<u64>,
    file_name: Option<String>,
    truth: Option<DrogueTruth>,
    result: std::result::Result<(Measured, Camera), String>,
}

fn load_pipeline(
    args: &MeasureArgs,
    camera: &Camera,
    geometry: &DrogueGeometry,
    config: &MeasureConfig,
) -> Result<drogue_pipeline::Pipeline> {
    let model = args
        .model
        .clone()
        .unwrap_or_else(crate::eval::default_model);
    let network = crate::eval::load_network(&model)?;
    let pipeline = drogue_pipeline::Pipeline::new(network, *camera, *geometry, *config)?;
    Ok(args.settings.load()?.configure(&pipeline))
}

/// The drogue's geometry: `--geometry`'s file, else what the dataset's annotations state
/// (with a note), else the full-size drogue. A file that contradicts the dataset is used,
/// with a warning naming both.
pub(crate) fn geometry_for(
    file: Option<&Path>,
    dataset: Option<&drogue_data::Dataset>,
    dir: &Path,
) -> Result<DrogueGeometry> {
    let stated = match dataset {
        Some(d) => d
            .coco
            .stated_geometry()
            .map_err(|e| anyhow::anyhow!("{}: {e} (give --geometry)", dir.display()))?,
        None => None,
    };
    Ok(match (file, stated) {
        (Some(path), stated) => {
            let g = load_geometry(path)?;
            for w in drogue_data::geometry_warnings(&g) {
                eprintln!("warning: {}: {w}", path.display());
            }
            if let Some(s) = stated.filter(|s| *s != g) {
                eprintln!(
                    "warning: {} gives radii {:.4} / {:.4} m and depth {:.4} m, but {}'s annotations state {:.4} / {:.4} / {:.4} m",
                    path.display(),
                    g.inner_radius(),
                    g.outer_radius(),
                    g.depth(),
                    dir.display(),
                    s.inner_radius(),
                    s.outer_radius(),
                    s.depth()
                );
            }
            g
        }
        (None, Some(s)) => {
            eprintln!(
                "note: the drogue's geometry from {}'s annotations: radii {:.4} / {:.4} m, depth {:.4} m",
                dir.display(),
                s.inner_radius(),
                s.outer_radius(),
                s.depth()
            );
            s
        }
        (None, None) => DrogueGeometry::default(),
    })
}

/// A dataset image's own camera (its `camera` record), else `default`.
pub(crate) fn image_camera(
    dir: &Path,
    image: &drogue_data::CocoImage,
    default: &Camera,
) -> Result<Camera> {
    match &image.camera {
        Some(spec) => spec
            .to_camera()
            .map_err(|e| anyhow::anyhow!("{}: image {}: camera: {e}", dir.display(), image.id)),
        None => Ok(*default),
    }
}

/// Find the drogue with the detector, then measure it.
fn detect_and_measure(
    finder: &drogue_pipeline::Finder,
    refinement: drogue_pipeline::Refinement,
    (image, path): (&image::GrayImage, Option<&Path>),
    ws: &mut drogue_pipeline::FinderWorkspace,
) -> std::result::Result<Measured, String> {
    let (found, fm) = finder
        .find_and_measure(image, refinement, ws)
        .map_err(|e| e.to_string())?;
    let mut measurement = fm.measurement;
    measurement.notes.extend(fm.notes);
    measurement.notes.push(format!(
        "box found by the detector (score {:.2})",
        found.score
    ));
    Ok(Measured {
        measurement,
        landmarks: fm.landmarks,
        bbox: found.bbox,
        image: path.map(Path::to_path_buf),
        contours: Some(fm.contours),
        joint: fm.joint,
        headline: fm.headline,
    })
}

fn measure_image(
    pipeline: &drogue_pipeline::Pipeline,
    path: &Path,
    given: &drogue_geometry::BoundingBox,
    snap: bool,
    ws: &mut drogue_pipeline::FinderWorkspace,
) -> std::result::Result<Measured, String> {
    let image = crate::images::open_grey(path)?;
    let bbox = &if snap {
        pipeline.snap_box(&image, given, &drogue_pipeline::RimSnap::DEFAULT, ws)
    } else {
        *given
    };
    let fm = pipeline
        .measure(&image, bbox, &mut ws.network)
        .map_err(|e| e.to_string())?;
    let mut measurement = fm.measurement;
    measurement.notes.extend(fm.notes);
    let overlap = given.iou(bbox);
    if snap && overlap < 0.5 {
        measurement.notes.push(format!(
            "the given box's snap moved it far from the one given (IoU {overlap:.2}): the given box is not the drogue's rim box, and the position is from the snapped one"
        ));
    }
    Ok(Measured {
        measurement,
        landmarks: fm.landmarks,
        bbox: *bbox,
        image: Some(path.to_path_buf()),
        contours: Some(fm.contours),
        joint: fm.joint,
        headline: fm.headline,
    })
}

/// One line of a `--landmarks` file, measured with the geometry alone.
fn landmark_item(
    path: &Path,
    frame: std::result::Result<drogue_data::LandmarkFrame, drogue_data::FrameError>,
    camera: &Camera,
    geometry: &DrogueGeometry,
    (config, joint_fit, systematic_px): (
        &MeasureConfig,
        Option<&drogue_geometry::JointFitConfig>,
        f64,
    ),
) -> Item {
    match frame {
        Err(e) => Item {
            id: e.id.clone().unwrap_or(Value::from(e.line)),
            line: Some(e.line),
            context: format!("{}:{}", path.display(), e.line),
            image_id: None,
            file_name: None,
            truth: None,
            result: Err(e.message.clone()),
        },
        Ok(f) => Item {
            id: f.id.clone(),
            line: Some(f.line),
            context: format!("{}:{}: frame {}", path.display(), f.line, display_id(&f.id)),
            image_id: None,
            file_name: None,
            truth: f.truth.clone(),
            result: measure(camera, geometry, config, &f.landmarks, &f.bbox)
                .map(|m| {
                    // The joint fit on the landmarks, from eq. 11's branches.
                    let (joint, headline) = drogue_geometry::joint_headline(
                        camera,
                        geometry,
                        &m,
                        (f.landmarks.inner(), f.landmarks.outer()),
                        joint_fit,
                        [systematic_px; 2],
                    );
                    (
                        Measured {
                            measurement: m,
                            landmarks: f.landmarks.clone(),
                            bbox: f.bbox,
                            image: None,
                            contours: None,
                            joint,
                            headline,
                        },
                        *camera,
                    )
                })
                .map_err(|e| e.to_string()),
        },
    }
}

/// The camera of `path` (a camera file, its warnings printed), or the paper's platform
/// camera without one.
pub(crate) fn camera_or_default(path: Option<&Path>) -> Result<Camera> {
    let Some(path) = path else {
        return Ok(Camera::platform_default());
    };
    let camera = load_camera(path)?;
    for w in drogue_data::camera_warnings(&camera) {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(camera)
}

/// What to measure: from `--data` (`opened`, read once by the caller), `--image` or the
/// boxes file.
fn collect_items(
    args: &MeasureArgs,
    opened: Option<&drogue_data::OpenedData>,
    camera: &Camera,
    geometry: &DrogueGeometry,
    config: &MeasureConfig,
) -> Result<Vec<Item>> {
    let mut items = Vec::new();
    let pipeline = load_pipeline(args, camera, geometry, config)?;
    let mut ws = drogue_pipeline::FinderWorkspace::default();
    let find = args.settings.load()?;
    let snap = find.given_boxes.snap;
    let detecting = args.detect.is_some() || (args.data.is_none() && args.boxes.is_none());
    if detecting {
        // The pipeline above (model, camera, geometry, settings, check) finding.
        let finder = crate::finder::build_finder(
            pipeline,
            args.detect.as_ref().and_then(|d| d.as_deref()),
            &args.refiners,
            &find,
            crate::finder::Thresholds::Configured,
        )?;
        let refinement = find.refinement;
        let mut fws = drogue_pipeline::FinderWorkspace::default();
        if let Some(video) = args
            .data
            .as_deref()
            .filter(|d| crate::sequence::is_video(d))
        {
            // (Frame times do not matter here: a stream without them is read at 30/s.)
            let mut frames = crate::sequence::Sequence::open(video, 30.0, *camera, false)?;
            for frame in frames.by_ref() {
                let frame = frame?;
                items.push(Item {
                    id: Value::from(frame.index),
                    line: None,
                    context: format!("{} (detected)", frame.name),
                    image_id: Some(frame.index),
                    file_name: Some(frame.name.clone()),
                    truth: None,
                    result: frame
                        .pixels
                        .and_then(|p| {
                            detect_and_measure(&finder, refinement, (&p.grey, None), &mut fws)
                        })
                        .map(|m| (m, *camera)),
                });
            }
            frames.state_decoding();
        } else if let (Some(dir), Some(opened)) = (&args.data, opened) {
            let dataset = &opened.dataset;
            let by_image = dataset.coco.annotations_by_image();
            let mut per_camera: Option<drogue_pipeline::Finder> = None;
            for image in &dataset.coco.images {
                let path = dataset.image_path(image);
                let image_camera = image_camera(dir, image, camera)?;
                // One copy per camera (a copy shares the networks).
                if per_camera
                    .as_ref()
                    .map(|f: &drogue_pipeline::Finder| *f.pipeline().camera())
                    != Some(image_camera)
                {
                    per_camera = Some(finder.with_camera(image_camera));
                }
                let per_image = per_camera.as_ref().unwrap_or(&finder);
                let truth = by_image
                    .get(&image.id)
                    .and_then(|a| a.first())
                    .and_then(|a| a.drogue.clone());
                items.push(Item {
                    id: Value::from(image.id),
                    line: None,
                    context: format!("{} (detected)", path.display()),
                    image_id: Some(image.id),
                    file_name: Some(image.file_name.clone()),
                    truth,
                    result: crate::images::open_grey(&path)
                        .and_then(|image| {
                            detect_and_measure(
                                per_image,
                                refinement,
                                (&image, Some(&path)),
                                &mut fws,
                            )
                        })
                        .map(|m| (m, image_camera)),
                });
            }
        } else {
            for (i, path) in args.images.iter().enumerate() {
                items.push(Item {
                    id: Value::from(path.display().to_string()),
                    line: None,
                    context: format!("{} (detected)", path.display()),
                    image_id: Some(i as u64),
                    file_name: None,
                    truth: None,
                    result: crate::images::open_grey(path)
                        .and_then(|image| {
                            detect_and_measure(&finder, refinement, (&image, Some(path)), &mut fws)
                        })
                        .map(|m| (m, *camera)),
                });
            }
        }
        return Ok(items);
    }
    if let (Some(dir), Some(opened)) = (&args.data, opened) {
        // A folder of frames (read without annotations) has no boxes.
        if opened.skipped.is_some() {
            anyhow::bail!(
                "{} has no {}: its frames have no boxes to measure in; give --detect to find the drogue in each",
                dir.display(),
                drogue_data::ANNOTATIONS_FILE
            );
        }
        let dataset = &opened.dataset;
        let by_image = dataset.coco.annotations_by_image();
        for image in &dataset.coco.images {
            let path = dataset.image_path(image);
            let image_camera = image_camera(dir, image, camera)?;
            let per_image = pipeline.with_camera(image_camera);
            for a in by_image.get(&image.id).into_iter().flatten() {
                let result = a
                    .bounding_box()
                    .and_then(|b| measure_image(&per_image, &path, &b, snap, &mut ws))
                    .map(|m| (m, image_camera));
                items.push(Item {
                    id: Value::from(a.id),
                    line: None,
                    context: format!("{} (annotation {})", path.display(), a.id),
                    image_id: Some(image.id),
                    file_name: Some(image.file_name.clone()),
                    truth: a.drogue.clone(),
                    result,
                });
            }
        }
        return Ok(items);
    }
    // --boxes, with or without --image.
    let boxes: Vec<(
        PathBuf,
        std::result::Result<drogue_geometry::BoundingBox, String>,
    )> = match &args.boxes {
        Some(Boxes::One([x, y, w, h])) => {
            if args.images.is_empty() {
                anyhow::bail!(
                    "--boxes {x},{y},{w},{h}: a single box needs the images it is for: --image IMG"
                );
            }
            let b = drogue_geometry::BoundingBox::new(*x, *y, *w, *h).map_err(|e| e.to_string());
            args.images.iter().map(|p| (p.clone(), b.clone())).collect()
        }
        Some(Boxes::File(file)) => drogue_data::read_box_lines(file)?
            .into_iter()
            .map(|l| (l.image, l.bbox))
            .collect(),
        None => anyhow::bail!("--image needs --boxes X,Y,W,H or --boxes FILE"),
    };
    let same = |w: &Path, path: &Path| path.ends_with(w) || w.ends_with(path) || w == path;
    let mut boxes = boxes;
    if let Some(Boxes::File(file)) = &args.boxes
        && !args.images.is_empty()
    {
        boxes.retain(|(path, _)| args.images.iter().any(|w| same(w, path)));
        for w in &args.images {
            if !boxes.iter().any(|(path, _)| same(w, path)) {
                boxes.push((
                    w.clone(),
                    Err(format!("{} has no box for this image", file.display())),
                ));
            }
        }
    }
    for (path, b) in boxes {
        let result = b
            .and_then(|b| measure_image(&pipeline, &path, &b, snap, &mut ws))
            .map(|m| (m, *camera));
        items.push(Item {
            id: Value::from(path.display().to_string()),
            line: None,
            context: path.display().to_string(),
            image_id: None,
            file_name: Some(path.display().to_string()),
            truth: None,
            result,
        });
    }
    Ok(items)
}

/// Draw a measured frame into `dir` (named after the image; a name taken by an earlier
/// image of the run gets a numbered suffix, with a note).
fn annotate(
    dir: &mut crate::output::OutputDir,
    image: &Path,
    measured: &Measured,
    camera: &Camera,
    id: &Value,
) -> Result<()> {
    let pixels = crate::images::open(image)
        .map_err(|e| anyhow::anyhow!("{}: {e}", image.display()))?
        .to_rgb8();
    let m = &measured.measurement;
    let mut overlay = drogue_viz::Overlay {
        bbox: Some(measured.bbox),
        inner: measured.landmarks.inner().iter().map(|p| (*p, 2)).collect(),
        outer: measured.landmarks.outer().iter().map(|p| (*p, 2)).collect(),
        inner_ellipse: m.inner.as_ref().ok().map(|c| c.fit.ellipse),
        outer_ellipse: m.outer.as_ref().ok().map(|c| c.fit.ellipse),
        marks: Vec::new(),
    };
    if let Some(p) = camera.project(&m.position) {
        overlay.marks.push(p);
    }
    let zoom = if pixels.width().max(pixels.height()) < 200 {
        4
    } else {
        1
    };
    let drawn = drogue_viz::draw(&pixels, &overlay, zoom)?;
    let stem = image
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| display_id(id));
    let name = PathBuf::from(format!("{stem}_measured.png"));
    let out = dir.path(&name)?;
    if out.file_name() != name.file_name() {
        eprintln!(
            "note: {} drawn as {} (its name was taken by an earlier image)",
            image.display(),
            out.display()
        );
    }
    Ok(drogue_report::write_png(&drawn, &out)?)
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
