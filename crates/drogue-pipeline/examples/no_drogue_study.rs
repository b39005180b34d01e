//! How well the pipeline's checks tell a drogue from an empty box.
//!
//! ```text
//! cargo run --release -p drogue-pipeline --example no_drogue_study -- MODEL FULL_FRAME_DATASET...
//! ```
//!
//! For every annotated drogue of full-frame datasets (`drogue synth --full-frame`), the
//! drogue's own box and up to four boxes of the same size elsewhere in the frame (not
//! touching the drogue) are measured. Prints how many of each the checks reject and the
//! quantiles of the hub contrast ([`drogue_pipeline::hub_contrast`]) for those they pass.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use drogue_geometry::{BoundingBox, Camera, DrogueGeometry, MeasureConfig};
use drogue_pipeline::{Pipeline, PipelineError, box_iou, hub_contrast, rim_edge};

fn quantiles(mut v: Vec<f64>) -> String {
    if v.is_empty() {
        return "-".into();
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    format!(
        "n {:4}  min {:+.3}  1% {:+.3}  5% {:+.3}  50% {:+.3}  95% {:+.3}  max {:+.3}",
        v.len(),
        q(0.0),
        q(0.01),
        q(0.05),
        q(0.5),
        q(0.95),
        q(1.0)
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model = PathBuf::from(&args[0]);
    let network = drogue_landmarks::load_model(&model).unwrap();
    let mut drogue = Vec::new();
    let mut empty = Vec::new();
    let (mut drogue_rejected, mut empty_rejected, mut empty_total) = (0, 0, 0);
    let mut workspace = drogue_landmarks::Workspace::default();
    for dir in &args[1..] {
        let dataset = drogue_data::Dataset::open(std::path::Path::new(dir)).unwrap();
        let by_image = dataset.coco.annotations_by_image();
        for image in &dataset.coco.images {
            let grey = image::open(dataset.image_path(image)).unwrap().to_luma8();
            let camera = image
                .camera
                .as_ref()
                .map(|c| c.to_camera().unwrap())
                .unwrap_or_else(Camera::platform_default);
            for a in by_image.get(&image.id).into_iter().flatten() {
                let geometry = a
                    .drogue
                    .as_ref()
                    .and_then(|d| {
                        DrogueGeometry::new(d.inner_radius?, d.outer_radius?, d.depth?).ok()
                    })
                    .unwrap_or_default();
                let pipeline =
                    Pipeline::new(network.clone(), camera, geometry, MeasureConfig::default())
                        .unwrap()
                        .with_drogue_check(None);
                let b = a.bounding_box().unwrap();
                let mut boxes = vec![(true, b)];
                for (dx, dy) in [(1.6, 0.0), (-1.6, 0.0), (0.0, 1.6), (0.0, -1.6)] {
                    let c = BoundingBox::new(
                        b.x + dx * b.width,
                        b.y + dy * b.height,
                        b.width,
                        b.height,
                    )
                    .unwrap();
                    let inside = c.x >= 0.0
                        && c.y >= 0.0
                        && c.x + c.width <= grey.width() as f64
                        && c.y + c.height <= grey.height() as f64;
                    if inside && box_iou(&c, &b) == 0.0 {
                        boxes.push((false, c));
                    }
                }
                for (is_drogue, bbox) in boxes {
                    if !is_drogue {
                        empty_total += 1;
                    }
                    match pipeline.measure(&grey, &bbox, &mut workspace) {
                        Ok(m) => {
                            let c = match (&m.measurement.inner, &m.measurement.outer) {
                                (Ok(i), Ok(o)) => (
                                    hub_contrast(&grey, &i.fit.ellipse, &o.fit.ellipse),
                                    rim_edge(&grey, &o.fit.ellipse),
                                ),
                                _ => (None, None),
                            };
                            let c = (c.0.unwrap_or(f64::NAN), c.1.unwrap_or(f64::NAN));
                            if is_drogue {
                                drogue.push(c)
                            } else {
                                empty.push(c)
                            }
                        }
                        Err(PipelineError::NoDrogue(_)) | Err(_) => {
                            if is_drogue {
                                drogue_rejected += 1
                            } else {
                                empty_rejected += 1
                            }
                        }
                    }
                }
            }
        }
    }
    let first = |v: &[(f64, f64)]| v.iter().map(|p| p.0).collect::<Vec<_>>();
    let second = |v: &[(f64, f64)]| v.iter().map(|p| p.1).collect::<Vec<_>>();
    println!("drogue boxes: {drogue_rejected} rejected by the checks; of the rest:");
    println!("  hub contrast {}", quantiles(first(&drogue)));
    println!("  rim edge     {}", quantiles(second(&drogue)));
    println!("empty boxes: {empty_rejected} of {empty_total} rejected; of the rest:");
    println!("  hub contrast {}", quantiles(first(&empty)));
    println!("  rim edge     {}", quantiles(second(&empty)));
    for a in [0.0, 0.05, 0.1, 0.15] {
        for b in [0.0, 0.02, 0.03, 0.04, 0.06, 0.08] {
            let pass = |p: &(f64, f64)| p.0 >= a && p.1 >= b;
            let d = drogue.iter().filter(|p| !pass(p)).count();
            let e = empty.iter().filter(|p| pass(p)).count();
            println!(
                "contrast ≥ {a:.2} and edge ≥ {b:.2}: drogues lost {d} of {}, empty boxes passed {e} of {empty_total}",
                drogue.len() + drogue_rejected
            );
        }
    }
}
