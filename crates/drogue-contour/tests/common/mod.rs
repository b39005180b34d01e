//! Images of known sub-pixel geometry: discs and rings rendered in light with area
//! coverage (supersampled), a Gaussian blur, then gamma-encoded, as a camera would.

#![allow(dead_code)]

/// A scene of nested discs: each `(radius, light)` drawn over the ones before it (the
/// first, largest, over `background`), all centred at `centre`.
pub struct Discs {
    pub width: u32,
    pub height: u32,
    pub centre: (f64, f64),
    pub background: f64,
    pub discs: Vec<(f64, f64)>,
    /// Gaussian blur σ, pixels (0: none).
    pub blur: f64,
    pub gamma: f64,
    /// Extra shapes drawn last: axis-aligned bars `(x0, y0, x1, y1, light)`.
    pub bars: Vec<(f64, f64, f64, f64, f64)>,
}

impl Discs {
    fn light_at(&self, x: f64, y: f64) -> f64 {
        for &(x0, y0, x1, y1, v) in &self.bars {
            if x >= x0 && x < x1 && y >= y0 && y < y1 {
                return v;
            }
        }
        let r = (x - self.centre.0).hypot(y - self.centre.1);
        let mut v = self.background;
        for &(radius, light) in &self.discs {
            if r < radius {
                v = light;
            }
        }
        v
    }

    /// The grey image.
    pub fn render(&self) -> image::GrayImage {
        let (w, h) = (self.width as usize, self.height as usize);
        let ss = 8;
        let mut light = vec![0.0f64; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0;
                for j in 0..ss {
                    for i in 0..ss {
                        let px = x as f64 - 0.5 + (i as f64 + 0.5) / ss as f64;
                        let py = y as f64 - 0.5 + (j as f64 + 0.5) / ss as f64;
                        sum += self.light_at(px, py);
                    }
                }
                light[y * w + x] = sum / (ss * ss) as f64;
            }
        }
        if self.blur > 0.0 {
            let radius = (4.0 * self.blur).ceil() as isize;
            let kernel: Vec<f64> = (-radius..=radius)
                .map(|k| (-(k as f64).powi(2) / (2.0 * self.blur * self.blur)).exp())
                .collect();
            let total: f64 = kernel.iter().sum();
            let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
            let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
            let mut tmp = vec![0.0f64; w * h];
            for y in 0..h {
                for x in 0..w {
                    tmp[y * w + x] = kernel
                        .iter()
                        .enumerate()
                        .map(|(k, c)| c * light[y * w + clamp(x as isize + k as isize - radius, w)])
                        .sum();
                }
            }
            for y in 0..h {
                for x in 0..w {
                    light[y * w + x] = kernel
                        .iter()
                        .enumerate()
                        .map(|(k, c)| c * tmp[clamp(y as isize + k as isize - radius, h) * w + x])
                        .sum();
                }
            }
        }
        image::GrayImage::from_fn(self.width, self.height, |x, y| {
            let v = light[y as usize * w + x as usize].clamp(0.0, 255.0);
            image::Luma([(255.0 * (v / 255.0).powf(1.0 / self.gamma)).round() as u8])
        })
    }
}
