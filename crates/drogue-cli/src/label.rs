//! `drogue label`: a few clicked contour points (or ellipses) per drogue → the 16 + 32
//! landmarks (section IV-A's auto-labelling), which is how real images become a training set.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use drogue_data::{CocoDataset, EllipsePair, EllipseSpec, write_json_atomic};
use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{
    BoundingBox, DrogueLandmarks, Ellipse, INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS,
    RansacConfig, auto_label, fit_ellipse_ransac,
};
use rand::SeedableRng;

/// Auto-label drogues: fit an ellipse to each contour's clicked points (least squares) and
/// generate the 16 hub and 32 rim landmarks from it in the chosen scheme.
///
/// Reads a COCO file whose annotations carry either "contours": {"inner": [[u, v], …],
/// "outer": [[u, v], …]} (five or more points per contour, spread around it) or "ellipses":
/// {"inner": {"centre", "semi_major", "semi_minor", "angle_deg"}, "outer": {…}}, or what a
/// labelling tool exports with the hub and the rim drawn as ellipses, polygons, polylines
/// or points: CVAT for images 1.1 XML, Label Studio JSON, COCO with `hub` and `rim`
/// segmentation polygons (labels `hub`/`inner`/`opening` and `rim`/`outer`/`canopy`, or a
/// CVAT attribute `contour` naming one; docs/SYNTH.md, "Your own images"); writes the
/// same file with "keypoints" (48 × [u, v, 2]), "ellipses" and, where none was given,
/// "bbox" (the rim ellipse's tight box). An annotation that cannot be labelled is reported
/// and left out; the others are written, and the exit status is then 1.
#[derive(Debug, Args)]
pub struct LabelArgs {
    /// The COCO annotation file, a dataset folder holding annotations.json, or a CVAT XML,
    /// Label Studio JSON or COCO-polygon export.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,

    /// Where to write the labelled COCO file.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,

    /// Landmark scheme: major-axis (the paper's) or image-axis.
    #[arg(long, default_value = "major-axis", value_parser = |s: &str| s.parse::<LandmarkScheme>().map_err(|e| e.to_string()))]
    scheme: LandmarkScheme,

    /// Fit robustly (RANSAC, seeded) so that a few stray clicks do not bend the ellipse.
    #[arg(long)]
    robust: bool,

    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
}

fn fit(
    points: &[[f64; 2]],
    robust: bool,
    scheme: LandmarkScheme,
    count: usize,
) -> Result<(Ellipse, Vec<Point2<f64>>), String> {
    let points: Vec<Point2<f64>> = points.iter().map(|p| Point2::new(p[0], p[1])).collect();
    if robust {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let r = fit_ellipse_ransac(&points, &RansacConfig::default(), &mut rng)
            .map_err(|e| e.to_string())?;
        Ok((r.fit.ellipse, scheme.landmarks(&r.fit.ellipse, count)))
    } else {
        let l = auto_label(&points, scheme, count).map_err(|e| e.to_string())?;
        Ok((l.fit.ellipse, l.landmarks))
    }
}

/// Run `drogue label`.
pub fn run(args: &LabelArgs) -> Result<ExitCode> {
    let input = if args.input.is_dir() {
        args.input.join(drogue_data::ANNOTATIONS_FILE)
    } else {
        args.input.clone()
    };
    crate::output::refuse_input(&args.out, std::slice::from_ref(&input), "--out")?;
    crate::output::replaceable(&args.out, args.force)?;
    // What a tool's file held that could not be read as a drogue counts as a failure.
    let mut left_out = 0usize;
    let mut coco: CocoDataset = match drogue_data::read_tool_labels(&input)? {
        Some(tool) => {
            eprintln!(
                "note: {}: read as {}: {} drogue(s) on {} image(s)",
                input.display(),
                tool.format.name(),
                tool.dataset.annotations.len(),
                tool.dataset.images.len()
            );
            for why in &tool.skipped {
                eprintln!("error: {}: left out: {why}", input.display());
            }
            left_out = tool.skipped.len();
            tool.dataset
        }
        None => {
            let text = std::fs::read_to_string(&input)
                .with_context(|| format!("{}: cannot read", input.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("{}: not a COCO file", input.display()))?
        }
    };
    let problems = coco.problems();
    if !problems.is_empty() {
        bail!("{}: {}", input.display(), problems.join("; "));
    }
    let mut failures = left_out;
    let mut labelled = Vec::new();
    let sizes: std::collections::HashMap<u64, (u32, u32)> = coco
        .images
        .iter()
        .map(|i| (i.id, (i.width, i.height)))
        .collect();
    for mut a in std::mem::take(&mut coco.annotations) {
        let result = (|| -> Result<(), String> {
            let (inner, outer) = match (&a.contours, &a.ellipses) {
                (Some(c), _) => {
                    let inner = fit(&c.inner, args.robust, args.scheme, INNER_LANDMARKS)
                        .map_err(|e| format!("contours.inner: {e}"))?;
                    let outer = fit(&c.outer, args.robust, args.scheme, OUTER_LANDMARKS)
                        .map_err(|e| format!("contours.outer: {e}"))?;
                    (inner, outer)
                }
                (None, Some(e)) => {
                    let inner = e
                        .inner
                        .to_ellipse()
                        .map_err(|x| format!("ellipses.inner: {x}"))?;
                    let outer = e
                        .outer
                        .to_ellipse()
                        .map_err(|x| format!("ellipses.outer: {x}"))?;
                    (
                        (inner, args.scheme.landmarks(&inner, INNER_LANDMARKS)),
                        (outer, args.scheme.landmarks(&outer, OUTER_LANDMARKS)),
                    )
                }
                (None, None) => {
                    return Err("neither `contours` nor `ellipses` to label from".into());
                }
            };
            // Impossible geometry is refused, never labelled (and then scored).
            if let Some(why) = drogue_geometry::impossible_pair(&inner.0, &outer.0) {
                return Err(why);
            }
            let landmarks = DrogueLandmarks::new(inner.1, outer.1).map_err(|e| e.to_string())?;
            a.set_landmarks(&landmarks, &[2; 48]);
            a.ellipses = Some(EllipsePair {
                inner: EllipseSpec::from_ellipse(&inner.0),
                outer: EllipseSpec::from_ellipse(&outer.0),
            });
            if a.bounding_box().is_err() {
                let b = BoundingBox::around_ellipse(&outer.0);
                a.bbox = [b.x, b.y, b.width, b.height];
                a.area = b.width * b.height;
            }
            if let Some(&(w, h)) = sizes.get(&a.image_id)
                && let Some(why) = drogue_data::box_problem(a.bbox, w, h)
            {
                return Err(why);
            }
            Ok(())
        })();
        match result {
            Ok(()) => labelled.push(a),
            Err(why) => {
                failures += 1;
                eprintln!(
                    "error: {}: annotation {} (image {}): {why}",
                    input.display(),
                    a.id,
                    a.image_id
                );
            }
        }
    }
    coco.annotations = labelled;
    if let serde_json::Value::Object(info) = &mut coco.info {
        info.insert(
            "labelled_by".into(),
            serde_json::json!(format!("drogue label --scheme {}", args.scheme)),
        );
    }
    write_json_atomic(&args.out, &coco)?;
    eprintln!(
        "labelled {} annotations into {}{}",
        coco.annotations.len(),
        args.out.display(),
        if failures > 0 {
            format!("; {failures} failed")
        } else {
            String::new()
        }
    );
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
