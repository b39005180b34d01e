//! A box of a grey image as a network's input: the landmark networks' crop and the
//! verifier's region.

use drogue_geometry::BoundingBox;
use image::GrayImage;

/// The network input for a drogue box of a grey image: the box resampled to `size × size`
/// values in [0, 1] (the mapping training uses; equations 5–6 invert it).
///
/// ```
/// let image = image::GrayImage::from_pixel(100, 80, image::Luma([51]));
/// let b = drogue_geometry::BoundingBox::new(10.0, 10.0, 40.0, 30.0).unwrap();
/// let input = drogue_nn::box_input(&image, &b, 64);
/// assert_eq!(input.len(), 64 * 64);
/// assert!((input[0] - 0.2).abs() < 1e-6);
/// ```
pub fn box_input(image: &GrayImage, bbox: &BoundingBox, size: usize) -> Vec<f32> {
    // The same samples as `box_pixels` with the identity transform, computed separably
    // (bilinear interpolation with per-axis clamping is a product of two 1-D filters): a
    // vertical pass over the columns the taps touch, contiguous along each source row so
    // that it vectorises, then a horizontal one on only `size` rows. About 30× faster for
    // a large box than the general resampler; equal to it up to float rounding (tested).
    let (w, h) = (image.width() as usize, image.height() as usize);
    if w == 0 || h == 0 || size == 0 {
        return vec![0.0; size * size];
    }
    let (sx, sy) = (bbox.width / size as f64, bbox.height / size as f64);
    let taps = sx.max(sy).ceil().clamp(1.0, 4.0) as usize;
    let cols = axis_taps(bbox.x, sx, size, taps, w);
    let rows = axis_taps(bbox.y, sy, size, taps, h);
    let first = cols.iter().map(|t| t.0).min().unwrap_or(0);
    let last = cols.iter().map(|t| t.0).max().unwrap_or(0);
    let span = last + 1 - first;
    // vertical[j][c − first]: the source columns filtered to output row j.
    let raw = image.as_raw();
    let mut vertical = vec![0.0f32; size * span];
    for (j, taps) in rows.chunks_exact(2 * taps).enumerate() {
        let out = &mut vertical[j * span..(j + 1) * span];
        for &(r, wr) in taps {
            let line = &raw[r * w + first..r * w + first + span];
            for (o, &v) in out.iter_mut().zip(line) {
                *o += wr * f32::from(v);
            }
        }
    }
    let mut pixels = vec![0.0f32; size * size];
    for (j, out) in pixels.chunks_exact_mut(size).enumerate() {
        let src = &vertical[j * span..(j + 1) * span];
        for (o, taps) in out.iter_mut().zip(cols.chunks_exact(2 * taps)) {
            *o = taps.iter().map(|&(c, wc)| wc * src[c - first]).sum::<f32>() / 255.0;
        }
    }
    pixels
}

/// Along one axis: for each of `size` outputs, the `2 × taps` (input index, weight) pairs
/// of its `taps` linearly interpolated samples (weights sum to 1), as `box_pixels` places
/// them, output after output in one flat list.
fn axis_taps(start: f64, step: f64, size: usize, taps: usize, len: usize) -> Vec<(usize, f32)> {
    let mut out = Vec::with_capacity(size * 2 * taps);
    let share = 1.0 / taps as f32;
    for i in 0..size {
        for t in 0..taps {
            let u = (start + (i as f64 + (t as f64 + 0.5) / taps as f64) * step - 0.5)
                .clamp(0.0, (len - 1) as f64);
            let u0 = u as usize;
            let u1 = (u0 + 1).min(len - 1);
            let f = (u - u0 as f64) as f32;
            out.push((u0, (1.0 - f) * share));
            out.push((u1, f * share));
        }
    }
    out
}
