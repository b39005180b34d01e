//! Heat-map peak decoding: the best cell and the local maxima after it.

/// Cells of a `width`-wide logit map to decode, best first: the best cell, then the other
/// cells above all their eight neighbours (a tie goes to the earlier cell) whose logit is
/// at least `min_logit`; at most `max` (at least 1) in all.
pub(crate) fn peak_cells(logits: &[f32], width: usize, max: usize, min_logit: f32) -> Vec<usize> {
    let mut best = 0;
    for (i, &v) in logits.iter().enumerate() {
        if v > logits[best] {
            best = i;
        }
    }
    let mut cells = vec![best];
    if max <= 1 || width == 0 {
        return cells;
    }
    let height = logits.len() / width;
    let is_peak = |i: usize| {
        let (r, c) = (i / width, i % width);
        let rows = r.saturating_sub(1)..(r + 2).min(height);
        rows.flat_map(|rr| (c.saturating_sub(1)..(c + 2).min(width)).map(move |cc| rr * width + cc))
            .all(|j| j == i || logits[j] < logits[i] || (logits[j] == logits[i] && j > i))
    };
    let mut others: Vec<usize> = (0..logits.len())
        .filter(|&i| i != best && logits[i] >= min_logit && is_peak(i))
        .collect();
    others.sort_by(|&a, &b| logits[b].total_cmp(&logits[a]).then(a.cmp(&b)));
    cells.extend(others.into_iter().take(max - 1));
    cells
}
