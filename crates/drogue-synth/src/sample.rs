//! One sample: a scene drawn from a scenario, rendered as a full frame or as a training
//! crop, with its ground truth in the stored image's own camera.
//!
//! A crop is the square around the rim box enlarged by `margin` on each side, resampled to
//! `size × size` pixels with a triangle filter. The stored camera maps the scene exactly
//! onto the stored pixels: output pixel `i` is centred on frame coordinate
//! `x0 + (i + 0.5)·s − 0.5` (s = frame pixels per output pixel), so `fx' = fx / s` and
//! `cx' = (cx − x0 + 0.5) / s − 0.5`. A crop region smaller than the output is rendered at
//! the frame's own resolution (the same pixels as the full frame) and upsampled; a larger
//! one is rendered directly through the crop's camera, its edges filtered by supersampling,
//! with noise and blur scaled to the coarser pixels.

use drogue_geometry::{Camera, Intrinsics, LandmarkScheme};
use image::{DynamicImage, RgbImage};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::platform::PlatformRecord;
use crate::presets::{Conditions, Scenario};
use crate::render::{RenderOptions, View};
use crate::scene::Scene;
use crate::truth::{GroundTruth, ground_truth};

/// What each stored image shows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Framing {
    /// The whole camera frame.
    FullFrame,
    /// A square crop around the drogue.
    Crop {
        /// Side of the stored crop, pixels.
        size: u32,
        /// Margin on each side of the rim box, as a fraction of the box's larger side.
        margin: f64,
    },
}

impl Default for Framing {
    /// 96 × 96 crops with a 25 % margin: the rim box spans 64 px, room for training's
    /// rotations and box jitter.
    fn default() -> Self {
        Framing::Crop {
            size: 96,
            margin: 0.25,
        }
    }
}

/// How samples are rendered and labelled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SampleOptions {
    /// Full frames or crops.
    pub framing: Framing,
    /// The landmark scheme of the labels.
    pub scheme: LandmarkScheme,
    /// Store 8-bit grey instead of RGB.
    pub grey: bool,
    /// Edge supersampling (k × k).
    pub supersampling: u32,
}

impl Default for SampleOptions {
    fn default() -> Self {
        Self {
            framing: Framing::default(),
            scheme: LandmarkScheme::MajorAxis,
            grey: false,
            supersampling: RenderOptions::default().supersampling,
        }
    }
}

impl SampleOptions {
    /// Check the values.
    ///
    /// ```
    /// use drogue_synth::{Framing, SampleOptions};
    /// assert!(SampleOptions::default().validate().is_ok());
    /// let bad = SampleOptions { framing: Framing::Crop { size: 0, margin: 0.2 }, ..Default::default() };
    /// assert!(bad.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        if let Framing::Crop { size, margin } = self.framing {
            if !(8..=4096).contains(&size) {
                return Err(SynthError::Invalid(format!(
                    "crop size {size} must be within 8–4096 px"
                )));
            }
            if !(margin.is_finite() && (0.0..=2.0).contains(&margin)) {
                return Err(SynthError::Invalid(format!(
                    "crop margin {margin} must be within 0–2"
                )));
            }
        }
        if !(1..=16).contains(&self.supersampling) {
            return Err(SynthError::Invalid(format!(
                "supersampling {} must be within 1–16",
                self.supersampling
            )));
        }
        Ok(())
    }
}

/// A rendered, labelled sample.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The stored image.
    pub image: DynamicImage,
    /// The camera of the stored image (a crop's own intrinsics).
    pub camera: Camera,
    /// Exact labels in the stored image's pixels.
    pub truth: GroundTruth,
    /// The scene.
    pub scene: Scene,
    /// The conditions drawn.
    pub conditions: Conditions,
    /// The bench's record, for a platform measurement.
    pub platform: Option<PlatformRecord>,
}

/// Triangle-filter weights for resampling one axis: for each output pixel, the first input
/// index and the weights from there.
fn axis_weights(start: f64, scale: f64, count: u32, input_len: usize) -> Vec<(usize, Vec<f32>)> {
    let support = scale.max(1.0);
    (0..count)
        .map(|i| {
            let centre = start + (i as f64 + 0.5) * scale - 0.5;
            let first = (centre - support).ceil().max(0.0) as usize;
            let last = ((centre + support).floor() as usize).min(input_len.saturating_sub(1));
            let mut w: Vec<f32> = (first..=last)
                .map(|x| (1.0 - (x as f64 - centre).abs() / support).max(0.0) as f32)
                .collect();
            let sum: f32 = w.iter().sum();
            if sum > 0.0 {
                for v in &mut w {
                    *v /= sum;
                }
            }
            (first, w)
        })
        .collect()
}

/// Resample `image` so that output pixel (i, j) is centred on input coordinate
/// `(x0 + (i + 0.5)s − 0.5, y0 + (j + 0.5)s − 0.5)`.
fn resample(image: &RgbImage, x0: f64, y0: f64, scale: f64, size: u32) -> RgbImage {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let columns = axis_weights(x0, scale, size, w);
    let rows = axis_weights(y0, scale, size, h);
    // Horizontal pass into f32.
    let mut horizontal = vec![[0f32; 3]; h * size as usize];
    for y in 0..h {
        for (i, (first, weights)) in columns.iter().enumerate() {
            let mut acc = [0f32; 3];
            for (k, wt) in weights.iter().enumerate() {
                let p = image.get_pixel((first + k) as u32, y as u32).0;
                for c in 0..3 {
                    acc[c] += wt * f32::from(p[c]);
                }
            }
            horizontal[y * size as usize + i] = acc;
        }
    }
    let mut out = RgbImage::new(size, size);
    for (j, (first, weights)) in rows.iter().enumerate() {
        for i in 0..size as usize {
            let mut acc = [0f32; 3];
            for (k, wt) in weights.iter().enumerate() {
                let p = horizontal[(first + k) * size as usize + i];
                for c in 0..3 {
                    acc[c] += wt * p[c];
                }
            }
            out.put_pixel(
                i as u32,
                j as u32,
                image::Rgb(acc.map(|v| (v + 0.5).clamp(0.0, 255.0) as u8)),
            );
        }
    }
    out
}

/// The camera whose pixel grid is the frame's resampled from `(x0, y0)` at `scale` frame
/// pixels per pixel.
fn scaled_camera(camera: &Camera, x0: f64, y0: f64, scale: f64, size: u32) -> Result<Camera> {
    let k = camera.intrinsics();
    Ok(Camera::new(
        Intrinsics {
            fx: k.fx / scale,
            fy: k.fy / scale,
            cx: (k.cx - x0 + 0.5) / scale - 0.5,
            cy: (k.cy - y0 + 0.5) / scale - 0.5,
        },
        camera.distortion(),
    )?
    .with_image_size(size, size)?)
}

/// Draw, render and label sample `index` of a run with `seed`.
///
/// ```
/// use drogue_synth::{make_sample, SampleOptions, Scenario};
/// let s = make_sample(&Scenario::preset("flight").unwrap(), 1, 0, &SampleOptions::default()).unwrap();
/// assert_eq!((s.image.width(), s.image.height()), (96, 96));
/// let b = s.truth.projected.bbox;
/// assert!((b.width.max(b.height) - 64.0).abs() < 1e-6); // the rim box spans 96 / 1.5 px
/// ```
pub fn make_sample(
    scenario: &Scenario,
    seed: u64,
    index: u64,
    options: &SampleOptions,
) -> Result<Sample> {
    let (scene, conditions) = scenario.sample(seed, index)?;
    render_sample(scene, conditions, &scenario.camera()?, options)
}

/// Render and label a given scene, seen by the full-frame `frame_camera`, as `options` ask.
///
/// ```
/// use drogue_synth::{render_sample, Conditions, SampleOptions, Scene};
/// let scene = Scene::example();
/// let conditions = Conditions { scenario: "example".into(), distance_m: 8.0, tilt_deg: 20.0, glare: false, low_light: false, probe: false, tanker: false, motion_px: 0.0, jpeg_quality: None };
/// let s = render_sample(scene, conditions, &drogue_geometry::Camera::platform_default(), &SampleOptions::default()).unwrap();
/// assert_eq!(s.image.width(), 96);
/// ```
pub fn render_sample(
    scene: Scene,
    conditions: Conditions,
    frame_camera: &Camera,
    options: &SampleOptions,
) -> Result<Sample> {
    options.validate()?;
    let frame_camera = *frame_camera;
    let render_options = RenderOptions {
        supersampling: options.supersampling,
    };
    let (rgb, camera) = match options.framing {
        Framing::FullFrame => {
            let view = View::full(frame_camera)?;
            (crate::render(&scene, &view, render_options)?, frame_camera)
        }
        Framing::Crop { size, margin } => {
            let frame_truth = ground_truth(&scene, &frame_camera, [1, 1], options.scheme)?;
            let b = frame_truth.projected.bbox;
            let side = b.width.max(b.height) * (1.0 + 2.0 * margin);
            let (x0, y0) = (
                b.x + 0.5 * b.width - 0.5 * side,
                b.y + 0.5 * b.height - 0.5 * side,
            );
            let scale = side / size as f64;
            let crop_camera = scaled_camera(&frame_camera, x0, y0, scale, size)?;
            if scale <= 1.0 {
                // The drogue is small in the frame: render the frame's own pixels under the
                // crop (plus the filter's support) and upsample them, as a real pipeline would.
                let pad = 2.0;
                let (ix0, iy0) = (
                    (x0 - 0.5 - pad).floor() as i64,
                    (y0 - 0.5 - pad).floor() as i64,
                );
                let extent = (side + 2.0 * pad + 2.0).ceil() as u32;
                let view = View::region(frame_camera, ix0, iy0, extent, extent)?;
                let native = crate::render(&scene, &view, render_options)?;
                (
                    resample(&native, x0 - ix0 as f64, y0 - iy0 as f64, scale, size),
                    crop_camera,
                )
            } else {
                // Larger than the crop: render the crop directly through its own camera (edge
                // supersampling filters it), with noise and blur scaled to the coarser pixels.
                let mut scaled = scene.clone();
                let s = scale as f32;
                scaled.sensor.read_noise /= s;
                scaled.sensor.shot_noise /= s;
                scaled.sensor.defocus_px /= s;
                scaled.sensor.motion_px /= s;
                let view = View::full(crop_camera)?;
                (crate::render(&scaled, &view, render_options)?, crop_camera)
            }
        }
    };
    let size = [rgb.width(), rgb.height()];
    let truth = ground_truth(&scene, &camera, size, options.scheme)?;
    let image = if options.grey {
        DynamicImage::ImageLuma8(DynamicImage::ImageRgb8(rgb).to_luma8())
    } else {
        DynamicImage::ImageRgb8(rgb)
    };
    Ok(Sample {
        image,
        camera,
        truth,
        scene,
        conditions,
        platform: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_at_scale_one_is_the_identity_and_centres_follow_the_mapping() {
        let mut img = RgbImage::new(9, 9);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([(x * 20) as u8, (y * 20) as u8, 7]);
        }
        let same = resample(&img, 2.0, 3.0, 1.0, 4);
        for j in 0..4 {
            for i in 0..4 {
                assert_eq!(same.get_pixel(i, j), img.get_pixel(i + 2, j + 3));
            }
        }
        // Halving: output pixel 1 is centred on input 2.5, between pixels 2 (40) and 3 (60),
        // with weights 1/8, 3/8, 3/8, 1/8 over pixels 1–4.
        let half = resample(&img, 0.0, 0.0, 2.0, 4);
        assert_eq!(half.get_pixel(1, 0).0[0], 50);
        assert_eq!(half.get_pixel(1, 1).0[1], 50);
    }
}
