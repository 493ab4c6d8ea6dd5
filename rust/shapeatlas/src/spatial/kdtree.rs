//! A static k-d tree over 3D points, for nearest-neighbour queries (ICP onto point clouds,
//! the symmetric term of non-rigid ICP).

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
