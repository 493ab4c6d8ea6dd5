//! Array conversion, GIL release and error mapping shared by the binding modules.

use faer::MatRef;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    shapeatlas,
    ShapeatlasError,
    PyValueError,
    "Bad input or an ill-posed problem; the message names the argument, what was expected and \
     what came. A subclass of ValueError."
);
pyo3::create_exception!(
    shapeatlas,
    NumericalError,
    ShapeatlasError,
    "A singular or ill-conditioned system, or a decomposition that did not converge."
);

/// A `ShapeatlasError` with `msg`.
pub fn err(msg: impl Into<String>) -> PyErr {
    ShapeatlasError::new_err(msg.into())
}

/// Maps a core error to the package's exception: `NumericalError` for singular systems
/// (duplicate points included) or non-converging numerics, `ShapeatlasError` (a `ValueError`)
/// for everything else.
pub fn to_py_err(e: shapeatlas::Error) -> PyErr {
    match e {
        shapeatlas::Error::SingularSystem { .. }
        | shapeatlas::Error::DuplicatePoints { .. }
        | shapeatlas::Error::Numerical { .. } => NumericalError::new_err(e.to_string()),
        _ => ShapeatlasError::new_err(e.to_string()),
    }
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}

/// Runs `f` without the GIL; a core error becomes the package's exception and a panic a
/// `ShapeatlasError` saying it is an internal error, instead of crossing into Python.
pub fn detached<T: Send, F: Send + FnOnce() -> shapeatlas::Result<T>>(
    py: Python<'_>,
    f: F,
) -> PyResult<T> {
    let r = py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py_err(e)),
        Err(p) => Err(err(format!(
            "internal error in shapeatlas (please report it): {}",
            panic_message(p.as_ref())
        ))),
    }
}

/// A C-contiguous 2D array as a slice, or an error naming the argument (a Fortran-ordered
/// array is refused: its buffer is not row-major).
pub fn slice2<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray2<'_, T>,
    name: &str,
) -> PyResult<&'a [T]> {
    if !a.is_c_contiguous() {
        return Err(err(format!("Expected `{name}` to be a C-contiguous array")));
    }
    a.as_slice()
        .map_err(|_| err(format!("Expected `{name}` to be a C-contiguous array")))
}

/// A C-contiguous 3D array as a slice.
pub fn slice3<'a>(a: &'a PyReadonlyArray3<'_, f64>, name: &str) -> PyResult<&'a [f64]> {
    if !a.is_c_contiguous() {
        return Err(err(format!("Expected `{name}` to be a C-contiguous array")));
    }
    a.as_slice()
        .map_err(|_| err(format!("Expected `{name}` to be a C-contiguous array")))
}

/// A contiguous 1D array as a slice.
pub fn slice1<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray1<'_, T>,
    name: &str,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| err(format!("Expected `{name}` to be a contiguous array")))
}

/// A 1D array of exactly `N` values.
pub fn fixed1<const N: usize>(a: &PyReadonlyArray1<'_, f64>, name: &str) -> PyResult<[f64; N]> {
    let s = slice1(a, name)?;
    s.try_into().map_err(|_| {
        err(format!(
            "Expected `{name}` to have shape ({N},), got ({},)",
            s.len()
        ))
    })
}

/// A `(R, C)` array as nested fixed-size rows.
pub fn fixed2<const R: usize, const C: usize>(
    a: &PyReadonlyArray2<'_, f64>,
    name: &str,
) -> PyResult<[[f64; C]; R]> {
    let sh = a.shape();
    if sh != [R, C] {
        return Err(err(format!(
            "Expected `{name}` to have shape ({R}, {C}), got ({}, {})",
            sh[0], sh[1]
        )));
    }
    let s = slice2(a, name)?;
    Ok(std::array::from_fn(|i| {
        std::array::from_fn(|j| s[i * C + j])
    }))
}

/// A 3D similarity from optional `rotation (3, 3)` and `translation (3,)` (identity and zero
/// when absent) and a scale, as given: the core checks it where it is used. Shape errors
/// name `name` (the user's argument, e.g. `init`).
pub fn similarity3(
    rotation: Option<&PyReadonlyArray2<'_, f64>>,
    scale: f64,
    translation: Option<&PyReadonlyArray1<'_, f64>>,
    name: &str,
) -> PyResult<shapeatlas::Similarity> {
    use shapeatlas::nalgebra::{DMatrix, DVector};
    let r = match rotation {
        Some(a) => fixed2::<3, 3>(a, name)?,
        None => [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    };
    let t = match translation {
        Some(a) => fixed1::<3>(a, name)?,
        None => [0.0; 3],
    };
    Ok(shapeatlas::Similarity {
        rotation: DMatrix::from_fn(3, 3, |i, j| r[i][j]),
        scale,
        translation: DVector::from_column_slice(&t),
    })
}

/// `(rows, 3)` uint32 index triples (faces, triangles) as fixed-size rows, checking the
/// column count; `rows` names the row count in the message (`"F"`, `"T"`).
pub fn triples(a: &PyReadonlyArray2<'_, u32>, name: &str, rows: &str) -> PyResult<Vec<[u32; 3]>> {
    let sh = a.shape();
    if sh[1] != 3 {
        return Err(err(format!(
            "Expected `{name}` to have shape ({rows}, 3), got ({}, {})",
            sh[0], sh[1]
        )));
    }
    Ok(slice2(a, name)?
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect())
}

/// `(n, D)` finite points as fixed-size rows, checking the column count.
pub fn points<const D: usize>(
    a: &PyReadonlyArray2<'_, f64>,
    name: &str,
) -> PyResult<Vec<[f64; D]>> {
    let rows = rows::<D>(a, name)?;
    if let Some(i) = rows.as_flattened().iter().position(|v| !v.is_finite()) {
        return Err(err(format!(
            "Expected `{name}` to contain only finite values, got a non-finite value in row {}",
            i / D
        )));
    }
    Ok(rows.to_vec())
}

/// A C-contiguous `(n, D)` array borrowed as `n` rows of `D`, without a copy (finiteness is
/// left to the core).
pub fn rows<'a, const D: usize>(
    a: &'a PyReadonlyArray2<'_, f64>,
    name: &str,
) -> PyResult<&'a [[f64; D]]> {
    let sh = a.shape();
    if sh[1] != D {
        return Err(err(format!(
            "Expected `{name}` to have shape (n, {D}), got ({}, {})",
            sh[0], sh[1]
        )));
    }
    Ok(slice2(a, name)?.as_chunks::<D>().0)
}

/// A 3D float32 or float64 numpy array, C or Fortran order, borrowed for the core without a
/// copy.
pub enum VolumeData<'py> {
    F32(PyReadonlyArray3<'py, f32>),
    F64(PyReadonlyArray3<'py, f64>),
}

impl<'py> VolumeData<'py> {
    /// Borrows `obj` (a float32/float64 array of 3 dimensions, C- or F-contiguous).
    pub fn extract(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Self> {
        if let Ok(a) = obj.extract::<PyReadonlyArray3<'py, f32>>() {
            return Ok(Self::F32(a));
        }
        if let Ok(a) = obj.extract::<PyReadonlyArray3<'py, f64>>() {
            return Ok(Self::F64(a));
        }
        Err(err(format!(
            "Expected `{name}` to be a 3D float32 or float64 array"
        )))
    }

    /// The core's view of the values.
    pub fn voxels(&self, name: &'static str) -> PyResult<shapeatlas::volume::Voxels<'_>> {
        use shapeatlas::volume::{Order, VoxelSlice, Voxels};
        fn order_of<T: numpy::Element>(a: &PyReadonlyArray3<'_, T>, name: &str) -> PyResult<Order> {
            if a.is_c_contiguous() {
                Ok(Order::C)
            } else if a.is_fortran_contiguous() {
                Ok(Order::F)
            } else {
                Err(err(format!(
                    "Expected `{name}` to be a C- or Fortran-contiguous array"
                )))
            }
        }
        let (values, shape, order) = match self {
            Self::F32(a) => (
                VoxelSlice::F32(
                    a.as_slice()
                        .map_err(|_| err(format!("Expected `{name}` to be contiguous")))?,
                ),
                a.shape(),
                order_of(a, name)?,
            ),
            Self::F64(a) => (
                VoxelSlice::F64(
                    a.as_slice()
                        .map_err(|_| err(format!("Expected `{name}` to be contiguous")))?,
                ),
                a.shape(),
                order_of(a, name)?,
            ),
        };
        Voxels::new(name, values, [shape[0], shape[1], shape[2]], order).map_err(to_py_err)
    }

    /// Whether the buffer is Fortran-ordered (and not also C-ordered).
    pub fn is_fortran(&self) -> bool {
        match self {
            Self::F32(a) => !a.is_c_contiguous() && a.is_fortran_contiguous(),
            Self::F64(a) => !a.is_c_contiguous() && a.is_fortran_contiguous(),
        }
    }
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
    let a = Array2::from_shape_vec((n, d), v).map_err(|e| {
        err(format!(
            "internal error in shapeatlas (please report it): {e}"
        ))
    })?;
    Ok(a.into_pyarray(py))
}

/// A row-major buffer as a `(n, a, b)` numpy array.
pub fn vec3_to_py(
    py: Python<'_>,
    v: Vec<f64>,
    shape: (usize, usize, usize),
) -> PyResult<Bound<'_, PyArray3<f64>>> {
    let a = Array3::from_shape_vec(shape, v).map_err(|e| {
        err(format!(
            "internal error in shapeatlas (please report it): {e}"
        ))
    })?;
    Ok(a.into_pyarray(py))
}

/// A vector as a 1D numpy array.
pub fn vec1_to_py<T: numpy::Element>(py: Python<'_>, v: Vec<T>) -> Bound<'_, PyArray1<T>> {
    Array1::from_vec(v).into_pyarray(py)
}

/// `(N, 3)` points as a numpy array.
pub fn p3s_to_py<'py>(py: Python<'py>, v: &[[f64; 3]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    vec2_to_py(py, v.iter().flatten().copied().collect(), v.len(), 3)
}

/// A 3D similarity's `rotation (3, 3)` and `translation (3,)` as numpy arrays (and its scale).
pub fn similarity_to_py<'py>(
    py: Python<'py>,
    tr: &shapeatlas::Similarity,
) -> PyResult<(Bound<'py, PyArray2<f64>>, f64, Bound<'py, PyArray1<f64>>)> {
    let rot: Vec<f64> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| tr.rotation[(i, j)])
        .collect();
    Ok((
        vec2_to_py(py, rot, 3, 3)?,
        tr.scale,
        vec1_to_py(py, tr.translation.iter().copied().collect()),
    ))
}

/// Sets `rotation`, `scale` and `translation` of a result dict from a 3D similarity.
pub fn set_similarity(
    out: &Bound<'_, pyo3::types::PyDict>,
    tr: &shapeatlas::Similarity,
) -> PyResult<()> {
    let (r, s, t) = similarity_to_py(out.py(), tr)?;
    out.set_item("rotation", r)?;
    out.set_item("scale", s)?;
    out.set_item("translation", t)
}
