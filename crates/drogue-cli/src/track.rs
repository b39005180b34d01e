//! `drogue track`: follow the drogue through a sequence with the detector, the landmark
//! network and a constant-velocity Kalman filter.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{Camera, PositionError};
use drogue_pipeline::{Finder, FinderWorkspace, TrackStatus, Tracker};
use serde_json::json;

/// Track the drogue through an image sequence (a dataset whose images carry `timestamp`
/// and `frame`, as `drogue synth --sequence` writes, or a plain folder of PNG or JPEG
/// frames, in the order of their names, timed by `--fps`): detect in the first frame, then look
/// where the drogue is predicted, re-detect when that fails, and smooth the 3-D position
/// with a constant-velocity Kalman filter that rejects outlying measurements.
///
/// Per frame: the box, the raw and filtered position, the axis, and the status (detected,
/// tracking, re-detected, lost) with notes. With ground truth, the summary compares the
/// raw and filtered positions' mean relative error and gives the longest run of lost
/// frames. Frames that cannot be read, of another size, or after a gap in time are stated
/// and the track goes on or restarts.
#[derive(Debug, Args)]
pub struct TrackArgs {
    /// The sequence: a dataset folder, a folder of frames without annotations, or a video
    /// file (MP4 / MOV with H.264, or a raw .h264 stream).
    #[arg(long, value_name = "DIR", required_unless_present = "print_config")]
    data: Option<PathBuf>,

    /// The detector [default: models/detector or $DROGUE_DETECTOR].
    #[arg(long, value_name = "DIR")]
    detector: Option<PathBuf>,

    #[command(flatten)]
    refiners: crate::finder::RefinerArgs,

    /// The landmark model [default: models/mpdcnn or $DROGUE_MODEL].
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,

    /// Drogue geometry file {"inner_radius", "outer_radius", "depth"} in metres [default:
    /// the dataset's annotations' drogue when they carry it, else the full-size drogue].
    #[arg(long, value_name = "FILE")]
    geometry: Option<PathBuf>,

    /// Frames per second for images without a timestamp.
    #[arg(long, default_value_t = 30.0, value_parser = positive)]
    fps: f64,

    /// Camera file for images without their own `camera` (a folder of frames): the
    /// project's JSON or a ROS camera_info YAML, as `measure --camera` [default: the paper's
    /// platform camera, 1280×960, fx = fy = 1333.33]
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,

    #[command(flatten)]
    settings: crate::config::ConfigArgs,

    /// Print one JSON object per frame and a summary object instead of a table.
    #[arg(long)]
    json: bool,

    /// Also write a report into DIR: the position against time (per frame, filtered with
    /// its ±2σ band, the truth where known), the status of every frame, the error against
    /// time, the summary; PNG and SVG figures and an index.html. A folder that holds files
    /// is refused unless --force.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,

    /// Draw every frame into DIR as `NAME_tracked.png`: the box, both contours' points and
    /// ellipses (the refined edge where there is one) and the measured position's image.
    /// A folder that holds files is refused unless --force.
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,

    /// Also write the drawn frames (as --annotate draws them) into FILE as an MP4 (H.264)
    /// video at the sequence's frame rate. An existing file is refused unless --force.
    #[arg(long, value_name = "FILE")]
    annotate_video: Option<PathBuf>,

    /// Write into a --report or --annotate folder that holds files, or replace an
    /// --annotate-video file (the run's own names are replaced; the frames never).
    #[arg(long)]
    force: bool,
}

/// `frame`'s finding drawn on `pixels`: the box, both contours' points and ellipses, and
/// the measured position's image.
fn drawn_frame(
    pixels: &image::RgbImage,
    frame: &drogue_pipeline::TrackFrame,
    camera: &Camera,
) -> Result<image::RgbImage> {
    let mut overlay = drogue_viz::Overlay {
        bbox: frame.bbox,
        inner: Vec::new(),
        outer: Vec::new(),
        inner_ellipse: None,
        outer_ellipse: None,
        marks: Vec::new(),
    };
    if let Some(m) = &frame.measurement {
        overlay.inner = m.contours.inner.points.iter().map(|p| (*p, 2)).collect();
        overlay.outer = m.contours.outer.points.iter().map(|p| (*p, 2)).collect();
        overlay.inner_ellipse = m.measurement.inner.as_ref().ok().map(|c| c.fit.ellipse);
        overlay.outer_ellipse = m.measurement.outer.as_ref().ok().map(|c| c.fit.ellipse);
        overlay.marks.extend(camera.project(&m.headline.position));
    }
    Ok(drogue_viz::draw(pixels, &overlay, 1)?)
}

/// The `--annotate-video` file being written.
struct AnnotatedVideo {
    #[cfg(feature = "video")]
    writer: drogue_video::VideoWriter,
    /// Frames left out for their size.
    #[cfg(feature = "video")]
    other_size: usize,
}

impl AnnotatedVideo {
    /// `file` to be written at `fps`: refused where it exists without `force`, or is one of
    /// the run's input frames.
    #[cfg(feature = "video")]
    fn create(file: &std::path::Path, fps: f64, force: bool, inputs: &[PathBuf]) -> Result<Self> {
        crate::output::refuse_input(file, inputs, "--annotate-video")?;
        crate::output::replaceable(file, force)?;
        Ok(Self {
            writer: drogue_video::VideoWriter::create(file, fps)?,
            other_size: 0,
        })
    }

    #[cfg(not(feature = "video"))]
    fn create(
        file: &std::path::Path,
        _fps: f64,
        _force: bool,
        _inputs: &[PathBuf],
    ) -> Result<Self> {
        bail!(
            "{}: this drogue was built without video support (build it with the default features, or `--features video`)",
            file.display()
        )
    }

    /// Adds `drawn` (the frame `name`); a frame of another size than the first is left
    /// out and counted (a video has one size).
    #[cfg(feature = "video")]
    fn push(&mut self, drawn: &image::RgbImage, name: &str) -> Result<()> {
        match self.writer.push(drawn) {
            Ok(()) => Ok(()),
            Err(drogue_video::VideoError::Frame { why, .. }) => {
                self.other_size += 1;
                eprintln!("warning: {name}: not in the --annotate-video file: {why}");
                Ok(())
            }
            Err(e) => Err(e.into()),
        }
    }

    #[cfg(not(feature = "video"))]
    fn push(&mut self, _drawn: &image::RgbImage, _name: &str) -> Result<()> {
        Ok(())
    }

    /// Writes the video's index and gives it its name.
    #[cfg(feature = "video")]
    fn finish(self) -> Result<()> {
        let path = self.writer_path();
        let frames = self.writer.finish()?;
        let left_out = match self.other_size {
            0 => String::new(),
            n => format!(" ({n} frame(s) of another size left out)"),
        };
        eprintln!(
            "annotated video written to {} ({frames} frames){left_out}",
            path.display()
        );
        Ok(())
    }

    #[cfg(not(feature = "video"))]
    fn finish(self) -> Result<()> {
        Ok(())
    }

    #[cfg(feature = "video")]
    fn writer_path(&self) -> PathBuf {
        self.writer.path().to_path_buf()
    }
}

fn positive(s: &str) -> std::result::Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be a positive number, got {s}"))
    }
}

fn xyz(v: &Vector3<f64>) -> serde_json::Value {
    json!([v.x, v.y, v.z])
}

/// Run `drogue track`.
pub fn run(args: &TrackArgs) -> Result<ExitCode> {
    let find = args.settings.load()?;
    if args.settings.print_config {
        outln!("{}", find.to_json());
        return Ok(ExitCode::SUCCESS);
    }
    let Some(data) = &args.data else {
        bail!("give the sequence: --data DIR");
    };
    let default_camera = crate::measure::camera_or_default(args.camera.as_deref())?;
    let pipeline = crate::finder::finding_pipeline(args.model.as_deref(), &find)?;
    let base = crate::finder::build_finder(
        pipeline,
        args.detector.as_deref(),
        &args.refiners,
        &find,
        crate::finder::Thresholds::Configured,
    )?;
    let drawing = args.annotate.is_some() || args.annotate_video.is_some();
    let mut sequence = crate::sequence::Sequence::open(data, args.fps, default_camera, drawing)?;
    let geometry =
        crate::measure::geometry_for(args.geometry.as_deref(), sequence.dataset(), data)?;
    let base = base.with_pipeline(base.pipeline().with_geometry(geometry));
    let mut tracker = Tracker::new(find.tracker());
    let mut ws = FinderWorkspace::default();
    let (mut raw_errors, mut filtered_errors, mut filtered_all) =
        (Vec::new(), Vec::new(), Vec::new());
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    let (mut lost_run, mut longest_lost) = (0usize, 0usize);
    let mut previous_time: Option<f64> = None;
    let mut report_frames = Vec::new();
    let mut frames_seen = 0usize;
    let mut unreadable = 0usize;
    let left_out = sequence.dataset().map_or(0, |d| d.left_out.len());
    // The outputs, before any work: never among the frames (its figures would be frames the
    // next time), refused where they hold files without --force; the frames are never
    // written over.
    for (flag, dir) in [
        ("--report", &args.report),
        ("--annotate", &args.annotate),
        ("--annotate-video", &args.annotate_video),
    ] {
        if let Some(dir) = dir.as_ref().filter(|d| crate::output::same_place(d, data)) {
            bail!(
                "{}: is the --data {}; {flag} does not write over it, even with --force (choose another {flag})",
                dir.display(),
                if data.is_dir() { "folder" } else { "file" }
            );
        }
    }
    let frame_files = sequence.frame_files();
    let open_output = |dir: &PathBuf| -> Result<crate::output::OutputDir> {
        let mut out = crate::output::OutputDir::create(dir, args.force)?;
        for file in &frame_files {
            out.protect(file);
        }
        Ok(out)
    };
    let mut report_dir = args.report.as_ref().map(open_output).transpose()?;
    let mut annotate_dir = args.annotate.as_ref().map(open_output).transpose()?;
    let mut annotated_video = match &args.annotate_video {
        Some(file) => Some(AnnotatedVideo::create(
            file,
            sequence.fps(args.fps),
            args.force,
            &frame_files,
        )?),
        None => None,
    };
    let mut finder: Option<Finder> = None;
    if !args.json {
        outln!(
            "{:>6} {:>8}  {:<11} {:>28}  {:>26}  {:>26}",
            "frame",
            "t (s)",
            "status",
            "box [x, y, w, h]",
            "raw X, Y, Z (m)",
            "filtered X, Y, Z (m)"
        );
    }
    for item in sequence.by_ref() {
        let item = item?;
        frames_seen += 1;
        let (index, t) = (item.index, item.time);
        let mut notes = Vec::new();
        if let Some(t0) = previous_time {
            if t <= t0 {
                notes.push(format!(
                    "timestamp {t:.3} s is not after the previous {t0:.3} s"
                ));
            }
        }
        previous_time = Some(t);
        let camera = item.camera;
        // One finder per camera (a copy shares the networks).
        if finder.as_ref().map(|f: &Finder| *f.pipeline().camera()) != Some(camera) {
            finder = Some(base.with_camera(camera));
        }
        let Some(finder) = finder.as_ref() else {
            continue;
        };
        let frame = match &item.pixels {
            Ok(pixels) => {
                let frame = tracker.track(finder, &pixels.grey, t, &mut ws);
                if let Some(colour) = &pixels.colour {
                    match drawn_frame(colour, &frame, &camera) {
                        Ok(drawn) => {
                            if let Some(dir) = annotate_dir.as_mut() {
                                let written = dir
                                    .path(std::path::Path::new(&format!(
                                        "{}_tracked.png",
                                        item.stem
                                    )))
                                    .and_then(|out| Ok(drogue_report::write_png(&drawn, &out)?));
                                if let Err(e) = written {
                                    eprintln!("warning: {}: not drawn: {e:#}", item.name);
                                }
                            }
                            if let Some(video) = annotated_video.as_mut() {
                                video.push(&drawn, &item.name)?;
                            }
                        }
                        Err(e) => eprintln!("warning: {}: not drawn: {e:#}", item.name),
                    }
                }
                frame
            }
            Err(e) => {
                unreadable += 1;
                tracker.missing_frame(t, e.clone())
            }
        };
        notes.extend(frame.notes.iter().cloned());
        notes.extend(
            frame
                .measurement
                .iter()
                .flat_map(|m| m.notes.iter().cloned()),
        );
        *counts.entry(frame.status.name()).or_default() += 1;
        if frame.status == TrackStatus::Lost {
            lost_run += 1;
            longest_lost = longest_lost.max(lost_run);
        } else {
            lost_run = 0;
        }
        // The frame's reported position (the joint fit's, or eq. 11's).
        let raw = frame.measurement.as_ref().map(|m| m.headline.position);
        let axis = frame.measurement.as_ref().map(|m| m.headline.axis);
        let method = frame.measurement.as_ref().map(|m| m.headline.method.name());
        let raw_covariance = frame
            .measurement
            .as_ref()
            .and_then(|m| m.headline.covariance.as_ref().map(drogue_data::matrix_rows));
        let truth = item.truth;
        let error = |estimate: &Vector3<f64>| {
            truth.and_then(|t| {
                PositionError::new(estimate, &t)
                    .ok()
                    .map(|e| e.average_relative)
            })
        };
        let raw_error = raw.as_ref().and_then(error);
        let filtered_error = frame.filtered.as_ref().and_then(error);
        if let (Some(r), Some(f)) = (raw_error, filtered_error) {
            raw_errors.push(r);
            filtered_errors.push(f);
        }
        if let Some(f) = filtered_error {
            filtered_all.push(f);
        }
        if report_dir.is_some() {
            report_frames.push(crate::track_report::ReportFrame {
                time: t,
                status: frame.status,
                raw,
                filtered: frame.filtered,
                filtered_covariance: frame.filtered_covariance,
                truth,
                raw_error,
                filtered_error,
            });
        }
        if args.json {
            outln!(
                "{}",
                json!({
                    "frame": index,
                    "image_id": item.image_id,
                    "file_name": item.name,
                    "timestamp": t,
                    "status": frame.status.name(),
                    "box": frame.bbox.map(|b| json!([b.x, b.y, b.width, b.height])),
                    "score": frame.score,
                    "raw_position": raw.as_ref().map(xyz),
                    "method": method,
                    "raw_covariance": raw_covariance,
                    "filtered_position": frame.filtered.as_ref().map(xyz),
                    "filtered_covariance": frame.filtered_covariance.as_ref().map(drogue_data::matrix_rows),
                    "axis": axis.as_ref().map(xyz),
                    "truth_position": truth.as_ref().map(xyz),
                    "raw_relative_error": raw_error,
                    "filtered_relative_error": filtered_error,
                    "notes": notes,
                })
            );
        } else {
            let b = frame
                .bbox
                .map(|b| format!("[{:.0}, {:.0}, {:.0}, {:.0}]", b.x, b.y, b.width, b.height))
                .unwrap_or_else(|| "-".into());
            let p = |v: Option<Vector3<f64>>| {
                v.map(|v| format!("{:8.3} {:8.3} {:8.3}", v.x, v.y, v.z))
                    .unwrap_or_else(|| "-".into())
            };
            outln!(
                "{:>6} {:>8.3}  {:<11} {:>28}  {:>26}  {:>26}",
                index,
                t,
                frame.status.name(),
                b,
                p(raw),
                p(frame.filtered)
            );
            for n in &notes {
                outln!("{:>17}note: {n}", "");
            }
        }
    }
    let mean = |v: &[f64]| {
        if v.is_empty() {
            None
        } else {
            Some(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    if let Some(video) = annotated_video {
        video.finish()?;
    }
    let decoding = sequence.state_decoding();
    let summary = json!({
        "frames": frames_seen,
        "video": decoding.as_ref().map(|d| d.2.clone()),
        "status": counts,
        "longest_lost_run": longest_lost,
        "measured_frames_with_truth": raw_errors.len(),
        "raw_mean_relative_error": mean(&raw_errors),
        "filtered_mean_relative_error": mean(&filtered_errors),
        "filtered_mean_relative_error_all_frames": mean(&filtered_all),
    });
    if let Some(out) = report_dir.as_mut() {
        let pct = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.3} %", 100.0 * v));
        let mut rows = vec![("frames".to_string(), frames_seen.to_string())];
        if let Some((line, _, _)) = &decoding {
            rows.push(("video".to_string(), line.clone()));
        }
        rows.extend(counts.iter().map(|(k, v)| (k.to_string(), v.to_string())));
        rows.extend([
            (
                "longest run of lost frames".into(),
                longest_lost.to_string(),
            ),
            (
                "measured frames with truth".into(),
                raw_errors.len().to_string(),
            ),
            (
                "mean relative error, per frame".into(),
                pct(mean(&raw_errors)),
            ),
            (
                "mean relative error, filtered".into(),
                pct(mean(&filtered_errors)),
            ),
        ]);
        let index = crate::track_report::write(out, data, &report_frames, &rows)?;
        eprintln!("report written to {}", index.display());
    }
    if args.json {
        outln!("{}", json!({ "summary": summary }));
    } else {
        outln!();
        let status: Vec<String> = counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
        outln!(
            "{} frames: {}; longest run of lost frames {}",
            frames_seen,
            status.join(", "),
            longest_lost
        );
        if let (Some(r), Some(f)) = (mean(&raw_errors), mean(&filtered_errors)) {
            outln!(
                "mean relative error over the {} measured frames with truth: raw {:.3} %, filtered {:.3} %",
                raw_errors.len(),
                100.0 * r,
                100.0 * f
            );
        }
    }
    if frames_seen == 0 {
        bail!("{}: no frame could be read", data.display());
    }
    if unreadable == frames_seen {
        bail!(
            "{}: none of its {frames_seen} frame(s) could be read (each is named above)",
            data.display()
        );
    }
    // Tracked through what could be read; the exit status says something could not.
    if unreadable + left_out > 0 {
        eprintln!(
            "{unreadable} frame(s) could not be read and {left_out} record(s) were left out; the others were tracked"
        );
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}
