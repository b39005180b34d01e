//! `drogue track --report DIR`: a tracked approach at a glance — the position against
//! time (per frame, filtered with its ±2σ band, the truth where known), the status of
//! every frame as a strip, the error against time, and the summary, as PNG and SVG
//! figures, Markdown and CSV tables and one `index.html`.

use std::path::{Path, PathBuf};

use anyhow::Result;
use drogue_geometry::nalgebra::{Matrix3, Vector3};
use drogue_pipeline::TrackStatus;
use drogue_report::{Band, Figure, Page, Panel, Series, Table, colours, write_figure, write_table};

use crate::output::OutputDir;

/// One frame of the track, as the report draws it.
#[derive(Debug, Clone)]
pub struct ReportFrame {
    /// Time, seconds.
    pub time: f64,
    /// The tracker's status.
    pub status: TrackStatus,
    /// The frame's measured position, metres.
    pub raw: Option<Vector3<f64>>,
    /// The filter's position, metres.
    pub filtered: Option<Vector3<f64>>,
    /// The filter's position covariance, m².
    pub filtered_covariance: Option<Matrix3<f64>>,
    /// The exact position, where known.
    pub truth: Option<Vector3<f64>>,
    /// The measured position's mean relative error (DESIGN §4), where the truth is known.
    pub raw_error: Option<f64>,
    /// The filtered position's.
    pub filtered_error: Option<f64>,
}

/// The statuses in the strip's order, top to bottom, with their colours.
const STATUSES: [(TrackStatus, (u8, u8, u8)); 4] = [
    (TrackStatus::Detected, colours::YIN),
    (TrackStatus::Tracking, colours::MARTINEZ),
    (TrackStatus::Redetected, colours::FUSED),
    (TrackStatus::Lost, colours::INNER),
];

/// The filter's standard deviation of `component` (0–2: X, Y, Z; 3: the range along the
/// line of sight) at `p`.
fn sigma(p: &Vector3<f64>, c: &Matrix3<f64>, component: usize) -> f64 {
    let variance = if component < 3 {
        c[(component, component)]
    } else {
        let u = p.normalize();
        (u.transpose() * c * u)[(0, 0)]
    };
    variance.max(0.0).sqrt()
}

fn value(p: &Vector3<f64>, component: usize) -> f64 {
    if component < 3 {
        p[component]
    } else {
        p.norm()
    }
}

/// The position figure: X, Y, Z and range against time.
fn position_figure(frames: &[ReportFrame], title: &str) -> Figure {
    let names = ["X", "Y", "Z", "range"];
    let any_truth = frames.iter().any(|f| f.truth.is_some());
    let panels = (0..4)
        .map(|c| {
            let line = |of: &dyn Fn(&ReportFrame) -> Option<Vector3<f64>>| -> Vec<(f64, f64)> {
                frames
                    .iter()
                    .map(|f| (f.time, of(f).map_or(f64::NAN, |p| value(&p, c))))
                    .collect()
            };
            let mut series = vec![
                Series {
                    name: "per frame".into(),
                    points: line(&|f| f.raw),
                    colour: colours::MARTINEZ,
                    markers: true,
                },
                Series {
                    name: "filtered".into(),
                    points: line(&|f| f.filtered),
                    colour: colours::FUSED,
                    markers: false,
                },
            ];
            if any_truth {
                series.push(Series {
                    name: "truth".into(),
                    points: line(&|f| f.truth),
                    colour: colours::REFERENCE,
                    markers: false,
                });
            }
            let band = Band {
                name: "filtered ±2σ".into(),
                points: frames
                    .iter()
                    .map(|f| match (f.filtered, f.filtered_covariance) {
                        (Some(p), Some(cov)) => {
                            let (v, s) = (value(&p, c), 2.0 * sigma(&p, &cov, c));
                            (f.time, v - s, v + s)
                        }
                        _ => (f.time, f64::NAN, f64::NAN),
                    })
                    .collect(),
                colour: colours::FUSED,
            };
            Panel {
                title: names[c].into(),
                y_label: "m".into(),
                series,
                bands: vec![band],
            }
        })
        .collect();
    Figure {
        title: format!("{title}: position against time"),
        x_label: "time (s)".into(),
        panels,
    }
}

/// The status strip: one row of marks per status.
fn status_figure(frames: &[ReportFrame], title: &str) -> Figure {
    let series = STATUSES
        .iter()
        .enumerate()
        .map(|(k, (status, colour))| Series {
            name: status.name().into(),
            points: frames
                .iter()
                .map(|f| {
                    let level = (STATUSES.len() - k) as f64;
                    (f.time, if f.status == *status { level } else { f64::NAN })
                })
                .collect(),
            colour: *colour,
            markers: true,
        })
        .collect();
    Figure {
        title: format!("{title}: status of each frame"),
        x_label: "time (s)".into(),
        panels: vec![Panel {
            title: "4 detected, 3 tracking, 2 re-detected, 1 lost".into(),
            y_label: "status".into(),
            series,
            bands: Vec::new(),
        }],
    }
}

/// The error figure: mean relative error against time, per frame and filtered.
fn error_figure(frames: &[ReportFrame], title: &str) -> Figure {
    let line = |of: fn(&ReportFrame) -> Option<f64>| -> Vec<(f64, f64)> {
        frames
            .iter()
            .map(|f| (f.time, of(f).map_or(f64::NAN, |e| 100.0 * e)))
            .collect()
    };
    Figure {
        title: format!("{title}: error against the truth"),
        x_label: "time (s)".into(),
        panels: vec![Panel {
            title: "mean relative error over the three axes (DESIGN §4)".into(),
            y_label: "%".into(),
            series: vec![
                Series {
                    name: "per frame".into(),
                    points: line(|f| f.raw_error),
                    colour: colours::MARTINEZ,
                    markers: true,
                },
                Series {
                    name: "filtered".into(),
                    points: line(|f| f.filtered_error),
                    colour: colours::FUSED,
                    markers: false,
                },
            ],
            bands: Vec::new(),
        }],
    }
}

/// The summary table from the track's `(name, value)` rows.
fn summary_table(rows: &[(String, String)]) -> Table {
    Table {
        title: "Summary".into(),
        header: vec!["".into(), "".into()],
        rows: rows
            .iter()
            .map(|(k, v)| vec![k.clone(), v.clone()])
            .collect(),
    }
}

/// Write the report of `frames` (tracked from `data`) into `out` (opened by the caller
/// before the work, the frames protected). Returns the index page.
pub fn write(
    out: &mut OutputDir,
    data: &Path,
    frames: &[ReportFrame],
    summary: &[(String, String)],
) -> Result<PathBuf> {
    let title = format!("Tracked: {}", data.display());
    let mut sections = Vec::new();
    let table = summary_table(summary);
    // Every file a figure or a table writes is checked before it is written.
    let stem = |out: &mut OutputDir, name: &str, [first, second]: [&str; 2]| -> Result<PathBuf> {
        let path = out.path(Path::new(&format!("{name}.{first}")))?;
        out.path(Path::new(&format!("{name}.{second}")))?;
        Ok(path.with_extension(""))
    };
    write_table(&table, &stem(out, "summary", ["md", "csv"])?)?;
    sections.push(("Summary".to_string(), vec![table], Vec::new()));
    let mut figures = vec![
        ("Position", "position", position_figure(frames, &title), 760),
        ("Status", "status", status_figure(frames, &title), 260),
    ];
    if frames.iter().any(|f| f.raw_error.is_some()) {
        figures.push(("Error", "error", error_figure(frames, &title), 320));
    }
    for (heading, name, figure, height) in figures {
        write_figure(&figure, &stem(out, name, ["png", "svg"])?, 1100, height)?;
        sections.push((heading.to_string(), Vec::new(), vec![format!("{name}.png")]));
    }
    let page = Page {
        title,
        intro: vec![format!(
            "{} frames. Per frame: the position measured in that frame alone; filtered: the \
             constant-velocity Kalman filter's, with its ±2σ band (the range's along the line \
             of sight); the truth where the data carries it. Each figure is also an SVG beside \
             its PNG.",
            frames.len()
        )],
        sections,
    };
    let index = out.path(Path::new("index.html"))?;
    page.write(&index)?;
    Ok(index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_range_sigma_is_the_covariance_along_the_line_of_sight() {
        let p = Vector3::new(0.0, 3.0, 4.0);
        let c = Matrix3::from_diagonal(&Vector3::new(1.0, 4.0, 9.0));
        assert_eq!(sigma(&p, &c, 1), 2.0);
        // u = (0, 0.6, 0.8): 0.36·4 + 0.64·9 = 7.2.
        assert!((sigma(&p, &c, 3) - 7.2f64.sqrt()).abs() < 1e-12);
        assert_eq!(value(&p, 3), 5.0);
    }
}
