//! Edge samples along one normal: the grey image in light, sampled bilinearly, and the
//! sub-pixel place of its edge.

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
        let mut table = [0.0f32; 256];
        for (v, t) in table.iter_mut().enumerate() {
            *t = (255.0 * (v as f64 / 255.0).powf(gamma)) as f32;
        }
        Self { image, table }
    }

    /// The image's width and height.
    pub fn size(&self) -> (u32, u32) {
        self.image.dimensions()
    }

    /// Bilinear value in light at `(x, y)` (pixel centres at integers), `None` outside the
    /// image's pixel centres.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        let (w, h) = self.image.dimensions();
        if !(x >= 0.0 && y >= 0.0 && x <= f64::from(w) - 1.0 && y <= f64::from(h) - 1.0) {
            return None;
        }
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

    /// [`LinearLight::sample`] at a point known to be inside the image's pixel centres.
    #[inline]
    fn sample_inside(&self, x: f64, y: f64) -> f64 {
        let (w, h) = self.image.dimensions();
        let (xi, yi) = (x as u32, y as u32);
        let (fx, fy) = ((x - f64::from(xi)) as f32, (y - f64::from(yi)) as f32);
        let raw = self.image.as_raw();
        let i = (yi * w + xi) as usize;
        // At the last column or row the neighbour is the pixel itself (its weight is 0).
        let right = usize::from(xi + 1 < w);
        let down = if yi + 1 < h { w as usize } else { 0 };
        let at = |j: usize| raw.get(j).map_or(0.0, |v| self.table[usize::from(*v)]);
        let (a, b) = (at(i), at(i + right));
        let (c, d) = (at(i + down), at(i + down + right));
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        f64::from(top + (bottom - top) * fy)
    }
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
        let n = (2.0 * band / step).round() as usize;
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
                if light.sample(first.x, first.y).is_none()
                    || light.sample(last.x, last.y).is_none()
                {
                    return false;
                }
                let (dx, dy) = (direction.x * step, direction.y * step);
                for i in 0..=n {
                    let k = i as f64;
                    self.values
                        .push(light.sample_inside(first.x + k * dx, first.y + k * dy));
                }
            }
        }
        // Central differences, grey levels per pixel.
        self.gradient.clear();
        self.gradient.push(0.0);
        for i in 1..n {
            self.gradient
                .push((self.values[i + 1] - self.values[i - 1]) / (2.0 * step));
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
        let g = &self.gradient;
        let n = g.len();
        if n < 5 {
            return None;
        }
        let middle = (n - 1) / 2;
        let reach = ((search / step).round() as usize).min(middle - 1);
        let range = middle - reach..=middle + reach;
        let (strongest_at, strongest) = range
            .clone()
            .map(|i| (i, sign * g[i]))
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        // The local peaks of at least `share` of the strongest.
        let peaks = |share: f64| {
            range
                .clone()
                .map(|i| (i, sign * g[i]))
                .filter(move |&(i, v)| {
                    v >= share * strongest && v >= sign * g[i - 1] && v >= sign * g[i + 1]
                })
        };
        let (peak_at, peak) = match pick {
            Pick::Strongest => None,
            Pick::Outermost { share } => peaks(share).next_back(),
            Pick::Nearest { share } => peaks(share).min_by_key(|&(i, _)| i.abs_diff(middle)),
        }
        .unwrap_or((strongest_at, strongest));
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
        let step_height: f64 = (run_lo..=run_hi).map(|i| sign * g[i]).sum::<f64>() * step;
        // The blur: a Gaussian's σ with the same step and peak.
        let sigma = step_height / (peak * (2.0 * std::f64::consts::PI).sqrt());
        // The centroid over a window of ±2σ about the centre, found again about the last
        // centroid: cut where the gradient ends instead, the tails would be cut unevenly
        // (grey levels are coarser on the bright side of an edge).
        let half = ((2.0 * sigma).max(1.5) / step).ceil() as usize;
        let mut centre = peak_at as f64;
        for _ in 0..2 {
            let c = centre.round() as usize;
            let from = c.saturating_sub(half).max(lo);
            let to = (c + half).min(hi);
            let (mut weight, mut moment) = (0.0, 0.0);
            for (i, gi) in g.iter().enumerate().take(to + 1).skip(from) {
                let w = sign * gi;
                weight += w;
                moment += w * i as f64;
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
