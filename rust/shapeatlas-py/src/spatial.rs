//! Bindings of `shapeatlas::spatial`.

use crate::conv::{detached, slice2, vec1_to_py};
use numpy::{PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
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

/// Unit normals `(n, 3)` of `points (n, 3)`: the smallest principal direction of each
/// point's `k` nearest points (signs arbitrary).
#[pyfunction]
fn estimate_normals<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    k: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let pts = crate::conv::points::<3>(&points, "points")?;
    if pts.is_empty() {
        return Err(crate::conv::err(
            "Expected `points` to have at least one row, got (0, 3)",
        ));
    }
    if k < 3 {
        return Err(crate::conv::err(format!(
            "Expected `k` to be at least 3, got {k}"
        )));
    }
    let n = detached(py, || {
        let tree = shapeatlas::spatial::KdTree::new(pts);
        Ok(shapeatlas::spatial::estimate_normals(&tree, k))
    })?;
    crate::conv::p3s_to_py(py, &n)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(farthest_point_sampling, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_normals, m)?)?;
    Ok(())
}
