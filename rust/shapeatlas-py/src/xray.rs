//! Bindings of `shapeatlas::xray`.

use crate::conv::{detached, slice2, vec1_to_py, vec2_to_py};
use crate::mesh::MeshCore;
use numpy::{
    PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::volume::Grid;
use shapeatlas::xray::{self, Attenuation, DrrMethod, DrrOptions, View};

fn view_of(matrix: &PyReadonlyArray2<'_, f64>, width: usize, height: usize) -> PyResult<View> {
    if matrix.shape() != [3, 4] {
        return Err(PyValueError::new_err(format!(
            "Expected `matrix` to have shape (3, 4), got ({}, {})",
            matrix.shape()[0],
            matrix.shape()[1]
        )));
    }
    let m = slice2(matrix, "matrix")?;
    let p = [
        [m[0], m[1], m[2], m[3]],
        [m[4], m[5], m[6], m[7]],
        [m[8], m[9], m[10], m[11]],
    ];
    View::new(p, width, height).map_err(crate::conv::to_py_err)
}

fn flat3(m: [[f64; 3]; 3]) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}

/// Validates a view: `(normalized matrix (3, 4), source (3,), K, R, t)`.
#[pyfunction]
fn view_info<'py>(
    py: Python<'py>,
    matrix: PyReadonlyArray2<'py, f64>,
    width: usize,
    height: usize,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
)> {
    let v = view_of(&matrix, width, height)?;
    let (k, r, t) = v.decompose();
    Ok((
        vec2_to_py(py, v.matrix().iter().flatten().copied().collect(), 3, 4)?,
        vec1_to_py(py, v.source().to_vec()),
        vec2_to_py(py, flat3(k), 3, 3)?,
        vec2_to_py(py, flat3(r), 3, 3)?,
        vec1_to_py(py, t.to_vec()),
    ))
}

/// Pixels `(M, 2)` and depths `(M,)` of world points.
#[pyfunction]
fn project<'py>(
    py: Python<'py>,
    matrix: PyReadonlyArray2<'py, f64>,
    width: usize,
    height: usize,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
    let v = view_of(&matrix, width, height)?;
    let p = slice2(&points, "points")?;
    let (uv, w): (Vec<[f64; 2]>, Vec<f64>) = p
        .chunks_exact(3)
        .map(|c| v.project_point([c[0], c[1], c[2]]))
        .unzip();
    let n = uv.len();
    Ok((
        vec2_to_py(py, uv.into_iter().flatten().collect(), n, 2)?,
        vec1_to_py(py, w),
    ))
}

/// Unit ray directions `(M, 3)` from the source through pixels `(M, 2)`.
#[pyfunction]
fn ray_directions<'py>(
    py: Python<'py>,
    matrix: PyReadonlyArray2<'py, f64>,
    width: usize,
    height: usize,
    pixels: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v = view_of(&matrix, width, height)?;
    let p = slice2(&pixels, "pixels")?;
    let d: Vec<f64> = p
        .chunks_exact(2)
        .flat_map(|c| v.ray_direction([c[0], c[1]]))
        .collect();
    let n = d.len() / 3;
    vec2_to_py(py, d, n, 3)
}

/// Silhouette contours as a list of dicts.
#[pyfunction]
fn silhouette<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    matrix: PyReadonlyArray2<'py, f64>,
    width: usize,
    height: usize,
    outer_only: bool,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let v = view_of(&matrix, width, height)?;
    let inner = &mesh.inner;
    let contours = detached(py, || Ok(xray::silhouette(inner, &v, outer_only)))?;
    contours
        .into_iter()
        .map(|c| {
            let d = PyDict::new(py);
            let m = c.vertices.len();
            d.set_item(
                "vertices",
                vec1_to_py(py, c.vertices.iter().map(|&x| i64::from(x)).collect()),
            )?;
            d.set_item(
                "points",
                vec2_to_py(py, c.points.into_iter().flatten().collect(), m, 2)?,
            )?;
            d.set_item(
                "points3d",
                vec2_to_py(py, c.points3d.into_iter().flatten().collect(), m, 3)?,
            )?;
            let e: Vec<i64> = c
                .mesh_edges
                .iter()
                .flat_map(|x| [i64::from(x[0]), i64::from(x[1])])
                .collect();
            let ea = numpy::ndarray::Array2::from_shape_vec((m, 2), e)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            d.set_item("mesh_edges", numpy::IntoPyArray::into_pyarray(ea, py))?;
            d.set_item("closed", c.closed)?;
            d.set_item("on_boundary", vec1_to_py(py, c.on_boundary))?;
            d.set_item("gap", vec1_to_py(py, c.gap))?;
            Ok(d)
        })
        .collect()
}

/// `(height, width)` mask of the projected triangles.
#[pyfunction]
fn project_mask<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    matrix: PyReadonlyArray2<'py, f64>,
    width: usize,
    height: usize,
) -> PyResult<Bound<'py, PyArray2<bool>>> {
    let v = view_of(&matrix, width, height)?;
    let inner = &mesh.inner;
    let m = detached(py, || Ok(xray::project_mask(inner, &v)))?;
    let a = numpy::ndarray::Array2::from_shape_vec((height, width), m)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(numpy::IntoPyArray::into_pyarray(a, py))
}

/// DRR `(height, width)` float32.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn drr<'py>(
    py: Python<'py>,
    data: PyReadonlyArray3<'py, f64>,
    spacing: PyReadonlyArray1<'py, f64>,
    origin: PyReadonlyArray1<'py, f64>,
    direction: PyReadonlyArray2<'py, f64>,
    include: Option<PyReadonlyArray3<'py, bool>>,
    matrix: PyReadonlyArray2<'py, f64>,
    width: usize,
    height: usize,
    method: &str,
    step: f64,
    mu_water: Option<f64>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let v = view_of(&matrix, width, height)?;
    let sh = data.shape();
    let s = spacing
        .as_slice()
        .map_err(|_| PyValueError::new_err("Expected `spacing` to be contiguous"))?;
    let o = origin
        .as_slice()
        .map_err(|_| PyValueError::new_err("Expected `origin` to be contiguous"))?;
    let d = slice2(&direction, "direction")?;
    let grid = Grid::new(
        [sh[0], sh[1], sh[2]],
        [s[0], s[1], s[2]],
        [o[0], o[1], o[2]],
        [[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], d[8]]],
    )
    .map_err(crate::conv::to_py_err)?;
    let vals = data
        .as_slice()
        .map_err(|_| PyValueError::new_err("Expected `volume` data to be C-contiguous"))?;
    let inc = match &include {
        Some(m) => Some(
            m.as_slice()
                .map_err(|_| PyValueError::new_err("Expected `labels` to be C-contiguous"))?,
        ),
        None => None,
    };
    let method = match method {
        "siddon" => DrrMethod::Siddon,
        "trilinear" => DrrMethod::Trilinear { step },
        other => {
            return Err(PyValueError::new_err(format!(
                "Expected `method` to be 'siddon' or 'trilinear', got '{other}'"
            )))
        }
    };
    let opts = DrrOptions {
        method,
        attenuation: mu_water.map_or(Attenuation::Identity, Attenuation::Hounsfield),
    };
    let img = detached(py, || xray::drr(&grid, vals, inc, &v, &opts))?;
    let a = numpy::ndarray::Array2::from_shape_vec((height, width), img)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(numpy::IntoPyArray::into_pyarray(a, py))
}

/// Normalized cross-correlation.
#[pyfunction]
#[pyo3(signature = (a, b, mask=None))]
fn ncc(
    a: PyReadonlyArray1<'_, f64>,
    b: PyReadonlyArray1<'_, f64>,
    mask: Option<PyReadonlyArray1<'_, bool>>,
) -> PyResult<f64> {
    let (a, b) = (crate::conv::slice1(&a, "a")?, crate::conv::slice1(&b, "b")?);
    let m = match &mask {
        Some(m) => Some(crate::conv::slice1(m, "mask")?),
        None => None,
    };
    xray::normalized_cross_correlation(a, b, m).map_err(crate::conv::to_py_err)
}

/// Gradient correlation of two `(H, W)` images.
#[pyfunction]
fn gradient_correlation(
    a: PyReadonlyArray2<'_, f64>,
    b: PyReadonlyArray2<'_, f64>,
) -> PyResult<f64> {
    let w = a.shape()[1];
    let (sa, sb) = (slice2(&a, "a")?, slice2(&b, "b")?);
    xray::gradient_correlation(sa, sb, w).map_err(crate::conv::to_py_err)
}

/// Mutual information (nats).
#[pyfunction]
#[pyo3(signature = (a, b, bins, mask=None))]
fn mutual_information(
    a: PyReadonlyArray1<'_, f64>,
    b: PyReadonlyArray1<'_, f64>,
    bins: usize,
    mask: Option<PyReadonlyArray1<'_, bool>>,
) -> PyResult<f64> {
    let (a, b) = (crate::conv::slice1(&a, "a")?, crate::conv::slice1(&b, "b")?);
    let m = match &mask {
        Some(m) => Some(crate::conv::slice1(m, "mask")?),
        None => None,
    };
    xray::mutual_information(a, b, bins, m).map_err(crate::conv::to_py_err)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(view_info, m)?)?;
    m.add_function(wrap_pyfunction!(project, m)?)?;
    m.add_function(wrap_pyfunction!(ray_directions, m)?)?;
    m.add_function(wrap_pyfunction!(silhouette, m)?)?;
    m.add_function(wrap_pyfunction!(project_mask, m)?)?;
    m.add_function(wrap_pyfunction!(drr, m)?)?;
    m.add_function(wrap_pyfunction!(ncc, m)?)?;
    m.add_function(wrap_pyfunction!(gradient_correlation, m)?)?;
    m.add_function(wrap_pyfunction!(mutual_information, m)?)?;
    Ok(())
}
