//! Bindings of `shapeatlas::density`.

use crate::conv::{detached, err, points, slice2, vec1_to_py, vec2_to_py};
use crate::volume::GridCore;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use shapeatlas::density::{
    bernstein_basis as core_basis, multi_indices, rasterize_tetrahedra as core_raster,
};

type Raster<'py> = (
    Bound<'py, PyArray1<u64>>,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray2<f64>>,
);

/// The voxel centres of `grid` inside the tetrahedra `tets (T, 4)` uint32 over `nodes (N, 3)`:
/// `(voxels (M,) uint64 flat C-order indices, tetrahedron (M,) uint32, barycentric (M, 4))`;
/// zero-volume tetrahedra are an error unless `skip_degenerate` (then they cover nothing).
#[pyfunction]
#[pyo3(signature = (grid, nodes, tets, skip_degenerate))]
pub fn rasterize_tetrahedra<'py>(
    py: Python<'py>,
    grid: &GridCore,
    nodes: PyReadonlyArray2<'_, f64>,
    tets: PyReadonlyArray2<'_, u32>,
    skip_degenerate: bool,
) -> PyResult<Raster<'py>> {
    let p = points::<3>(&nodes, "nodes")?;
    if tets.shape()[1] != 4 {
        return Err(err(format!(
            "Expected `tets` to have shape (T, 4), got ({}, {})",
            tets.shape()[0],
            tets.shape()[1]
        )));
    }
    let t: Vec<[u32; 4]> = slice2(&tets, "tets")?
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    let g = &grid.inner;
    let r = detached(py, || core_raster(&p, &t, g, skip_degenerate))?;
    let m = r.voxels.len();
    Ok((
        vec1_to_py(py, r.voxels.into_iter().map(|v| v as u64).collect()),
        vec1_to_py(py, r.tetrahedron),
        vec2_to_py(py, r.barycentric.into_iter().flatten().collect(), m, 4)?,
    ))
}

/// The Bernstein basis `(n, m)` of `degree` at `barycentric (n, 4)`, one column per
/// multi-index of `bernstein_multi_indices(degree)`.
#[pyfunction]
#[pyo3(signature = (barycentric, degree))]
pub fn bernstein_basis<'py>(
    py: Python<'py>,
    barycentric: PyReadonlyArray2<'_, f64>,
    degree: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let sh = barycentric.shape();
    if sh[1] != 4 {
        return Err(err(format!(
            "Expected `barycentric` to have shape (n, 4), got ({}, {})",
            sh[0], sh[1]
        )));
    }
    let s = slice2(&barycentric, "barycentric")?;
    let l: Vec<[f64; 4]> = s
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    let n = l.len();
    let (v, m) = detached(py, || {
        let m = multi_indices(degree)?.len();
        Ok((core_basis(&l, degree)?, m))
    })?;
    vec2_to_py(py, v, n, m)
}

/// The multi-indices `(m, 4)` uint8 of the Bernstein basis of `degree` (`|α| = degree`).
#[pyfunction]
#[pyo3(signature = (degree))]
pub fn bernstein_multi_indices<'py>(
    py: Python<'py>,
    degree: usize,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let idx = detached(py, || multi_indices(degree))?;
    let m = idx.len();
    let a = Array2::from_shape_vec((m, 4), idx.into_iter().flatten().collect()).map_err(|e| {
        err(format!(
            "internal error in shapeatlas (please report it): {e}"
        ))
    })?;
    Ok(a.into_pyarray(py))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rasterize_tetrahedra, m)?)?;
    m.add_function(wrap_pyfunction!(bernstein_basis, m)?)?;
    m.add_function(wrap_pyfunction!(bernstein_multi_indices, m)?)?;
    Ok(())
}
