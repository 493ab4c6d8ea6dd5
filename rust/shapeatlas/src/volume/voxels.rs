//! Voxel values as they come from the user's libraries: `float32` or `float64`, C order (as
//! numpy makes arrays) or Fortran order (as nibabel returns NIfTI data), read in place.

use crate::error::{Error, Result};

/// The value buffer of a volume, in its own element type.
#[derive(Debug, Clone, Copy)]
pub enum VoxelSlice<'a> {
    /// Single precision (CT volumes as nibabel scales them, DRR-ready data).
    F32(&'a [f32]),
    /// Double precision.
    F64(&'a [f64]),
}

impl VoxelSlice<'_> {
    /// Number of values in the buffer.
    pub fn len(&self) -> usize {
        match self {
            Self::F32(v) => v.len(),
            Self::F64(v) => v.len(),
        }
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value at buffer offset `i`, as `f64`.
    #[inline(always)]
    pub fn at(&self, i: usize) -> f64 {
        match self {
            Self::F32(v) => f64::from(v[i]),
            Self::F64(v) => v[i],
        }
    }
}

/// Voxel values of a grid of shape `(nx, ny, nz)` with element strides: voxel `(i, j, k)` is
/// buffer element `i·s₀ + j·s₁ + k·s₂`. C order has strides `(ny·nz, nz, 1)`, Fortran order
/// `(1, nx, nx·ny)`.
#[derive(Debug, Clone, Copy)]
pub struct Voxels<'a> {
    values: VoxelSlice<'a>,
    shape: [usize; 3],
    strides: [usize; 3],
}

/// Memory order of a volume's buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// Last index fastest (numpy's default).
    C,
    /// First index fastest (nibabel, ITK, MATLAB).
    F,
}

impl<'a> Voxels<'a> {
    /// A view of `values` as a `shape` grid stored in `order`.
    ///
    /// # Errors
    /// [`Error::Shape`] (naming `name`) if `values` does not hold exactly one value per voxel.
    pub fn new(
        name: &'static str,
        values: VoxelSlice<'a>,
        shape: [usize; 3],
        order: Order,
    ) -> Result<Self> {
        let n: usize = shape.iter().product();
        if values.len() != n {
            return Err(Error::Shape {
                name,
                expected: format!("({}, {}, {})", shape[0], shape[1], shape[2]),
                got: format!("{} values", values.len()),
            });
        }
        let strides = match order {
            Order::C => [shape[1] * shape[2], shape[2], 1],
            Order::F => [1, shape[0], shape[0] * shape[1]],
        };
        Ok(Self {
            values,
            shape,
            strides,
        })
    }

    /// C-ordered `f64` values (the common case in Rust code).
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn c_f64(name: &'static str, values: &'a [f64], shape: [usize; 3]) -> Result<Self> {
        Self::new(name, VoxelSlice::F64(values), shape, Order::C)
    }

    /// Grid shape.
    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }

    /// Element strides `(s₀, s₁, s₂)`.
    pub fn strides(&self) -> [usize; 3] {
        self.strides
    }

    /// The value buffer.
    pub fn values(&self) -> VoxelSlice<'a> {
        self.values
    }

    /// Buffer offset of voxel `(i, j, k)`.
    #[inline(always)]
    pub fn offset(&self, i: usize, j: usize, k: usize) -> usize {
        i * self.strides[0] + j * self.strides[1] + k * self.strides[2]
    }

    /// Value of voxel `(i, j, k)`.
    #[inline(always)]
    pub fn get(&self, i: usize, j: usize, k: usize) -> f64 {
        self.values.at(self.offset(i, j, k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_and_fortran_orders_address_the_same_voxels() {
        let shape = [2, 3, 4];
        let c: Vec<f64> = (0..24).map(f64::from).collect();
        // the same volume in Fortran order, as f32
        let mut f = vec![0.0f32; 24];
        for i in 0..2 {
            for j in 0..3 {
                for k in 0..4 {
                    f[i + 2 * (j + 3 * k)] = ((i * 3 + j) * 4 + k) as f32;
                }
            }
        }
        let a = Voxels::c_f64("data", &c, shape).unwrap();
        let b = Voxels::new("data", VoxelSlice::F32(&f), shape, Order::F).unwrap();
        for i in 0..2 {
            for j in 0..3 {
                for k in 0..4 {
                    assert_eq!(a.get(i, j, k), b.get(i, j, k));
                }
            }
        }
        assert!(Voxels::c_f64("data", &c[..23], shape).is_err());
    }
}
