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
use crate::model::Prepared;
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
    /// Sub-samples per axis in pixels where the surface changes (k × k samples).
    pub supersampling: u32,
}

impl Default for RenderOptions {
    /// 4 × 4 samples at edges: coverage in 1/16 steps, edges placed to about 0.03 px.
    fn default() -> Self {
        Self { supersampling: 4 }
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

fn ray(camera: &Camera, u: f64, v: f64) -> Option<Vector3<f64>> {
    let n = camera.normalize(Point2::new(u, v)).ok()?;
    Some(Vector3::new(n.x, n.y, 1.0).normalize())
}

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
    let camera = view.camera;
    let centre: Vec<(Rgb, u32)> = (0..eh)
        .into_par_iter()
        .flat_map_iter(|j| {
            let prepared = &prepared;
            (0..ew).map(
                move |i| match ray(&camera, (ex0 + i) as f64, (ey0 + j) as f64) {
                    Some(d) => prepared.trace(&d),
                    None => (Rgb::BLACK, u32::MAX),
                },
            )
        })
        .collect();
    let k = options.supersampling as i64;
    let pixels: Vec<Rgb> = (0..h)
        .into_par_iter()
        .flat_map_iter(|j| {
            let (prepared, centre) = (&prepared, &centre);
            (0..w).map(move |i| {
                let at = |di: i64, dj: i64| centre[((j + 1 + dj) * ew + (i + 1 + di)) as usize];
                let (c, id) = at(0, 0);
                let edge = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .any(|(a, b)| at(*a, *b).1 != id);
                if !edge || k == 1 {
                    return c;
                }
                let (u, v) = ((ex0 + 1 + i) as f64, (ey0 + 1 + j) as f64);
                let mut sum = Rgb::BLACK;
                for sj in 0..k {
                    for si in 0..k {
                        let su = u - 0.5 + (si as f64 + 0.5) / k as f64;
                        let sv = v - 0.5 + (sj as f64 + 0.5) / k as f64;
                        sum += match ray(&camera, su, sv) {
                            Some(d) => prepared.trace(&d).0,
                            None => Rgb::BLACK,
                        };
                    }
                }
                sum * (1.0 / (k * k) as f32)
            })
        })
        .collect();
    Ok(Radiance {
        width: w as usize,
        height: h as usize,
        margin: margin as usize,
        origin: [view.origin[0] - m, view.origin[1] - m],
        pixels,
    })
}
