//! Report building blocks: line figures with several panels written as PNG and SVG (with the
//! bundled DejaVu Sans, so no system font is needed), tables as Markdown and CSV, and an
//! HTML index that shows them.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use thiserror::Error;

/// What can go wrong writing a report.
#[derive(Debug, Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("{}: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, ReportError>;

/// The bundled font (DejaVu Sans, Bitstream Vera licence: assets/fonts/LICENSE-DejaVu.txt).
const FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled font is valid; registration only fails for a malformed font.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A line (with markers) of a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// `(x, y)` points; a non-finite one breaks the line (a frame without a value).
    pub points: Vec<(f64, f64)>,
    /// Colour (RGB).
    pub colour: (u8, u8, u8),
    /// Draw markers as well as the line.
    pub markers: bool,
}

/// A shaded band of a panel, e.g. an estimate's ±2σ.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Legend name.
    pub name: String,
    /// `(x, lower, upper)`; a non-finite one breaks the band.
    pub points: Vec<(f64, f64, f64)>,
    /// Colour (RGB), drawn translucent.
    pub colour: (u8, u8, u8),
}

/// One panel of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Panel title.
    pub title: String,
    /// Y axis label.
    pub y_label: String,
    /// Series.
    pub series: Vec<Series>,
    /// Bands, drawn under the series.
    pub bands: Vec<Band>,
}

/// The runs of consecutive finite items of `points` (split where one is not finite).
fn finite_runs<T: Copy>(points: &[T], finite: impl Fn(&T) -> bool) -> Vec<Vec<T>> {
    let mut runs = vec![Vec::new()];
    for p in points {
        if finite(p) {
            if let Some(run) = runs.last_mut() {
                run.push(*p);
            }
        } else if runs.last().is_some_and(|r| !r.is_empty()) {
            runs.push(Vec::new());
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// A figure: panels stacked vertically, sharing the x axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Title over the figure.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Panels, top to bottom.
    pub panels: Vec<Panel>,
}

/// Colours for methods, distinguishable in print and by most colour-blind readers.
pub mod colours {
    /// Reference or truth.
    pub const REFERENCE: (u8, u8, u8) = (0, 0, 0);
    /// The paper's fused method.
    pub const FUSED: (u8, u8, u8) = (213, 94, 0);
    /// Martinez et al.
    pub const MARTINEZ: (u8, u8, u8) = (0, 114, 178);
    /// Yin.
    pub const YIN: (u8, u8, u8) = (0, 158, 115);
    /// Hub only.
    pub const INNER: (u8, u8, u8) = (204, 121, 167);
    /// Rim only.
    pub const OUTER: (u8, u8, u8) = (86, 180, 233);
    /// The joint fit of both contours (Okabe–Ito yellow, darkened to read on white).
    pub const JOINT: (u8, u8, u8) = (200, 160, 0);
}

/// An axis label: whole numbers without decimals, others with as few as they need.
fn tick(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 * v.abs().max(1.0) {
        // `+ 0.0` turns a −0 (a tick a rounding error below zero) into 0.
        format!("{:.0}", v.round() + 0.0)
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').to_string()
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    figure: &Figure,
) -> std::result::Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root
        .titled(&figure.title, ("sans-serif", 22))
        .map_err(|e| e.to_string())?;
    let areas = root.split_evenly((figure.panels.len().max(1), 1));
    for (i, (area, panel)) in areas.iter().zip(&figure.panels).enumerate() {
        // Each panel spans its own x range (panels of one figure may plot different things).
        let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut extend = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                (x0, x1) = (x0.min(x), x1.max(x));
                (y0, y1) = (y0.min(y), y1.max(y));
            }
        };
        for s in &panel.series {
            for &(x, y) in &s.points {
                extend(x, y);
            }
        }
        for b in &panel.bands {
            for &(x, lo, hi) in &b.points {
                if lo.is_finite() && hi.is_finite() {
                    extend(x, lo);
                    extend(x, hi);
                }
            }
        }
        if !(x0.is_finite() && x1 > x0) {
            x0 = 0.0;
            x1 = 1.0;
        }
        if !(y0.is_finite() && y1.is_finite()) {
            y0 = 0.0;
            y1 = 1.0;
        }
        let pad = ((y1 - y0) * 0.08).max(1e-9);
        // Head room for the legend in the upper right, a line per series.
        let legend_room = (y1 - y0) * 0.07 * panel.series.len() as f64;
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(if i + 1 == figure.panels.len() { 36 } else { 22 })
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad + legend_room))
            .map_err(|e| e.to_string())?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 12))
            .light_line_style(RGBColor(235, 235, 235))
            .x_label_formatter(&|x| tick(*x))
            .y_label_formatter(&|y| tick(*y));
        if i + 1 == figure.panels.len() {
            mesh.x_desc(figure.x_label.as_str());
        }
        mesh.draw().map_err(|e| e.to_string())?;
        for b in &panel.bands {
            let colour = RGBColor(b.colour.0, b.colour.1, b.colour.2);
            let fill = colour.mix(0.25).filled();
            let runs = finite_runs(&b.points, |(x, lo, hi)| {
                x.is_finite() && lo.is_finite() && hi.is_finite()
            });
            for run in &runs {
                // The upper edge forward, the lower edge back: one polygon per run.
                let outline: Vec<(f64, f64)> = run
                    .iter()
                    .map(|&(x, _, hi)| (x, hi))
                    .chain(run.iter().rev().map(|&(x, lo, _)| (x, lo)))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(outline, fill)))
                    .map_err(|e| e.to_string())?;
            }
            if !runs.is_empty() {
                // A legend entry without drawing anything more.
                chart
                    .draw_series(std::iter::empty::<Polygon<(f64, f64)>>())
                    .map_err(|e| e.to_string())?
                    .label(b.name.as_str())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 18, y + 5)], colour.mix(0.25).filled())
                    });
            }
        }
        for s in &panel.series {
            let colour = RGBColor(s.colour.0, s.colour.1, s.colour.2);
            let style = ShapeStyle::from(&colour).stroke_width(2);
            let runs = finite_runs(&s.points, |(x, y)| x.is_finite() && y.is_finite());
            for (k, run) in runs.iter().enumerate() {
                let drawn = chart
                    .draw_series(LineSeries::new(run.clone(), style))
                    .map_err(|e| e.to_string())?;
                if k == 0 {
                    drawn.label(s.name.as_str()).legend(move |(x, y)| {
                        PathElement::new(
                            vec![(x, y), (x + 18, y)],
                            ShapeStyle::from(&colour).stroke_width(2),
                        )
                    });
                }
                if s.markers {
                    chart
                        .draw_series(
                            run.iter()
                                .map(|p| Circle::new(*p, 3, ShapeStyle::from(&colour).filled())),
                        )
                        .map_err(|e| e.to_string())?;
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Write `figure` as `STEM.png` and `STEM.svg`; returns both paths.
///
/// ```
/// use drogue_report::{write_figure, Band, Figure, Panel, Series};
/// let dir = tempfile::tempdir().unwrap();
/// let figure = Figure {
///     title: "test".into(),
///     x_label: "x".into(),
///     panels: vec![Panel { title: "p".into(), y_label: "y".into(), series: vec![Series {
///         name: "a".into(), points: vec![(0.0, 1.0), (1.0, 2.0), (2.0, f64::NAN), (3.0, 1.5)],
///         colour: (200, 0, 0), markers: true }],
///         bands: vec![Band { name: "±2σ".into(), points: vec![(0.0, 0.5, 1.5), (1.0, 1.5, 2.5)],
///         colour: (200, 0, 0) }] }],
/// };
/// let (png, svg) = write_figure(&figure, &dir.path().join("fig"), 600, 300).unwrap();
/// assert!(png.is_file() && svg.is_file());
/// ```
pub fn write_figure(
    figure: &Figure,
    stem: &Path,
    width: u32,
    height: u32,
) -> Result<(PathBuf, PathBuf)> {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let fail = |path: &Path, message: String| ReportError::Write {
        path: path.to_path_buf(),
        message,
    };
    let mut buffer = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        draw(root, figure).map_err(|e| fail(&png, e))?;
    }
    let image = image::RgbImage::from_raw(width, height, buffer)
        .ok_or_else(|| fail(&png, "buffer size".into()))?;
    write_png(&image, &png)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (width, height)).into_drawing_area();
        draw(root, figure).map_err(|e| fail(&svg, e))?;
    }
    drogue_data::write_bytes_atomic(&svg, text.as_bytes())
        .map_err(|e| fail(&svg, e.to_string()))?;
    Ok((png, svg))
}

/// Write an image as PNG, atomically (a reader never sees half a file).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("a.png");
/// drogue_report::write_png(&image::RgbImage::new(4, 3), &path).unwrap();
/// assert_eq!(image::open(&path).unwrap().width(), 4);
/// ```
pub fn write_png(image: &image::RgbImage, path: &Path) -> Result<()> {
    let fail = |message: String| ReportError::Write {
        path: path.to_path_buf(),
        message,
    };
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| fail(e.to_string()))?;
    drogue_data::write_bytes_atomic(path, &bytes).map_err(|e| fail(e.to_string()))
}

/// A table: a header and rows of cells.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Title (a Markdown heading, the HTML caption).
    pub title: String,
    /// Column names.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// As Markdown.
    ///
    /// ```
    /// let t = drogue_report::Table { title: "T".into(), header: vec!["a".into(), "b".into()], rows: vec![vec!["1".into(), "2".into()]] };
    /// assert!(t.markdown().contains("| a | b |\n|---|---|\n| 1 | 2 |"));
    /// ```
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### {}\n\n| {} |\n|{}|\n",
            self.title,
            self.header.join(" | "),
            vec!["---"; self.header.len()].join("|")
        );
        for r in &self.rows {
            s += &format!("| {} |\n", r.join(" | "));
        }
        s
    }

    /// As CSV (RFC 4180 quoting).
    ///
    /// ```
    /// let t = drogue_report::Table { title: "T".into(), header: vec!["a".into()], rows: vec![vec!["x, \"y\"".into()]] };
    /// assert_eq!(t.csv(), "a\n\"x, \"\"y\"\"\"\n");
    /// ```
    pub fn csv(&self) -> String {
        let cell = |c: &String| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        };
        let mut s = self.header.iter().map(cell).collect::<Vec<_>>().join(",") + "\n";
        for r in &self.rows {
            s += &(r.iter().map(cell).collect::<Vec<_>>().join(",") + "\n");
        }
        s
    }

    /// As an HTML table.
    pub fn html(&self) -> String {
        let esc = |s: &str| {
            s.replace('&', "&amp;")
                .replace('<', "&lt;")
                .replace('>', "&gt;")
        };
        let mut s = format!("<table><caption>{}</caption><tr>", esc(&self.title));
        for h in &self.header {
            s += &format!("<th>{}</th>", esc(h));
        }
        s += "</tr>";
        for r in &self.rows {
            s += "<tr>";
            for c in r {
                s += &format!("<td>{}</td>", esc(c));
            }
            s += "</tr>";
        }
        s + "</table>"
    }
}

/// Write a table as `STEM.md` and `STEM.csv`.
pub fn write_table(table: &Table, stem: &Path) -> Result<()> {
    for (ext, text) in [("md", table.markdown()), ("csv", table.csv())] {
        let path = stem.with_extension(ext);
        drogue_data::write_bytes_atomic(&path, text.as_bytes()).map_err(|e| {
            ReportError::Write {
                path: path.clone(),
                message: e.to_string(),
            }
        })?;
    }
    Ok(())
}

/// An HTML page showing tables, figures and images, with relative links.
#[derive(Debug, Clone, Default)]
pub struct Page {
    /// Page title.
    pub title: String,
    /// Paragraphs of text (plain, escaped) before everything else.
    pub intro: Vec<String>,
    /// Sections: heading, tables, figure and image paths relative to the page.
    pub sections: Vec<(String, Vec<Table>, Vec<String>)>,
}

impl Page {
    /// Write the page to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let esc = |s: &str| {
            s.replace('&', "&amp;")
                .replace('<', "&lt;")
                .replace('>', "&gt;")
        };
        let mut s = format!(
            "<!doctype html><html><head><meta charset=\"utf-8\"><title>{0}</title><style>\
             body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}\
             table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}\
             caption{{font-weight:bold;text-align:left;padding:4px 0}}img{{max-width:100%;border:1px solid #eee;margin:6px 0}}\
             </style></head><body><h1>{0}</h1>",
            esc(&self.title)
        );
        for p in &self.intro {
            s += &format!("<p>{}</p>", esc(p));
        }
        for (heading, tables, images) in &self.sections {
            s += &format!("<h2>{}</h2>", esc(heading));
            for t in tables {
                s += &t.html();
            }
            for i in images {
                s += &format!(
                    "<div><a href=\"{0}\"><img src=\"{0}\" alt=\"{0}\"></a></div>",
                    esc(i)
                );
            }
        }
        s += "</body></html>\n";
        drogue_data::write_bytes_atomic(path, s.as_bytes()).map_err(|e| ReportError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{finite_runs, tick};

    #[test]
    fn a_non_finite_point_breaks_a_line_into_runs() {
        let p = [1.0, f64::NAN, 2.0, 3.0, f64::INFINITY, f64::NAN, 4.0];
        let runs = finite_runs(&p, |v| v.is_finite());
        assert_eq!(runs, vec![vec![1.0], vec![2.0, 3.0], vec![4.0]]);
        assert!(finite_runs(&[f64::NAN], |v: &f64| v.is_finite()).is_empty());
    }

    #[test]
    fn ticks_are_short_and_never_negative_zero() {
        assert_eq!(tick(-1e-17), "0");
        assert_eq!(tick(-0.0), "0");
        assert_eq!(tick(5.0), "5");
        assert_eq!(tick(-3.0), "-3");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(-0.1), "-0.1");
        assert_eq!(tick(2.5), "2.5");
    }
}
