//! Linear RGB radiance, the renderer's working colour.

use std::ops::{Add, AddAssign, Mul};

use serde::{Deserialize, Serialize};

/// A linear RGB triple (not gamma-encoded).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Rgb(pub [f32; 3]);

impl Rgb {
    /// Black.
    pub const BLACK: Rgb = Rgb([0.0; 3]);

    /// A grey of the given level.
    ///
    /// ```
    /// assert_eq!(drogue_synth::Rgb::grey(0.5).0, [0.5; 3]);
    /// ```
    pub const fn grey(v: f32) -> Self {
        Rgb([v, v, v])
    }

    /// Rec. 601 luma of the linear values.
    ///
    /// ```
    /// assert!((drogue_synth::Rgb::grey(0.3).luma() - 0.3).abs() < 1e-6);
    /// ```
    pub fn luma(&self) -> f32 {
        0.299 * self.0[0] + 0.587 * self.0[1] + 0.114 * self.0[2]
    }

    /// Linear interpolation towards `other` by `t` in [0, 1].
    ///
    /// ```
    /// use drogue_synth::Rgb;
    /// assert_eq!(Rgb::grey(0.0).lerp(Rgb::grey(1.0), 0.25), Rgb::grey(0.25));
    /// ```
    pub fn lerp(self, other: Rgb, t: f32) -> Rgb {
        let [a, b, c] = self.0;
        let [x, y, z] = other.0;
        Rgb([a + (x - a) * t, b + (y - b) * t, c + (z - c) * t])
    }

    /// Component-wise product.
    ///
    /// ```
    /// use drogue_synth::Rgb;
    /// assert_eq!(Rgb([1.0, 0.5, 0.0]).tint(Rgb::grey(0.5)), Rgb([0.5, 0.25, 0.0]));
    /// ```
    pub fn tint(self, other: Rgb) -> Rgb {
        Rgb([
            self.0[0] * other.0[0],
            self.0[1] * other.0[1],
            self.0[2] * other.0[2],
        ])
    }
}

impl Add for Rgb {
    type Output = Rgb;
    fn add(self, o: Rgb) -> Rgb {
        Rgb([self.0[0] + o.0[0], self.0[1] + o.0[1], self.0[2] + o.0[2]])
    }
}

impl AddAssign for Rgb {
    fn add_assign(&mut self, o: Rgb) {
        *self = *self + o;
    }
}

impl Mul<f32> for Rgb {
    type Output = Rgb;
    fn mul(self, k: f32) -> Rgb {
        Rgb([self.0[0] * k, self.0[1] * k, self.0[2] * k])
    }
}
