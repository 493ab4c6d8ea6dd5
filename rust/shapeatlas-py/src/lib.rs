//! PyO3 bindings of the shapeatlas core, exposed as `shapeatlas._core`.
//!
//! This crate only converts arrays, releases the GIL around the numeric work (every call goes
//! through `conv::detached`, which also turns a panic into an exception), and maps the core's
//! typed errors to the package's exceptions: `ShapeatlasError` (a `ValueError`) and its
//! subclass `NumericalError` for singular or non-converging numerics. The Python package
//! converts arguments (dtype, contiguity, mesh-likes); the core validates them and its messages
//! name the argument.

// Binding signatures return tuples of numpy arrays; naming each tuple type adds nothing.
#![allow(clippy::type_complexity)]

use pyo3::prelude::*;

/// The extension's allocator. The numeric work allocates and frees buffers of a few MB on
/// every iteration (Jacobians, closest points, k-d trees) from several threads; glibc's
/// allocator returns them to the kernel and takes page faults to get them back (10–20 % of a
/// shape-model fit), mimalloc keeps them for reuse.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod appearance;
mod body;
mod conv;
mod density;
mod fitting;
mod mesh;
mod pca;
mod procrustes;
mod rbf;
mod registration;
mod spatial;
mod volume;
mod xray;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add(
        "ShapeatlasError",
        m.py().get_type::<conv::ShapeatlasError>(),
    )?;
    m.add("NumericalError", m.py().get_type::<conv::NumericalError>())?;
    appearance::register(m)?;
    body::register(m)?;
    density::register(m)?;
    pca::register(m)?;
    procrustes::register(m)?;
    rbf::register(m)?;
    mesh::register(m)?;
    volume::register(m)?;
    registration::register(m)?;
    fitting::register(m)?;
    spatial::register(m)?;
    xray::register(m)?;
    Ok(())
}
