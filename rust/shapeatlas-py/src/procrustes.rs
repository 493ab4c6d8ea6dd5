//! Bindings of `shapeatlas::procrustes`.

use crate::conv::{
    detached, mat_to_py, slice1, slice2, slice3, to_py_err, vec1_to_py, vec2_to_py, vec3_to_py,
    view,
};
use numpy::PyUntypedArrayMethods;
use numpy::{PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use shapeatlas::faer::MatRef;
use shapeatlas::nalgebra::{DMatrix, DVector};
use shapeatlas::procrustes::{
    fit_similarity, generalized_procrustes, GpaOptions, ProcrustesOptions, Similarity,
};

fn rot_vec(t: &Similarity) -> Vec<f64> {
    let d = t.dim();
    let mut v = Vec::with_capacity(d * d);
    for i in 0..d {
        for j in 0..d {
            v.push(t.rotation[(i, j)]);
        }
    }
    v
}

/// A similarity transform `y = s R x + t` (`shapeatlas::Similarity`), checked once;
/// `shapeatlas.SimilarityTransform` wraps it.
#[pyclass(name = "SimilarityCore", module = "shapeatlas._core", frozen)]
pub struct SimilarityCore {
    pub inner: Similarity,
}

#[pymethods]
impl SimilarityCore {
    /// From `rotation (D, D)` (orthogonal), `scale > 0` and `translation (D,)`.
    #[new]
    fn new(
        rotation: PyReadonlyArray2<'_, f64>,
        scale: f64,
        translation: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Self> {
        let (r, c) = (rotation.shape()[0], rotation.shape()[1]);
        let rs = slice2(&rotation, "rotation")?;
        let t = slice1(&translation, "translation")?;
        let inner = Similarity::new(
            DMatrix::from_row_slice(r, c, rs),
            scale,
            DVector::from_column_slice(t),
        )
        .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// From a `(D+1, D+1)` homogeneous matrix `[[s R, t], [0, 1]]`.
    #[staticmethod]
    fn from_matrix(matrix: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let (r, c) = (matrix.shape()[0], matrix.shape()[1]);
        let m = slice2(&matrix, "matrix")?;
        let inner = Similarity::from_matrix(view(m, r, c)).map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// `(D, D)` rotation.
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let d = self.inner.dim();
        vec2_to_py(py, rot_vec(&self.inner), d, d)
    }

    /// Isotropic scale.
    #[getter]
    fn scale(&self) -> f64 {
        self.inner.scale
    }

    /// `(D,)` translation.
    #[getter]
    fn translation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1_to_py(py, self.inner.translation.iter().copied().collect())
    }

    /// `(D+1, D+1)` homogeneous matrix.
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.inner.matrix();
        let d = m.nrows();
        let v: Vec<f64> = (0..d)
            .flat_map(|i| (0..d).map(move |j| (i, j)))
            .map(|(i, j)| m[(i, j)])
            .collect();
        vec2_to_py(py, v, d, d)
    }

    /// `points (n, D)` transformed.
    fn apply<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, d) = (points.shape()[0], points.shape()[1]);
        let p = slice2(&points, "points")?;
        let inner = &self.inner;
        let r = detached(py, || inner.apply(view(p, n, d)))?;
        Ok(mat_to_py(py, r.as_ref()))
    }

    /// The inverse transform.
    fn inverse(&self) -> Self {
        Self {
            inner: self.inner.inverse(),
        }
    }

    /// `self ∘ other` (apply `other` first).
    fn compose(&self, other: &SimilarityCore) -> PyResult<Self> {
        if other.inner.dim() != self.inner.dim() {
            return Err(crate::conv::err(format!(
                "Expected `other` to be a {}D similarity, got a {}D one",
                self.inner.dim(),
                other.inner.dim()
            )));
        }
        Ok(Self {
            inner: self.inner.compose(&other.inner),
        })
    }
}

type SimilarityParts<'py> = (
    Bound<'py, PyArray2<f64>>,
    f64,
    Bound<'py, PyArray1<f64>>,
    f64,
);

/// Similarity fit of `source (n, D)` onto `target (n, D)`; returns
/// `(rotation (D, D), scale, translation (D,), rms)`.
#[pyfunction]
#[pyo3(signature = (source, target, weights=None, scaling=true, reflection=false))]
fn procrustes_fit<'py>(
    py: Python<'py>,
    source: PyReadonlyArray2<'py, f64>,
    target: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    scaling: bool,
    reflection: bool,
) -> PyResult<SimilarityParts<'py>> {
    let (n, d) = (source.shape()[0], source.shape()[1]);
    let (nt, dt) = (target.shape()[0], target.shape()[1]);
    let s = slice2(&source, "source")?;
    let t = slice2(&target, "target")?;
    let w = match &weights {
        Some(w) => Some(slice1(w, "weights")?),
        None => None,
    };
    let opts = ProcrustesOptions {
        scaling,
        reflection,
    };
    let (tr, rms) = detached(py, || {
        fit_similarity(view(s, n, d), view(t, nt, dt), w, &opts)
    })?;
    Ok((
        vec2_to_py(py, rot_vec(&tr), d, d)?,
        tr.scale,
        vec1_to_py(py, tr.translation.iter().copied().collect()),
        rms,
    ))
}

type GpaParts<'py> = (
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    usize,
    bool,
);

/// Generalized Procrustes analysis of `shapes (N, V, D)`; returns `(aligned (N, V, D),
/// mean (V, D), rotations (N, D, D), scales (N,), translations (N, D), iterations, converged)`.
#[pyfunction]
#[pyo3(signature = (shapes, scaling=true, tol=1e-10, max_iter=100))]
fn gpa<'py>(
    py: Python<'py>,
    shapes: PyReadonlyArray3<'py, f64>,
    scaling: bool,
    tol: f64,
    max_iter: usize,
) -> PyResult<GpaParts<'py>> {
    let sh = shapes.shape();
    let (n, v, d) = (sh[0], sh[1], sh[2]);
    let s = slice3(&shapes, "shapes")?;
    let opts = GpaOptions {
        scaling,
        tol,
        max_iter,
    };
    let r = detached(py, || {
        let views: Vec<MatRef<'_, f64>> = (0..n)
            .map(|i| view(&s[i * v * d..(i + 1) * v * d], v, d))
            .collect();
        generalized_procrustes(&views, &opts)
    })?;
    let mut aligned = Vec::with_capacity(n * v * d);
    for a in &r.aligned {
        for i in 0..v {
            for j in 0..d {
                aligned.push(a[(i, j)]);
            }
        }
    }
    let mut mean = Vec::with_capacity(v * d);
    for i in 0..v {
        for j in 0..d {
            mean.push(r.mean[(i, j)]);
        }
    }
    let rots: Vec<f64> = r.transforms.iter().flat_map(rot_vec).collect();
    let scales: Vec<f64> = r.transforms.iter().map(|t| t.scale).collect();
    let trans: Vec<f64> = r
        .transforms
        .iter()
        .flat_map(|t| t.translation.iter().copied().collect::<Vec<_>>())
        .collect();
    Ok((
        vec3_to_py(py, aligned, (n, v, d))?,
        vec2_to_py(py, mean, v, d)?,
        vec3_to_py(py, rots, (n, d, d))?,
        vec1_to_py(py, scales),
        vec2_to_py(py, trans, n, d)?,
        r.iterations,
        r.converged,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<SimilarityCore>()?;
    m.add_function(wrap_pyfunction!(procrustes_fit, m)?)?;
    m.add_function(wrap_pyfunction!(gpa, m)?)?;
    Ok(())
}
