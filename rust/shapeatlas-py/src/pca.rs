//! Bindings of `shapeatlas::pca`.

use crate::conv::{detached, mat_to_py, slice2, vec1_to_py, vec2_to_py, view};
use numpy::PyReadonlyArray2;
use numpy::PyUntypedArrayMethods;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::pca::{PcaMethod, PcaModel, PcaOptions};

/// Fits a PCA model to `data (N, p)`; returns a dict with `mean (p,)`, `basis (p, K)`,
/// `variance (K,)`, `scores (N, K)`, `total_variance`, `noise_variance`, `method`.
#[pyfunction]
#[pyo3(signature = (data, n_modes=None, variance_kept=None, method="auto"))]
fn pca_fit<'py>(
    py: Python<'py>,
    data: PyReadonlyArray2<'py, f64>,
    n_modes: Option<usize>,
    variance_kept: Option<f64>,
    method: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let method_e = match method {
        "auto" => PcaMethod::Auto,
        "svd" => PcaMethod::Svd,
        "gram" => PcaMethod::Gram,
        other => {
            return Err(PyValueError::new_err(format!(
                "Invalid value for `method`: expected one of 'auto', 'svd', 'gram', got '{other}'"
            )))
        }
    };
    let (n, p) = (data.shape()[0], data.shape()[1]);
    let s = slice2(&data, "data")?;
    let opts = PcaOptions {
        n_modes,
        variance_kept,
        method: method_e,
    };
    let used = match method_e {
        PcaMethod::Auto if p >= 4 * n => "gram",
        PcaMethod::Auto => "svd",
        PcaMethod::Svd => "svd",
        PcaMethod::Gram => "gram",
    };
    let model = detached(py, || PcaModel::fit(view(s, n, p), &opts))?;
    let d = PyDict::new(py);
    d.set_item("scores", mat_to_py(py, model.scores()))?;
    d.set_item("total_variance", model.total_variance())?;
    d.set_item("noise_variance", model.noise_variance())?;
    d.set_item("method", used)?;
    let k = model.n_modes();
    let (mean, basis, variance) = model.into_parts();
    d.set_item("mean", vec1_to_py(py, mean))?;
    d.set_item("basis", vec2_to_py(py, basis, p, k)?)?;
    d.set_item("variance", vec1_to_py(py, variance))?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(pca_fit, m)?)?;
    Ok(())
}
