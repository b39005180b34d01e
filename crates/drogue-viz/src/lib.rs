//! Overlays and contact sheets: the drogue box, the 48 landmarks (hub and rim in different
//! colours, hidden ones hollow) and both ellipses drawn antialiased over an image.

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{BoundingBox, Ellipse};
use image::{Rgb, RgbImage, RgbaImage};
use thiserror::Error;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

/// What can go wrong drawing.
#[derive(Debug, Error)]
pub enum VizError {
    /// The canvas could not be made (zero or huge size).
    #[error("cannot make a {0}×{1} canvas")]
    Canvas(u32, u32),
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, VizError>;

/// Colours of the overlay.
pub mod palette {
    /// The drogue box.
    pub const BOX: [u8; 3] = [60, 220, 60];
    /// Hub landmarks and ellipse.
    pub const INNER: [u8; 3] = [0, 200, 255];
    /// Rim landmarks and ellipse.
    pub const OUTER: [u8; 3] = [255, 60, 200];
    /// Landmark 1 of each contour (shows the scheme's start).
    pub const FIRST: [u8; 3] = [255, 230, 0];
}

/// What to draw over one image. Coordinates are the image's pixels (DESIGN §2).
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// The drogue box.
    pub bbox: Option<BoundingBox>,
    /// Hub landmarks with their visibility (2 visible, 1 hidden).
    pub inner: Vec<(Point2<f64>, u8)>,
    /// Rim landmarks with their visibility.
    pub outer: Vec<(Point2<f64>, u8)>,
    /// Hub ellipse.
    pub inner_ellipse: Option<Ellipse>,
    /// Rim ellipse.
    pub outer_ellipse: Option<Ellipse>,
    /// Extra points (e.g. a measurement's reprojected centre), drawn as crosses.
    pub marks: Vec<Point2<f64>>,
}

fn paint(rgb: [u8; 3], alpha: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(rgb[0], rgb[1], rgb[2], alpha));
    p.anti_alias = true;
    p
}

/// Draw `overlay` over `image`, upscaled by `zoom` (nearest neighbour) so that small crops
/// stay legible. A pixel centre (u, v) lands at `((u + 0.5)·zoom, (v + 0.5)·zoom)`.
///
/// ```
/// use drogue_viz::{draw, Overlay};
/// use drogue_geometry::{nalgebra::Point2, Ellipse};
/// let img = image::RgbImage::from_pixel(32, 32, image::Rgb([0, 0, 0]));
/// let overlay = Overlay {
///     outer_ellipse: Some(Ellipse::new(Point2::new(16.0, 16.0), 10.0, 6.0, 0.3).unwrap()),
///     ..Default::default()
/// };
/// let out = draw(&img, &overlay, 2).unwrap();
/// assert_eq!(out.dimensions(), (64, 64));
/// assert!(out.pixels().any(|p| p.0[0] > 100)); // the magenta rim ellipse
/// ```
pub fn draw(image: &RgbImage, overlay: &Overlay, zoom: u32) -> Result<RgbImage> {
    let zoom = zoom.max(1);
    let (w, h) = (image.width() * zoom, image.height() * zoom);
    let mut pixmap = Pixmap::new(w, h).ok_or(VizError::Canvas(w, h))?;
    for (x, y, p) in image.enumerate_pixels() {
        for dy in 0..zoom {
            for dx in 0..zoom {
                let i = (((y * zoom + dy) * w + x * zoom + dx) * 4) as usize;
                let data = pixmap.data_mut();
                data[i..i + 4].copy_from_slice(&[p.0[0], p.0[1], p.0[2], 255]);
            }
        }
    }
    let z = zoom as f32;
    let to_canvas = |p: &Point2<f64>| (((p.x + 0.5) as f32) * z, ((p.y + 0.5) as f32) * z);
    let width = (z * 0.6).clamp(1.0, 2.5);
    let stroke = Stroke {
        width,
        ..Stroke::default()
    };
    let thin = Stroke {
        width: width * 0.6,
        ..Stroke::default()
    };
    if let Some(b) = &overlay.bbox {
        let (x, y) = to_canvas(&Point2::new(b.x - 0.5, b.y - 0.5));
        if let Some(rect) =
            tiny_skia::Rect::from_xywh(x, y, (b.width as f32) * z, (b.height as f32) * z)
        {
            let path = PathBuilder::from_rect(rect);
            pixmap.stroke_path(
                &path,
                &paint(palette::BOX, 230),
                &stroke,
                Transform::identity(),
                None,
            );
        }
    }
    for (ellipse, colour) in [
        (&overlay.inner_ellipse, palette::INNER),
        (&overlay.outer_ellipse, palette::OUTER),
    ] {
        if let Some(e) = ellipse {
            let mut pb = PathBuilder::new();
            let n = 128;
            for i in 0..=n {
                let p = e.point_at_parameter(i as f64 * std::f64::consts::TAU / n as f64);
                let (x, y) = to_canvas(&p);
                if i == 0 {
                    pb.move_to(x, y)
                } else {
                    pb.line_to(x, y)
                }
            }
            pb.close();
            if let Some(path) = pb.finish() {
                pixmap.stroke_path(
                    &path,
                    &paint(colour, 200),
                    &thin,
                    Transform::identity(),
                    None,
                );
            }
        }
    }
    let radius = (z * 1.2).clamp(1.5, 4.0);
    for (points, colour) in [
        (&overlay.inner, palette::INNER),
        (&overlay.outer, palette::OUTER),
    ] {
        for (k, (p, visibility)) in points.iter().enumerate() {
            let (x, y) = to_canvas(p);
            let Some(circle) = PathBuilder::from_circle(x, y, radius) else {
                continue;
            };
            let c = if k == 0 { palette::FIRST } else { colour };
            if *visibility >= 2 {
                pixmap.fill_path(
                    &circle,
                    &paint(c, 255),
                    FillRule::Winding,
                    Transform::identity(),
                    None,
                );
            } else {
                pixmap.stroke_path(&circle, &paint(c, 255), &thin, Transform::identity(), None);
            }
        }
    }
    for p in &overlay.marks {
        let (x, y) = to_canvas(p);
        let mut pb = PathBuilder::new();
        let s = radius * 2.0;
        pb.move_to(x - s, y);
        pb.line_to(x + s, y);
        pb.move_to(x, y - s);
        pb.line_to(x, y + s);
        if let Some(path) = pb.finish() {
            pixmap.stroke_path(
                &path,
                &paint(palette::FIRST, 255),
                &stroke,
                Transform::identity(),
                None,
            );
        }
    }
    let rgba = RgbaImage::from_raw(w, h, pixmap.take()).ok_or(VizError::Canvas(w, h))?;
    Ok(image::DynamicImage::ImageRgba8(rgba).to_rgb8())
}

/// Tiles of equal size in a grid, `columns` wide, each image scaled to fit a `tile × tile`
/// cell (aspect kept), on a dark background with a 2 px gap.
///
/// ```
/// let tiles = vec![image::RgbImage::from_pixel(10, 20, image::Rgb([255, 0, 0])); 5];
/// let sheet = drogue_viz::contact_sheet(&tiles, 3, 40);
/// assert_eq!(sheet.dimensions(), (3 * 42 + 2, 2 * 42 + 2));
/// ```
pub fn contact_sheet(images: &[RgbImage], columns: u32, tile: u32) -> RgbImage {
    let columns = columns.max(1);
    let rows = (images.len() as u32).div_ceil(columns).max(1);
    let gap = 2;
    let mut sheet = RgbImage::from_pixel(
        columns * (tile + gap) + gap,
        rows * (tile + gap) + gap,
        Rgb([24, 24, 28]),
    );
    for (k, img) in images.iter().enumerate() {
        let (col, row) = (k as u32 % columns, k as u32 / columns);
        let scale = tile as f64 / img.width().max(img.height()).max(1) as f64;
        let (tw, th) = (
            ((img.width() as f64 * scale).round() as u32).max(1),
            ((img.height() as f64 * scale).round() as u32).max(1),
        );
        let resized = image::imageops::resize(img, tw, th, image::imageops::FilterType::Triangle);
        let x0 = gap + col * (tile + gap) + (tile - tw) / 2;
        let y0 = gap + row * (tile + gap) + (tile - th) / 2;
        image::imageops::overlay(&mut sheet, &resized, x0 as i64, y0 as i64);
    }
    sheet
}
