//! Sampling a volume at world points.

use super::{Grid, Voxels};
use crate::error::{Error, Result};
use crate::mesh::P3;
use rayon::prelude::*;

/// Interpolation order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Value of the nearest voxel centre.
    Nearest,
    /// Trilinear interpolation of the 8 surrounding voxel centres.
    Linear,
}

impl Grid {
    /// Values of `data` (this grid's shape, any [`Voxels`] layout) at world `points`; `fill` outside the
    /// grid, i.e. beyond the outermost voxel centres (`[0, n − 1]` in index space, as scipy's
    /// `map_coordinates(mode="constant")`), for both interpolation orders.
    ///
    /// # Errors
    /// [`Error::Shape`] if `data` does not have this grid's shape.
    pub fn sample(
        &self,
        data: Voxels<'_>,
        points: &[P3],
        order: Interpolation,
        fill: f64,
    ) -> Result<Vec<f64>> {
        if data.shape() != self.shape {
            return Err(Error::Shape {
                name: "data",
                expected: format!("{:?}", self.shape),
                got: format!("{:?}", data.shape()),
            });
        }
        let [nx, ny, nz] = self.shape;
        let at = |i: usize, j: usize, k: usize| data.get(i, j, k);
        Ok(points
            .par_iter()
            .with_min_len(1024)
            .map(|p| {
                let u = self.world_to_index(*p);
                let n = [nx, ny, nz];
                // inside the outermost voxel centres, with a tolerance for the rounding of the
                // world → index map (rotated grids put their own border a hair outside)
                let mut u = u;
                for d in 0..3 {
                    let hi = (n[d] - 1) as f64;
                    let tol = 1e-9 * (1.0 + hi);
                    if !(u[d] >= -tol && u[d] <= hi + tol) {
                        return fill;
                    }
                    u[d] = u[d].clamp(0.0, hi);
                }
                match order {
                    Interpolation::Nearest => {
                        let idx = [
                            u[0].round() as usize,
                            u[1].round() as usize,
                            u[2].round() as usize,
                        ];
                        at(idx[0], idx[1], idx[2])
                    }
                    Interpolation::Linear => {
                        let mut i0 = [0usize; 3];
                        let mut t = [0.0f64; 3];
                        for d in 0..3 {
                            let f = u[d].floor();
                            let base = (f as usize).min(n[d].saturating_sub(2));
                            i0[d] = base;
                            t[d] = u[d] - base as f64;
                        }
                        let i1 = [
                            (i0[0] + 1).min(nx - 1),
                            (i0[1] + 1).min(ny - 1),
                            (i0[2] + 1).min(nz - 1),
                        ];
                        let mut v = 0.0;
                        for (a, wa) in [(i0[0], 1.0 - t[0]), (i1[0], t[0])] {
                            for (b, wb) in [(i0[1], 1.0 - t[1]), (i1[1], t[1])] {
                                for (c, wc) in [(i0[2], 1.0 - t[2]), (i1[2], t[2])] {
                                    let w = wa * wb * wc;
                                    if w != 0.0 {
                                        v += w * at(a, b, c);
                                    }
                                }
                            }
                        }
                        v
                    }
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        let d = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let g = Grid::new([5, 6, 7], [0.5, 2.0, 1.0], [1.0, 2.0, 3.0], d).unwrap();
        let f = |p: P3| 2.0 * p[0] - p[1] + 0.5 * p[2] + 3.0;
        let values: Vec<f64> = g.voxel_centres().into_iter().map(f).collect();
        let data = Voxels::c_f64("data", &values, g.shape()).unwrap();
        let pts = vec![
            g.index_to_world([1.3, 2.7, 5.5]),
            g.index_to_world([4.0, 5.0, 6.0]),
            g.index_to_world([0.0, 0.0, 0.0]),
        ];
        let v = g
            .sample(data, &pts, Interpolation::Linear, f64::NAN)
            .unwrap();
        for (p, x) in pts.iter().zip(&v) {
            assert!((f(*p) - x).abs() < 1e-10);
        }
        let out = g
            .sample(
                data,
                &[g.index_to_world([-0.1, 0.0, 0.0])],
                Interpolation::Linear,
                -7.0,
            )
            .unwrap();
        assert_eq!(out, vec![-7.0]);
        let near = g
            .sample(
                data,
                &[g.index_to_world([1.4, 2.6, 5.5])],
                Interpolation::Nearest,
                0.0,
            )
            .unwrap();
        assert!((near[0] - f(g.index_to_world([1.0, 3.0, 6.0]))).abs() < 1e-10);
    }
}
