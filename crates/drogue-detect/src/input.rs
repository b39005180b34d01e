//! The detector's input: a frame (or a region of it) area-averaged by an integer factor,
//! edge-padded and folded 2 × 2 into four channels, and the mapping of boxes between frame
//! and downscaled pixels.

use image::GrayImage;

use drogue_geometry::BoundingBox;

/// The network input made from a frame: the area-averaged frame folded 2 × 2 into four
/// channels, `[4][rows][columns]`, values in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorInput {
    /// `[4][rows][columns]`: channel `2·dy + dx` holds downscaled pixel `(2x + dx, 2y + dy)`.
    pub planes: Vec<f32>,
    /// Rows of each plane.
    pub rows: usize,
    /// Columns of each plane.
    pub columns: usize,
    /// The factor from frame to downscaled pixels.
    pub downscale: u32,
    /// Downscaled pixels of padding on each side, included in the planes.
    pub pad: u32,
}

/// Area-average a grey frame by `factor` (dropping leftover rows and columns) into values in
/// [0, 1], row-major, with its size.
///
/// ```
/// let frame = image::GrayImage::from_fn(8, 4, |x, _| image::Luma([if x < 4 { 0 } else { 255 }]));
/// let (pixels, w, h) = drogue_detect::downscale_frame(&frame, 4);
/// assert_eq!((w, h), (2, 1));
/// assert_eq!(pixels, vec![0.0, 1.0]);
/// ```
pub fn downscale_frame(frame: &GrayImage, factor: u32) -> (Vec<f32>, usize, usize) {
    downscale_region(frame, [0, 0, frame.width(), frame.height()], factor)
}

/// [`downscale_frame`] of the region `[x, y, width, height]` of `frame` (clipped to the
/// frame), without copying it first.
///
/// ```
/// let frame = image::GrayImage::from_fn(8, 8, |x, y| image::Luma([if x >= 4 && y >= 4 { 255 } else { 0 }]));
/// let (pixels, w, h) = drogue_detect::downscale_region(&frame, [4, 4, 4, 4], 2);
/// assert_eq!((w, h), (2, 2));
/// assert_eq!(pixels, vec![1.0; 4]);
/// ```
pub fn downscale_region(
    frame: &GrayImage,
    region: [u32; 4],
    factor: u32,
) -> (Vec<f32>, usize, usize) {
    let f = factor.max(1) as usize;
    let stride = frame.width() as usize;
    let x0 = (region[0] as usize).min(stride);
    let y0 = (region[1] as usize).min(frame.height() as usize);
    let fw = (region[2] as usize).min(stride - x0);
    let fh = (region[3] as usize).min(frame.height() as usize - y0);
    let (w, h) = (fw / f, fh / f);
    let mut out = vec![0.0f32; w * h];
    // Column sums of `f` rows fit 16 bits up to f = 257, and 16-bit lanes add twice as
    // many pixels a step as 32-bit ones (a near drogue's region is a million pixels).
    if f <= 257 {
        area_means_u16(frame.as_raw(), [stride, x0, y0, fw], f, w, &mut out);
    } else {
        let rows = Rows {
            raw: frame.as_raw(),
            stride,
            x0,
            y0,
            width: fw,
        };
        area_means::<u32>(&rows, f, w, &mut out);
    }
    (out, w, h)
}

/// [`area_means`] in 16-bit column sums, compiled for AVX2 (or AVX-512) where the CPU has
/// it (the region `[stride, x0, y0, width]` of `raw`, as [`Rows`]).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2+fma"))]
fn area_means_u16(
    raw: &[u8],
    [stride, x0, y0, width]: [usize; 4],
    f: usize,
    w: usize,
    out: &mut [f32],
) {
    let rows = Rows {
        raw,
        stride,
        x0,
        y0,
        width,
    };
    area_means::<u16>(&rows, f, w, out);
}

/// The rows of a region of a frame's raw pixels.
struct Rows<'a> {
    raw: &'a [u8],
    stride: usize,
    x0: usize,
    y0: usize,
    width: usize,
}

/// The means of `f × f` blocks of `rows` into `out` (`w` a row), in [0, 1], with column
/// sums accumulated in `S` (wide enough for `f` pixels). The block sums of the detector's
/// factors (2, 4, 8) are unrolled: the general loop's per-pixel slice sum was most of a
/// frame's input time. Inlined into its callers, so that [`area_means_u16`]'s versions
/// compile it for their instruction sets.
#[inline(always)]
fn area_means<S>(rows: &Rows<'_>, f: usize, w: usize, out: &mut [f32])
where
    S: Copy + Default + std::ops::AddAssign + From<u8> + Into<u32>,
{
    let scale = 1.0 / (255.0 * (f * f) as f32);
    let mut sums = vec![S::default(); rows.width];
    for (y, line_out) in out.chunks_exact_mut(w.max(1)).enumerate() {
        sums.fill(S::default());
        for r in 0..f {
            let start = (rows.y0 + y * f + r) * rows.stride + rows.x0;
            for (s, &v) in sums.iter_mut().zip(&rows.raw[start..start + rows.width]) {
                *s += S::from(v);
            }
        }
        match f {
            2 => block_means::<S, 2>(&sums, scale, line_out),
            4 => block_means::<S, 4>(&sums, scale, line_out),
            8 => block_means::<S, 8>(&sums, scale, line_out),
            _ => {
                for (x, o) in line_out.iter_mut().enumerate() {
                    let block: u32 = sums[x * f..(x + 1) * f].iter().map(|&v| v.into()).sum();
                    *o = block as f32 * scale;
                }
            }
        }
    }
}

/// `out[x]` = the sum of `sums[F·x .. F·x + F]` × `scale`, for the small factors F whose
/// block sums (at most 255 · F², F ≤ 8) fit 31 bits.
#[inline(always)]
fn block_means<S: Copy + Into<u32>, const F: usize>(sums: &[S], scale: f32, out: &mut [f32]) {
    for (o, block) in out.iter_mut().zip(sums.chunks_exact(F)) {
        let total: u32 = block.iter().map(|&v| v.into()).sum();
        // Through i32: a signed conversion is one instruction, an unsigned one is not.
        *o = (total as i32) as f32 * scale;
    }
}

/// Fold a row-major `width × height` image into the detector's four channels (an odd last
/// row or column is dropped).
fn space_to_depth(pixels: &[f32], width: usize, height: usize) -> (Vec<f32>, usize, usize) {
    let (w, h) = (width / 2, height / 2);
    let mut planes = vec![0.0f32; 4 * w * h];
    for dy in 0..2 {
        for dx in 0..2 {
            let plane = &mut planes[(2 * dy + dx) * w * h..(2 * dy + dx + 1) * w * h];
            for y in 0..h {
                let src = &pixels[(2 * y + dy) * width..(2 * y + dy + 1) * width];
                for (x, o) in plane[y * w..(y + 1) * w].iter_mut().enumerate() {
                    *o = src[2 * x + dx];
                }
            }
        }
    }
    (planes, w, h)
}

impl DetectorInput {
    /// The input of a frame.
    ///
    /// ```
    /// let frame = image::GrayImage::new(1280, 960);
    /// let input = drogue_detect::DetectorInput::of_frame(&frame, 4);
    /// assert_eq!((input.rows, input.columns), (120, 160));
    /// ```
    pub fn of_frame(frame: &GrayImage, downscale: u32) -> Self {
        let (pixels, w, h) = downscale_frame(frame, downscale);
        Self::of_downscaled(&pixels, w, h, downscale)
    }

    /// The input of an already downscaled frame (row-major `width × height`, values in
    /// [0, 1]).
    ///
    /// ```
    /// let input = drogue_detect::DetectorInput::of_downscaled(&vec![0.5; 100 * 80], 100, 80, 4);
    /// assert_eq!(input.planes.len(), 4 * 50 * 40);
    /// ```
    pub fn of_downscaled(pixels: &[f32], width: usize, height: usize, downscale: u32) -> Self {
        let (planes, columns, rows) = space_to_depth(pixels, width, height);
        Self {
            planes,
            rows,
            columns,
            downscale,
            pad: 0,
        }
    }

    /// The input of an already downscaled frame with `pad` pixels added on each side
    /// (repeating the edge pixels; see [`DetectorConfig::pad`]).
    ///
    /// ```
    /// let input = drogue_detect::DetectorInput::of_downscaled_padded(&vec![0.5; 100 * 80], 100, 80, 4, 10);
    /// assert_eq!((input.columns, input.rows, input.pad), (60, 50, 10));
    /// ```
    pub fn of_downscaled_padded(
        pixels: &[f32],
        width: usize,
        height: usize,
        downscale: u32,
        pad: u32,
    ) -> Self {
        if pad == 0 {
            return Self::of_downscaled(pixels, width, height, downscale);
        }
        let (padded, w, h) = pad_edges(pixels, width, height, pad as usize);
        Self {
            pad,
            ..Self::of_downscaled(&padded, w, h, downscale)
        }
    }
}

/// `pixels` (`width × height`, row-major) with `pad` pixels added on each side, each the
/// nearest edge pixel; the padded image and its size.
///
/// ```
/// let (p, w, h) = drogue_detect::pad_edges(&[1.0, 2.0, 3.0, 4.0], 2, 2, 1);
/// assert_eq!((w, h), (4, 4));
/// assert_eq!(&p[..4], &[1.0, 1.0, 2.0, 2.0]);
/// assert_eq!(&p[12..], &[3.0, 3.0, 4.0, 4.0]);
/// ```
pub fn pad_edges(
    pixels: &[f32],
    width: usize,
    height: usize,
    pad: usize,
) -> (Vec<f32>, usize, usize) {
    let (w, h) = (width + 2 * pad, height + 2 * pad);
    let mut out = Vec::with_capacity(w * h);
    if width == 0 || height == 0 {
        return (vec![0.0; w * h], w, h);
    }
    for y in 0..h {
        let sy = y.saturating_sub(pad).min(height - 1);
        let row = &pixels[sy * width..(sy + 1) * width];
        out.extend(std::iter::repeat_n(row[0], pad));
        out.extend_from_slice(row);
        out.extend(std::iter::repeat_n(row[width - 1], pad));
    }
    (out, w, h)
}

/// Frame pixel coordinate of a downscaled-pixel coordinate (pixel centres at integers in
/// both).
pub(crate) fn to_frame(v: f64, factor: u32) -> f64 {
    f64::from(factor) * (v + 0.5) - 0.5
}

/// Downscaled-pixel coordinate of a frame coordinate.
pub(crate) fn to_downscaled(v: f64, factor: u32) -> f64 {
    (v + 0.5) / f64::from(factor) - 0.5
}

/// A box in downscaled pixels from one in frame pixels.
///
/// ```
/// use drogue_geometry::BoundingBox;
/// let b = BoundingBox::new(99.5, 199.5, 40.0, 20.0).unwrap();
/// let d = drogue_detect::box_to_downscaled(&b, 4);
/// assert_eq!((d.x, d.y, d.width, d.height), (24.5, 49.5, 10.0, 5.0));
/// ```
pub fn box_to_downscaled(b: &BoundingBox, factor: u32) -> BoundingBox {
    BoundingBox {
        x: to_downscaled(b.x, factor),
        y: to_downscaled(b.y, factor),
        width: b.width / f64::from(factor),
        height: b.height / f64::from(factor),
    }
}
