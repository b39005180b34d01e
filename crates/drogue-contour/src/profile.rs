//! Edge samples along one normal: the grey image in light, sampled bilinearly, and the
//! sub-pixel place of its edge.

use std::cell::Cell;

use drogue_geometry::nalgebra::{Point2, Vector2};
use image::GrayImage;

/// Which way an edge steps along the outward normal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarity {
    /// Dark inside, bright outside (the hub's opening against its face).
    DarkInside,
    /// Bright inside, dark outside.
    BrightInside,
    /// Either: decided per arc (the rim, the canopy against sky, tanker or ground).
    Either,
}

/// A grey image seen in light: grey levels through the display gamma, on the 0–255 scale.
#[derive(Debug, Clone)]
pub struct LinearLight<'a> {
    image: &'a GrayImage,
    table: [f32; 256],
}

impl<'a> LinearLight<'a> {
    /// `image`, whose grey levels were encoded with display gamma `gamma`.
    ///
    /// ```
    /// let img = image::GrayImage::from_pixel(4, 4, image::Luma([128]));
    /// let light = drogue_contour::LinearLight::new(&img, 2.2);
    /// let v = light.sample(1.5, 1.5).unwrap();
    /// assert!((v - 255.0 * (128.0f64 / 255.0).powf(2.2)).abs() < 1e-3);
    /// assert!(light.sample(3.5, 0.0).is_none()); // outside the last pixel centre
    /// ```
    pub fn new(image: &'a GrayImage, gamma: f64) -> Self {
        Self {
            image,
            table: light_table(gamma),
        }
    }

    /// The image's width and height.
    pub fn size(&self) -> (u32, u32) {
        self.image.dimensions()
    }

    /// Whether `(x, y)` lies within the image's pixel centres.
    #[inline]
    fn contains(&self, x: f64, y: f64) -> bool {
        let (w, h) = self.image.dimensions();
        x >= 0.0 && y >= 0.0 && x <= f64::from(w) - 1.0 && y <= f64::from(h) - 1.0
    }

    /// Bilinear value in light at `(x, y)` (pixel centres at integers), `None` outside the
    /// image's pixel centres.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !self.contains(x, y) {
            return None;
        }
        let (w, h) = self.image.dimensions();
        // Non-negative: truncation is the floor.
        let (xi, yi) = (x as u32, y as u32);
        let (fx, fy) = ((x - f64::from(xi)) as f32, (y - f64::from(yi)) as f32);
        let x1 = (xi + 1).min(w - 1);
        let y1 = (yi + 1).min(h - 1);
        let raw = self.image.as_raw();
        let at = |x: u32, y: u32| self.table[usize::from(raw[(y * w + x) as usize])];
        let top = at(xi, yi) + (at(x1, yi) - at(xi, yi)) * fx;
        let bottom = at(xi, y1) + (at(x1, y1) - at(xi, y1)) * fx;
        Some(f64::from(top + (bottom - top) * fy))
    }

    /// The samples of [`LinearLight::sample`] at `first + k · delta`, `k = 0, 1, …`, one
    /// per entry of `out`, for a segment whose ends lie inside the image's pixel centres.
    fn sample_segment(&self, first: Point2<f64>, delta: Vector2<f64>, out: &mut [f64]) {
        let (w, h) = self.image.dimensions();
        let (w, h) = (w as usize, h as usize);
        let raw = self.image.as_raw().as_slice();
        let table = &self.table;
        let at = |j: usize| raw.get(j).map_or(0.0, |v| table[usize::from(*v)]);
        for (k, out) in out.iter_mut().enumerate() {
            let k = k as f64;
            let (x, y) = (first.x + k * delta.x, first.y + k * delta.y);
            // Non-negative (up to rounding): truncation is the floor.
            let (xi, yi) = (x as u32, y as u32);
            let (fx, fy) = ((x - f64::from(xi)) as f32, (y - f64::from(yi)) as f32);
            let (xi, yi) = (xi as usize, yi as usize);
            let i = yi * w + xi;
            // At the last column or row the neighbour is the pixel itself (its weight is 0).
            let right = usize::from(xi + 1 < w);
            let down = if yi + 1 < h { w } else { 0 };
            let (a, b, c, d) = match raw.get(i..=i + down + right) {
                // One bounds check for the four pixels.
                Some(q) => (
                    table[usize::from(q[0])],
                    table[usize::from(q[right])],
                    table[usize::from(q[down])],
                    table[usize::from(q[down + right])],
                ),
                None => (at(i), at(i + right), at(i + down), at(i + down + right)),
            };
            let top = a + (b - a) * fx;
            let bottom = c + (d - c) * fx;
            *out = f64::from(top + (bottom - top) * fy);
        }
    }
}

/// `x.round() as usize` (halves away from zero, 0 below zero), without a library call.
#[inline]
pub(crate) fn round_index(x: f64) -> usize {
    // Below 2³¹ the truncation and the fraction are exact.
    if (0.0..2_147_483_648.0).contains(&x) {
        let t = x as usize;
        t + usize::from(x - t as f64 >= 0.5)
    } else {
        x.round() as usize
    }
}

/// `x.ceil() as usize` (0 below zero), without a library call.
#[inline]
fn ceil_index(x: f64) -> usize {
    if (0.0..2_147_483_648.0).contains(&x) {
        let t = x as usize;
        t + usize::from((t as f64) < x)
    } else {
        x.ceil() as usize
    }
}

/// Whether `x` is a positive normal power of two.
fn is_power_of_two(x: f64) -> bool {
    x > 0.0 && x.is_normal() && x.to_bits() & ((1 << 52) - 1) == 0
}

/// Grey level → light for display gamma `gamma`, on the 0–255 scale. The table of the
/// last gamma asked for on this thread is kept.
fn light_table(gamma: f64) -> [f32; 256] {
    thread_local! {
        static LAST: Cell<Option<(u64, [f32; 256])>> = const { Cell::new(None) };
    }
    let key = gamma.to_bits();
    if let Some((_, table)) = LAST.with(Cell::get).filter(|(k, _)| *k == key) {
        return table;
    }
    let mut table = [0.0f32; 256];
    for (v, t) in table.iter_mut().enumerate() {
        *t = (255.0 * (v as f64 / 255.0).powf(gamma)) as f32;
    }
    LAST.with(|last| last.set(Some((key, table))));
    table
}

/// Which of a normal's gradient peaks is the edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pick {
    /// The strongest.
    Strongest,
    /// The outermost of at least `share` of the strongest: a silhouette (the rim against
    /// the background) with a painted band just inside it.
    Outermost {
        /// The least strength, as a share of the strongest peak's.
        share: f64,
    },
    /// The nearest the normal's origin of at least `share` of the strongest: once the
    /// ellipse is close, the edge it follows.
    Nearest {
        /// The least strength, as a share of the strongest peak's.
        share: f64,
    },
}

/// An edge found on a normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Its offset along the normal from the normal's origin, pixels (outward positive).
    pub offset: f64,
    /// The gradient's peak, grey levels in light per pixel, signed along the normal.
    pub strength: f64,
    /// The blur of the edge: the width σ of a Gaussian with the same step and peak, pixels.
    pub sigma: f64,
}

/// The samples along one normal, reused between normals.
#[derive(Debug, Default, Clone)]
pub struct Profile {
    values: Vec<f64>,
    gradient: Vec<f64>,
}

impl Profile {
    /// Sample `light` along `direction` (unit) from `origin − band` to `origin + band` in
    /// steps of `step`, each sample point mapped by `to_image` (ideal → observed pixels;
    /// `None`: the identity, no lens distortion). `false` when a sample falls outside the
    /// image (the normal is not used).
    pub fn sample(
        &mut self,
        light: &LinearLight,
        origin: Point2<f64>,
        direction: Vector2<f64>,
        band: f64,
        step: f64,
        to_image: Option<&dyn Fn(Point2<f64>) -> Point2<f64>>,
    ) -> bool {
        let n = round_index(2.0 * band / step);
        self.values.clear();
        match to_image {
            Some(map) => {
                for i in 0..=n {
                    let p = map(origin + direction * (-band + i as f64 * step));
                    match light.sample(p.x, p.y) {
                        Some(v) => self.values.push(v),
                        None => return false,
                    }
                }
            }
            None => {
                // A straight segment: inside when both its ends are.
                let first = origin - direction * band;
                let last = origin + direction * (-band + n as f64 * step);
                if !light.contains(first.x, first.y) || !light.contains(last.x, last.y) {
                    return false;
                }
                self.values.resize(n + 1, 0.0);
                light.sample_segment(first, direction * step, &mut self.values);
            }
        }
        // Central differences, grey levels per pixel. Dividing by a power of two is
        // multiplying by its inverse, exactly.
        let twice = 2.0 * step;
        let inverse = 1.0 / twice;
        let differences = self.values.windows(3).map(|v| v[2] - v[0]);
        self.gradient.clear();
        self.gradient.push(0.0);
        if is_power_of_two(twice) && is_power_of_two(inverse) {
            self.gradient.extend(differences.map(|d| d * inverse));
        } else {
            self.gradient.extend(differences.map(|d| d / twice));
        }
        self.gradient.push(0.0);
        true
    }

    /// The edge of `sign` (+1: brighter outward, −1: darker outward) of the sampled
    /// profile ([`Profile::sample`], with its `band` and `step`): the centroid of the
    /// gradient over ±2σ about the peak of that sign that `pick` chooses within `search`
    /// of the middle (the rest of the band is the blurred edge's tails), bounded by the
    /// valleys to the next edges. `None` when the strongest peak is below `min_gradient`
    /// or the chosen one at the band's end (the edge may lie beyond).
    ///
    /// ```
    /// use drogue_contour::{LinearLight, Pick, profile::Profile};
    /// use drogue_geometry::nalgebra::{Point2, Vector2};
    /// // A vertical edge at x = 10.3: dark left, bright right, a 1-pixel ramp.
    /// let img = image::GrayImage::from_fn(20, 5, |x, _| {
    ///     image::Luma([(20.0 + 200.0 * (x as f64 - 10.3 + 0.5).clamp(0.0, 1.0)) as u8])
    /// });
    /// let light = LinearLight::new(&img, 1.0);
    /// let mut p = Profile::default();
    /// assert!(p.sample(&light, Point2::new(9.0, 2.0), Vector2::new(1.0, 0.0), 4.0, 0.5, None));
    /// let e = p.edge(1.0, 4.0, 3.0, 0.5, 3.0, Pick::Strongest).unwrap();
    /// assert!((9.0 + e.offset - 10.3).abs() < 0.05, "{e:?}");
    /// assert!(p.edge(-1.0, 4.0, 3.0, 0.5, 3.0, Pick::Strongest).is_none()); // no darkening step
    /// ```
    pub fn edge(
        &self,
        sign: f64,
        band: f64,
        search: f64,
        step: f64,
        min_gradient: f64,
        pick: Pick,
    ) -> Option<Edge> {
        let range = self.search_range(search, step)?;
        let strongest = strongest(&self.gradient, range, sign);
        self.edge_at(sign, band, step, min_gradient, pick, range, strongest)
    }

    /// [`Profile::edge`] of both signs, +1 then −1, in fewer passes over the profile.
    pub(crate) fn edges(
        &self,
        band: f64,
        search: f64,
        step: f64,
        min_gradient: f64,
        pick: Pick,
    ) -> (Option<Edge>, Option<Edge>) {
        let Some(range) = self.search_range(search, step) else {
            return (None, None);
        };
        let (brighter, darker) = strongest_both(&self.gradient, range);
        (
            self.edge_at(1.0, band, step, min_gradient, pick, range, brighter),
            self.edge_at(-1.0, band, step, min_gradient, pick, range, darker),
        )
    }

    /// The indices searched for the peak (within `search` of the middle, inside the
    /// profile's ends), `None` for a profile too short.
    fn search_range(&self, search: f64, step: f64) -> Option<SearchRange> {
        let n = self.gradient.len();
        if n < 5 {
            return None;
        }
        let middle = (n - 1) / 2;
        let reach = round_index(search / step).min(middle - 1);
        Some(SearchRange { middle, reach })
    }

    /// [`Profile::edge`] given its search range and the strongest peak of `sign` in it.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn edge_at(
        &self,
        sign: f64,
        band: f64,
        step: f64,
        min_gradient: f64,
        pick: Pick,
        range: SearchRange,
        (strongest_at, strongest): (usize, f64),
    ) -> Option<Edge> {
        let g = self.gradient.as_slice();
        let n = g.len();
        let SearchRange { middle, reach } = range;
        // A local peak of at least `share` of the strongest.
        let peak = |share: f64| {
            move |&i: &usize| {
                let v = sign * g[i];
                v >= share * strongest && v >= sign * g[i - 1] && v >= sign * g[i + 1]
            }
        };
        let chosen = match pick {
            Pick::Strongest => None,
            Pick::Outermost { share } => (middle - reach..=middle + reach).rev().find(peak(share)),
            // The nearest the middle; of two as near, the inner.
            Pick::Nearest { share } => {
                let is_peak = peak(share);
                (0..=reach).find_map(|d| [middle - d, middle + d].into_iter().find(&is_peak))
            }
        };
        let (peak_at, peak) = chosen.map_or((strongest_at, strongest), |i| (i, sign * g[i]));
        // A peak at the search's end may be the flank of a stronger edge beyond it.
        let beyond = |i: usize| i > 0 && i < n - 1 && sign * g[i] > peak;
        if !(peak >= min_gradient)
            || peak_at <= 1
            || peak_at >= n - 2
            || beyond(peak_at - 1)
            || beyond(peak_at + 1)
        {
            return None;
        }
        // How far the edge's gradient may reach on each side: to the band's end, or to a
        // valley after which it rises again by a tenth of the peak (the next edge). Flat
        // stretches do not end it: in coarse grey levels the tails are runs of zeros and
        // single steps.
        let rise = 0.1 * peak;
        let walk = |mut i: usize, forward: bool| {
            let mut lowest = (peak, i);
            loop {
                let next = if forward { i + 1 } else { i - 1 };
                if next == 0 || next >= n - 1 {
                    break;
                }
                let v = sign * g[next];
                if v > lowest.0 + rise {
                    i = lowest.1;
                    break;
                }
                if v < lowest.0 {
                    lowest = (v, next);
                }
                i = next;
            }
            i
        };
        let (lo, hi) = (walk(peak_at, false), walk(peak_at, true));
        // The step across the gradient's run above a twentieth of the peak.
        let above = |i: usize| sign * g[i] > 0.05 * peak;
        let mut run_lo = peak_at;
        while run_lo > lo && above(run_lo - 1) {
            run_lo -= 1;
        }
        let mut run_hi = peak_at;
        while run_hi < hi && above(run_hi + 1) {
            run_hi += 1;
        }
        let step_height: f64 = g[run_lo..=run_hi].iter().map(|v| sign * v).sum::<f64>() * step;
        // The blur: a Gaussian's σ with the same step and peak.
        let sigma = step_height / (peak * (2.0 * std::f64::consts::PI).sqrt());
        // The centroid over a window of ±2σ about the centre, found again about the last
        // centroid: cut where the gradient ends instead, the tails would be cut unevenly
        // (grey levels are coarser on the bright side of an edge).
        let half = ceil_index((2.0 * sigma).max(1.5) / step);
        let mut centre = peak_at as f64;
        let mut last = None;
        for _ in 0..2 {
            let c = round_index(centre);
            if last == Some(c) {
                // The same window: the same centroid.
                break;
            }
            last = Some(c);
            let from = c.saturating_sub(half).max(lo);
            let to = c.saturating_add(half).min(hi);
            let (mut weight, mut moment) = (0.0, 0.0);
            if from <= to {
                for (i, gi) in (from..).zip(&g[from..=to]) {
                    let w = sign * gi;
                    weight += w;
                    moment += w * i as f64;
                }
            }
            if !(weight > 0.0) {
                return None;
            }
            centre = moment / weight;
        }
        let index = centre;
        Some(Edge {
            offset: -band + index * step,
            strength: sign * peak,
            sigma,
        })
    }
}

/// The indices of a profile searched for an edge's peak: `middle ± reach`.
#[derive(Debug, Clone, Copy)]
struct SearchRange {
    middle: usize,
    reach: usize,
}

/// The strongest of `sign · g` over `range` (the last of equals) and where.
fn strongest(g: &[f64], range: SearchRange, sign: f64) -> (usize, f64) {
    let from = range.middle - range.reach;
    let mut best = (from, sign * g[from]);
    for (i, v) in (from..).zip(&g[from..=range.middle + range.reach]) {
        let v = sign * v;
        if v.total_cmp(&best.1).is_ge() {
            best = (i, v);
        }
    }
    best
}

/// [`strongest`] of both signs, +1 then −1, in one pass.
fn strongest_both(g: &[f64], range: SearchRange) -> ((usize, f64), (usize, f64)) {
    let from = range.middle - range.reach;
    let mut up = (from, g[from]);
    let mut down = (from, -g[from]);
    for (i, &v) in (from..).zip(&g[from..=range.middle + range.reach]) {
        if v.total_cmp(&up.1).is_ge() {
            up = (i, v);
        }
        if (-v).total_cmp(&down.1).is_ge() {
            down = (i, -v);
        }
    }
    (up, down)
}
