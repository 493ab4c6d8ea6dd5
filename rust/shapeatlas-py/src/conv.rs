//! Array conversion, GIL release and error mapping shared by the binding modules.

use faer::MatRef;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// Maps a core error to `ValueError` with the core's message.
pub fn to_py_err(e: shapeatlas::Error) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Runs `f` without the GIL; a panic becomes a `RuntimeError` instead of crossing into Python.
pub fn detached<T: Send, F: Send + FnOnce() -> shapeatlas::Result<T>>(
    py: Python<'_>,
    f: F,
) -> PyResult<T> {
    let r = py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py_err(e)),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(PyRuntimeError::new_err(format!(
                "internal error in shapeatlas (please report it): {msg}"
            )))
        }
    }
}

/// A C-contiguous 2D array as a slice, or a `ValueError` naming the argument.
pub fn slice2<'a>(a: &'a PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<&'a [f64]> {
    a.as_slice().map_err(|_| {
        PyValueError::new_err(format!(
            "Expected `{name}` to be a C-contiguous float64 array"
        ))
    })
}

/// A C-contiguous 3D array as a slice.
pub fn slice3<'a>(a: &'a PyReadonlyArray3<'_, f64>, name: &str) -> PyResult<&'a [f64]> {
    a.as_slice().map_err(|_| {
        PyValueError::new_err(format!(
            "Expected `{name}` to be a C-contiguous float64 array"
        ))
    })
}

/// A contiguous 1D array as a slice.
pub fn slice1<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray1<'_, T>,
    name: &str,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| PyValueError::new_err(format!("Expected `{name}` to be a contiguous array")))
}

/// A row-major `(n, d)` view of a slice.
pub fn view(s: &[f64], n: usize, d: usize) -> MatRef<'_, f64> {
    MatRef::from_row_major_slice(s, n, d)
}

/// A faer matrix as a numpy array: Fortran-ordered (a plain copy of the columns) when the
/// matrix is column-major, C-ordered otherwise. Callers that need C order convert with
/// `np.ascontiguousarray`, whose blocked transpose is faster than a strided copy here.
pub fn mat_to_py<'py>(py: Python<'py>, m: MatRef<'_, f64>) -> Bound<'py, PyArray2<f64>> {
    use numpy::ndarray::ShapeBuilder;
    let (r, c) = m.shape();
    if m.row_stride() == 1 {
        let mut v = Vec::with_capacity(r * c);
        for j in 0..c {
            v.extend((0..r).map(|i| m[(i, j)]));
        }
        if let Ok(a) = Array2::from_shape_vec((r, c).f(), v) {
            return a.into_pyarray(py);
        }
    }
    let a = Array2::from_shape_fn((r, c), |(i, j)| m[(i, j)]);
    a.into_pyarray(py)
}

/// A row-major buffer as a `(n, d)` numpy array.
pub fn vec2_to_py(
    py: Python<'_>,
    v: Vec<f64>,
    n: usize,
    d: usize,
) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let a = Array2::from_shape_vec((n, d), v)
        .map_err(|e| PyRuntimeError::new_err(format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A row-major buffer as a `(n, a, b)` numpy array.
pub fn vec3_to_py(
    py: Python<'_>,
    v: Vec<f64>,
    shape: (usize, usize, usize),
) -> PyResult<Bound<'_, PyArray3<f64>>> {
    let a = Array3::from_shape_vec(shape, v)
        .map_err(|e| PyRuntimeError::new_err(format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A vector as a 1D numpy array.
pub fn vec1_to_py<T: numpy::Element>(py: Python<'_>, v: Vec<T>) -> Bound<'_, PyArray1<T>> {
    Array1::from_vec(v).into_pyarray(py)
}
