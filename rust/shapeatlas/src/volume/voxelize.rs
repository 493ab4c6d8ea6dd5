//! Exact voxelization of a closed mesh by scanline parity along the grid's `k` columns.
//!
//! The mesh is taken to index space; each triangle is rasterized onto the `(i, j)` lattice of
//! column lines (with the top-left rule, see `mesh::parity`), giving the `k` at which each
//! column crosses it; each column is then filled by parity. A voxel centre is inside iff the
//! exact parity test ([`TriMesh::contains`]) says so — no per-voxel ray casts.

use super::Grid;
use crate::error::{Error, Result};
use crate::mesh::parity::Projected;
use crate::mesh::TriMesh;
use rayon::prelude::*;

impl Grid {
    /// Inside (`true`) / outside of every voxel centre, C-order.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming `mesh` if it is not closed and consistently oriented,
    /// [`Error::TooLarge`] for a grid whose mask cannot be allocated.
    pub fn voxelize(&self, mesh: &TriMesh) -> Result<Vec<bool>> {
        if !mesh.is_watertight() {
            let t = mesh.topology();
            return Err(Error::InvalidArgument {
                name: "mesh",
                expected: "a closed, consistently oriented mesh to voxelize".into(),
                got: format!(
                    "a mesh with {} boundary edges{}",
                    t.boundary_edges().len(),
                    if t.is_consistently_oriented() {
                        ""
                    } else {
                        " and inconsistently oriented faces"
                    }
                ),
            });
        }
        let [nx, ny, nz] = self.shape;
        // the output and the column table first: a grid too large fails here, cleanly
        let mut out = crate::error::try_vec("shape", self.len(), false)?;
        let n_cols = nx * ny;
        if n_cols > u32::MAX as usize {
            return Err(Error::TooLarge {
                name: "shape",
                count: format!("{nx} × {ny} columns"),
                bytes_each: 4,
            });
        }
        let mut start = crate::error::try_vec("shape", n_cols + 1, 0usize)?;
        let verts: Vec<[f64; 3]> = mesh
            .vertices()
            .iter()
            .map(|v| self.world_to_index(*v))
            .collect();
        // crossings (column, k)
        let mut crossings: Vec<(u32, f64)> = mesh
            .faces()
            .par_iter()
            .with_min_len(256)
            .flat_map_iter(|f| {
                let mut out = Vec::new();
                if let Some(t) = Projected::new(f.map(|i| verts[i as usize])) {
                    let i0 = t.lo[0].ceil().max(0.0);
                    let i1 = t.hi[0].floor().min((nx - 1) as f64);
                    let j0 = t.lo[1].ceil().max(0.0);
                    let j1 = t.hi[1].floor().min((ny - 1) as f64);
                    if i0 <= i1 && j0 <= j1 {
                        for i in i0 as usize..=i1 as usize {
                            for j in j0 as usize..=j1 as usize {
                                if let Some(z) = t.crossing([i as f64, j as f64]) {
                                    out.push(((i * ny + j) as u32, z));
                                }
                            }
                        }
                    }
                }
                out
            })
            .collect();
        crossings.par_sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        // column starts
        for &(c, _) in &crossings {
            start[c as usize + 1] += 1;
        }
        for c in 0..n_cols {
            start[c + 1] += start[c];
        }
        out.par_chunks_mut(nz).enumerate().for_each(|(c, col)| {
            let zs = &crossings[start[c]..start[c + 1]];
            if zs.is_empty() {
                return;
            }
            // inside iff the crossings at or below k are odd in number: for a closed surface
            // that is the parity of the crossings strictly above k, as `contains` counts them
            let mut m = 0usize;
            for (k, v) in col.iter_mut().enumerate() {
                while m < zs.len() && zs[m].1 <= k as f64 {
                    m += 1;
                }
                *v = m % 2 == 1;
            }
        });
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::{cube, sphere};

    #[test]
    fn voxelized_sphere_and_box_match_contains() {
        let s = sphere(3.0, 3);
        let g = Grid::new(
            [13, 14, 15],
            [0.5, 0.5, 0.5],
            [-3.2, -3.3, -3.6],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let v = g.voxelize(&s).unwrap();
        let centres = g.voxel_centres();
        let flat: Vec<f64> = centres.iter().flatten().copied().collect();
        let c = s
            .contains(faer::MatRef::from_row_major_slice(&flat, centres.len(), 3))
            .unwrap();
        assert_eq!(v, c);
        assert!(v.iter().filter(|&&x| x).count() > 100);
        // a box whose faces lie exactly on voxel centres in two axes (degenerate columns)
        let b = cube([1.0, 1.0, 0.5], [4.0, 3.0, 2.5]);
        let g = Grid::new(
            [6, 5, 4],
            [1.0; 3],
            [0.0; 3],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let v = g.voxelize(&b).unwrap();
        for i in 0..6 {
            for j in 0..5 {
                for k in 0..4 {
                    let inside = v[(i * 5 + j) * 4 + k];
                    let strictly =
                        (1..4).contains(&i) && (1..3).contains(&j) && (1..=2).contains(&k);
                    let out = !(1..=4).contains(&i) || !(1..=3).contains(&j) || k == 0 || k == 3;
                    if strictly && i != 1 && j != 1 {
                        assert!(inside, "{i} {j} {k}");
                    }
                    if out {
                        assert!(!inside, "{i} {j} {k}");
                    }
                }
            }
        }
    }
}
