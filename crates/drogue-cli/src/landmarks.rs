//! `drogue experiment landmarks`: Tables II and III of the paper (section VI-A) — the
//! landmark errors of MPDCNN and every baseline network on held-out data, with a breakdown
//! by condition, as tables, figures and a report.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use drogue_landmarks::{Evaluation, LabelledDrogue};
use drogue_report::{Figure, Page, Panel, Series, Table, write_figure, write_table};
use drogue_synth::{DatasetSpec, Framing, SampleOptions, Scenario};

use crate::eval::{Which, default_model, evaluate_models, load_drogues};

/// Tables II and III: per-landmark errors (equations 16–17) and the comparison of the
/// parallel architectures, on held-out data.
///
/// Without --data, held-out sets are generated once under target/drogue (the `flight`
/// preset with seed 201 and the `hard` preset with seed 202, never used for training;
/// crops as the training data: 96 px, 25 % margin, grey, the first model's landmark scheme)
/// and every image of them is used.
#[derive(Debug, Args)]
pub struct LandmarksArgs {
    /// Model folders to compare (repeat; `drogue train --arch …` makes them) [default: the
    /// shipped MPDCNN, models/mpdcnn, or $DROGUE_MODEL]. With both an `sc1` and an `sc2`
    /// model their combination is added as the single-network baseline.
    #[arg(long = "model", value_name = "DIR")]
    models: Vec<PathBuf>,

    /// Dataset folders to evaluate on (repeat) [default: the generated held-out sets].
    #[arg(long = "data", value_name = "DIR")]
    data: Vec<PathBuf>,

    /// Which images of --data [default: test; every image of the generated held-out sets].
    #[arg(long, value_enum)]
    split: Option<Which>,

    /// Images of the generated held-out `flight` set (the `hard` set has half as many).
    #[arg(long, value_name = "N", default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    held_out: u64,

    /// Write the tables (Markdown, CSV), figures (PNG, SVG), annotated crops and index.html
    /// into this folder.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,

    /// Write into a --report folder that holds files (the report's own are replaced).
    #[arg(long)]
    force: bool,

    /// Print JSON instead of tables: every model's evaluation under `models`.
    #[arg(long)]
    json: bool,
}

/// The generated held-out sets.
fn held_out_sets(count: u64, scheme: drogue_geometry::LandmarkScheme) -> Result<Vec<PathBuf>> {
    let mut dirs = Vec::new();
    for (preset, seed, n) in [("flight", 201, count), ("hard", 202, count.div_ceil(2))] {
        let spec = DatasetSpec {
            scenario: Scenario::preset(preset)?,
            count: n,
            seed,
            options: SampleOptions {
                framing: Framing::Crop {
                    size: 96,
                    margin: 0.25,
                },
                grey: true,
                scheme,
                ..Default::default()
            },
            platform: None,
            drogue_free: false,
        };
        let dir = crate::models::work_dir().join(format!("held-out-{preset}-{seed}"));
        crate::models::generated(
            &spec,
            &dir,
            &format!("the held-out `{preset}` set ({n} crops, seed {seed})"),
        )?;
        dirs.push(dir);
    }
    Ok(dirs)
}

fn pct(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |x| format!("{:.2}", 100.0 * x))
}

/// A short name per model: the architecture, with the folder where two share one.
fn names(evaluations: &[(PathBuf, Evaluation)]) -> Vec<String> {
    evaluations
        .iter()
        .map(|(p, e)| {
            if evaluations.iter().filter(|(_, o)| o.arch == e.arch).count() > 1 {
                format!(
                    "{} ({})",
                    e.arch,
                    p.file_name().map_or("?".into(), |n| n.to_string_lossy())
                )
            } else {
                e.arch.clone()
            }
        })
        .collect()
}

/// Table III: one row per architecture.
fn table_iii(evaluations: &[(PathBuf, Evaluation)], images: usize) -> Table {
    let baseline = evaluations
        .iter()
        .find(|(_, e)| e.arch == "sc1+sc2")
        .map(|(_, e)| e.landmark_error);
    let names = names(evaluations);
    Table {
        title: format!(
            "Table III: landmark error e (equation 16, % of the box width) by architecture, {images} held-out images"
        ),
        header: [
            "network",
            "e (all 48)",
            "hub (16)",
            "rim (32)",
            "scheme-free",
            "× SC1+SC2",
            "model",
        ]
        .map(String::from)
        .to_vec(),
        rows: evaluations
            .iter()
            .zip(&names)
            .map(|((p, e), name)| {
                vec![
                    name.clone(),
                    pct(Some(e.landmark_error)),
                    pct(e.inner_error),
                    pct(e.outer_error),
                    pct(Some(e.ellipse_error)),
                    baseline.map_or("-".into(), |b| format!("{:.2}", e.landmark_error / b)),
                    p.display().to_string(),
                ]
            })
            .collect(),
    }
}

/// Table II: δi of equation 17 per landmark, one column per network.
fn table_ii(evaluations: &[(PathBuf, Evaluation)]) -> Table {
    let mut header = vec!["landmark".to_string()];
    header.extend(names(evaluations));
    let mut rows: Vec<Vec<String>> = (0..48)
        .map(|i| {
            let mut r = vec![if i < 16 {
                format!("hub {:02}", i + 1)
            } else {
                format!("rim {:02}", i - 15)
            }];
            r.extend(evaluations.iter().map(|(_, e)| pct(e.per_landmark[i])));
            r
        })
        .collect();
    for (label, pick) in [
        ("mean hub", 0usize),
        ("mean rim", 1),
        ("mean (e, eq. 16)", 2),
    ] {
        let mut r = vec![label.to_string()];
        r.extend(evaluations.iter().map(|(_, e)| {
            pct(match pick {
                0 => e.inner_error,
                1 => e.outer_error,
                _ => Some(e.landmark_error),
            })
        }));
        rows.push(r);
    }
    Table {
        title: "Table II: error of each landmark (δi of equation 17, % of the box width)".into(),
        header,
        rows,
    }
}

/// The breakdown by condition: e per group, one column per network.
fn conditions_table(evaluations: &[(PathBuf, Evaluation)]) -> Table {
    let with: Vec<(usize, &Evaluation)> = evaluations
        .iter()
        .enumerate()
        .filter(|(_, (_, e))| !e.by_condition.is_empty())
        .map(|(i, (_, e))| (i, e))
        .collect();
    let all_names = names(evaluations);
    let mut header = vec![
        "condition".to_string(),
        "group".to_string(),
        "images".to_string(),
    ];
    header.extend(with.iter().map(|(i, _)| all_names[*i].clone()));
    let rows = with
        .first()
        .map(|(_, first)| {
            first
                .by_condition
                .iter()
                .map(|(c, g, v)| {
                    let mut r = vec![c.clone(), g.clone(), v.images.to_string()];
                    r.extend(with.iter().map(|(_, e)| {
                        pct(e
                            .by_condition
                            .iter()
                            .find(|(c2, g2, _)| c2 == c && g2 == g)
                            .map(|(_, _, v)| v.landmark_error))
                    }));
                    r
                })
                .collect()
        })
        .unwrap_or_default();
    Table {
        title: "Landmark error e by condition (% of the box width)".into(),
        header,
        rows,
    }
}

pub(crate) fn print_table(out: &mut impl Write, t: &Table) -> Result<()> {
    writeln!(out, "{}", t.title)?;
    writeln!(out)?;
    let widths: Vec<usize> = (0..t.header.len())
        .map(|c| {
            t.rows
                .iter()
                .map(|r| r.get(c).map_or(0, |s| s.chars().count()))
                .chain([t.header[c].chars().count()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let line = |cells: &[String]| -> String {
        cells
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(i, (s, w))| {
                let pad = w.saturating_sub(s.chars().count());
                if i == 0 {
                    format!("{s}{}", " ".repeat(pad))
                } else {
                    format!("{}{s}", " ".repeat(pad))
                }
            })
            .collect::<Vec<_>>()
            .join("  ")
    };
    writeln!(out, "{}", line(&t.header))?;
    for r in &t.rows {
        writeln!(out, "{}", line(r))?;
    }
    writeln!(out)?;
    Ok(())
}

/// Up to `count` held-out crops, spread over the set, with the first model's landmarks
/// and fitted ellipses drawn (hub cyan, rim magenta), as one contact sheet.
fn annotated_sheet(
    model: &Path,
    drogues: &[LabelledDrogue],
    count: usize,
    path: &Path,
) -> Result<()> {
    let model = crate::eval::load_landmark_model(model)?;
    let step = (drogues.len() / count.max(1)).max(1);
    let picked: Vec<LabelledDrogue> = drogues.iter().step_by(step).take(count).cloned().collect();
    let predicted = model.predict_all(&picked)?;
    let mut tiles = Vec::new();
    for (d, (points, bbox)) in picked.iter().zip(&predicted) {
        let (inner, outer): (Vec<_>, Vec<_>) = match points.len() {
            48 => (points[..16].to_vec(), points[16..].to_vec()),
            16 => (points.clone(), Vec::new()),
            _ => (Vec::new(), points.clone()),
        };
        let ellipse = |p: &[drogue_geometry::nalgebra::Point2<f64>]| {
            drogue_geometry::fit_ellipse(p).ok().map(|f| f.ellipse)
        };
        let overlay = drogue_viz::Overlay {
            bbox: Some(*bbox),
            inner_ellipse: ellipse(&inner),
            outer_ellipse: ellipse(&outer),
            inner: inner.into_iter().map(|p| (p, 2)).collect(),
            outer: outer.into_iter().map(|p| (p, 2)).collect(),
            marks: Vec::new(),
        };
        let rgb = image::DynamicImage::ImageLuma8(d.image.clone()).to_rgb8();
        tiles.push(drogue_viz::draw(&rgb, &overlay, 3)?);
    }
    let sheet = drogue_viz::contact_sheet(&tiles, 6, 200);
    drogue_report::write_png(&sheet, path)?;
    Ok(())
}

fn per_landmark_figure(evaluations: &[(PathBuf, Evaluation)]) -> Figure {
    const PALETTE: [(u8, u8, u8); 8] = [
        (213, 94, 0),
        (0, 114, 178),
        (0, 158, 115),
        (204, 121, 167),
        (86, 180, 233),
        (230, 159, 0),
        (0, 0, 0),
        (120, 120, 120),
    ];
    let names = names(evaluations);
    let panel = |title: &str, range: std::ops::Range<usize>| Panel {
        title: title.into(),
        y_label: "δi (% of box width)".into(),
        series: evaluations
            .iter()
            .zip(&names)
            .enumerate()
            // SC1 + SC2 repeats SC1's and SC2's own points.
            .filter(|(_, ((_, e), _))| {
                e.arch != "sc1+sc2" && range.clone().any(|i| e.per_landmark[i].is_some())
            })
            .map(|(k, ((_, e), name))| Series {
                name: name.clone(),
                points: range
                    .clone()
                    .map(|i| {
                        (
                            (i - range.start + 1) as f64,
                            e.per_landmark[i].map_or(f64::NAN, |v| 100.0 * v),
                        )
                    })
                    .collect(),
                colour: PALETTE[k % PALETTE.len()],
                markers: true,
            })
            .collect(),
        bands: Vec::new(),
    };
    Figure {
        title: "Table II as a figure: error of each landmark".into(),
        x_label: "landmark number".into(),
        panels: vec![
            panel("hub (inner) landmarks 1–16", 0..16),
            panel("rim (outer) landmarks 1–32", 16..48),
        ],
    }
}

fn write_report(
    dir: &Path,
    evaluations: &[(PathBuf, Evaluation)],
    drogues: &[LabelledDrogue],
    data: &[PathBuf],
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let t3 = table_iii(evaluations, drogues.len());
    let t2 = table_ii(evaluations);
    let tc = conditions_table(evaluations);
    write_table(&t3, &dir.join("table3"))?;
    write_table(&t2, &dir.join("table2"))?;
    write_table(&tc, &dir.join("conditions"))?;
    write_figure(
        &per_landmark_figure(evaluations),
        &dir.join("table2_per_landmark"),
        1100,
        640,
    )?;
    let mut sections = vec![
        ("Table III".to_string(), vec![t3], Vec::new()),
        (
            "Table II".to_string(),
            vec![t2],
            vec!["table2_per_landmark.png".to_string()],
        ),
        ("By condition".to_string(), vec![tc], Vec::new()),
    ];
    if let Some((model, _)) = evaluations.first() {
        annotated_sheet(model, drogues, 12, &dir.join("predicted.png"))?;
        sections.push((
            format!(
                "Predicted landmarks ({}; hub cyan, rim magenta, landmark 1 yellow)",
                model.display()
            ),
            Vec::new(),
            vec!["predicted.png".to_string()],
        ));
    }
    let page = Page {
        title: "Landmark detection on held-out simulated data (section VI-A)".into(),
        intro: vec![
            format!(
                "Data: {}.",
                data.iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            "Errors are Euclidean distances normalised by the box width (equations 16–17); the scheme-free error is the mean distance of the predicted points to the true ellipses, whatever their order along the contour.".into(),
        ],
        sections,
    };
    let index = dir.join("index.html");
    page.write(&index)?;
    Ok(index)
}

/// Run `drogue experiment landmarks`.
pub fn run(args: &LandmarksArgs) -> Result<ExitCode> {
    if let Some(dir) = &args.report {
        crate::output::OutputDir::create(dir, args.force)?;
    }
    let models = if args.models.is_empty() {
        vec![default_model()]
    } else {
        args.models.clone()
    };
    let (data, split) = if args.data.is_empty() {
        let first = crate::eval::load_landmark_model(&models[0])?;
        (
            held_out_sets(args.held_out, first.scheme())?,
            args.split.unwrap_or(Which::All),
        )
    } else {
        (args.data.clone(), args.split.unwrap_or(Which::Test))
    };
    let (drogues, _) = load_drogues(&data, split)?;
    let evaluations = evaluate_models(&models, &drogues)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        let value = serde_json::json!({
            "images": drogues.len(),
            "split": format!("{split:?}").to_lowercase(),
            "data": data,
            "models": evaluations.iter().map(|(p, e)| serde_json::json!({"model": p, "evaluation": e})).collect::<Vec<_>>(),
        });
        writeln!(out, "{}", serde_json::to_string(&value)?)?;
    } else {
        print_table(&mut out, &table_iii(&evaluations, drogues.len()))?;
        print_table(&mut out, &table_ii(&evaluations))?;
        print_table(&mut out, &conditions_table(&evaluations))?;
        writeln!(
            out,
            "(The paper, on its real images: MPDCNN 3.9 %, more than 2× better than SC1 + SC2.)"
        )?;
    }
    if let Some(dir) = &args.report {
        let index = write_report(dir, &evaluations, &drogues, &data)?;
        eprintln!("report written to {}", index.display());
    }
    Ok(ExitCode::SUCCESS)
}
