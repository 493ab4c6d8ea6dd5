//! Normals of a point cloud: the smallest principal direction of each point's neighbours.

use super::KdTree;
use rayon::prelude::*;

type P3 = [f64; 3];

/// Unit normals `(n, 3)` of the points of `tree`, each the eigenvector of the smallest
/// eigenvalue of the covariance of its `k` nearest points (itself included). Their signs are
/// arbitrary (a cloud has no inside): orient them with what is known (a sensor's position).
/// A point whose neighbours are all the same point gets an arbitrary unit vector.
pub fn estimate_normals(tree: &KdTree, k: usize) -> Vec<P3> {
    let pts = tree.points();
    pts.par_iter()
        .map(|p| {
            let nb = tree.k_nearest(*p, k.max(3));
            let mut c = [0.0; 3];
            for (i, _) in &nb {
                for d in 0..3 {
                    c[d] += pts[*i][d] / nb.len() as f64;
                }
            }
            let mut cov = nalgebra::Matrix3::<f64>::zeros();
            for (i, _) in &nb {
                let q = pts[*i];
                let v = nalgebra::Vector3::new(q[0] - c[0], q[1] - c[1], q[2] - c[2]);
                cov += v * v.transpose();
            }
            let e = cov.symmetric_eigen();
            let n = e.eigenvectors.column(e.eigenvalues.imin());
            let len = n.norm();
            if len > 0.0 && len.is_finite() {
                [n[0] / len, n[1] / len, n[2] / len]
            } else {
                [0.0, 0.0, 1.0]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_has_its_normal() {
        let pts: Vec<P3> = (0..100)
            .map(|i| [(i % 10) as f64, (i / 10) as f64, 0.5 * (i % 10) as f64])
            .collect();
        let n = estimate_normals(&KdTree::new(pts), 8);
        let want = [-0.5 / 1.25f64.sqrt(), 0.0, 1.0 / 1.25f64.sqrt()];
        for v in n {
            let dot: f64 = (0..3).map(|d| v[d] * want[d]).sum();
            assert!((dot.abs() - 1.0).abs() < 1e-9, "{v:?}");
        }
    }
}
