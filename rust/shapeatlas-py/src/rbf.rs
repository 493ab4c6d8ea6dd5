//! Bindings of `shapeatlas::rbf`.

use crate::conv::{detached, slice1, slice2, vec1_to_py, vec2_to_py, view};
use numpy::PyUntypedArrayMethods;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use shapeatlas::rbf::{Centers, Kernel, Rbf, RbfOptions};

/// A fitted RBF interpolant (immutable).
#[pyclass(frozen, module = "shapeatlas._core")]
pub struct RbfCore {
    inner: Rbf,
}

#[pymethods]
impl RbfCore {
    /// Fits the interpolant of `target (n, k)` at `source (n, D)`.
    #[new]
    #[pyo3(signature = (source, target, kernel, epsilon, smoothing, degree, center_indices=None, n_centers=None, chunk_rows=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        source: PyReadonlyArray2<'_, f64>,
        target: PyReadonlyArray2<'_, f64>,
        kernel: &str,
        epsilon: Option<f64>,
        smoothing: PyReadonlyArray1<'_, f64>,
        degree: i32,
        center_indices: Option<PyReadonlyArray1<'_, u64>>,
        n_centers: Option<usize>,
        chunk_rows: usize,
    ) -> PyResult<Self> {
        let kernel: Kernel = kernel.parse().map_err(crate::conv::to_py_err)?;
        let (n, d) = (source.shape()[0], source.shape()[1]);
        let (nt, k) = (target.shape()[0], target.shape()[1]);
        let s = slice2(&source, "source")?;
        let t = slice2(&target, "target")?;
        let centers = match (&center_indices, n_centers) {
            (Some(ix), _) => {
                Centers::Indices(slice1(ix, "centers")?.iter().map(|&i| i as usize).collect())
            }
            (None, Some(m)) => Centers::Count(m),
            (None, None) => Centers::All,
        };
        let opts = RbfOptions {
            kernel,
            epsilon,
            smoothing: slice1(&smoothing, "smoothing")?.to_vec(),
            degree,
            centers,
            chunk_rows,
        };
        let inner = detached(py, || Rbf::fit(view(s, n, d), view(t, nt, k), &opts))?;
        Ok(Self { inner })
    }

    /// Evaluates at `points (M, D)`; returns `(M, k)`.
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = points.shape()[0];
        let x = slice2(&points, "points")?;
        let out = PyArray2::<f64>::zeros(py, [m, self.inner.out_dim()], false);
        {
            let mut rw = out.readwrite();
            let o = rw.as_slice_mut().map_err(|_| {
                crate::conv::err(
                    "internal error in shapeatlas (please report it): output not contiguous",
                )
            })?;
            let inner = &self.inner;
            detached(py, || inner.evaluate_into(x, o))?;
        }
        Ok(out)
    }

    /// Kernel name.
    #[getter]
    fn kernel(&self) -> &'static str {
        self.inner.kernel().name()
    }
    /// Shape parameter in use (support radius for Wendland).
    #[getter]
    fn epsilon(&self) -> f64 {
        self.inner.epsilon()
    }
    /// Input dimension.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    /// Output dimension.
    #[getter]
    fn out_dim(&self) -> usize {
        self.inner.out_dim()
    }
    /// Centres `(m, D)`.
    #[getter]
    fn centers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self.inner.centers().to_vec();
        let m = c.len() / self.inner.dim();
        vec2_to_py(py, c, m, self.inner.dim())
    }
    /// Indices of the centres into the source, or None when every source point is a centre.
    #[getter]
    fn center_indices<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<u64>>> {
        self.inner
            .center_indices()
            .map(|v| vec1_to_py(py, v.iter().map(|&i| i as u64).collect()))
    }
    /// Kernel weights `(m, k)`.
    #[getter]
    fn coefficients<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self.inner.coefficients().to_vec();
        let m = c.len() / self.inner.out_dim();
        vec2_to_py(py, c, m, self.inner.out_dim())
    }
    /// Polynomial coefficients `(q, k)` in the normalized monomial basis.
    #[getter]
    fn polynomial_coefficients<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self.inner.polynomial_coefficients().to_vec();
        let q = c.len() / self.inner.out_dim();
        vec2_to_py(py, c, q, self.inner.out_dim())
    }
    /// Monomial exponents `(q, D)`.
    #[getter]
    fn powers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = &self.inner.polynomial().powers;
        let v: Vec<f64> = p.iter().flat_map(|r| r.iter().map(|&e| e as f64)).collect();
        vec2_to_py(py, v, p.len(), self.inner.dim())
    }
    /// Shift of the normalized polynomial coordinates `(D,)`.
    #[getter]
    fn shift<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1_to_py(py, self.inner.polynomial().shift.clone())
    }
    /// Scale of the normalized polynomial coordinates `(D,)`.
    #[getter]
    fn scale<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1_to_py(py, self.inner.polynomial().scale.clone())
    }
    /// Affine part `(D+1, k)`: constant row, then the linear map.
    #[getter]
    fn affine<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        vec2_to_py(
            py,
            self.inner.affine(),
            self.inner.dim() + 1,
            self.inner.out_dim(),
        )
    }
}

/// The core's kernels: `(name, scale_invariant, min_degree)` for each.
#[pyfunction]
fn kernels() -> Vec<(&'static str, bool, i32)> {
    shapeatlas::rbf::Kernel::ALL
        .iter()
        .map(|k| (k.name(), k.is_scale_invariant(), k.min_degree()))
        .collect()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(kernels, m)?)?;
    m.add_class::<RbfCore>()?;
    Ok(())
}
