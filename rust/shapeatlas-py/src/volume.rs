//! Bindings of `shapeatlas::volume`.

use crate::conv::{detached, slice2, vec1_to_py};
use crate::mesh::MeshCore;
use numpy::{
    PyArray1, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use shapeatlas::volume::{Grid, Interpolation};

fn grid(
    shape: [usize; 3],
    spacing: PyReadonlyArray1<'_, f64>,
    origin: PyReadonlyArray1<'_, f64>,
    direction: PyReadonlyArray2<'_, f64>,
) -> PyResult<Grid> {
    let s = spacing
        .as_slice()
        .map_err(|_| PyValueError::new_err("Expected `spacing` to be contiguous"))?;
    let o = origin
        .as_slice()
        .map_err(|_| PyValueError::new_err("Expected `origin` to be contiguous"))?;
    let d = slice2(&direction, "direction")?;
    if s.len() != 3 || o.len() != 3 || d.len() != 9 {
        return Err(PyValueError::new_err(
            "Expected `spacing` (3,), `origin` (3,) and `direction` (3, 3)",
        ));
    }
    Grid::new(
        shape,
        [s[0], s[1], s[2]],
        [o[0], o[1], o[2]],
        [[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], d[8]]],
    )
    .map_err(crate::conv::to_py_err)
}

/// Samples `data (nx, ny, nz)` at world `points (M, 3)`; order 0 (nearest) or 1 (trilinear).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn grid_sample<'py>(
    py: Python<'py>,
    data: PyReadonlyArray3<'py, f64>,
    spacing: PyReadonlyArray1<'py, f64>,
    origin: PyReadonlyArray1<'py, f64>,
    direction: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    order: u8,
    fill: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let sh = data.shape();
    let g = grid([sh[0], sh[1], sh[2]], spacing, origin, direction)?;
    let vals = data
        .as_slice()
        .map_err(|_| PyValueError::new_err("Expected `data` to be C-contiguous"))?;
    if points.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "Expected `points` to have shape (n, 3), got ({}, {})",
            points.shape()[0],
            points.shape()[1]
        )));
    }
    let p = slice2(&points, "points")?;
    let pts: Vec<[f64; 3]> = p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let order = match order {
        0 => Interpolation::Nearest,
        1 => Interpolation::Linear,
        o => {
            return Err(PyValueError::new_err(format!(
                "Expected `order` to be 0 or 1, got {o}"
            )))
        }
    };
    let r = detached(py, || g.sample(vals, &pts, order, fill))?;
    Ok(vec1_to_py(py, r))
}

/// Exact voxelization of a watertight mesh on a grid: bool `(nx, ny, nz)`.
#[pyfunction]
fn voxelize<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    shape: [usize; 3],
    spacing: PyReadonlyArray1<'py, f64>,
    origin: PyReadonlyArray1<'py, f64>,
    direction: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray3<bool>>> {
    let g = grid(shape, spacing, origin, direction)?;
    let inner = &mesh.inner;
    let v = detached(py, || g.voxelize(inner))?;
    let a = numpy::ndarray::Array3::from_shape_vec((shape[0], shape[1], shape[2]), v)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(numpy::IntoPyArray::into_pyarray(a, py))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(grid_sample, m)?)?;
    m.add_function(wrap_pyfunction!(voxelize, m)?)?;
    Ok(())
}
