//! Bindings of `shapeatlas::volume`: the grid geometry as a Rust-owned object, made once per
//! `shapeatlas.Volume`.

use crate::conv::{detached, err, fixed1, fixed2, vec1_to_py, vec2_to_py, VolumeData};
use crate::mesh::MeshCore;
use numpy::{PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use shapeatlas::volume::{Grid, Interpolation};

/// An image grid: shape, spacing, origin, direction (`shapeatlas::Grid`).
#[pyclass(name = "GridCore", module = "shapeatlas._core", frozen)]
pub struct GridCore {
    pub inner: Grid,
}

#[pymethods]
impl GridCore {
    /// A grid of `shape (3,)` voxels, `spacing (3,)`, `origin (3,)`, `direction (3, 3)`
    /// (columns are the world directions of the index axes).
    #[new]
    fn new(
        shape: [usize; 3],
        spacing: PyReadonlyArray1<'_, f64>,
        origin: PyReadonlyArray1<'_, f64>,
        direction: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        let s = fixed1::<3>(&spacing, "spacing")?;
        let o = fixed1::<3>(&origin, "origin")?;
        let d = fixed2::<3, 3>(&direction, "direction")?;
        let inner = Grid::new(shape, s, o, d).map_err(crate::conv::to_py_err)?;
        Ok(Self { inner })
    }

    /// World positions `(M, 3)` of continuous indices `(M, 3)`.
    fn index_to_world<'py>(
        &self,
        py: Python<'py>,
        index: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = crate::conv::points::<3>(&index, "index")?;
        let g = &self.inner;
        let w: Vec<f64> = detached(py, || {
            Ok(p.iter().flat_map(|&x| g.index_to_world(x)).collect())
        })?;
        vec2_to_py(py, w, p.len(), 3)
    }

    /// Continuous indices `(M, 3)` of world points `(M, 3)`.
    fn world_to_index<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = crate::conv::points::<3>(&points, "points")?;
        let g = &self.inner;
        let w: Vec<f64> = detached(py, || {
            Ok(p.iter().flat_map(|&x| g.world_to_index(x)).collect())
        })?;
        vec2_to_py(py, w, p.len(), 3)
    }

    /// Samples `data` (this grid's shape; float32 or float64, C or Fortran order, read in
    /// place) at world `points (M, 3)`; `order` 0 (nearest) or 1 (trilinear), `fill` outside.
    fn sample<'py>(
        &self,
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        points: PyReadonlyArray2<'py, f64>,
        order: u8,
        fill: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let vd = VolumeData::extract(data, "data")?;
        let vox = vd.voxels("data")?;
        let pts = crate::conv::points::<3>(&points, "points")?;
        let order = match order {
            0 => Interpolation::Nearest,
            1 => Interpolation::Linear,
            o => {
                return Err(err(format!(
                    "Expected `order` to be 0 (nearest) or 1 (trilinear), got {o}"
                )))
            }
        };
        let g = &self.inner;
        let r = detached(py, || g.sample(vox, &pts, order, fill))?;
        Ok(vec1_to_py(py, r))
    }

    /// Exact voxelization of a watertight mesh on this grid: bool `(nx, ny, nz)`.
    fn voxelize<'py>(
        &self,
        py: Python<'py>,
        mesh: &MeshCore,
    ) -> PyResult<Bound<'py, PyArray3<bool>>> {
        let g = &self.inner;
        let inner = &mesh.inner;
        let v = detached(py, || g.voxelize(inner))?;
        let [a, b, c] = g.shape();
        let arr = numpy::ndarray::Array3::from_shape_vec((a, b, c), v).map_err(|e| {
            err(format!(
                "internal error in shapeatlas (please report it): {e}"
            ))
        })?;
        Ok(numpy::IntoPyArray::into_pyarray(arr, py))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<GridCore>()?;
    Ok(())
}
