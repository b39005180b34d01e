//! From radiance to a stored 8-bit image: glare, exposure, defocus and motion blur, noise,
//! the tone curve, quantisation and an optional JPEG round trip.
//!
//! Noise is keyed by frame coordinates, so a region develops to the same pixels as the
//! full frame cropped there (blur reads the margin the renderer adds).

use image::{ImageEncoder, RgbImage};
use rayon::prelude::*;

use crate::color::Rgb;
use crate::error::{Result, SynthError};
use crate::hash::{hash, normal};
use crate::render::{Radiance, View};
use crate::scene::Scene;

/// Pixels of margin the sensor effects need around a view.
///
/// ```
/// let s = drogue_synth::Scene::example();
/// assert_eq!(drogue_synth::sensor_margin(&s), 1);
/// ```
pub fn sensor_margin(scene: &Scene) -> u32 {
    let s = &scene.sensor;
    (3.0 * s.defocus_px.max(0.0)).ceil() as u32 + (0.5 * s.motion_px.max(0.0)).ceil() as u32 + 1
}

fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil() as i32;
    let mut k: Vec<f32> = (-radius..=radius)
        .map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = k.iter().sum();
    for v in &mut k {
        *v /= sum;
    }
    k
}

/// Separable convolution with clamped borders (the margin keeps borders out of the view),
/// rows in parallel.
fn convolve(
    pixels: &[Rgb],
    width: usize,
    height: usize,
    kernel: &[f32],
    horizontal: bool,
) -> Vec<Rgb> {
    let r = (kernel.len() / 2) as i64;
    let mut out = vec![Rgb::BLACK; pixels.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = Rgb::BLACK;
            for (i, w) in kernel.iter().enumerate() {
                let off = i as i64 - r;
                let (sx, sy) = if horizontal {
                    ((x as i64 + off).clamp(0, width as i64 - 1) as usize, y)
                } else {
                    (x, (y as i64 + off).clamp(0, height as i64 - 1) as usize)
                };
                acc += pixels[sy * width + sx] * *w;
            }
            *o = acc;
        }
    });
    out
}

fn bilinear(pixels: &[Rgb], width: usize, height: usize, x: f32, y: f32) -> Rgb {
    let x = x.clamp(0.0, (width - 1) as f32);
    let y = y.clamp(0.0, (height - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let top = pixels[y0 * width + x0].lerp(pixels[y0 * width + x1], fx);
    let bottom = pixels[y1 * width + x0].lerp(pixels[y1 * width + x1], fx);
    top.lerp(bottom, fy)
}

/// Develop radiance into the 8-bit RGB image of `view`.
///
/// ```
/// use drogue_synth::{develop, render_radiance, sensor_margin, RenderOptions, Scene, View};
/// let scene = Scene::example();
/// let view = View::region(drogue_geometry::Camera::platform_default(), 600, 440, 64, 64).unwrap();
/// let r = render_radiance(&scene, &view, sensor_margin(&scene), RenderOptions::default()).unwrap();
/// let img = develop(&scene, &view, &r).unwrap();
/// assert_eq!(img.dimensions(), (64, 64));
/// ```
pub fn develop(scene: &Scene, view: &View, radiance: &Radiance) -> Result<RgbImage> {
    let (w, h) = (radiance.width, radiance.height);
    let m = radiance.margin;
    if view.width as usize + 2 * m != w || view.height as usize + 2 * m != h {
        return Err(SynthError::Invalid(
            "radiance buffer does not match the view".into(),
        ));
    }
    if (m as u32) < sensor_margin(scene) {
        return Err(SynthError::Invalid(format!(
            "the sensor effects need a margin of {} px, the radiance has {m}",
            sensor_margin(scene)
        )));
    }
    let lighting = &scene.lighting;
    let sensor = &scene.sensor;
    let mut pixels = radiance.pixels.clone();

    // Veiling glare around the sun's image, then the exposure.
    let sun_pixel = if lighting.glare > 0.0 {
        view.camera.project(&(lighting.sun_direction * 1e6))
    } else {
        None
    };
    let diagonal = ((view.width as f64).hypot(view.height as f64)) as f32;
    pixels.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, p) in row.iter_mut().enumerate() {
            if let Some(sun) = sun_pixel {
                let u = (radiance.origin[0] + x as i64) as f64 - sun.x;
                let v = (radiance.origin[1] + y as i64) as f64 - sun.y;
                let r = (u.hypot(v) as f32) / diagonal;
                let g = lighting.glare
                    * lighting.sun
                    * (0.8 / (1.0 + (r / 0.04).powi(2)) + 0.25 * (-r / 0.35).exp());
                *p += Rgb::grey(g);
            }
            *p = *p * lighting.exposure;
        }
    });
    if sensor.defocus_px > 0.05 {
        let k = gaussian_kernel(sensor.defocus_px);
        pixels = convolve(&pixels, w, h, &k, true);
        pixels = convolve(&pixels, w, h, &k, false);
    }
    if sensor.motion_px > 0.5 {
        let steps = sensor.motion_px.ceil() as usize + 1;
        let (dy, dx) = sensor.motion_angle.sin_cos();
        let source = pixels.clone();
        pixels.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, p) in row.iter_mut().enumerate() {
                let mut acc = Rgb::BLACK;
                for s in 0..steps {
                    let t = sensor.motion_px * (s as f32 / (steps - 1) as f32 - 0.5);
                    acc += bilinear(&source, w, h, x as f32 + t * dx, y as f32 + t * dy);
                }
                *p = acc * (1.0 / steps as f32);
            }
        });
    }
    let tone = ToneCurve::new(sensor.gamma);
    let (vw, vh) = (view.width as usize, view.height as usize);
    let mut bytes = vec![0u8; vw * vh * 3];
    bytes
        .par_chunks_mut(vw * 3)
        .enumerate()
        .for_each(|(y, row)| {
            for x in 0..vw {
                let p = pixels[(y + m) * w + (x + m)];
                let (fx, fy) = (view.origin[0] + x as i64, view.origin[1] + y as i64);
                for c in 0..3 {
                    let mut v = p.0[c];
                    if sensor.read_noise > 0.0 || sensor.shot_noise > 0.0 {
                        let sigma = (sensor.read_noise.powi(2)
                            + sensor.shot_noise.powi(2) * v.max(0.0))
                        .sqrt();
                        v += sigma
                            * normal(hash(&[scene.noise_seed, fx as u64, fy as u64, c as u64]));
                    }
                    row[x * 3 + c] = tone.encode(v);
                }
            }
        });
    let mut image = RgbImage::from_raw(view.width, view.height, bytes)
        .ok_or_else(|| SynthError::Invalid("image buffer size".into()))?;
    if let Some(quality) = sensor.jpeg_quality {
        image = jpeg_round_trip(&image, quality)?;
    }
    Ok(image)
}

/// The display gamma as a table: `powf` per pixel and channel was a tenth of the time.
struct ToneCurve {
    table: Vec<f32>,
}

impl ToneCurve {
    const STEPS: usize = 4096;

    fn new(gamma: f32) -> Self {
        let inverse = 1.0 / gamma.max(0.1);
        Self {
            table: (0..=Self::STEPS)
                .map(|i| (i as f32 / Self::STEPS as f32).powf(inverse) * 255.0)
                .collect(),
        }
    }

    /// Clamp to [0, 1], gamma-encode by linear interpolation in the table, quantise.
    #[inline]
    fn encode(&self, v: f32) -> u8 {
        let x = v.clamp(0.0, 1.0) * Self::STEPS as f32;
        let i = (x as usize).min(Self::STEPS - 1);
        let f = x - i as f32;
        (self.table[i] + (self.table[i + 1] - self.table[i]) * f + 0.5) as u8
    }
}

/// Compress and decompress, to add JPEG's block artefacts.
fn jpeg_round_trip(image: &RgbImage, quality: u8) -> Result<RgbImage> {
    let fail = |e: image::ImageError| SynthError::Image {
        path: "<memory>".into(),
        message: format!("JPEG round trip: {e}"),
    };
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100))
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(fail)?;
    Ok(
        image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)
            .map_err(fail)?
            .to_rgb8(),
    )
}
