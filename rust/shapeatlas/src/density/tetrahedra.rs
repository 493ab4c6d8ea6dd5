//! The voxel centres of a grid inside a tetrahedral mesh, with their tetrahedron and
//! barycentric coordinates.

use crate::error::{Error, Result};
use crate::volume::Grid;

/// Voxels of a grid covered by a tetrahedral mesh.
#[derive(Debug, Clone, Default)]
pub struct TetRaster {
    /// Flat C-order indices of the covered voxels, increasing.
    pub voxels: Vec<usize>,
    /// The tetrahedron of each voxel.
    pub tetrahedron: Vec<u32>,
    /// Barycentric coordinates of each voxel centre in its tetrahedron (sum 1).
    pub barycentric: Vec<[f64; 4]>,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn det(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
}

/// The voxel centres of `grid` inside the tetrahedra `tets (T, 4)` over `nodes (N, 3)`
/// (world coordinates); a centre on a face shared by two tetrahedra belongs to the first.
/// With `skip_degenerate`, tetrahedra of zero volume cover nothing (a mesh carried onto
/// another shape can flatten some); otherwise they are an error.
///
/// # Errors
/// [`Error::NonFinite`] for non-finite nodes; [`Error::InvalidArgument`] for an index out of
/// range or, unless `skip_degenerate`, a tetrahedron of zero volume (relative to the mesh's
/// extent).
pub fn rasterize_tetrahedra(
    nodes: &[[f64; 3]],
    tets: &[[u32; 4]],
    grid: &Grid,
    skip_degenerate: bool,
) -> Result<TetRaster> {
    if let Some(row) = nodes.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(Error::NonFinite { name: "nodes", row });
    }
    let n = nodes.len();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in nodes {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let extent = (0..3)
        .map(|d| hi[d] - lo[d])
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    crate::mesh::check_indices(tets, n, "tets", "tetrahedron", "node")?;
    for (t, tet) in tets.iter().enumerate() {
        let [a, b, c, d] = tet.map(|i| nodes[i as usize]);
        let v = det(sub(b, a), sub(c, a), sub(d, a)) / 6.0;
        if !skip_degenerate && !(v.abs() > 1e-12 * extent.powi(3)) {
            return Err(Error::InvalidArgument {
                name: "tets",
                expected: "tetrahedra of non-zero volume".into(),
                got: format!(
                    "tetrahedron {t} (nodes {}, {}, {}, {}) of zero volume",
                    tet[0], tet[1], tet[2], tet[3]
                ),
            });
        }
    }
    let shape = grid.shape();
    let (nx, ny, nz) = (shape[0], shape[1], shape[2]);
    let mut taken = std::collections::HashSet::new();
    let mut hits: Vec<(usize, u32, [f64; 4])> = Vec::new();
    let eps = 1e-10;
    for (t, tet) in tets.iter().enumerate() {
        let p = tet.map(|i| nodes[i as usize]);
        // the tetrahedron's index-space bounding box
        let idx = p.map(|q| grid.world_to_index(q));
        let mut blo = [f64::INFINITY; 3];
        let mut bhi = [f64::NEG_INFINITY; 3];
        for q in &idx {
            for d in 0..3 {
                blo[d] = blo[d].min(q[d]);
                bhi[d] = bhi[d].max(q[d]);
            }
        }
        let range = |d: usize, n: usize| -> Option<(usize, usize)> {
            let a = blo[d].ceil().max(0.0);
            let b = bhi[d].floor().min(n as f64 - 1.0);
            (a <= b).then_some((a as usize, b as usize))
        };
        let (Some(rx), Some(ry), Some(rz)) = (range(0, nx), range(1, ny), range(2, nz)) else {
            continue;
        };
        // barycentric coordinates from index space: λ = M⁻¹ (x − p0)
        let e1 = sub(idx[1], idx[0]);
        let e2 = sub(idx[2], idx[0]);
        let e3 = sub(idx[3], idx[0]);
        let dt = det(e1, e2, e3);
        if !(dt.abs() > 1e-12) {
            continue;
        }
        for i in rx.0..=rx.1 {
            for j in ry.0..=ry.1 {
                for k in rz.0..=rz.1 {
                    let x = sub([i as f64, j as f64, k as f64], idx[0]);
                    let l1 = det(x, e2, e3) / dt;
                    let l2 = det(e1, x, e3) / dt;
                    let l3 = det(e1, e2, x) / dt;
                    let l0 = 1.0 - l1 - l2 - l3;
                    if l0 < -eps || l1 < -eps || l2 < -eps || l3 < -eps {
                        continue;
                    }
                    let flat = (i * ny + j) * nz + k;
                    if taken.insert(flat) {
                        hits.push((flat, t as u32, [l0, l1, l2, l3]));
                    }
                }
            }
        }
    }
    hits.sort_unstable_by_key(|h| h.0);
    Ok(TetRaster {
        voxels: hits.iter().map(|h| h.0).collect(),
        tetrahedron: hits.iter().map(|h| h.1).collect(),
        barycentric: hits.iter().map(|h| h.2).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube_tets() -> (Vec<[f64; 3]>, Vec<[u32; 4]>) {
        // the unit cube [0, 4]³ split into 6 tetrahedra around the diagonal 0–6
        let s = 4.0;
        let v = vec![
            [0.0, 0.0, 0.0],
            [s, 0.0, 0.0],
            [s, s, 0.0],
            [0.0, s, 0.0],
            [0.0, 0.0, s],
            [s, 0.0, s],
            [s, s, s],
            [0.0, s, s],
        ];
        let t = vec![
            [0, 1, 2, 6],
            [0, 2, 3, 6],
            [0, 3, 7, 6],
            [0, 7, 4, 6],
            [0, 4, 5, 6],
            [0, 5, 1, 6],
        ];
        (v, t)
    }

    #[test]
    fn cube_covers_each_voxel_once_with_exact_barycentrics() {
        let (v, t) = cube_tets();
        let g = Grid::new(
            [8, 8, 8],
            [1.0; 3],
            [-1.0; 3],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let r = rasterize_tetrahedra(&v, &t, &g, false).unwrap();
        // centres at -1..6: those in [0, 4] are 5 per axis
        assert_eq!(r.voxels.len(), 125);
        for ((&flat, &tet), l) in r.voxels.iter().zip(&r.tetrahedron).zip(&r.barycentric) {
            let (i, j, k) = (flat / 64, (flat / 8) % 8, flat % 8);
            let x = g.index_to_world([i as f64, j as f64, k as f64]);
            let nodes = t[tet as usize].map(|q| v[q as usize]);
            for d in 0..3 {
                let y: f64 = (0..4).map(|c| l[c] * nodes[c][d]).sum();
                assert!((y - x[d]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn zero_volume_is_named() {
        let (v, _) = cube_tets();
        let g = Grid::new(
            [4, 4, 4],
            [1.0; 3],
            [0.0; 3],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let e = rasterize_tetrahedra(&v, &[[0, 1, 2, 3]], &g, false).unwrap_err();
        assert!(e.to_string().contains("zero volume"), "{e}");
        let e = rasterize_tetrahedra(&v, &[[0, 1, 2, 9]], &g, false).unwrap_err();
        let r = rasterize_tetrahedra(&v, &[[0, 1, 2, 3]], &g, true).unwrap();
        assert!(r.voxels.is_empty());
        assert!(e.to_string().contains("tets"), "{e}");
    }
}
