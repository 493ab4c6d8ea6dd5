//! Bindings of `shapeatlas::body`.

use crate::conv::{detached, err, fixed1, fixed2};
use crate::mesh::MeshCore;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use shapeatlas::body::{render_depth as core_render, DepthCamera};

/// The depth image `(height, width)` float32 (NaN: no hit) and the face seen at each pixel
/// (`(height, width)` uint32, `2**32 - 1`: none) of `mesh` seen by a pinhole camera with
/// intrinsics `fx, fy, cx, cy`, camera-to-world `rotation (3, 3)` and `centre (3,)`.
#[pyfunction]
#[pyo3(signature = (mesh, fx, fy, cx, cy, width, height, rotation, centre))]
#[allow(clippy::too_many_arguments)]
pub fn render_depth<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: usize,
    height: usize,
    rotation: PyReadonlyArray2<'_, f64>,
    centre: PyReadonlyArray1<'_, f64>,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<u32>>)> {
    let camera = DepthCamera {
        fx,
        fy,
        cx,
        cy,
        width,
        height,
        rotation: fixed2::<3, 3>(&rotation, "rotation")?,
        centre: fixed1::<3>(&centre, "centre")?,
    };
    let img = detached(py, || core_render(&mesh.inner, &camera))?;
    let shape = (height, width);
    let internal = |e: numpy::ndarray::ShapeError| {
        err(format!(
            "internal error in shapeatlas (please report it): {e}"
        ))
    };
    let depth = Array2::from_shape_vec(shape, img.depth).map_err(internal)?;
    let face = Array2::from_shape_vec(shape, img.face).map_err(internal)?;
    Ok((depth.into_pyarray(py), face.into_pyarray(py)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_depth, m)?)?;
    Ok(())
}
