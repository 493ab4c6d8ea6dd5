//! PyO3 bindings of the shapeatlas core, exposed as `shapeatlas._core`.
//!
//! This crate only converts arrays, releases the GIL around the numeric work, and maps the
//! core's typed errors to Python exceptions. Validation of shapes and dtypes happens in the
//! Python package (one place, at the boundary); the core re-checks everything and its errors
//! arrive as `ValueError`s naming the argument.

// Binding signatures return tuples of numpy arrays; naming each tuple type adds nothing.
#![allow(clippy::type_complexity)]

use pyo3::prelude::*;

mod conv;
mod mesh;
mod pca;
mod procrustes;
mod rbf;
mod registration;
mod volume;
mod xray;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    pca::register(m)?;
    procrustes::register(m)?;
    rbf::register(m)?;
    mesh::register(m)?;
    volume::register(m)?;
    registration::register(m)?;
    xray::register(m)?;
    Ok(())
}
