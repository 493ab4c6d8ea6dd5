//! Bindings of `shapeatlas::registration`.

use crate::conv::{detached, slice1, slice2, vec1_to_py, vec2_to_py, view};
use crate::mesh::MeshCore;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::nalgebra::{DMatrix, DVector};
use shapeatlas::procrustes::Similarity;
use shapeatlas::registration::{
    icp as icp_core, nonrigid_icp as nonrigid_core, IcpOptions, IcpTarget, NonrigidOptions,
    StiffnessStep,
};
use shapeatlas::spatial::KdTree;

type IcpOut<'py> = (
    Bound<'py, PyArray2<f64>>,
    f64,
    Bound<'py, PyArray1<f64>>,
    f64,
    usize,
    bool,
    f64,
);

/// ICP of `source (n, 3)` onto a mesh or onto `target_points (m, 3)`; returns
/// `(rotation, scale, translation, rms, iterations, converged, fitness)`.
#[pyfunction]
#[pyo3(signature = (source, target_mesh, target_points, target_normals, init_rotation, init_scale, init_translation, scaling, point_to_plane, max_iterations, trim, max_distance, tolerance))]
#[allow(clippy::too_many_arguments)]
fn icp<'py>(
    py: Python<'py>,
    source: PyReadonlyArray2<'py, f64>,
    target_mesh: Option<PyRef<'py, MeshCore>>,
    target_points: Option<PyReadonlyArray2<'py, f64>>,
    target_normals: Option<PyReadonlyArray2<'py, f64>>,
    init_rotation: PyReadonlyArray2<'py, f64>,
    init_scale: f64,
    init_translation: PyReadonlyArray1<'py, f64>,
    scaling: bool,
    point_to_plane: bool,
    max_iterations: usize,
    trim: Option<f64>,
    max_distance: f64,
    tolerance: f64,
) -> PyResult<IcpOut<'py>> {
    let (n, d) = (source.shape()[0], source.shape()[1]);
    let s = slice2(&source, "source_points")?;
    let r = slice2(&init_rotation, "init")?;
    let t = slice1(&init_translation, "init")?;
    if r.len() != 9 || t.len() != 3 {
        return Err(PyValueError::new_err(
            "Expected `init` to be a 3D similarity",
        ));
    }
    let init = Similarity {
        rotation: DMatrix::from_row_slice(3, 3, r),
        scale: init_scale,
        translation: DVector::from_column_slice(t),
    };
    let opts = IcpOptions {
        scaling,
        point_to_plane,
        max_iterations,
        trim,
        max_distance,
        tolerance,
    };
    let tp: Option<Vec<[f64; 3]>> = match &target_points {
        Some(a) => Some(
            slice2(a, "target")?
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        ),
        None => None,
    };
    let tn: Option<Vec<[f64; 3]>> = match &target_normals {
        Some(a) => Some(
            slice2(a, "target_normals")?
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        ),
        None => None,
    };
    let mesh = target_mesh.as_ref().map(|m| &m.inner);
    let res = detached(py, || {
        let tree;
        let target = match (mesh, tp) {
            (Some(m), _) => IcpTarget::Mesh(m),
            (None, Some(p)) => {
                tree = KdTree::new(p);
                IcpTarget::Points(&tree, tn.as_deref())
            }
            (None, None) => {
                return Err(shapeatlas::Error::InvalidArgument {
                    name: "target",
                    expected: "a mesh or points".into(),
                    got: "nothing".into(),
                })
            }
        };
        icp_core(view(s, n, d), target, Some(&init), &opts)
    })?;
    let tr = &res.transform;
    let rot: Vec<f64> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| tr.rotation[(i, j)])
        .collect();
    Ok((
        vec2_to_py(py, rot, 3, 3)?,
        tr.scale,
        vec1_to_py(py, tr.translation.iter().copied().collect()),
        res.rms,
        res.iterations,
        res.converged,
        res.fitness,
    ))
}

/// Non-rigid ICP; returns `(vertices (V, 3), iterations, stopped)`.
#[pyfunction]
#[pyo3(signature = (template, target, landmark_vertices, landmark_points, steps, gamma, distance_threshold, normal_threshold, exclude_boundary, symmetric, affine_iterations, tolerance, callback=None))]
#[allow(clippy::too_many_arguments)]
fn nonrigid_icp<'py>(
    py: Python<'py>,
    template: PyRef<'py, MeshCore>,
    target: PyRef<'py, MeshCore>,
    landmark_vertices: PyReadonlyArray1<'py, u32>,
    landmark_points: PyReadonlyArray2<'py, f64>,
    steps: PyReadonlyArray2<'py, f64>,
    gamma: f64,
    distance_threshold: f64,
    normal_threshold: f64,
    exclude_boundary: bool,
    symmetric: bool,
    affine_iterations: usize,
    tolerance: f64,
    callback: Option<Py<PyAny>>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, usize, bool)> {
    let lv = slice1(&landmark_vertices, "template_landmarks")?;
    let lp = slice2(&landmark_points, "target_landmarks")?;
    if lp.len() != 3 * lv.len() {
        return Err(PyValueError::new_err(format!(
            "Expected `target_landmarks` to have shape ({}, 3), got {} values",
            lv.len(),
            lp.len()
        )));
    }
    let landmarks: Vec<(u32, [f64; 3])> = lv
        .iter()
        .zip(lp.chunks_exact(3))
        .map(|(&v, p)| (v, [p[0], p[1], p[2]]))
        .collect();
    let st = slice2(&steps, "stiffness")?;
    if steps.shape()[1] != 3 {
        return Err(PyValueError::new_err(
            "Expected `steps` to have shape (S, 3)",
        ));
    }
    let opts = NonrigidOptions {
        steps: st
            .chunks_exact(3)
            .map(|s| StiffnessStep {
                stiffness: s[0],
                landmark_weight: s[1],
                max_iterations: s[2] as usize,
            })
            .collect(),
        gamma,
        distance_threshold,
        normal_threshold,
        exclude_boundary,
        symmetric,
        affine_iterations,
        tolerance,
    };
    let (tm, tg) = (&template.inner, &target.inner);
    let mut cb_error: Option<PyErr> = None;
    let res = {
        let cb_error = &mut cb_error;
        detached(py, move || {
            let mut f = |p: &shapeatlas::registration::NonrigidProgress| -> bool {
                let Some(cb) = &callback else { return true };
                Python::attach(|py| {
                    let d = PyDict::new(py);
                    let ok = (|| -> PyResult<bool> {
                        d.set_item("step", p.step)?;
                        d.set_item("iteration", p.iteration)?;
                        d.set_item("stiffness", p.stiffness)?;
                        d.set_item("mean_distance", p.mean_distance)?;
                        d.set_item("matched", p.matched)?;
                        d.set_item("shift", p.shift)?;
                        let r = cb.call1(py, (d,))?;
                        // `False` stops the fit; anything else (None) goes on
                        Ok(r.bind(py).extract::<bool>().unwrap_or(true))
                    })();
                    match ok {
                        Ok(go) => go,
                        Err(e) => {
                            *cb_error = Some(e);
                            false
                        }
                    }
                })
            };
            nonrigid_core(tm, tg, &landmarks, &opts, &mut f)
        })?
    };
    if let Some(e) = cb_error {
        return Err(e);
    }
    let n = res.vertices.len();
    Ok((
        vec2_to_py(py, res.vertices.into_iter().flatten().collect(), n, 3)?,
        res.iterations,
        res.stopped,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(icp, m)?)?;
    m.add_function(wrap_pyfunction!(nonrigid_icp, m)?)?;
    Ok(())
}
