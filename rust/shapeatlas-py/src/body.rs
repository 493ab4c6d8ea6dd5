//! Bindings of `shapeatlas::body`.

use crate::conv::{
    detached, err, fixed1, fixed2, p3s_to_py, points, slice2, vec1_to_py, vec2_to_py,
};
use crate::mesh::MeshCore;
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use shapeatlas::body::{
    blend, depth_mesh as core_depth_mesh, render_depth as core_render,
    skinning_weights as core_weights, Bone, DepthCamera,
};

#[allow(clippy::too_many_arguments)]
fn camera_of(
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: usize,
    height: usize,
    rotation: &PyReadonlyArray2<'_, f64>,
    centre: &PyReadonlyArray1<'_, f64>,
) -> PyResult<DepthCamera> {
    Ok(DepthCamera {
        fx,
        fy,
        cx,
        cy,
        width,
        height,
        rotation: fixed2::<3, 3>(rotation, "rotation")?,
        centre: fixed1::<3>(centre, "centre")?,
    })
}

fn internal(e: numpy::ndarray::ShapeError) -> PyErr {
    err(format!(
        "internal error in shapeatlas (please report it): {e}"
    ))
}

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
    let camera = camera_of(fx, fy, cx, cy, width, height, &rotation, &centre)?;
    let img = detached(py, || core_render(&mesh.inner, &camera))?;
    let shape = (height, width);
    let depth = Array2::from_shape_vec(shape, img.depth).map_err(internal)?;
    let face = Array2::from_shape_vec(shape, img.face).map_err(internal)?;
    Ok((depth.into_pyarray(py), face.into_pyarray(py)))
}

type DepthMesh<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<u32>>,
    Bound<'py, PyArray1<u32>>,
);

/// The surface of a depth image `(height, width)` float32 seen by the camera: `(vertices
/// (N, 3), faces (F, 3) uint32, pixel (N,) uint32)` where `pixel` is each vertex's
/// `row * width + col`; blocks whose depths differ by more than `max_jump` (relative) are cut.
#[pyfunction]
#[pyo3(signature = (depth, fx, fy, cx, cy, width, height, rotation, centre, max_jump))]
#[allow(clippy::too_many_arguments)]
pub fn depth_mesh<'py>(
    py: Python<'py>,
    depth: PyReadonlyArray2<'_, f32>,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: usize,
    height: usize,
    rotation: PyReadonlyArray2<'_, f64>,
    centre: PyReadonlyArray1<'_, f64>,
    max_jump: f64,
) -> PyResult<DepthMesh<'py>> {
    let camera = camera_of(fx, fy, cx, cy, width, height, &rotation, &centre)?;
    let (h, w) = (depth.shape()[0], depth.shape()[1]);
    if (h, w) != (height, width) {
        return Err(err(format!(
            "Expected `depth` to have shape ({height}, {width}), got ({h}, {w})"
        )));
    }
    let d = slice2(&depth, "depth")?;
    let (mesh, pixels) = detached(py, || core_depth_mesh(d, &camera, max_jump))?;
    let f: Vec<u32> = mesh.faces().iter().flatten().copied().collect();
    let nf = mesh.faces().len();
    let faces = Array2::from_shape_vec((nf, 3), f).map_err(internal)?;
    Ok((
        p3s_to_py(py, mesh.vertices())?,
        faces.into_pyarray(py),
        vec1_to_py(py, pixels),
    ))
}

/// Linear-blend-skinning weights `(V, B)` of `mesh` for the bones `heads[b] → tails[b]`
/// (`(B, 3)` each) with limb radii `head_radii`, `tail_radii` `(B,)` and `open_ends (B,)` bool
/// (the bone goes on past its tail): nearest bone in units of the limb radius, then `smoothing` rounds of diffusion over the edges; rows sum to 1.
#[pyfunction]
#[pyo3(signature = (mesh, heads, tails, head_radii, tail_radii, open_ends, smoothing))]
#[allow(clippy::too_many_arguments)]
pub fn skinning_weights<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    heads: PyReadonlyArray2<'_, f64>,
    tails: PyReadonlyArray2<'_, f64>,
    head_radii: PyReadonlyArray1<'_, f64>,
    tail_radii: PyReadonlyArray1<'_, f64>,
    open_ends: PyReadonlyArray1<'_, bool>,
    smoothing: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let h = points::<3>(&heads, "heads")?;
    let t = points::<3>(&tails, "tails")?;
    let rh = crate::conv::slice1(&head_radii, "head_radii")?;
    let rt = crate::conv::slice1(&tail_radii, "tail_radii")?;
    let open = crate::conv::slice1(&open_ends, "open_ends")?;
    let nb = h.len();
    for (name, n) in [
        ("tails", t.len()),
        ("head_radii", rh.len()),
        ("tail_radii", rt.len()),
        ("open_ends", open.len()),
    ] {
        if n != nb {
            return Err(err(format!(
                "Expected `{name}` to have {nb} rows (one per bone of `heads`), got {n}"
            )));
        }
    }
    let bones: Vec<Bone> = (0..nb)
        .map(|b| Bone {
            head: h[b],
            tail: t[b],
            head_radius: rh[b],
            tail_radius: rt[b],
            open_end: open[b],
        })
        .collect();
    let nv = mesh.inner.vertices().len();
    let w = detached(py, || core_weights(&mesh.inner, &bones, smoothing))?;
    vec2_to_py(py, w, nv, nb)
}

/// `vertices (V, 3)` blended by the per-bone affine maps `transforms (B, 3, 4)` with the
/// weights `(V, B)`: `Σ_b w_vb (A_b v + t_b)`.
#[pyfunction]
#[pyo3(signature = (vertices, weights, transforms))]
pub fn blend_skinning<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'_, f64>,
    weights: PyReadonlyArray2<'_, f64>,
    transforms: PyReadonlyArray3<'_, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v = points::<3>(&vertices, "vertices")?;
    let sh = transforms.shape();
    if sh[1] != 3 || sh[2] != 4 {
        return Err(err(format!(
            "Expected `transforms` to have shape (B, 3, 4), got ({}, {}, {})",
            sh[0], sh[1], sh[2]
        )));
    }
    let ws = weights.shape();
    if ws[0] != v.len() || ws[1] != sh[0] {
        return Err(err(format!(
            "Expected `weights` to have shape ({}, {}), got ({}, {})",
            v.len(),
            sh[0],
            ws[0],
            ws[1]
        )));
    }
    let w = slice2(&weights, "weights")?;
    let t = crate::conv::slice3(&transforms, "transforms")?;
    let tr: Vec<[[f64; 4]; 3]> = t
        .chunks_exact(12)
        .map(|c| std::array::from_fn(|r| std::array::from_fn(|k| c[4 * r + k])))
        .collect();
    let out = detached(py, || blend(&v, w, &tr))?;
    p3s_to_py(py, &out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_depth, m)?)?;
    m.add_function(wrap_pyfunction!(depth_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(skinning_weights, m)?)?;
    m.add_function(wrap_pyfunction!(blend_skinning, m)?)?;
    Ok(())
}
