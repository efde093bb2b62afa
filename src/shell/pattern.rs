//! The block sparsity pattern of the shell Hessian: one 3×3 block per pair of vertices that share a
//! triangle or a bending stencil. Stored as the upper triangle in compressed sparse columns, with
//! every vertex's three DOFs kept in place (fixed vertices become identity rows), so one pattern and
//! one symbolic factorisation serve every solve on the mesh.

/// Upper-triangular CSC pattern of the 3n × 3n Hessian.
#[derive(Debug, Clone)]
pub struct BlockPattern {
    pub n_vertices: usize,
    /// CSC column pointers (3n + 1).
    pub col_ptr: Vec<usize>,
    /// CSC row indices, sorted within each column.
    pub row_idx: Vec<usize>,
    /// For vertex b, its neighbours a ≤ b in ascending order (b itself last): `lower[lower_ptr[b]..lower_ptr[b+1]]`.
    lower_ptr: Vec<usize>,
    lower: Vec<usize>,
}

impl BlockPattern {
    /// Pattern for the given vertex couplings (each pair in any order; self pairs are implied).
    pub fn new(n_vertices: usize, pairs: impl Iterator<Item = (usize, usize)>) -> Self {
        let mut lists: Vec<Vec<usize>> = (0..n_vertices).map(|b| vec![b]).collect();
        for (a, b) in pairs {
            let (lo, hi) = (a.min(b), a.max(b));
            if lo != hi {
                lists[hi].push(lo);
            }
        }
        let mut lower_ptr = Vec::with_capacity(n_vertices + 1);
        let mut lower = Vec::new();
        lower_ptr.push(0);
        for l in &mut lists {
            l.sort_unstable();
            l.dedup();
            lower.extend_from_slice(l);
            lower_ptr.push(lower.len());
        }
        let mut col_ptr = Vec::with_capacity(3 * n_vertices + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for b in 0..n_vertices {
            let nb = &lower[lower_ptr[b]..lower_ptr[b + 1]];
            for q in 0..3 {
                for &a in nb {
                    let rows = if a == b { q + 1 } else { 3 };
                    for p in 0..rows {
                        row_idx.push(3 * a + p);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        Self {
            n_vertices,
            col_ptr,
            row_idx,
            lower_ptr,
            lower,
        }
    }

    /// Number of stored (upper) entries.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Position of `a` among the lower neighbours of `b` (requires a ≤ b and a coupled to b).
    pub fn block_index(&self, a: usize, b: usize) -> usize {
        let nb = &self.lower[self.lower_ptr[b]..self.lower_ptr[b + 1]];
        nb.binary_search(&a)
            .expect("vertex pair not in the pattern")
    }

    /// Index into the values array of entry (3a + p, 3b + q) with a ≤ b (and p ≤ q when a = b),
    /// where `k = block_index(a, b)`.
    #[inline]
    pub fn slot(&self, b: usize, k: usize, p: usize, q: usize) -> usize {
        self.col_ptr[3 * b + q] + 3 * k + p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_address_the_right_rows() {
        let pat = BlockPattern::new(4, [(0, 1), (1, 2), (3, 0), (2, 1)].into_iter());
        for (a, b) in [(0, 1), (1, 2), (0, 3), (2, 2), (0, 0)] {
            let k = pat.block_index(a, b);
            for q in 0..3 {
                for p in 0..3 {
                    if a == b && p > q {
                        continue;
                    }
                    let s = pat.slot(b, k, p, q);
                    assert_eq!(pat.row_idx[s], 3 * a + p);
                    assert!(s >= pat.col_ptr[3 * b + q] && s < pat.col_ptr[3 * b + q + 1]);
                }
            }
        }
        // Column of a diagonal block ends on the diagonal.
        for c in 0..12 {
            assert_eq!(pat.row_idx[pat.col_ptr[c + 1] - 1], c);
        }
    }
}
