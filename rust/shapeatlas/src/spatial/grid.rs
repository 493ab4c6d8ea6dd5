//! A uniform grid over points in 1 to 3 dimensions, for fixed-radius neighbour queries
//! (compactly supported kernels).

use std::collections::HashMap;

/// Points bucketed into cubic cells of side `cell`.
#[derive(Debug, Clone)]
pub(crate) struct UniformGrid {
    dim: usize,
    cell: f64,
    /// point indices sorted by cell
    order: Vec<u32>,
    /// cell key → range in `order`
    cells: HashMap<[i64; 3], (u32, u32)>,
}

impl UniformGrid {
    /// Buckets `points (n, dim)` row-major, `1 ≤ dim ≤ 3`, into cells of side `cell > 0`.
    pub(crate) fn new(points: &[f64], dim: usize, cell: f64) -> Self {
        assert!((1..=3).contains(&dim) && cell > 0.0);
        let n = points.len() / dim;
        let mut keyed: Vec<([i64; 3], u32)> = (0..n)
            .map(|i| {
                (
                    Self::key_of(&points[i * dim..(i + 1) * dim], cell),
                    i as u32,
                )
            })
            .collect();
        keyed.sort_unstable();
        let mut cells = HashMap::with_capacity(n / 2 + 1);
        let mut start = 0usize;
        while start < keyed.len() {
            let k = keyed[start].0;
            let mut end = start + 1;
            while end < keyed.len() && keyed[end].0 == k {
                end += 1;
            }
            cells.insert(k, (start as u32, end as u32));
            start = end;
        }
        Self {
            dim,
            cell,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            cells,
        }
    }

    fn key_of(p: &[f64], cell: f64) -> [i64; 3] {
        let mut k = [0i64; 3];
        for (d, v) in p.iter().enumerate() {
            k[d] = (v / cell).floor() as i64;
        }
        k
    }

    /// Calls `f(j)` for every point `j` in the cells that overlap the ball of radius
    /// `cell` around `p` (a superset of the neighbours within `cell`).
    #[inline]
    pub(crate) fn for_each_candidate(&self, p: &[f64], mut f: impl FnMut(usize)) {
        let k = Self::key_of(p, self.cell);
        let r = |d: usize| if d < self.dim { -1i64..=1 } else { 0i64..=0 };
        for a in r(0) {
            for b in r(1) {
                for c in r(2) {
                    let key = [k[0] + a, k[1] + b, k[2] + c];
                    if let Some(&(s, e)) = self.cells.get(&key) {
                        for &j in &self.order[s as usize..e as usize] {
                            f(j as usize);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_finds_all_neighbours() {
        let mut pts = Vec::new();
        for i in 0..200 {
            let t = i as f64 * 0.37;
            pts.extend_from_slice(&[t.sin() * 3.0, (t * 1.3).cos() * 2.0, (t * 0.7).sin()]);
        }
        let g = UniformGrid::new(&pts, 3, 0.5);
        for i in 0..200 {
            let p = &pts[i * 3..i * 3 + 3];
            let mut cand = Vec::new();
            g.for_each_candidate(p, |j| cand.push(j));
            for j in 0..200 {
                let q = &pts[j * 3..j * 3 + 3];
                let d: f64 = (0..3).map(|d| (p[d] - q[d]).powi(2)).sum::<f64>().sqrt();
                if d < 0.5 {
                    assert!(cand.contains(&j));
                }
            }
        }
    }
}
