//! PyO3 bindings of the shapeatlas core, exposed as `shapeatlas._core`.
//!
//! This crate only converts arrays, releases the GIL around the numeric work, and maps the
//! core's typed errors to Python exceptions. Validation of shapes and dtypes happens in the
//! Python package (one place, at the boundary); the core re-checks everything and its errors
//! arrive as `ValueError`s naming the argument.

use pyo3::prelude::*;

mod conv;
mod pca;
mod procrustes;
mod rbf;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    pca::register(m)?;
    procrustes::register(m)?;
    rbf::register(m)?;
    Ok(())
}
