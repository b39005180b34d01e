//! How close each contour's ellipse is to the exact one: the network's landmarks against
//! the full-resolution contours (docs/CONTOURS.md).
//!
//! ```text
//! cargo run --release -p drogue-pipeline --example contour_study -- MODEL DATASET...
//! ```
//!
//! For every annotated drogue with its pose (`drogue synth`), the exact hub and rim
//! ellipses are projected from the pose and compared (centre, semi-axes, pixels) with the
//! ellipses fitted to the network's landmarks and to the refined contours' points, and the
//! position errors of eq. 11 on each and of the joint fit are summed. Prints medians, and
//! the mean errors by rim whole or clipped and by range. Environment switches print more:
//! `STUDY_NOTES` (the contours' notes), `STUDY_VERBOSE` (each refined ellipse and the
//! exact one), `STUDY_WORSE` (drogues the contours made worse), `STUDY_NEES` and
//! `STUDY_JOINT` (each joint fit); `STUDY_CALIBRATION=REFINED_PX,RMS_SHARE,NETWORK_PX`
//! sets the covariance calibration.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use drogue_data::ContourSource;
use drogue_geometry::nalgebra::{Point2, Vector3};
use drogue_geometry::{
    Camera, DrogueGeometry, DroguePose, Ellipse, LandmarkScheme, MeasureConfig, PositionError,
    fit_ellipse,
};
use drogue_pipeline::Pipeline;

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Centre error and the larger semi-axis error, pixels.
fn ellipse_errors(fit: &Ellipse, truth: &Ellipse) -> (f64, f64) {
    let c = (fit.centre() - truth.centre()).norm();
    let a = (fit.semi_major() - truth.semi_major()).abs();
    let b = (fit.semi_minor() - truth.semi_minor()).abs();
    (c, a.max(b))
}

/// Which rows a summary line takes.
type Group = fn(&Row) -> bool;

/// One measured drogue's relative errors, and where it was.
struct Row {
    /// Its rim box runs past the frame's edge.
    clipped: bool,
    /// The exact depth, metres.
    z: f64,
    /// Eq. 11 on the network's landmarks.
    eq11_network: f64,
    /// The position `measure` reports (the joint fit or eq. 11 on the contours).
    headline: f64,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let network = drogue_landmarks::load_model(&PathBuf::from(&args[0])).unwrap();
    let mut workspace = drogue_landmarks::Workspace::default();
    // [contour][source] → (centre errors, axis errors)
    let mut errs: [[(Vec<f64>, Vec<f64>); 2]; 2] = Default::default();
    let mut refined_share = [0usize; 2];
    let (mut eq11_net, mut eq11_ref, mut joint) = (Vec::new(), Vec::new(), Vec::new());
    let mut nees = Vec::new();
    let mut total = 0usize;
    let mut refused = 0usize;
    let mut rows: Vec<Row> = Vec::new();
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
                let Some(d) = &a.drogue else { continue };
                let geometry = DrogueGeometry::new(
                    d.inner_radius.unwrap_or(0.12),
                    d.outer_radius.unwrap_or(0.30),
                    d.depth.unwrap_or(0.25),
                )
                .unwrap();
                let Some(axis) = d.axis else { continue };
                let pose = DroguePose::new(Vector3::from(d.position), Vector3::from(axis)).unwrap();
                let Ok(truth) = pose.project(&camera, &geometry, LandmarkScheme::MajorAxis) else {
                    continue;
                };
                let Ok(bbox) = a.bounding_box() else { continue };
                let mut pipeline =
                    Pipeline::new(network.clone(), camera, geometry, MeasureConfig::default())
                        .unwrap();
                // STUDY_CALIBRATION=REFINED_PX,RMS_SHARE,NETWORK_PX: another covariance calibration.
                if let Ok(c) = std::env::var("STUDY_CALIBRATION") {
                    let v: Vec<f64> = c.split(',').map(|x| x.parse().unwrap()).collect();
                    pipeline = pipeline.with_calibration(drogue_pipeline::CovarianceCalibration {
                        refined_px: v[0],
                        refined_rms_share: v[1],
                        network_px: v[2],
                    });
                }
                let clipped = bbox.x < 0.0
                    || bbox.y < 0.0
                    || bbox.x + bbox.width > f64::from(grey.width())
                    || bbox.y + bbox.height > f64::from(grey.height());
                let fm = match pipeline.measure(&grey, &bbox, &mut workspace) {
                    Ok(fm) => fm,
                    Err(e) => {
                        println!("refused: {} (rim clipped: {clipped}): {e}", image.file_name);
                        refused += 1;
                        continue;
                    }
                };
                total += 1;
                if std::env::var("STUDY_NOTES").is_ok() {
                    for n in fm.notes.iter().filter(|n| n.contains("contour")) {
                        println!("note: {} {n}", image.file_name);
                    }
                }
                let exact = [truth.inner_ellipse, truth.outer_ellipse];
                let network_points = [fm.landmarks.inner(), fm.landmarks.outer()];
                let contours = [&fm.contours.inner, &fm.contours.outer];
                for k in 0..2 {
                    let ideal = |pts: &[Point2<f64>]| -> Vec<Point2<f64>> {
                        pts.iter()
                            .map(|p| camera.undistort_pixel(*p).unwrap())
                            .collect()
                    };
                    if let Ok(f) = fit_ellipse(&ideal(network_points[k])) {
                        let (c, ax) = ellipse_errors(&f.ellipse, &exact[k]);
                        errs[k][0].0.push(c);
                        errs[k][0].1.push(ax);
                    }
                    if contours[k].source == ContourSource::Refined {
                        refined_share[k] += 1;
                        if let Ok(f) = fit_ellipse(&ideal(&contours[k].points)) {
                            if std::env::var("STUDY_VERBOSE").is_ok() {
                                let e = &f.ellipse;
                                let t = &exact[k];
                                println!(
                                    "{} {k}: rms {:.3} n {} refined ({:.2},{:.2}) {:.2}x{:.2} truth ({:.2},{:.2}) {:.2}x{:.2}",
                                    image.file_name,
                                    contours[k].rms_px,
                                    contours[k].points.len(),
                                    e.centre().x,
                                    e.centre().y,
                                    e.semi_major(),
                                    e.semi_minor(),
                                    t.centre().x,
                                    t.centre().y,
                                    t.semi_major(),
                                    t.semi_minor()
                                );
                            }
                            let (c, ax) = ellipse_errors(&f.ellipse, &exact[k]);
                            errs[k][1].0.push(c);
                            errs[k][1].1.push(ax);
                        }
                    }
                }
                let truth_position = Vector3::from(d.position);
                let rel = |p: &Vector3<f64>| {
                    PositionError::new(p, &truth_position)
                        .unwrap()
                        .average_relative
                };
                let net = drogue_geometry::measure(
                    &camera,
                    &geometry,
                    &MeasureConfig::default(),
                    &fm.landmarks,
                    &bbox,
                )
                .unwrap();
                rows.push(Row {
                    clipped,
                    z: truth_position.z,
                    eq11_network: rel(&net.position),
                    headline: rel(&fm.headline.position),
                });
                eq11_net.push(rel(&net.position));
                eq11_ref.push(rel(&fm.measurement.position));
                if std::env::var("STUDY_WORSE").is_ok()
                    && rel(&fm.measurement.position) > 2.0 * rel(&net.position) + 0.005
                {
                    let move_of = |k: usize, c: &drogue_pipeline::Contour| -> String {
                        let n = fit_ellipse(
                            &network_points[k]
                                .iter()
                                .map(|p| camera.undistort_pixel(*p).unwrap())
                                .collect::<Vec<_>>(),
                        )
                        .unwrap()
                        .ellipse;
                        let r = fit_ellipse(
                            &c.points
                                .iter()
                                .map(|p| camera.undistort_pixel(*p).unwrap())
                                .collect::<Vec<_>>(),
                        )
                        .unwrap()
                        .ellipse;
                        let (ce, ae) = ellipse_errors(&r, &exact[k]);
                        let (cn, an) = ellipse_errors(&n, &exact[k]);
                        format!(
                            "{:?} a {:.1}: refined err c {ce:.2} ax {ae:.2}, network c {cn:.2} ax {an:.2}, rms {:.2} arc {:.0} n {}",
                            c.source,
                            exact[k].semi_major(),
                            c.rms_px,
                            c.arc_deg,
                            c.points.len()
                        )
                    };
                    println!(
                        "{dir} {}: eq11 net {:.2} % refined {:.2} %\n   hub {}\n   rim {}",
                        image.file_name,
                        100.0 * rel(&net.position),
                        100.0 * rel(&fm.measurement.position),
                        move_of(0, contours[0]),
                        move_of(1, contours[1])
                    );
                }
                if let Some(j) = &fm.joint {
                    if std::env::var("STUDY_JOINT").is_ok() {
                        println!(
                            "joint {} case {:?} hub {:?} rim {:?} e1 {:?} e2 {:?}: eq11 {:.3} % joint {:.3} % tilt {:.0} start {} margin {:?} sigma {:.2} hub {:?} rim {:?}",
                            image.file_name,
                            fm.measurement.case,
                            fm.contours.inner.source,
                            fm.contours.outer.source,
                            fm.measurement.e1.map(|v| (v * 1000.0).round() / 1000.0),
                            fm.measurement.e2.map(|v| (v * 1000.0).round() / 1000.0),
                            100.0 * rel(&net.position),
                            100.0 * rel(&j.position),
                            d.axis.map_or(0.0, |a| {
                                let a = Vector3::from(a).normalize();
                                let p = Vector3::from(d.position).normalize();
                                a.dot(&-p).acos().to_degrees()
                            }),
                            j.best_start,
                            j.branch_margin,
                            j.sigma_px,
                            j.hub,
                            j.rim
                        );
                    }
                    joint.push(rel(&j.position));
                    // The normalised estimation error squared (3 dof) of the joint fit.
                    let e = j.position - truth_position;
                    if let Some(inv) = j.covariance.try_inverse() {
                        let d = (e.transpose() * inv * e)[(0, 0)];
                        nees.push(d);
                        if std::env::var("STUDY_NEES").is_ok() {
                            println!(
                                "nees {d:.2} rim {:?} hub {:?} n {} sigma {:.3} nh {} nr {}",
                                fm.contours.outer.source,
                                fm.contours.inner.source,
                                fm.contours.outer.points.len() + fm.contours.inner.points.len(),
                                j.sigma_px,
                                j.hub.map_or(0, |h| h.inliers),
                                j.rim.map_or(0, |r| r.inliers)
                            );
                        }
                    }
                }
            }
        }
    }
    println!(
        "{total} drogues measured, {refused} refused; refined hub {} / rim {}",
        refined_share[0], refined_share[1]
    );
    let groups: [(&str, Group); 4] = [
        ("rim whole", |r| !r.clipped),
        ("rim clipped", |r| r.clipped),
        ("Z < 1.2 m", |r| r.z < 1.2),
        ("Z ≥ 1.2 m", |r| r.z >= 1.2),
    ];
    for (name, keep) in groups {
        let chosen: Vec<&Row> = rows.iter().filter(|r| keep(r)).collect();
        if chosen.is_empty() || chosen.len() == rows.len() {
            continue;
        }
        let of =
            |f: fn(&Row) -> f64| 100.0 * mean(&chosen.iter().map(|r| f(r)).collect::<Vec<_>>());
        println!(
            "{name:12}: eq. 11 network {:.3} %, headline {:.3} % (n {})",
            of(|r| r.eq11_network),
            of(|r| r.headline),
            chosen.len()
        );
    }
    println!(
        "headline (the position `measure` reports): {:.3} %",
        100.0 * mean(&rows.iter().map(|r| r.headline).collect::<Vec<_>>())
    );
    for (k, name) in ["hub", "rim"].iter().enumerate() {
        for (s, source) in ["network", "refined"].iter().enumerate() {
            let (c, ax) = &errs[k][s];
            println!(
                "{name:4} {source:8}: median centre error {:.3} px, median semi-axis error {:.3} px (n {})",
                median(c.clone()),
                median(ax.clone()),
                c.len()
            );
        }
    }
    println!(
        "mean relative error: eq. 11 network {:.3} %, eq. 11 refined {:.3} %, joint fit {:.3} % (n {})",
        100.0 * mean(&eq11_net),
        100.0 * mean(&eq11_ref),
        100.0 * mean(&joint),
        joint.len()
    );
    let inside = nees.iter().filter(|&&d| d <= 7.815).count();
    println!(
        "joint fit covariance: mean NEES {:.2} (3 if calibrated), median {:.2}, {:.1} % inside the 95 % ellipsoid (n {})",
        mean(&nees),
        median(nees.clone()),
        100.0 * inside as f64 / nees.len().max(1) as f64,
        nees.len()
    );
}
