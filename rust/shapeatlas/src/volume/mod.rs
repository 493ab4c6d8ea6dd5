//! Image grids in world space and the mesh → volume operations.
//!
//! A grid has a shape `(nx, ny, nz)`, a spacing, an origin and a direction matrix, as NIfTI
//! and ITK images do: `world = origin + direction · (index ⊙ spacing)`, voxel centres at integer
//! indices. Values are stored C-order (`k` fastest): voxel `(i, j, k)` is element
//! `(i · ny + j) · nz + k`.
//!
//! - `sample.rs`: trilinear / nearest-neighbour sampling at world points;
//! - `voxelize.rs`: exact inside/outside of every voxel centre by scanline parity along grid
//!   columns;
//! - `voxels.rs`: voxel values read in place, `f32` or `f64`, C or Fortran order.

mod sample;
mod voxelize;
mod voxels;

pub use sample::Interpolation;
pub use voxels::{Order, VoxelSlice, Voxels};

use crate::error::{Error, Result};
use crate::mesh::P3;
use crate::vec3::{det3, inv3};

/// The geometry of an image grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    shape: [usize; 3],
    spacing: P3,
    origin: P3,
    direction: [[f64; 3]; 3],
    /// `(direction · diag(spacing))⁻¹`
    inverse: [[f64; 3]; 3],
}

impl Grid {
    /// A grid; `direction` is row-major (`direction[r][c]`).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for an empty shape, non-positive or non-finite spacing, a
    /// non-finite origin, or a singular or non-finite direction matrix.
    pub fn new(
        shape: [usize; 3],
        spacing: P3,
        origin: P3,
        direction: [[f64; 3]; 3],
    ) -> Result<Self> {
        if shape
            .iter()
            .try_fold(1usize, |acc, &n| acc.checked_mul(n))
            .is_none_or(|n| n > isize::MAX as usize)
        {
            return Err(Error::TooLarge {
                name: "shape",
                count: format!("{} × {} × {}", shape[0], shape[1], shape[2]),
                bytes_each: 1,
            });
        }
        if shape.contains(&0) {
            return Err(Error::InvalidArgument {
                name: "shape",
                expected: "three positive sizes".into(),
                got: format!("{shape:?}"),
            });
        }
        if !spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(Error::InvalidArgument {
                name: "spacing",
                expected: "positive (three finite values > 0)".into(),
                got: format!("{spacing:?}"),
            });
        }
        if !origin.iter().all(|o| o.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "origin",
                expected: "three finite values".into(),
                got: format!("{origin:?}"),
            });
        }
        let mut a = direction;
        for r in 0..3 {
            for c in 0..3 {
                a[r][c] *= spacing[c];
            }
        }
        let inverse = inv3(&a)
            .filter(|m| m.iter().flatten().all(|v| v.is_finite()))
            .ok_or_else(|| Error::InvalidArgument {
                name: "direction",
                expected: "an invertible 3×3 matrix".into(),
                got: format!("{direction:?} (determinant {})", det3(&direction)),
            })?;
        Ok(Self {
            shape,
            spacing,
            origin,
            direction,
            inverse,
        })
    }

    /// Shape `(nx, ny, nz)`.
    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// Whether the grid has no voxels (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Spacing.
    pub fn spacing(&self) -> P3 {
        self.spacing
    }
    /// Origin (world position of voxel `(0, 0, 0)`).
    pub fn origin(&self) -> P3 {
        self.origin
    }
    /// Direction matrix (row-major).
    pub fn direction(&self) -> [[f64; 3]; 3] {
        self.direction
    }

    /// World position of a continuous index.
    #[inline]
    pub fn index_to_world(&self, idx: P3) -> P3 {
        let s = [
            idx[0] * self.spacing[0],
            idx[1] * self.spacing[1],
            idx[2] * self.spacing[2],
        ];
        let d = &self.direction;
        [
            self.origin[0] + d[0][0] * s[0] + d[0][1] * s[1] + d[0][2] * s[2],
            self.origin[1] + d[1][0] * s[0] + d[1][1] * s[1] + d[1][2] * s[2],
            self.origin[2] + d[2][0] * s[0] + d[2][1] * s[1] + d[2][2] * s[2],
        ]
    }

    /// Continuous index of a world point.
    #[inline]
    pub fn world_to_index(&self, p: P3) -> P3 {
        let r = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        let m = &self.inverse;
        [
            m[0][0] * r[0] + m[0][1] * r[1] + m[0][2] * r[2],
            m[1][0] * r[0] + m[1][1] * r[1] + m[1][2] * r[2],
            m[2][0] * r[0] + m[2][1] * r[1] + m[2][2] * r[2],
        ]
    }

    /// World positions of every voxel centre, C-order, `(N, 3)`.
    pub fn voxel_centres(&self) -> Vec<P3> {
        let [nx, ny, nz] = self.shape;
        let mut out = Vec::with_capacity(self.len());
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    out.push(self.index_to_world([i as f64, j as f64, k as f64]));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_world_round_trip() {
        let th = 0.3f64;
        let d = [
            [th.cos(), -th.sin(), 0.0],
            [th.sin(), th.cos(), 0.0],
            [0.0, 0.0, -1.0],
        ];
        let g = Grid::new([4, 5, 6], [0.5, 1.0, 2.5], [10.0, -3.0, 7.0], d).unwrap();
        let idx = [1.5, 2.0, 3.25];
        let w = g.world_to_index(g.index_to_world(idx));
        for k in 0..3 {
            assert!((w[k] - idx[k]).abs() < 1e-12);
        }
        assert_eq!(g.index_to_world([0.0; 3]), [10.0, -3.0, 7.0]);
        assert!(Grid::new([4, 5, 6], [0.0, 1.0, 1.0], [0.0; 3], d).is_err());
        assert!(Grid::new(
            [4, 5, 6],
            [1.0; 3],
            [0.0; 3],
            [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        )
        .is_err());
        assert!(Grid::new([0, 5, 6], [1.0; 3], [0.0; 3], d).is_err());
    }
}
