//! Inside tests and signed distances: exact parity of crossings for closed, consistently
//! oriented meshes; the generalized winding number (Jacobson et al. 2013) otherwise.

use super::parity::Projected;
use super::{cross, dot, norm, query_points, sub, TriMesh, P3};
use crate::error::{Error, Result};
use faer::MatRef;
use rayon::prelude::*;

/// Threshold on the generalized winding number above which a point of a mesh with holes is
/// considered inside.
pub const WINDING_THRESHOLD: f64 = 0.5;

/// Triangles bucketed by the cells of a uniform grid on the xy-plane that their projections
/// overlap, for the crossings of vertical lines.
#[derive(Debug, Clone)]
pub(crate) struct ColumnIndex {
    lo: [f64; 2],
    cell: f64,
    dims: [usize; 2],
    ptr: Vec<usize>,
    tris: Vec<u32>,
    projected: Vec<Option<Projected>>,
}

impl ColumnIndex {
    pub(crate) fn new(mesh: &TriMesh) -> Self {
        let projected: Vec<Option<Projected>> = mesh
            .faces
            .iter()
            .map(|f| Projected::new(f.map(|i| mesh.vertices[i as usize])))
            .collect();
        let (lo3, hi3) = mesh.bounds();
        let lo = [lo3[0], lo3[1]];
        let ext = [(hi3[0] - lo3[0]).max(1e-300), (hi3[1] - lo3[1]).max(1e-300)];
        let n_cells = (mesh.faces.len() / 2).max(1) as f64;
        let cell = (ext[0] * ext[1] / n_cells)
            .sqrt()
            .max(ext[0].max(ext[1]) / 4096.0);
        let dims = [
            ((ext[0] / cell).floor() as usize + 1).max(1),
            ((ext[1] / cell).floor() as usize + 1).max(1),
        ];
        let cell_of = |x: f64, d: usize| -> usize {
            (((x - lo[d]) / cell).floor().max(0.0) as usize).min(dims[d] - 1)
        };
        let mut count = vec![0usize; dims[0] * dims[1]];
        for t in projected.iter().flatten() {
            for i in cell_of(t.lo[0], 0)..=cell_of(t.hi[0], 0) {
                for j in cell_of(t.lo[1], 1)..=cell_of(t.hi[1], 1) {
                    count[i * dims[1] + j] += 1;
                }
            }
        }
        let mut ptr = vec![0usize; count.len() + 1];
        for (k, c) in count.iter().enumerate() {
            ptr[k + 1] = ptr[k] + c;
        }
        let mut fill = ptr.clone();
        let mut tris = vec![0u32; ptr[count.len()]];
        for (f, t) in projected.iter().enumerate() {
            if let Some(t) = t {
                for i in cell_of(t.lo[0], 0)..=cell_of(t.hi[0], 0) {
                    for j in cell_of(t.lo[1], 1)..=cell_of(t.hi[1], 1) {
                        let k = i * dims[1] + j;
                        tris[fill[k]] = f as u32;
                        fill[k] += 1;
                    }
                }
            }
        }
        Self {
            lo,
            cell,
            dims,
            ptr,
            tris,
            projected,
        }
    }

    /// Number of crossings of the vertical line through `p` strictly above `p`.
    pub(crate) fn crossings_above(&self, p: P3) -> usize {
        let fi = (p[0] - self.lo[0]) / self.cell;
        let fj = (p[1] - self.lo[1]) / self.cell;
        if fi < -1.0 || fj < -1.0 {
            return 0;
        }
        let (i, j) = (fi.floor().max(0.0) as usize, fj.floor().max(0.0) as usize);
        if i >= self.dims[0] || j >= self.dims[1] {
            return 0;
        }
        let k = i * self.dims[1] + j;
        let q = [p[0], p[1]];
        self.tris[self.ptr[k]..self.ptr[k + 1]]
            .iter()
            .filter(|&&f| {
                self.projected[f as usize]
                    .as_ref()
                    .and_then(|t| t.crossing(q))
                    .is_some_and(|z| z > p[2])
            })
            .count()
    }
}

/// Solid angle of triangle `(a, b, c)` seen from the origin (Van Oosterom & Strackee 1983).
#[inline]
fn solid_angle(a: P3, b: P3, c: P3) -> f64 {
    let (la, lb, lc) = (norm(a), norm(b), norm(c));
    let num = dot(a, cross(b, c));
    let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
    2.0 * num.atan2(den)
}

impl TriMesh {
    fn column_index(&self) -> &ColumnIndex {
        self.columns.get_or_init(|| ColumnIndex::new(self))
    }

    /// Whether each of `points (M, 3)` is inside the mesh.
    ///
    /// Exact for closed, consistently oriented meshes ([`is_watertight`](Self::is_watertight)):
    /// the parity of the crossings of a vertical line above the point, with the top-left rule
    /// on shared edges and vertices. For other meshes (holes, open scans), the generalized
    /// winding number at least [`WINDING_THRESHOLD`] (0.5).
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`].
    pub fn contains(&self, points: MatRef<'_, f64>) -> Result<Vec<bool>> {
        let q = query_points("points", points)?;
        if self.is_watertight() {
            Ok(self.contains_parity(&q))
        } else {
            Ok(self
                .winding_numbers(&q)
                .into_iter()
                .map(|w| w >= WINDING_THRESHOLD)
                .collect())
        }
    }

    /// As [`contains`](Self::contains), but an error for meshes that are not closed and
    /// consistently oriented (where no exact answer exists).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming `mesh` when it is not watertight, and as
    /// [`contains`](Self::contains).
    pub fn contains_exact(&self, points: MatRef<'_, f64>) -> Result<Vec<bool>> {
        self.check_watertight("an exact inside test")?;
        let q = query_points("points", points)?;
        Ok(self.contains_parity(&q))
    }

    /// `Ok` for a closed, consistently oriented mesh ([`is_watertight`](Self::is_watertight)).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming `mesh` otherwise, saying that `purpose` needs it.
    pub(crate) fn check_watertight(&self, purpose: &str) -> Result<()> {
        if self.is_watertight() {
            return Ok(());
        }
        let t = self.topology();
        Err(Error::InvalidArgument {
            name: "mesh",
            expected: format!("a closed, consistently oriented mesh for {purpose}"),
            got: format!(
                "{} boundary edges{}",
                t.boundary_edges().len(),
                if t.is_consistently_oriented() {
                    ""
                } else {
                    " and inconsistent face orientation"
                }
            ),
        })
    }

    pub(crate) fn contains_parity(&self, q: &[P3]) -> Vec<bool> {
        let idx = self.column_index();
        q.par_iter()
            .with_min_len(256)
            .map(|p| idx.crossings_above(*p) % 2 == 1)
            .collect()
    }

    /// The generalized winding number at each of `points (M, 3)`: 1 inside a closed
    /// outward-oriented mesh, 0 outside, fractional near holes.
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`].
    pub fn winding_number(&self, points: MatRef<'_, f64>) -> Result<Vec<f64>> {
        let q = query_points("points", points)?;
        Ok(self.winding_numbers(&q))
    }

    pub(crate) fn winding_numbers(&self, q: &[P3]) -> Vec<f64> {
        q.par_iter()
            .map(|p| {
                let s: f64 = self
                    .faces
                    .iter()
                    .map(|f| {
                        let [a, b, c] = f.map(|i| sub(self.vertices[i as usize], *p));
                        solid_angle(a, b, c)
                    })
                    .sum();
                s / (4.0 * std::f64::consts::PI)
            })
            .collect()
    }

    /// Signed distance to the surface at each of `points (M, 3)`: negative inside (as decided
    /// by [`contains`](Self::contains)).
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`].
    pub fn signed_distance(&self, points: MatRef<'_, f64>) -> Result<Vec<f64>> {
        let q = query_points("points", points)?;
        Ok(self.signed_distances(&q))
    }

    pub(crate) fn signed_distances(&self, q: &[P3]) -> Vec<f64> {
        let inside = if self.is_watertight() {
            self.contains_parity(q)
        } else {
            self.winding_numbers(q)
                .into_iter()
                .map(|w| w >= WINDING_THRESHOLD)
                .collect()
        };
        let cp = self.closest_points_of(q);
        cp.distances
            .iter()
            .zip(inside)
            .map(|(d, i)| if i { -d } else { *d })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_meshes::{cube, sphere};
    use super::*;
    use crate::random::Rng;

    #[test]
    fn parity_and_winding_agree_with_the_analytic_sphere() {
        let s = sphere(1.0, 4);
        let mut rng = Rng::new(2);
        let pts: Vec<f64> = (0..3000).map(|_| rng.uniform() * 2.4 - 1.2).collect();
        let m = MatRef::from_row_major_slice(&pts, 1000, 3);
        let inside = s.contains(m).unwrap();
        let wn = s.winding_number(m).unwrap();
        let sd = s.signed_distance(m).unwrap();
        for i in 0..1000 {
            let p = [pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]];
            let r = norm(p);
            if (r - 1.0).abs() > 0.01 {
                assert_eq!(inside[i], r < 1.0, "{p:?}");
                assert!((wn[i] - if r < 1.0 { 1.0 } else { 0.0 }).abs() < 1e-9);
                assert_eq!(sd[i] < 0.0, r < 1.0);
            }
        }
    }

    #[test]
    fn points_on_grid_lines_through_vertices_and_edges() {
        // a cube with corners on integer coordinates: lattice lines hit its edges exactly
        let c = cube([0.0, 0.0, 0.0], [2.0, 2.0, 2.0]);
        let mut pts = Vec::new();
        let mut expect = Vec::new();
        for i in -1..=3 {
            for j in -1..=3 {
                for k in [-0.5, 0.5, 1.5, 2.5] {
                    pts.extend_from_slice(&[i as f64, j as f64, k]);
                    let inside_xy = (0..=2).contains(&i) && (0..=2).contains(&j);
                    let on_side = i == 0 || i == 2 || j == 0 || j == 2;
                    expect.push(if inside_xy && !on_side {
                        Some((0.0..2.0).contains(&k))
                    } else if !inside_xy {
                        Some(false)
                    } else {
                        None // on the surface: either answer
                    });
                }
            }
        }
        let n = expect.len();
        let r = c
            .contains(MatRef::from_row_major_slice(&pts, n, 3))
            .unwrap();
        for (got, want) in r.iter().zip(&expect) {
            if let Some(w) = want {
                assert_eq!(got, w);
            }
        }
    }

    #[test]
    fn open_meshes_use_the_winding_number_or_refuse_exactness() {
        let s = sphere(1.0, 2);
        // drop one face: a hole
        let mut f = s.faces().to_vec();
        f.pop();
        let open = TriMesh::from_vec(s.vertices().to_vec(), f).unwrap();
        assert!(!open.is_watertight());
        let p = [0.0, 0.0, 0.1, 3.0, 0.0, 0.0];
        let m = MatRef::from_row_major_slice(&p, 2, 3);
        assert_eq!(open.contains(m).unwrap(), vec![true, false]);
        let e = open.contains_exact(m).unwrap_err();
        assert!(e.to_string().contains("3 boundary edges"), "{e}");
    }
}
