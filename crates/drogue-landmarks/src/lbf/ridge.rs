//! The global regression of a stage: ridge regression of the 96 shape residuals on the
//! binary features, `(XᵀX + λN·I) W = XᵀY`, solved exactly by a dense Cholesky
//! factorisation (nalgebra). X is never stored: each row is the list of its columns that
//! are one (one leaf per tree), so XᵀX counts how often two leaves are reached together.

use drogue_geometry::nalgebra::{DMatrix, linalg::Cholesky};
use drogue_nn::{NnError, Result};
use rayon::prelude::*;

use super::COORDS;

/// Solve the ridge regression of `targets` (`rows × 96`) on the binary rows `active`
/// (`rows × per_row` column indices, each row's distinct and below `columns`), penalty
/// `lambda · rows` on the squared weights. Returns `columns × 96` weights, row-major.
pub(crate) fn solve(
    active: &[u32],
    per_row: usize,
    targets: &[f32],
    columns: usize,
    lambda: f64,
) -> Result<Vec<f32>> {
    let rows = active.len() / per_row.max(1);
    if rows == 0 || active.len() != rows * per_row || targets.len() != rows * COORDS {
        return Err(NnError::Shape(format!(
            "ridge: {} feature indices of {per_row} per row and {} targets do not make whole rows",
            active.len(),
            targets.len()
        )));
    }
    // Per thread: co-occurrence counts (col a ≤ row b, column-major) and XᵀY.
    let threads = rayon::current_num_threads().max(1);
    let chunk = rows.div_ceil(threads);
    let parts: Vec<(Vec<u32>, Vec<f64>)> = (0..threads)
        .into_par_iter()
        .map(|t| {
            let mut counts = vec![0u32; columns * columns];
            let mut xty = vec![0.0f64; columns * COORDS];
            for r in (t * chunk)..((t + 1) * chunk).min(rows) {
                let cols = &active[r * per_row..(r + 1) * per_row];
                let y = &targets[r * COORDS..(r + 1) * COORDS];
                for (i, &a) in cols.iter().enumerate() {
                    let a = a as usize;
                    for &b in &cols[i..] {
                        let (lo, hi) = if (b as usize) < a {
                            (b as usize, a)
                        } else {
                            (a, b as usize)
                        };
                        counts[lo * columns + hi] += 1;
                    }
                    for (s, v) in xty[a * COORDS..(a + 1) * COORDS].iter_mut().zip(y) {
                        *s += f64::from(*v);
                    }
                }
            }
            (counts, xty)
        })
        .collect();
    let mut counts = vec![0u64; columns * columns];
    let mut xty = vec![0.0f64; columns * COORDS];
    for (c, y) in &parts {
        for (s, v) in counts.iter_mut().zip(c) {
            *s += u64::from(*v);
        }
        for (s, v) in xty.iter_mut().zip(y) {
            *s += v;
        }
    }
    drop(parts);
    let penalty = lambda * rows as f64;
    let gram = DMatrix::from_fn(columns, columns, |r, c| {
        let (lo, hi) = if r < c { (r, c) } else { (c, r) };
        counts[lo * columns + hi] as f64 + if r == c { penalty } else { 0.0 }
    });
    drop(counts);
    let rhs = DMatrix::from_fn(columns, COORDS, |r, c| xty[r * COORDS + c]);
    let factor = Cholesky::new(gram).ok_or_else(|| {
        NnError::Config(format!(
            "ridge: the normal equations are not positive definite (λ = {lambda})"
        ))
    })?;
    let w = factor.solve(&rhs);
    let mut out = vec![0.0f32; columns * COORDS];
    for r in 0..columns {
        for c in 0..COORDS {
            out[r * COORDS + c] = w[(r, c)] as f32;
        }
    }
    if out.iter().any(|v| !v.is_finite()) {
        return Err(NnError::Config(
            "ridge: the solution is not finite (raise `ridge`)".into(),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_solution_matches_the_closed_form_on_a_small_problem() {
        // 3 columns, one active per row (one tree of three leaves): the ridge solution of
        // a one-hot design is per column Σy / (count + λN).
        let active = [0u32, 1, 1, 2, 2, 2];
        let mut targets = vec![0.0f32; 6 * COORDS];
        for (r, v) in [1.0f32, 2.0, 4.0, 3.0, 3.0, 6.0].iter().enumerate() {
            targets[r * COORDS] = *v;
            targets[r * COORDS + 1] = -v;
        }
        let lambda = 0.5;
        let w = solve(&active, 1, &targets, 3, lambda).unwrap();
        let penalty = lambda * 6.0;
        for (col, (sum, count)) in [(1.0, 1.0), (6.0, 2.0), (12.0, 3.0)].iter().enumerate() {
            let expected = sum / (count + penalty);
            assert!((f64::from(w[col * COORDS]) - expected).abs() < 1e-6);
            assert!((f64::from(w[col * COORDS + 1]) + expected).abs() < 1e-6);
        }
    }

    #[test]
    fn two_active_columns_per_row_share_the_fit() {
        // Rows [0, 2] and [1, 2]: check the normal equations hold for the solution.
        let active = [0u32, 2, 1, 2, 0, 2];
        let mut targets = vec![0.0f32; 3 * COORDS];
        targets[0] = 1.0;
        targets[COORDS] = -1.0;
        targets[2 * COORDS] = 2.0;
        let lambda = 0.1;
        let w = solve(&active, 2, &targets, 3, lambda).unwrap();
        let w: Vec<f64> = (0..3).map(|c| f64::from(w[c * COORDS])).collect();
        // XᵀX + λN I with N = 3; Xᵀy.
        let gram = [
            [2.0 + 0.3, 0.0, 2.0],
            [0.0, 1.0 + 0.3, 1.0],
            [2.0, 1.0, 3.0 + 0.3],
        ];
        let xty = [3.0, -1.0, 2.0];
        for r in 0..3 {
            let lhs: f64 = (0..3).map(|c| gram[r][c] * w[c]).sum();
            assert!((lhs - xty[r]).abs() < 1e-5, "row {r}: {lhs} vs {}", xty[r]);
        }
    }

    #[test]
    fn ragged_input_is_refused() {
        assert!(solve(&[0, 1, 2], 2, &[0.0; COORDS], 3, 0.5).is_err());
        assert!(solve(&[], 2, &[], 3, 0.5).is_err());
    }
}
