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

/// Farthest-point sampling: `k` indices into `points (n, dim)` row-major, starting from the
/// point farthest from the centroid, each next point the one farthest from those chosen.
pub fn farthest_point_sampling(points: &[f64], dim: usize, k: usize) -> Vec<usize> {
    use rayon::prelude::*;
    let n = points.len().checked_div(dim).unwrap_or(0);
    let k = k.min(n);
    if k == 0 {
        return Vec::new();
    }
    let mut centroid = vec![0.0; dim];
    for i in 0..n {
        for d in 0..dim {
            centroid[d] += points[i * dim + d] / n as f64;
        }
    }
    let d2 = |i: usize, c: &[f64]| -> f64 {
        (0..dim)
            .map(|d| {
                let t = points[i * dim + d] - c[d];
                t * t
            })
            .sum()
    };
    let first = (0..n)
        .max_by(|&a, &b| {
            d2(a, &centroid)
                .total_cmp(&d2(b, &centroid))
                .then(b.cmp(&a))
        })
        .unwrap_or(0);
    let mut chosen = vec![first];
    let mut dist: Vec<f64> = vec![f64::INFINITY; n];
    let mut last = first;
    while chosen.len() < k {
        let c: Vec<f64> = points[last * dim..(last + 1) * dim].to_vec();
        let (best, _) = dist
            .par_iter_mut()
            .enumerate()
            .map(|(i, di)| {
                let v = d2(i, &c);
                if v < *di {
                    *di = v;
                }
                (i, *di)
            })
            .reduce(
                || (usize::MAX, f64::NEG_INFINITY),
                |a, b| {
                    if b.1 > a.1 || (b.1 == a.1 && b.0 < a.0) {
                        b
                    } else {
                        a
                    }
                },
            );
        chosen.push(best);
        last = best;
    }
    chosen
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

    #[test]
    fn fps_spreads_points() {
        let pts: Vec<f64> = (0..100).map(|i| i as f64).collect();
        let idx = farthest_point_sampling(&pts, 1, 3);
        let mut v: Vec<usize> = idx.clone();
        v.sort();
        assert_eq!(v, vec![0, 49, 99]);
    }
}

/// A static k-d tree over 3D points, for nearest-neighbour queries.
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<[f64; 3]>,
    /// permutation of point indices; leaves are contiguous ranges
    order: Vec<u32>,
    nodes: Vec<KdNode>,
}

#[derive(Debug, Clone, Copy)]
struct KdNode {
    /// range in `order`
    start: u32,
    end: u32,
    /// split axis (3 = leaf) and value
    axis: u8,
    split: f64,
    /// children (indices into `nodes`)
    left: u32,
    right: u32,
}

const LEAF: usize = 12;

impl KdTree {
    /// Builds the tree over `points`.
    pub fn new(points: Vec<[f64; 3]>) -> Self {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * points.len() / LEAF + 1);
        if !points.is_empty() {
            Self::build(&points, &mut order, 0, points.len(), &mut nodes);
        }
        Self {
            points,
            order,
            nodes,
        }
    }

    fn build(
        pts: &[[f64; 3]],
        order: &mut [u32],
        start: usize,
        end: usize,
        nodes: &mut Vec<KdNode>,
    ) -> u32 {
        let id = nodes.len() as u32;
        nodes.push(KdNode {
            start: start as u32,
            end: end as u32,
            axis: 3,
            split: 0.0,
            left: 0,
            right: 0,
        });
        if end - start <= LEAF {
            return id;
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &i in &order[start..end] {
            for d in 0..3 {
                lo[d] = lo[d].min(pts[i as usize][d]);
                hi[d] = hi[d].max(pts[i as usize][d]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        if hi[axis] - lo[axis] <= 0.0 {
            return id; // all points equal: a leaf
        }
        let mid = (start + end) / 2;
        order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            pts[a as usize][axis].total_cmp(&pts[b as usize][axis])
        });
        let split = pts[order[mid] as usize][axis];
        let left = Self::build(pts, order, start, mid, nodes);
        let right = Self::build(pts, order, mid, end, nodes);
        let n = &mut nodes[id as usize];
        n.axis = axis as u8;
        n.split = split;
        n.left = left;
        n.right = right;
        id
    }

    /// The points.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// Index of and squared distance to the nearest point of `q` (`None` for an empty tree).
    pub fn nearest(&self, q: [f64; 3]) -> Option<(usize, f64)> {
        if self.nodes.is_empty() {
            return None;
        }
        let mut best = (usize::MAX, f64::INFINITY);
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        stack.push((0, 0.0));
        while let Some((id, dmin)) = stack.pop() {
            if dmin >= best.1 {
                continue;
            }
            let n = self.nodes[id as usize];
            if n.axis == 3 {
                for &i in &self.order[n.start as usize..n.end as usize] {
                    let p = self.points[i as usize];
                    let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    if d < best.1 {
                        best = (i as usize, d);
                    }
                }
                continue;
            }
            let diff = q[n.axis as usize] - n.split;
            let (near, far) = if diff < 0.0 {
                (n.left, n.right)
            } else {
                (n.right, n.left)
            };
            stack.push((far, dmin.max(diff * diff)));
            stack.push((near, dmin));
        }
        Some(best)
    }

    /// The `k` nearest points of `q`, closest first, as `(index, squared distance)`.
    pub fn k_nearest(&self, q: [f64; 3], k: usize) -> Vec<(usize, f64)> {
        let mut best: Vec<(usize, f64)> = Vec::with_capacity(k + 1);
        if self.nodes.is_empty() || k == 0 {
            return best;
        }
        let mut stack: Vec<(u32, f64)> = vec![(0, 0.0)];
        while let Some((id, dmin)) = stack.pop() {
            if best.len() == k && dmin >= best[k - 1].1 {
                continue;
            }
            let n = self.nodes[id as usize];
            if n.axis == 3 {
                for &i in &self.order[n.start as usize..n.end as usize] {
                    let p = self.points[i as usize];
                    let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    if best.len() < k || d < best[k - 1].1 {
                        let pos = best.partition_point(|b| b.1 <= d);
                        best.insert(pos, (i as usize, d));
                        best.truncate(k);
                    }
                }
                continue;
            }
            let diff = q[n.axis as usize] - n.split;
            let (near, far) = if diff < 0.0 {
                (n.left, n.right)
            } else {
                (n.right, n.left)
            };
            stack.push((far, dmin.max(diff * diff)));
            stack.push((near, dmin));
        }
        best
    }
}

#[cfg(test)]
mod kd_tests {
    use super::*;
    use crate::random::Rng;

    #[test]
    fn nearest_equals_brute_force() {
        let mut rng = Rng::new(5);
        let pts: Vec<[f64; 3]> = (0..2000)
            .map(|_| [rng.normal(), rng.normal(), rng.normal() * 3.0])
            .collect();
        let t = KdTree::new(pts.clone());
        for _ in 0..300 {
            let q = [rng.normal() * 2.0, rng.normal(), rng.normal()];
            let d2 = |p: &[f64; 3]| (0..3).map(|d| (p[d] - q[d]).powi(2)).sum::<f64>();
            let (bi, bd) = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, d2(p)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            let (i, d) = t.nearest(q).unwrap();
            assert_eq!(d, bd);
            assert_eq!(i, bi);
            let knn = t.k_nearest(q, 7);
            let mut all: Vec<f64> = pts.iter().map(d2).collect();
            all.sort_by(|a, b| a.total_cmp(b));
            for (j, (_, d)) in knn.iter().enumerate() {
                assert_eq!(*d, all[j]);
            }
        }
        assert!(KdTree::new(vec![]).nearest([0.0; 3]).is_none());
        let same = KdTree::new(vec![[1.0; 3]; 100]);
        assert_eq!(same.nearest([0.0; 3]).unwrap().1, 3.0);
    }
}
