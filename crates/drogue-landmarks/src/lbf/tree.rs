//! One regression tree of a landmark's forest: each node tries fresh random
//! pixel-difference features around the landmark and keeps the one whose threshold best
//! splits the landmark's 2-D residual (OpenCV `FacemarkLBF`'s rule: threshold at a random
//! quantile in [5 %, 95 %] of the node's values, least summed variance of x and y).

use rand::{Rng, RngExt};

use super::{COORDS, SPLIT_VALUES, Similarity, feature};

/// What a stage grows its trees on: every row's crop, current shape, similarity to the
/// mean shape and residual (true − current).
pub(crate) struct Rows<'a> {
    /// `rows × size²` grey values.
    pub(crate) pixels: &'a [f32],
    /// Crop side.
    pub(crate) size: usize,
    /// `rows × 96` current shapes.
    pub(crate) shapes: &'a [f32],
    /// Per row, the map from the mean shape's frame.
    pub(crate) maps: &'a [Similarity],
    /// `rows × 96` residuals.
    pub(crate) residuals: &'a [f32],
}

impl Rows<'_> {
    fn value(&self, row: u32, landmark: usize, offsets: &[f32]) -> f32 {
        let r = row as usize;
        let pixels = &self.pixels[r * self.size * self.size..(r + 1) * self.size * self.size];
        let shape = &self.shapes[r * COORDS..(r + 1) * COORDS];
        let at = (shape[2 * landmark], shape[2 * landmark + 1]);
        feature(pixels, self.size, at, self.maps[r], offsets)
    }

    fn residual(&self, row: u32, landmark: usize) -> (f64, f64) {
        let k = row as usize * COORDS + 2 * landmark;
        (
            f64::from(self.residuals[k]),
            f64::from(self.residuals[k + 1]),
        )
    }
}

/// A point drawn uniformly in the disc of `radius` about the origin.
fn in_disc<R: Rng>(radius: f32, rng: &mut R) -> (f32, f32) {
    let rho = radius * rng.random_range(0.0f32..1.0).sqrt();
    let theta = std::f32::consts::TAU * rng.random_range(0.0f32..1.0);
    (rho * theta.cos(), rho * theta.sin())
}

/// Grow one tree of `depth` splits for `landmark` on the rows of `bag`: the split nodes,
/// breadth-first, each `[offset₁, offset₂, threshold]` (a sample goes right when its
/// feature exceeds the threshold). A node left with fewer than two samples sends all to
/// the left.
pub(crate) fn grow<R: Rng>(
    rows: &Rows<'_>,
    bag: &[u32],
    landmark: usize,
    depth: usize,
    candidates: usize,
    radius: f32,
    rng: &mut R,
) -> Vec<f32> {
    let nodes = (1usize << depth) - 1;
    let mut splits = vec![0.0f32; nodes * SPLIT_VALUES];
    let mut members: Vec<Vec<u32>> = vec![bag.to_vec()];
    // `[candidate][sample]`: computed sample by sample, so that each crop is read once
    // per node while it is in cache (the rows' crops are hundreds of MB).
    let mut values: Vec<f32> = Vec::new();
    let mut order: Vec<f32> = Vec::new();
    let mut drawn: Vec<[f32; 4]> = Vec::with_capacity(candidates);
    for node in 0..nodes {
        let samples = std::mem::take(&mut members[node]);
        let split = &mut splits[node * SPLIT_VALUES..(node + 1) * SPLIT_VALUES];
        let mut best: Option<(f64, [f32; 5])> = None;
        if samples.len() >= 2 {
            drawn.clear();
            for _ in 0..candidates {
                let (ax, ay) = in_disc(radius, rng);
                let (bx, by) = in_disc(radius, rng);
                drawn.push([ax, ay, bx, by]);
            }
            let n = samples.len();
            let residuals: Vec<(f64, f64)> = samples
                .iter()
                .map(|&r| rows.residual(r, landmark))
                .collect();
            values.clear();
            values.resize(candidates * n, 0.0);
            for (i, &r) in samples.iter().enumerate() {
                for (c, offsets) in drawn.iter().enumerate() {
                    values[c * n + i] = rows.value(r, landmark, offsets);
                }
            }
            for (c, offsets) in drawn.iter().enumerate() {
                let values = &values[c * n..(c + 1) * n];
                let quantile = rng.random_range(0.05f64..0.95);
                let k = ((n - 1) as f64 * quantile) as usize;
                order.clear();
                order.extend_from_slice(values);
                let (_, threshold, _) = order.select_nth_unstable_by(k, f32::total_cmp);
                let threshold = *threshold;
                // Least summed squared error = greatest Σ|Σr|²/n over the two sides.
                let (mut left, mut right) = ((0.0f64, 0.0f64, 0usize), (0.0f64, 0.0f64, 0usize));
                for (&(x, y), &v) in residuals.iter().zip(values) {
                    let side = if v > threshold { &mut right } else { &mut left };
                    side.0 += x;
                    side.1 += y;
                    side.2 += 1;
                }
                if left.2 == 0 || right.2 == 0 {
                    continue;
                }
                let gain = (left.0 * left.0 + left.1 * left.1) / left.2 as f64
                    + (right.0 * right.0 + right.1 * right.1) / right.2 as f64;
                if best.is_none_or(|(g, _)| gain > g) {
                    let [ax, ay, bx, by] = *offsets;
                    best = Some((gain, [ax, ay, bx, by, threshold]));
                }
            }
        }
        match best {
            Some((_, s)) => split.copy_from_slice(&s),
            None => split[4] = f32::MAX,
        }
        let (mut left, mut right) = (Vec::new(), Vec::new());
        for &r in &samples {
            if rows.value(r, landmark, &split[..4]) > split[4] {
                right.push(r);
            } else {
                left.push(r);
            }
        }
        members.push(left);
        members.push(right);
    }
    splits
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lbf::leaf_of;
    use rand::SeedableRng;

    #[test]
    fn a_tree_separates_samples_whose_residual_follows_the_image() {
        // Crops dark on the left half or the right half; residual +0.1 or −0.1 in x with it.
        let size = 16;
        let n = 200u32;
        let mut pixels = Vec::new();
        let mut residuals = Vec::new();
        for r in 0..n {
            let bright_left = r % 2 == 0;
            for _j in 0..size {
                for i in 0..size {
                    pixels.push(if (i < size / 2) == bright_left {
                        1.0
                    } else {
                        0.0
                    });
                }
            }
            let mut res = vec![0.0f32; COORDS];
            res[0] = if bright_left { 0.1 } else { -0.1 };
            residuals.extend(res);
        }
        let shapes = vec![0.5f32; n as usize * COORDS];
        let maps = vec![[1.0f32, 0.0]; n as usize];
        let rows = Rows {
            pixels: &pixels,
            size,
            shapes: &shapes,
            maps: &maps,
            residuals: &residuals,
        };
        let bag: Vec<u32> = (0..n).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let tree = grow(&rows, &bag, 0, 1, 50, 0.4, &mut rng);
        let leaf = |r: u32| {
            let p = &pixels[r as usize * size * size..(r as usize + 1) * size * size];
            leaf_of(&tree, 1, p, size, (0.5, 0.5), [1.0, 0.0])
        };
        // Every bright-left crop in one leaf, every bright-right one in the other.
        assert_ne!(leaf(0), leaf(1));
        assert!((0..n).all(|r| leaf(r) == leaf(r % 2)));
    }
}
