//! The renderer: per-pixel ray casting for the DESIGN §2 pinhole camera, with adaptive
//! supersampling where the surface under the pixel changes.
//!
//! A pixel's value depends only on the scene, the camera and its own *frame* coordinates:
//! rendering a region of the frame gives exactly the pixels of the full frame cropped
//! there (tested). Pixel centres are at integer coordinates, the top-left pixel's centre at
//! (0, 0); sub-samples of a pixel at (u, v) lie at `u − 0.5 + (i + 0.5)/k`.

use drogue_geometry::Camera;
use drogue_geometry::nalgebra::{Point2, Vector3};
use rayon::prelude::*;

use crate::color::Rgb;
use crate::error::{Result, SynthError};
use crate::model::{OBJECT_MASK, Prepared};
use crate::scene::Scene;

/// Which pixels to render: a camera and a rectangle of its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The camera (its intrinsics define the frame's pixel grid).
    pub camera: Camera,
    /// Frame coordinates of the view's top-left pixel.
    pub origin: [i64; 2],
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl View {
    /// The whole frame of a camera with a known image size.
    ///
    /// ```
    /// let v = drogue_synth::View::full(drogue_geometry::Camera::platform_default()).unwrap();
    /// assert_eq!((v.width, v.height), (1280, 960));
    /// ```
    pub fn full(camera: Camera) -> Result<Self> {
        let [width, height] = camera.image_size().ok_or_else(|| {
            SynthError::Invalid("the camera needs an image size to render a full frame".into())
        })?;
        Ok(Self {
            camera,
            origin: [0, 0],
            width,
            height,
        })
    }

    /// A rectangle of the camera's frame.
    ///
    /// ```
    /// let cam = drogue_geometry::Camera::platform_default();
    /// let v = drogue_synth::View::region(cam, 100, 50, 64, 32).unwrap();
    /// assert_eq!(v.origin, [100, 50]);
    /// assert!(drogue_synth::View::region(cam, 0, 0, 0, 32).is_err());
    /// ```
    pub fn region(camera: Camera, x: i64, y: i64, width: u32, height: u32) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(SynthError::Invalid(format!(
                "a view needs a positive size, got {width}×{height}"
            )));
        }
        Ok(Self {
            camera,
            origin: [x, y],
            width,
            height,
        })
    }
}

/// Rendering quality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderOptions {
    /// Sub-samples per axis in pixels where the object under the pixel changes (k × k
    /// samples); where only the texture changes (ribs, panels, stripes), 2 × 2.
    pub supersampling: u32,
}

impl Default for RenderOptions {
    /// 3 × 3 samples at contrasted object edges: the hub's rendered edge lies within 0.02 px
    /// of the exact ellipse (tested); 4 × 4 changed that by less than 0.005 px.
    fn default() -> Self {
        Self { supersampling: 3 }
    }
}

/// Linear radiance of a view plus a margin on every side (for blur kernels).
#[derive(Debug, Clone, PartialEq)]
pub struct Radiance {
    /// Width including the margins.
    pub width: usize,
    /// Height including the margins.
    pub height: usize,
    /// Margin on each side, pixels.
    pub margin: usize,
    /// Frame coordinates of the buffer's top-left pixel (the view's origin minus the margin).
    pub origin: [i64; 2],
    /// Row-major pixels.
    pub pixels: Vec<Rgb>,
}

/// Pixel → unit viewing ray, with a fast path for cameras without distortion.
#[derive(Clone, Copy)]
struct Rays {
    camera: Camera,
    inverse_f: [f64; 2],
    centre: [f64; 2],
    distorted: bool,
}

impl Rays {
    fn new(camera: Camera) -> Self {
        let k = camera.intrinsics();
        Self {
            camera,
            inverse_f: [1.0 / k.fx, 1.0 / k.fy],
            centre: [k.cx, k.cy],
            distorted: camera.distortion().is_some(),
        }
    }

    #[inline]
    fn at(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let (x, y) = if self.distorted {
            let n = self.camera.normalize(Point2::new(u, v)).ok()?;
            (n.x, n.y)
        } else {
            (
                (u - self.centre[0]) * self.inverse_f[0],
                (v - self.centre[1]) * self.inverse_f[1],
            )
        };
        Some(Vector3::new(x, y, 1.0).normalize())
    }
}

/// Spacing of the background's interpolation grid, frame pixels.
const GRID: i64 = 4;

/// Relative luma contrast above which an object boundary gets the full k × k samples.
const CONTRAST: f32 = 0.04;

/// Render the scene's radiance over `view` plus `margin` pixels on every side.
///
/// ```
/// use drogue_synth::{render_radiance, RenderOptions, Scene, View};
/// let cam = drogue_geometry::Camera::platform_default();
/// let view = View::region(cam, 600, 440, 80, 80).unwrap();
/// let r = render_radiance(&Scene::example(), &view, 2, RenderOptions::default()).unwrap();
/// assert_eq!((r.width, r.height), (84, 84));
/// ```
pub fn render_radiance(
    scene: &Scene,
    view: &View,
    margin: u32,
    options: RenderOptions,
) -> Result<Radiance> {
    scene.validate().map_err(SynthError::Invalid)?;
    if options.supersampling == 0 {
        return Err(SynthError::Invalid(
            "supersampling must be at least 1".into(),
        ));
    }
    let prepared = Prepared::new(scene);
    let m = margin as i64;
    let (w, h) = (view.width as i64 + 2 * m, view.height as i64 + 2 * m);
    // Centre samples over the buffer plus a one-pixel ring, for the neighbour test.
    let (ew, eh) = (w + 2, h + 2);
    let ex0 = view.origin[0] - m - 1;
    let ey0 = view.origin[1] - m - 1;
    let rays = Rays::new(view.camera);
    // The background (sky, clouds, ground) is smooth: it is evaluated on a grid of every
    // GRID-th frame pixel and interpolated where the four surrounding nodes agree. The grid
    // is anchored to frame coordinates, so regions still match the full frame exactly.
    let (gx0, gy0) = (ex0.div_euclid(GRID), ey0.div_euclid(GRID));
    let (gx1, gy1) = (
        (ex0 + ew - 1).div_euclid(GRID) + 1,
        (ey0 + eh - 1).div_euclid(GRID) + 1,
    );
    let gw = (gx1 - gx0 + 1) as usize;
    let mut grid = vec![(Rgb::BLACK, u32::MAX); gw * (gy1 - gy0 + 1) as usize];
    grid.par_chunks_mut(gw).enumerate().for_each(|(j, row)| {
        for (i, node) in row.iter_mut().enumerate() {
            let (u, v) = ((gx0 + i as i64) * GRID, (gy0 + j as i64) * GRID);
            if let Some(d) = rays.at(u as f64, v as f64) {
                *node = prepared.background(&d);
            }
        }
    });
    let background = |u: i64, v: i64, d: &Vector3<f64>| -> (Rgb, u32) {
        let (cx, cy) = (u.div_euclid(GRID), v.div_euclid(GRID));
        let (fx, fy) = (
            (u - cx * GRID) as f32 / GRID as f32,
            (v - cy * GRID) as f32 / GRID as f32,
        );
        let node = |a: i64, b: i64| grid[((cy + b - gy0) as usize) * gw + (cx + a - gx0) as usize];
        let corners = [node(0, 0), node(1, 0), node(0, 1), node(1, 1)];
        let id = corners[0].1;
        if Prepared::smooth_background(id) && corners.iter().all(|c| c.1 == id) {
            let top = corners[0].0.lerp(corners[1].0, fx);
            let bottom = corners[2].0.lerp(corners[3].0, fx);
            (top.lerp(bottom, fy), id)
        } else {
            prepared.background(d)
        }
    };
    let mut centre = vec![(Rgb::BLACK, 0u32); (ew * eh) as usize];
    centre
        .par_chunks_mut(ew as usize)
        .enumerate()
        .for_each(|(j, row)| {
            for (i, out) in row.iter_mut().enumerate() {
                let (u, v) = (ex0 + i as i64, ey0 + j as i64);
                *out = match rays.at(u as f64, v as f64) {
                    Some(d) => prepared
                        .trace_objects(&d)
                        .unwrap_or_else(|| background(u, v, &d)),
                    None => (Rgb::BLACK, u32::MAX),
                };
            }
        });
    let k = options.supersampling as i64;
    let mut pixels = vec![Rgb::BLACK; (w * h) as usize];
    pixels
        .par_chunks_mut(w as usize)
        .enumerate()
        .for_each(|(j, row)| {
            let j = j as i64;
            for (i, out) in row.iter_mut().enumerate() {
                let i = i as i64;
                let at = |di: i64, dj: i64| centre[((j + 1 + dj) * ew + (i + 1 + di)) as usize];
                let (c, id) = at(0, 0);
                // Contrasted object boundaries (the landmark contours among them) get k × k
                // samples; texture boundaries (ribs, panels, stripes) and faint ones 2 × 2.
                let mut samples = 1;
                let luma = c.luma();
                for (a, b) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let (oc, other) = at(a, b);
                    if other == id {
                        continue;
                    }
                    let ol = oc.luma();
                    let contrast = (luma - ol).abs() / (luma + ol + 1e-3);
                    if other & OBJECT_MASK != id & OBJECT_MASK && contrast > CONTRAST {
                        samples = k;
                        break;
                    }
                    samples = samples.max(k.min(2));
                }
                if samples == 1 {
                    *out = c;
                    continue;
                }
                let (u, v) = ((ex0 + 1 + i) as f64, (ey0 + 1 + j) as f64);
                let mut sum = Rgb::BLACK;
                for sj in 0..samples {
                    for si in 0..samples {
                        let su = u - 0.5 + (si as f64 + 0.5) / samples as f64;
                        let sv = v - 0.5 + (sj as f64 + 0.5) / samples as f64;
                        sum += match rays.at(su, sv) {
                            Some(d) => prepared.trace(&d).0,
                            None => Rgb::BLACK,
                        };
                    }
                }
                *out = sum * (1.0 / (samples * samples) as f32);
            }
        });
    Ok(Radiance {
        width: w as usize,
        height: h as usize,
        margin: margin as usize,
        origin: [view.origin[0] - m, view.origin[1] - m],
        pixels,
    })
}
