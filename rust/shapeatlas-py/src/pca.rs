//! Bindings of `shapeatlas::pca`: the model object, owned by Rust, created once.

use crate::conv::{detached, err, mat_to_py, slice2, vec1_to_py, vec2_to_py, view};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use shapeatlas::pca::{GramAccumulator, PcaMethod, PcaModel, PcaOptions, StreamedModes};

/// A PCA shape model (`shapeatlas::PcaModel`); `shapeatlas.ShapeModel` wraps it.
#[pyclass(name = "PcaModel", module = "shapeatlas._core", frozen)]
pub struct PyPcaModel {
    pub inner: PcaModel,
    method: &'static str,
}

fn method_of(method: &str) -> PyResult<PcaMethod> {
    match method {
        "auto" => Ok(PcaMethod::Auto),
        "svd" => Ok(PcaMethod::Svd),
        "gram" => Ok(PcaMethod::Gram),
        other => Err(err(format!(
            "Expected `method` to be one of 'auto', 'svd', 'gram', got '{other}'"
        ))),
    }
}

#[pymethods]
impl PyPcaModel {
    /// Fits the model of the rows of `data (N, p)`.
    #[staticmethod]
    #[pyo3(signature = (data, *, n_modes=None, variance_kept=None, method="auto"))]
    fn fit(
        py: Python<'_>,
        data: PyReadonlyArray2<'_, f64>,
        n_modes: Option<usize>,
        variance_kept: Option<f64>,
        method: &str,
    ) -> PyResult<Self> {
        let method_e = method_of(method)?;
        let (n, p) = (data.shape()[0], data.shape()[1]);
        let s = slice2(&data, "shapes")?;
        let opts = PcaOptions {
            n_modes,
            variance_kept,
            method: method_e,
        };
        let inner = detached(py, || PcaModel::fit(view(s, n, p), &opts))?;
        let used = match method_e {
            PcaMethod::Auto if p >= 4 * n => "gram",
            PcaMethod::Auto => "svd",
            PcaMethod::Svd => "svd",
            PcaMethod::Gram => "gram",
        };
        Ok(Self {
            inner,
            method: used,
        })
    }

    /// A model from its parts: `mean (p,)`, `basis (p, K)`, `variance (K,)`, optional
    /// `scores (N, K)`.
    #[staticmethod]
    #[pyo3(signature = (mean, basis, variance, *, total_variance=None, noise_variance=0.0, scores=None))]
    fn from_parts(
        py: Python<'_>,
        mean: PyReadonlyArray1<'_, f64>,
        basis: PyReadonlyArray2<'_, f64>,
        variance: PyReadonlyArray1<'_, f64>,
        total_variance: Option<f64>,
        noise_variance: f64,
        scores: Option<PyReadonlyArray2<'_, f64>>,
    ) -> PyResult<Self> {
        let mean = crate::conv::slice1(&mean, "mean")?.to_vec();
        let var = crate::conv::slice1(&variance, "variance")?.to_vec();
        let (p, k) = (basis.shape()[0], basis.shape()[1]);
        let b = slice2(&basis, "basis")?;
        let total = total_variance.unwrap_or_else(|| var.iter().sum());
        let sc = match &scores {
            Some(a) => Some((slice2(a, "scores")?, a.shape()[0], a.shape()[1])),
            None => None,
        };
        let inner = detached(py, || {
            let m = PcaModel::from_parts(mean, view(b, p, k), var, total, noise_variance)?;
            match sc {
                Some((s, n, c)) => m.with_scores(view(s, n, c)),
                None => Ok(m),
            }
        })?;
        Ok(Self {
            inner,
            method: "given",
        })
    }

    /// `(p,)` mean.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1_to_py(py, self.inner.mean().to_vec())
    }

    /// `(p, K)` orthonormal modes.
    #[getter]
    fn basis<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let b = self.inner.basis();
        // one copy of the row-major buffer into numpy's memory
        PyArray1::from_slice(py, self.inner.basis_row_major()).reshape([b.nrows(), b.ncols()])
    }

    /// `(K,)` variances, decreasing.
    #[getter]
    fn variance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1_to_py(py, self.inner.variance().to_vec())
    }

    /// `(N, K)` standardized coefficients of the training shapes (`(0, K)` when unknown).
    #[getter]
    fn scores<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, self.inner.scores())
    }

    /// Total variance of the training population.
    #[getter]
    fn total_variance(&self) -> f64 {
        self.inner.total_variance()
    }

    /// Isotropic noise variance.
    #[getter]
    fn noise_variance(&self) -> f64 {
        self.inner.noise_variance()
    }

    /// `"svd"`, `"gram"` or `"given"`.
    #[getter]
    fn method(&self) -> &'static str {
        self.method
    }

    /// Number of modes `K`.
    #[getter]
    fn n_modes(&self) -> usize {
        self.inner.n_modes()
    }

    /// Length `p` of a shape vector.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    /// Standardized coefficients `(M, K)` of the rows of `shapes (M, p)`.
    fn project<'py>(
        &self,
        py: Python<'py>,
        shapes: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (m, p) = (shapes.shape()[0], shapes.shape()[1]);
        let s = slice2(&shapes, "shape")?;
        let r = detached(py, || self.inner.project_rows(view(s, m, p)))?;
        Ok(mat_to_py(py, r.as_ref()))
    }

    /// Shapes `(M, p)` of the rows of standardized coefficients `beta (M, k)`, `k <= K`.
    fn instance<'py>(
        &self,
        py: Python<'py>,
        beta: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (m, k) = (beta.shape()[0], beta.shape()[1]);
        let b = slice2(&beta, "beta")?;
        let r = detached(py, || self.inner.instance_rows(view(b, m, k)))?;
        Ok(mat_to_py(py, r.as_ref()))
    }

    /// `n` random shapes `(n, p)` with `beta ~ N(0, I)`, reproducible for `seed`.
    fn sample<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        seed: u64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let r = detached(py, || self.inner.sample(n, seed))?;
        Ok(mat_to_py(py, r.as_ref()))
    }

    /// The posterior model given observed `points (M, dim)` of the points `indices (M,)`,
    /// with observation noise variance `noise_variance`.
    fn posterior(
        &self,
        py: Python<'_>,
        indices: PyReadonlyArray1<'_, u64>,
        points: PyReadonlyArray2<'_, f64>,
        dim: usize,
        noise_variance: f64,
    ) -> PyResult<Self> {
        let idx: Vec<usize> = crate::conv::slice1(&indices, "indices")?
            .iter()
            .map(|&i| usize::try_from(i).unwrap_or(usize::MAX))
            .collect();
        let (m, d) = (points.shape()[0], points.shape()[1]);
        let p = slice2(&points, "points")?;
        let inner = detached(py, || {
            self.inner
                .posterior(&idx, view(p, m, d), dim, noise_variance)
        })?;
        Ok(Self {
            inner,
            method: "posterior",
        })
    }

    /// Standard deviation `(V,)` of each point (`dim` coordinates per point).
    fn point_std<'py>(&self, py: Python<'py>, dim: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let r = detached(py, || self.inner.point_std(dim))?;
        Ok(vec1_to_py(py, r))
    }

    /// `(dim, dim)` covariance of point `index`.
    fn point_covariance<'py>(
        &self,
        py: Python<'py>,
        index: usize,
        dim: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let r = detached(py, || self.inner.point_covariance(index, dim))?;
        vec2_to_py(py, r, dim, dim)
    }

    /// The model restricted to its first `k` modes.
    fn truncate(&self, py: Python<'_>, k: usize) -> PyResult<Self> {
        let inner = detached(py, || self.inner.truncate(k))?;
        Ok(Self {
            inner,
            method: self.method,
        })
    }
}

/// First pass of the streamed build (`shapeatlas::pca::GramAccumulator`): column blocks of
/// every shape, in order.
#[pyclass(name = "GramAccumulator", module = "shapeatlas._core")]
pub struct PyGramAccumulator {
    inner: Option<GramAccumulator>,
}

fn used_up() -> PyErr {
    err("this accumulator was already finished")
}

#[pymethods]
impl PyGramAccumulator {
    #[new]
    fn new(py: Python<'_>, n_shapes: usize, n_coords: usize) -> PyResult<Self> {
        let inner = detached(py, || GramAccumulator::new(n_shapes, n_coords))?;
        Ok(Self { inner: Some(inner) })
    }

    /// An accumulator of a Gram matrix computed elsewhere: `gram (N, N)` of the centred data,
    /// `mean (p,)`, the total sum of squares and the largest magnitude of the data.
    #[staticmethod]
    fn from_gram(
        py: Python<'_>,
        gram: PyReadonlyArray2<'_, f64>,
        mean: PyReadonlyArray1<'_, f64>,
        total_ss: f64,
        max_abs: f64,
    ) -> PyResult<Self> {
        let (n, m) = (gram.shape()[0], gram.shape()[1]);
        let g = slice2(&gram, "gram")?;
        let mean = crate::conv::slice1(&mean, "mean")?.to_vec();
        let inner = detached(py, || {
            GramAccumulator::from_gram(view(g, n, m), mean, total_ss, max_abs)
        })?;
        Ok(Self { inner: Some(inner) })
    }

    /// Adds `block (N, c)`: the next `c` coordinates of every shape.
    fn add_columns(&mut self, py: Python<'_>, block: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let (n, c) = (block.shape()[0], block.shape()[1]);
        let s = slice2(&block, "block")?;
        let acc = self.inner.as_mut().ok_or_else(used_up)?;
        detached(py, || acc.add_columns(view(s, n, c)))
    }

    /// Columns added so far.
    #[getter]
    fn columns_done(&self) -> PyResult<usize> {
        Ok(self.inner.as_ref().ok_or_else(used_up)?.columns_done())
    }

    /// The modes kept (the accumulator is used up): the second pass adds the same blocks.
    #[pyo3(signature = (*, n_modes=None, variance_kept=None))]
    fn finish(
        &mut self,
        py: Python<'_>,
        n_modes: Option<usize>,
        variance_kept: Option<f64>,
    ) -> PyResult<PyStreamedModes> {
        let acc = self.inner.take().ok_or_else(used_up)?;
        let opts = PcaOptions {
            n_modes,
            variance_kept,
            method: PcaMethod::Gram,
        };
        let inner = detached(py, || acc.finish(&opts))?;
        Ok(PyStreamedModes { inner: Some(inner) })
    }
}

/// Second pass of the streamed build (`shapeatlas::pca::StreamedModes`).
#[pyclass(name = "StreamedModes", module = "shapeatlas._core")]
pub struct PyStreamedModes {
    inner: Option<StreamedModes>,
}

#[pymethods]
impl PyStreamedModes {
    /// Adds the next block (the same blocks as the first pass, in order).
    fn add_columns(&mut self, py: Python<'_>, block: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let (n, c) = (block.shape()[0], block.shape()[1]);
        let s = slice2(&block, "block")?;
        let modes = self.inner.as_mut().ok_or_else(used_up)?;
        detached(py, || modes.add_columns(view(s, n, c)))
    }

    /// Number of modes kept.
    #[getter]
    fn n_modes(&self) -> PyResult<usize> {
        Ok(self.inner.as_ref().ok_or_else(used_up)?.n_modes())
    }

    /// The model, once every block was added.
    fn finish(&mut self, py: Python<'_>) -> PyResult<PyPcaModel> {
        let modes = self.inner.take().ok_or_else(used_up)?;
        let inner = detached(py, || modes.finish())?;
        Ok(PyPcaModel {
            inner,
            method: "gram",
        })
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPcaModel>()?;
    m.add_class::<PyGramAccumulator>()?;
    m.add_class::<PyStreamedModes>()?;
    Ok(())
}
