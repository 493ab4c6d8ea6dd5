//! Bindings of `shapeatlas::spatial`.

use crate::conv::{detached, slice2, vec1_to_py};
use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// Farthest-point sampling of `k` rows of `points (n, D)`.
#[pyfunction]
fn farthest_point_sampling<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    k: usize,
) -> PyResult<Bound<'py, PyArray1<u64>>> {
    let d = points.shape()[1];
    let x = slice2(&points, "points")?;
    let idx = detached(py, || shapeatlas::spatial::farthest_point_sampling(x, d, k))?;
    Ok(vec1_to_py(py, idx.into_iter().map(|i| i as u64).collect()))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(farthest_point_sampling, m)?)?;
    Ok(())
}
