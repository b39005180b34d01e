//! Training data: labelled drogues from a dataset, split 3:1:1, turned into network inputs
//! with augmentation (section VI-A): rotation between −10° and 10° in 1° steps, mirror
//! flips, and box jitter that mimics a detector.
//!
//! Augmentation transforms the *ellipses* and regenerates the landmarks from the scheme
//! (DESIGN §3), so a mirrored drogue gets clockwise labels from the scheme's start again,
//! never the mirrored labels in reversed order. The input is the (jittered) box resampled to
//! the network's square input; targets are normalised to that box (equation 4).

use std::path::Path;

use drogue_data::Dataset;
use drogue_geometry::nalgebra::{Matrix2, Point2, Vector2};
use drogue_geometry::{
    BoundingBox, Ellipse, INNER_LANDMARKS, LandmarkScheme, OUTER_LANDMARKS, fit_ellipse,
};
use image::GrayImage;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use drogue_nn::{NnError, Result};

/// One labelled drogue.
#[derive(Debug, Clone)]
pub struct LabelledDrogue {
    /// Dataset image id.
    pub image_id: u64,
    /// The image (grey).
    pub image: GrayImage,
    /// The drogue box of the annotation.
    pub bbox: BoundingBox,
    /// Hub ellipse (exact for synthetic data, fitted to the labels otherwise).
    pub inner: Ellipse,
    /// Rim ellipse.
    pub outer: Ellipse,
    /// The scheme of the labels.
    pub scheme: LandmarkScheme,
    /// The annotation's conditions (synthetic data), for breakdowns.
    pub conditions: serde_json::Value,
    /// Labelled landmarks (16 + 32, pixels) and their visibility.
    pub landmarks: Vec<Point2<f64>>,
}

impl LabelledDrogue {
    /// The drogue labelled in `scheme`: its landmarks regenerated from its ellipses when its
    /// labels are in another scheme (exact for synthetic data, whose ellipses are exact; on
    /// the fitted ellipses otherwise), so that datasets of both schemes train one network.
    ///
    /// ```no_run
    /// # let drogue: drogue_landmarks::LabelledDrogue = todo!();
    /// use drogue_geometry::LandmarkScheme;
    /// let d = drogue.in_scheme(LandmarkScheme::ImageAxis);
    /// assert_eq!(d.scheme, LandmarkScheme::ImageAxis);
    /// ```
    pub fn in_scheme(self, scheme: LandmarkScheme) -> Self {
        if self.scheme == scheme {
            return self;
        }
        let landmarks = scheme
            .landmarks(&self.inner, INNER_LANDMARKS)
            .into_iter()
            .chain(scheme.landmarks(&self.outer, OUTER_LANDMARKS))
            .collect();
        Self {
            scheme,
            landmarks,
            ..self
        }
    }
}

/// Which part of a 3:1:1 split an image belongs to (by a hash of its id, so that the split is
/// the same whatever the order or number of images).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// 3 of 5.
    Train,
    /// 1 of 5.
    Validation,
    /// 1 of 5.
    Test,
}

impl Split {
    /// The split of an image id.
    ///
    /// ```
    /// use drogue_landmarks::Split;
    /// let counts = (0..10_000u64).fold([0; 3], |mut c, id| {
    ///     c[Split::of(id) as usize] += 1;
    ///     c
    /// });
    /// assert!((counts[0] as f64 / 10_000.0 - 0.6).abs() < 0.02);
    /// ```
    pub fn of(image_id: u64) -> Split {
        let mut z = image_id.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        match (z ^ (z >> 31)) % 5 {
            0..=2 => Split::Train,
            3 => Split::Validation,
            _ => Split::Test,
        }
    }
}

/// Read every annotated drogue of a dataset (grey images), with the ellipses that
/// augmentation needs. An annotation that cannot be used is reported in the second list and
/// skipped; the others are returned.
///
/// ```no_run
/// let (drogues, skipped) = drogue_landmarks::load_labelled(std::path::Path::new("data/flight")).unwrap();
/// assert!(skipped.is_empty());
/// ```
pub fn load_labelled(dir: &Path) -> Result<(Vec<LabelledDrogue>, Vec<String>)> {
    let dataset = Dataset::open(dir)?;
    let by_image = dataset.coco.annotations_by_image();
    let mut out = Vec::new();
    let mut skipped: Vec<String> = dataset.left_out.iter().map(|l| l.to_string()).collect();
    for image in &dataset.coco.images {
        let Some(annotations) = by_image.get(&image.id) else {
            continue;
        };
        let path = dataset.image_path(image);
        let pixels = match drogue_data::check_image_file(&path)
            .and_then(|()| image::open(&path).map_err(|e| format!("cannot read the image: {e}")))
        {
            Ok(p) => p.to_luma8(),
            Err(e) => {
                skipped.push(format!("{}: {e}", path.display()));
                continue;
            }
        };
        for a in annotations {
            let labelled = match a.labelled_landmarks() {
                Ok(l) => l,
                Err(e) => {
                    skipped.push(format!("annotation {} (image {}): {e}", a.id, image.id));
                    continue;
                }
            };
            let bbox = match a.bounding_box() {
                Ok(b) => b,
                Err(e) => {
                    skipped.push(format!("annotation {} (image {}): {e}", a.id, image.id));
                    continue;
                }
            };
            let ellipses = match &a.ellipses {
                Some(e) => e
                    .inner
                    .to_ellipse()
                    .and_then(|i| e.outer.to_ellipse().map(|o| (i, o))),
                None => fit_ellipse(labelled.landmarks.inner()).and_then(|i| {
                    fit_ellipse(labelled.landmarks.outer()).map(|o| (i.ellipse, o.ellipse))
                }),
            };
            let (inner, outer) = match ellipses {
                Ok(e) => e,
                Err(e) => {
                    skipped.push(format!(
                        "annotation {} (image {}): no ellipse for augmentation: {e}",
                        a.id, image.id
                    ));
                    continue;
                }
            };
            let scheme = a
                .drogue
                .as_ref()
                .and_then(|d| d.scheme.as_deref())
                .and_then(|s| s.parse().ok())
                .unwrap_or_default();
            out.push(LabelledDrogue {
                image_id: image.id,
                image: pixels.clone(),
                bbox,
                inner,
                outer,
                scheme,
                conditions: a.conditions.clone().unwrap_or(serde_json::Value::Null),
                landmarks: labelled
                    .landmarks
                    .inner()
                    .iter()
                    .chain(labelled.landmarks.outer())
                    .copied()
                    .collect(),
            });
        }
    }
    if out.is_empty() {
        return Err(NnError::Config(format!(
            "{}: no usable annotated drogue{}",
            dir.display(),
            skipped
                .first()
                .map(|s| format!(" (first problem: {s})"))
                .unwrap_or_default()
        )));
    }
    Ok((out, skipped))
}

/// Augmentation settings (a field left out of a JSON file takes its default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Augmentation {
    /// Largest rotation, whole degrees (drawn in 1° steps from −max to max).
    pub max_rotation_deg: i32,
    /// Mirror with probability one half.
    pub mirror: bool,
    /// Box jitter: centre shifted by up to this fraction of the box size, each side scaled
    /// by up to this fraction.
    pub jitter: f64,
}

impl Default for Augmentation {
    /// ±10° in 1° steps and mirrors (the paper's), and a 5 % box jitter.
    fn default() -> Self {
        Self {
            max_rotation_deg: 10,
            mirror: true,
            jitter: 0.05,
        }
    }
}

impl Augmentation {
    /// No augmentation (evaluation).
    pub const NONE: Augmentation = Augmentation {
        max_rotation_deg: 0,
        mirror: false,
        jitter: 0.0,
    };
}

/// A network input and its target: `size²` grey values in [0, 1] and 96 normalised
/// coordinates (16 hub then 32 rim landmarks), and the box the input shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// Input pixels, row-major.
    pub pixels: Vec<f32>,
    /// Targets, equation 4.
    pub targets: Vec<f32>,
    /// The box the input shows, in the drogue image's (augmented) coordinates.
    pub bbox: BoundingBox,
}

/// Bilinear sample of a grey image at `(x, y)` (pixel centres at integers), clamped at the
/// borders, as a value in [0, 1].
fn sample(image: &GrayImage, x: f64, y: f64) -> f32 {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let raw = image.as_raw();
    let p = |a: usize, b: usize| f32::from(raw[b * w + a]);
    let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * fx;
    let bottom = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * fx;
    (top + (bottom - top) * fy) / 255.0
}

/// Make the network input and target of a drogue, with an augmentation drawn from `rng`
/// (pass [`Augmentation::NONE`] for the plain box).
///
/// ```no_run
/// # let drogue: drogue_landmarks::LabelledDrogue = todo!();
/// let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
/// let p = drogue_landmarks::prepare(&drogue, 64, &drogue_landmarks::Augmentation::default(), &mut rng).unwrap();
/// assert_eq!((p.pixels.len(), p.targets.len()), (64 * 64, 96));
/// ```
pub fn prepare<R: Rng>(
    drogue: &LabelledDrogue,
    size: usize,
    augmentation: &Augmentation,
    rng: &mut R,
) -> Result<Prepared> {
    let centre = Point2::new(
        (drogue.image.width() as f64 - 1.0) / 2.0,
        (drogue.image.height() as f64 - 1.0) / 2.0,
    );
    let angle = if augmentation.max_rotation_deg > 0 {
        f64::from(rng.random_range(-augmentation.max_rotation_deg..=augmentation.max_rotation_deg))
            .to_radians()
    } else {
        0.0
    };
    let mirror = augmentation.mirror && rng.random_range(0..2) == 1;
    let (s, c) = angle.sin_cos();
    let rotation = Matrix2::new(c, -s, s, c);
    let linear = if mirror {
        rotation * Matrix2::new(-1.0, 0.0, 0.0, 1.0)
    } else {
        rotation
    };
    let translation = centre.coords - linear * centre.coords;
    let transformed = angle != 0.0 || mirror;
    let (inner, outer, bbox) = if transformed {
        let inner = drogue.inner.affine_transformed(&linear, &translation)?;
        let outer = drogue.outer.affine_transformed(&linear, &translation)?;
        (inner, outer, BoundingBox::around_ellipse(&outer))
    } else {
        (drogue.inner, drogue.outer, drogue.bbox)
    };
    // Detector-like jitter of the box.
    let bbox = if augmentation.jitter > 0.0 {
        let j = augmentation.jitter;
        let (dx, dy) = (
            rng.random_range(-j..=j) * bbox.width,
            rng.random_range(-j..=j) * bbox.height,
        );
        let (sw, sh) = (
            1.0 + rng.random_range(-j..=j),
            1.0 + rng.random_range(-j..=j),
        );
        BoundingBox::centred(
            bbox.centre() + Vector2::new(dx, dy),
            bbox.width * sw,
            bbox.height * sh,
        )?
    } else {
        bbox
    };
    let landmarks: Vec<Point2<f64>> = if transformed {
        drogue
            .scheme
            .landmarks(&inner, INNER_LANDMARKS)
            .into_iter()
            .chain(drogue.scheme.landmarks(&outer, OUTER_LANDMARKS))
            .collect()
    } else {
        drogue.landmarks.clone()
    };
    let mut targets = Vec::with_capacity(96);
    for p in &landmarks {
        targets.push(((p.x - bbox.x) / bbox.width) as f32);
        targets.push(((p.y - bbox.y) / bbox.height) as f32);
    }
    let inverse = linear.try_inverse().unwrap_or_else(Matrix2::identity);
    let pixels = box_pixels(&drogue.image, &bbox, size, &inverse, &translation);
    Ok(Prepared {
        pixels,
        targets,
        bbox,
    })
}

/// The network input showing `bbox` of `image`: box pixel centres mapped back through an
/// image transform (`p = inverse·(q − translation)`) and sampled bilinearly; boxes much
/// larger than the input are averaged over several taps per input pixel.
pub(crate) fn box_pixels(
    image: &GrayImage,
    bbox: &BoundingBox,
    size: usize,
    inverse: &Matrix2<f64>,
    translation: &Vector2<f64>,
) -> Vec<f32> {
    let (sx, sy) = (bbox.width / size as f64, bbox.height / size as f64);
    let taps = sx.max(sy).ceil().clamp(1.0, 4.0) as usize;
    let mut pixels = Vec::with_capacity(size * size);
    for j in 0..size {
        for i in 0..size {
            let mut acc = 0.0;
            for ty in 0..taps {
                for tx in 0..taps {
                    let u = bbox.x + (i as f64 + (tx as f64 + 0.5) / taps as f64) * sx - 0.5;
                    let v = bbox.y + (j as f64 + (ty as f64 + 0.5) / taps as f64) * sy - 0.5;
                    let q = inverse * (Vector2::new(u, v) - translation);
                    acc += sample(image, q.x, q.y);
                }
            }
            pixels.push(acc / (taps * taps) as f32);
        }
    }
    pixels
}

/// Landmarks in pixels of the drogue image from normalised network outputs (equations 5–6).
///
/// ```
/// use drogue_geometry::BoundingBox;
/// let b = BoundingBox::new(10.0, 20.0, 100.0, 50.0).unwrap();
/// let p = drogue_landmarks::denormalise(&[0.5, 0.5], &b);
/// assert_eq!((p[0].x, p[0].y), (60.0, 45.0));
/// ```
pub fn denormalise(values: &[f32], bbox: &BoundingBox) -> Vec<Point2<f64>> {
    values
        .chunks_exact(2)
        .map(|c| {
            Point2::new(
                f64::from(c[0]) * bbox.width + bbox.x,
                f64::from(c[1]) * bbox.height + bbox.y,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use drogue_nn::box_input;
    use rand::SeedableRng;

    #[test]
    fn the_separable_box_input_equals_the_general_resampler() {
        let mut image = GrayImage::new(300, 200);
        for (x, y, p) in image.enumerate_pixels_mut() {
            p.0[0] = ((x * 37 + y * 91 + x * y) % 251) as u8;
        }
        for (x, y, w, h) in [
            (10.0, 20.0, 64.0, 64.0),     // 1 tap
            (0.3, 5.7, 150.0, 120.0),     // 3 taps
            (40.2, 10.9, 250.0, 180.0),   // 4 taps, the most
            (-30.0, -20.0, 100.0, 90.0),  // partly outside: edges repeat
            (250.0, 150.0, 120.0, 100.0), // partly outside on the other side
            (100.5, 60.25, 20.0, 30.0),   // smaller than the input: upsampled
        ] {
            let b = BoundingBox::new(x, y, w, h).unwrap();
            for size in [64, 39] {
                let fast = box_input(&image, &b, size);
                let general = box_pixels(&image, &b, size, &Matrix2::identity(), &Vector2::zeros());
                assert_eq!(fast.len(), general.len());
                let worst = fast
                    .iter()
                    .zip(&general)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0f32, f32::max);
                assert!(worst < 1e-5, "box {x},{y},{w},{h} at {size}: {worst}");
            }
        }
    }

    fn drogue() -> LabelledDrogue {
        let inner = Ellipse::new(Point2::new(50.0, 46.0), 14.0, 10.0, 0.4).unwrap();
        let outer = Ellipse::new(Point2::new(48.0, 48.0), 32.0, 26.0, 0.3).unwrap();
        let scheme = LandmarkScheme::MajorAxis;
        let mut image = GrayImage::new(96, 96);
        for (x, y, p) in image.enumerate_pixels_mut() {
            let q = Point2::new(x as f64, y as f64);
            let inside = |e: &Ellipse| e.conic().evaluate(q) < 0.0;
            p.0[0] = if inside(&inner) {
                10
            } else if inside(&outer) {
                200
            } else {
                120
            };
        }
        LabelledDrogue {
            image_id: 1,
            image,
            bbox: BoundingBox::around_ellipse(&outer),
            inner,
            outer,
            scheme,
            conditions: serde_json::Value::Null,
            landmarks: scheme
                .landmarks(&inner, INNER_LANDMARKS)
                .into_iter()
                .chain(scheme.landmarks(&outer, OUTER_LANDMARKS))
                .collect(),
        }
    }

    #[test]
    fn relabelling_in_another_scheme_keeps_the_points_on_the_ellipses_and_reorders_them() {
        let d = drogue();
        let same = d.clone().in_scheme(LandmarkScheme::MajorAxis);
        assert_eq!(same.landmarks, d.landmarks);
        let other = d.clone().in_scheme(LandmarkScheme::ImageAxis);
        assert_eq!(other.scheme, LandmarkScheme::ImageAxis);
        assert_eq!(other.landmarks.len(), INNER_LANDMARKS + OUTER_LANDMARKS);
        for (k, p) in other.landmarks.iter().enumerate() {
            let e = if k < INNER_LANDMARKS {
                &d.inner
            } else {
                &d.outer
            };
            assert!(
                e.conic().evaluate(*p).abs() < 1e-9,
                "landmark {k} off its ellipse"
            );
        }
        // The rim's first landmark starts from the image's +u direction now: right of the
        // centre, not at the end of the major axis (tilted by 0.3 rad).
        let first = other.landmarks[INNER_LANDMARKS];
        assert!((first.y - d.outer.centre().y).abs() < 1e-9 && first.x > d.outer.centre().x);
        assert!((first - d.landmarks[INNER_LANDMARKS]).norm() > 1.0);
    }

    #[test]
    fn augmented_labels_stay_on_the_transformed_ellipses_and_in_clockwise_order() {
        let d = drogue();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let augmentation = Augmentation {
            jitter: 0.0,
            ..Default::default()
        };
        for _ in 0..50 {
            let p = prepare(&d, 64, &augmentation, &mut rng).unwrap();
            let points = denormalise(&p.targets, &p.bbox);
            // Fit the ellipses back: labels lie on ellipses of the original size.
            let inner = fit_ellipse(&points[..16]).unwrap().ellipse;
            let outer = fit_ellipse(&points[16..]).unwrap().ellipse;
            // (Targets are f32: about 1e-5 px of rounding.)
            assert!(
                (inner.semi_major() - 14.0).abs() < 1e-3
                    && (outer.semi_minor() - 26.0).abs() < 1e-3
            );
            // Clockwise on screen from landmark 1 (positive cross products).
            for ring in [&points[..16], &points[16..]] {
                let c = fit_ellipse(ring).unwrap().ellipse.centre();
                for w in ring.windows(2) {
                    let (a, b) = (w[0] - c, w[1] - c);
                    assert!(a.x * b.y - a.y * b.x > 0.0);
                }
            }
            // The box is the rim ellipse's: its targets span [0, 1].
            let xs: Vec<f32> = p.targets[32..].iter().step_by(2).copied().collect();
            let max = xs.iter().cloned().fold(f32::MIN, f32::max);
            assert!(max <= 1.0 + 1e-6 && max > 0.95);
            // The image follows the labels: the dark hub lies under the hub landmarks' centre.
            let centre = fit_ellipse(&points[..16]).unwrap().ellipse.centre();
            let (i, j) = (
                ((centre.x - p.bbox.x) / p.bbox.width * 64.0) as usize,
                ((centre.y - p.bbox.y) / p.bbox.height * 64.0) as usize,
            );
            assert!(
                p.pixels[j * 64 + i] < 0.1,
                "hub at ({i}, {j}) is {}",
                p.pixels[j * 64 + i]
            );
        }
    }

    #[test]
    fn without_augmentation_the_labels_are_the_annotations() {
        let d = drogue();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let p = prepare(&d, 64, &Augmentation::NONE, &mut rng).unwrap();
        let points = denormalise(&p.targets, &p.bbox);
        for (a, b) in points.iter().zip(&d.landmarks) {
            assert!((a - b).norm() < 1e-4);
        }
        assert_eq!(p.bbox, d.bbox);
    }
}
