//! One-to-one assignment within a gate: the cheapest pairing of rows and columns by distance,
//! pairs farther apart than the gate never made. The tracker's association and the tracking
//! metrics' matching both use it; the solver is `pathfinding`'s Kuhn-Munkres.

use pathfinding::prelude::{kuhn_munkres_min, Matrix};

/// Distances are compared in micrometres: the solver needs an ordered integer cost.
const SCALE: f64 = 1e6;

/// For each of `rows` rows, the column it is paired with: the assignment that pairs as many as
/// it can within `gate` and, among those, minimises the summed `distance(row, column)`.
pub fn assign_within(rows: usize, columns: usize, gate: f64, distance: impl Fn(usize, usize) -> f64) -> Vec<Option<usize>> {
    if rows == 0 || columns == 0 {
        return vec![None; rows];
    }
    // A square matrix: pairs outside the gate, and the padding, cost more than any number of
    // pairs inside it, so the solver uses them only where nothing within the gate is left.
    let n = rows.max(columns);
    let outside = (gate * SCALE) as i64 * (n as i64 + 1);
    let mut costs = Matrix::new(n, n, outside);
    for i in 0..rows {
        for j in 0..columns {
            let d = distance(i, j);
            if d <= gate {
                costs[(i, j)] = (d * SCALE) as i64;
            }
        }
    }
    let (_, assigned) = kuhn_munkres_min(&costs);
    (0..rows).map(|i| Some(assigned[i]).filter(|&j| j < columns && costs[(i, j)] < outside)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn global_not_greedy_and_gated() {
        let (rows, cols) = ([0.0, 0.5], [0.3, 0.8, 9.0]);
        let d = |i: usize, j: usize| f64::abs(rows[i] - cols[j]);
        // Closest pair first would give row 1 column 0 (0.2) and leave row 0 nothing within 0.6.
        assert_eq!(assign_within(2, 3, 0.6, d), [Some(0), Some(1)]);
        assert_eq!(assign_within(2, 3, 0.1, d), [None, None]);
        assert_eq!(assign_within(2, 0, 0.6, d), [None, None]);
        assert_eq!(assign_within(0, 3, 0.6, d), Vec::<Option<usize>>::new());
    }
}
