//! Bindings of `shapeatlas::fitting`.

use crate::conv::{detached, err, vec1_to_py};
use crate::mesh::MeshCore;
use crate::pca::PyPcaModel;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::fitting::{fit as fit_core, FitOptions, FitTarget, Pose, PosePrior, Robust};

use crate::conv::p3s_to_py;

/// Fits `model` (3D points, surface `faces (F, 3)`) to a mesh or to points; the options are
/// the core's `FitOptions` fields, by keyword, with the core's defaults. Returns a dict with
/// `rotation`, `scale`, `translation`, `beta`, `model_points`, `vertices`, `history`,
/// `iterations`, `converged`, `correspondence_vertices`, `correspondence_points` (the
/// distances of the result are the package's, computed when first read).
#[pyfunction]
#[pyo3(signature = (model, faces, *, target_mesh=None, target_points=None, init_rotation=None, init_scale=1.0, init_translation=None, landmark_vertices=None, landmark_points=None, n_modes=None, pose="similarity", pose_prior=None, regularization=None, trim=None, huber=None, max_distance=None, symmetric=None, landmark_weight=None, max_target_points=None, max_iterations=None, tolerance=None))]
#[allow(clippy::too_many_arguments)]
fn fit<'py>(
    py: Python<'py>,
    model: &PyPcaModel,
    faces: PyReadonlyArray2<'py, u32>,
    target_mesh: Option<PyRef<'py, MeshCore>>,
    target_points: Option<PyReadonlyArray2<'py, f64>>,
    init_rotation: Option<PyReadonlyArray2<'py, f64>>,
    init_scale: f64,
    init_translation: Option<PyReadonlyArray1<'py, f64>>,
    landmark_vertices: Option<PyReadonlyArray1<'py, u32>>,
    landmark_points: Option<PyReadonlyArray2<'py, f64>>,
    n_modes: Option<usize>,
    pose: &str,
    pose_prior: Option<(f64, f64)>,
    regularization: Option<f64>,
    trim: Option<f64>,
    huber: Option<f64>,
    max_distance: Option<f64>,
    symmetric: Option<bool>,
    landmark_weight: Option<f64>,
    max_target_points: Option<usize>,
    max_iterations: Option<usize>,
    tolerance: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let f = crate::conv::triples(&faces, "faces", "F")?;
    let init = crate::conv::similarity3(
        init_rotation.as_ref(),
        init_scale,
        init_translation.as_ref(),
        "init",
    )?;
    let lv: &[u32] = match &landmark_vertices {
        Some(a) => crate::conv::slice1(a, "landmarks")?,
        None => &[],
    };
    let lp: Vec<[f64; 3]> = match &landmark_points {
        Some(a) => crate::conv::points::<3>(a, "landmarks")?,
        None => Vec::new(),
    };
    if lv.len() != lp.len() {
        return Err(err(format!(
            "Expected `landmarks` to hold one point per model landmark ({}), got {}",
            lv.len(),
            lp.len()
        )));
    }
    let landmarks: Vec<(u32, [f64; 3])> = lv.iter().copied().zip(lp).collect();
    let pose = match pose {
        "similarity" => Pose::Similarity,
        "rigid" => Pose::Rigid,
        "fixed" => Pose::Fixed,
        other => {
            return Err(err(format!(
                "Expected `pose` to be 'similarity', 'rigid' or None, got '{other}'"
            )))
        }
    };
    let d = FitOptions::default();
    let robust = match (trim, huber) {
        (Some(_), Some(_)) => return Err(err("Expected `trim` or `huber`, not both")),
        (Some(f), None) => Robust::Trimmed(f),
        (None, Some(h)) => Robust::Huber(h),
        (None, None) => Robust::None,
    };
    let opts = FitOptions {
        n_modes,
        pose,
        pose_prior: pose_prior.map(|(r, t)| PosePrior {
            rotation_sd_deg: r,
            translation_sd: t,
        }),
        regularization: regularization.unwrap_or(d.regularization),
        robust,
        max_distance: max_distance.unwrap_or(d.max_distance),
        symmetric: symmetric.unwrap_or(d.symmetric),
        landmark_weight: landmark_weight.unwrap_or(d.landmark_weight),
        max_target_points: max_target_points.unwrap_or(d.max_target_points),
        max_iterations: max_iterations.unwrap_or(d.max_iterations),
        tolerance: tolerance.unwrap_or(d.tolerance),
    };
    let pts: Option<Vec<[f64; 3]>> = match &target_points {
        Some(a) => Some(crate::conv::points::<3>(a, "target")?),
        None => None,
    };
    let mesh = target_mesh.as_ref().map(|m| &m.inner);
    let inner = &model.inner;
    let res = detached(py, || {
        let target = match (mesh, &pts) {
            (Some(m), None) => FitTarget::Mesh(m),
            (None, Some(p)) => FitTarget::Points(p),
            _ => {
                return Err(shapeatlas::Error::InvalidArgument {
                    name: "target",
                    expected: "a mesh or points".into(),
                    got: "both or neither".into(),
                })
            }
        };
        fit_core(inner, &f, target, &init, &landmarks, &opts)
    })?;
    let out = PyDict::new(py);
    crate::conv::set_similarity(&out, &res.transform)?;
    out.set_item("beta", vec1_to_py(py, res.beta))?;
    out.set_item("model_points", p3s_to_py(py, &res.model_points)?)?;
    out.set_item("vertices", p3s_to_py(py, &res.vertices)?)?;
    out.set_item("history", vec1_to_py(py, res.history))?;
    out.set_item("iterations", res.iterations)?;
    out.set_item("converged", res.converged)?;
    let (cv, cp): (Vec<u64>, Vec<[f64; 3]>) = res
        .correspondences
        .iter()
        .map(|(i, p)| (*i as u64, *p))
        .unzip();
    out.set_item("correspondence_vertices", vec1_to_py(py, cv))?;
    out.set_item("correspondence_points", p3s_to_py(py, &cp)?)?;
    Ok(out)
}

/// `(N,)` distance of each of `points (N, 3)` to the surface `(vertices (V, 3), faces (F, 3))`
/// (`shapeatlas::fitting::surface_distances`: the faces around each point's nearest vertex).
#[pyfunction]
fn surface_distances<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, u32>,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
    let f = crate::conv::triples(&faces, "faces", "F")?;
    let v = crate::conv::points::<3>(&vertices, "vertices")?;
    let p = crate::conv::points::<3>(&points, "points")?;
    let d = detached(py, || shapeatlas::fitting::surface_distances(&v, &f, &p))?;
    Ok(vec1_to_py(py, d))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(surface_distances, m)?)?;
    Ok(())
}
