//! A static k-d tree over 3D points, for nearest-neighbour queries (ICP onto point clouds,
//! the symmetric term of non-rigid ICP).

/// A static k-d tree over 3D points, for nearest-neighbour queries.
///
/// The tree is balanced (median splits along the widest axis) and its leaves hold their
/// points contiguously, so a query scans memory in order; queries that come in spatial order
/// (the vertices of a mesh, the points of a scan) can pass the previous answer as a hint
/// ([`KdTree::nearest_from`]), which bounds the search from the start.
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<[f64; 3]>,
    /// the points in leaf order
    sorted: Vec<[f64; 3]>,
    /// `order[j]`: the index in `points` of `sorted[j]`
    order: Vec<u32>,
    nodes: Vec<KdNode>,
}

#[derive(Debug, Clone, Copy)]
struct KdNode {
    /// range in `sorted`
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

/// Subtrees at least this large are built in parallel.
const PARALLEL_BUILD: usize = 2048;

/// The traversal stack of a query: a balanced tree over `u32` indices is < 64 levels deep.
const STACK: usize = 64;

impl KdTree {
    /// Builds the tree over `points`.
    pub fn new(points: Vec<[f64; 3]>) -> Self {
        let mut items: Vec<([f64; 3], u32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (*p, i as u32))
            .collect();
        let mut nodes = Vec::with_capacity(2 * points.len() / LEAF + 1);
        if !items.is_empty() {
            Self::build(&mut items, 0, &mut nodes);
        }
        let (sorted, order) = items.into_iter().unzip();
        Self {
            points,
            sorted,
            order,
            nodes,
        }
    }

    /// Builds the subtree over `items` (which start at `offset` in leaf order) and appends
    /// its nodes, root first, to `nodes`; returns the root's index.
    fn build(items: &mut [([f64; 3], u32)], offset: usize, nodes: &mut Vec<KdNode>) -> u32 {
        let id = nodes.len() as u32;
        let n = items.len();
        nodes.push(KdNode {
            start: offset as u32,
            end: (offset + n) as u32,
            axis: 3,
            split: 0.0,
            left: 0,
            right: 0,
        });
        if n <= LEAF {
            return id;
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (p, _) in items.iter() {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        if hi[axis] - lo[axis] <= 0.0 {
            return id; // all points equal: a leaf
        }
        let mid = n / 2;
        items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
        let split = items[mid].0[axis];
        let (left_items, right_items) = items.split_at_mut(mid);
        let (left, right) = if n >= PARALLEL_BUILD {
            // each half into its own node list, then appended with offset indices
            let (mut a, mut b) = rayon::join(
                || {
                    let mut v = Vec::new();
                    Self::build(left_items, offset, &mut v);
                    v
                },
                || {
                    let mut v = Vec::new();
                    Self::build(right_items, offset + mid, &mut v);
                    v
                },
            );
            let base_a = nodes.len() as u32;
            let base_b = base_a + a.len() as u32;
            for (v, base) in [(&mut a, base_a), (&mut b, base_b)] {
                for nd in v.iter_mut() {
                    if nd.axis != 3 {
                        nd.left += base;
                        nd.right += base;
                    }
                }
            }
            nodes.extend(a);
            nodes.extend(b);
            (base_a, base_b)
        } else {
            let left = Self::build(left_items, offset, nodes);
            let right = Self::build(right_items, offset + mid, nodes);
            (left, right)
        };
        let nd = &mut nodes[id as usize];
        nd.axis = axis as u8;
        nd.split = split;
        nd.left = left;
        nd.right = right;
        id
    }

    /// The points.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// Index of and squared distance to the nearest point of `q` (`None` for an empty tree).
    pub fn nearest(&self, q: [f64; 3]) -> Option<(usize, f64)> {
        self.search(q, (usize::MAX, f64::INFINITY))
    }

    /// [`KdTree::nearest`], starting from the bound of the point `hint` (an index into
    /// [`KdTree::points`], e.g. the answer of the previous query of a coherent sequence; out
    /// of range: no hint). The distance is the same (on an exact tie the index may be another
    /// of the tied points); only the work is less when the hint is near.
    pub fn nearest_from(&self, q: [f64; 3], hint: usize) -> Option<(usize, f64)> {
        match self.points.get(hint) {
            Some(p) => self.search(q, (hint, d2(p, &q))),
            None => self.nearest(q),
        }
    }

    fn search(&self, q: [f64; 3], mut best: (usize, f64)) -> Option<(usize, f64)> {
        if self.nodes.is_empty() {
            return None;
        }
        // depth first, nearer child first; a farther child is kept only while the slab
        // between it and the query is nearer than the best so far
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut top = 0;
        let (mut id, mut dmin) = (0u32, 0.0f64);
        loop {
            let n = &self.nodes[id as usize];
            if n.axis != 3 {
                let diff = q[n.axis as usize] - n.split;
                let (near, far) = if diff < 0.0 {
                    (n.left, n.right)
                } else {
                    (n.right, n.left)
                };
                let slab = dmin.max(diff * diff);
                if slab < best.1 {
                    stack[top] = (far, slab);
                    top += 1;
                }
                id = near;
                continue;
            }
            let (s, e) = (n.start as usize, n.end as usize);
            for (j, p) in self.sorted[s..e].iter().enumerate() {
                let d = d2(p, &q);
                if d < best.1 {
                    best = (self.order[s + j] as usize, d);
                }
            }
            // the next subtree that may hold a nearer point
            loop {
                if top == 0 {
                    // no finite distance (coordinates near f64::MAX): the first point
                    return Some(if best.0 == usize::MAX {
                        (0, d2(&self.points[0], &q))
                    } else {
                        best
                    });
                }
                top -= 1;
                (id, dmin) = stack[top];
                if dmin < best.1 {
                    break;
                }
            }
        }
    }

    /// [`KdTree::nearest`] of every query, in parallel over chunks of consecutive queries,
    /// each search bounded by the previous query's answer (queries in spatial order, such as
    /// a mesh's or a scan's vertices, then search little). `None` for an empty tree.
    pub fn nearest_each(&self, queries: &[[f64; 3]]) -> Vec<Option<(usize, f64)>> {
        use rayon::prelude::*;
        queries
            .par_chunks(256)
            .flat_map_iter(|chunk| {
                let mut hint = usize::MAX;
                chunk.iter().map(move |q| {
                    let r = self.nearest_from(*q, hint);
                    hint = r.map_or(usize::MAX, |(v, _)| v);
                    r
                })
            })
            .collect()
    }

    /// The `k` nearest points of `q`, closest first, as `(index, squared distance)`.
    pub fn k_nearest(&self, q: [f64; 3], k: usize) -> Vec<(usize, f64)> {
        let mut best: Vec<(usize, f64)> = Vec::with_capacity(k + 1);
        if self.nodes.is_empty() || k == 0 {
            return best;
        }
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let (id, dmin) = stack[top];
            if best.len() == k && dmin >= best[k - 1].1 {
                continue;
            }
            let n = self.nodes[id as usize];
            if n.axis == 3 {
                let (s, e) = (n.start as usize, n.end as usize);
                for (j, p) in self.sorted[s..e].iter().enumerate() {
                    let d = d2(p, &q);
                    if best.len() < k || d < best[k - 1].1 {
                        let pos = best.partition_point(|b| b.1 <= d);
                        best.insert(pos, (self.order[s + j] as usize, d));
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
            stack[top] = (far, dmin.max(diff * diff));
            stack[top + 1] = (near, dmin);
            top += 2;
        }
        best
    }
}

/// Squared distance.
#[inline]
fn d2(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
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
        assert!(KdTree::new(vec![]).nearest_from([0.0; 3], 0).is_none());
        let same = KdTree::new(vec![[1.0; 3]; 100]);
        assert_eq!(same.nearest([0.0; 3]).unwrap().1, 3.0);
    }

    #[test]
    fn parallel_build_and_hinted_queries_equal_brute_force() {
        let mut rng = Rng::new(9);
        // large enough for the parallel build, with duplicated points
        let mut pts: Vec<[f64; 3]> = (0..20_000)
            .map(|_| [rng.normal() * 5.0, rng.normal(), rng.normal() * 2.0])
            .collect();
        pts.extend_from_within(..500);
        let t = KdTree::new(pts.clone());
        assert_eq!(t.points(), &pts[..]);
        let mut hint = 0;
        for i in 0..400 {
            let q = [rng.normal() * 5.0, rng.normal(), rng.normal() * 2.0];
            let d2 = |p: &[f64; 3]| (0..3).map(|d| (p[d] - q[d]).powi(2)).sum::<f64>();
            let bd = pts.iter().map(d2).fold(f64::INFINITY, f64::min);
            let (j, d) = t.nearest(q).unwrap();
            assert_eq!(d, bd);
            assert_eq!(d2(&pts[j]), bd);
            // a near hint, a far one, and none
            for h in [hint, (i * 7919) % pts.len(), usize::MAX] {
                let (jh, dh) = t.nearest_from(q, h).unwrap();
                assert_eq!(dh, bd);
                assert_eq!(d2(&pts[jh]), bd);
            }
            hint = j;
        }
        let qs: Vec<[f64; 3]> = (0..1000)
            .map(|_| [rng.normal() * 5.0, rng.normal(), rng.normal() * 2.0])
            .collect();
        let each = t.nearest_each(&qs);
        for (q, r) in qs.iter().zip(&each) {
            assert_eq!(r.unwrap().1, t.nearest(*q).unwrap().1);
        }
        assert!(KdTree::new(vec![]).nearest_each(&qs)[0].is_none());
    }
}
