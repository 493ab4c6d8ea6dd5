//! Bindings of `shapeatlas::registration`.

use crate::conv::{detached, slice1, slice2, vec2_to_py, view};
use crate::mesh::MeshCore;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::registration::{
    icp as icp_core, nonrigid_icp_to as nonrigid_core, IcpOptions, IcpTarget, NonrigidOptions,
    NonrigidTarget, StiffnessStep,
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

/// ICP of `source (n, 3)` onto a mesh or onto `target_points (m, 3)`; the options are the
/// core's `IcpOptions` fields, by keyword, with the core's defaults. Returns
/// `(rotation, scale, translation, rms, iterations, converged, fitness)`.
#[pyfunction]
#[pyo3(signature = (source, *, target_mesh=None, target_points=None, target_normals=None, init_rotation=None, init_scale=1.0, init_translation=None, scaling=None, point_to_plane=None, max_iterations=None, trim=None, max_distance=None, tolerance=None))]
#[allow(clippy::too_many_arguments)]
fn icp<'py>(
    py: Python<'py>,
    source: PyReadonlyArray2<'py, f64>,
    target_mesh: Option<PyRef<'py, MeshCore>>,
    target_points: Option<PyReadonlyArray2<'py, f64>>,
    target_normals: Option<PyReadonlyArray2<'py, f64>>,
    init_rotation: Option<PyReadonlyArray2<'py, f64>>,
    init_scale: f64,
    init_translation: Option<PyReadonlyArray1<'py, f64>>,
    scaling: Option<bool>,
    point_to_plane: Option<bool>,
    max_iterations: Option<usize>,
    trim: Option<f64>,
    max_distance: Option<f64>,
    tolerance: Option<f64>,
) -> PyResult<IcpOut<'py>> {
    let (n, d) = (source.shape()[0], source.shape()[1]);
    let s = slice2(&source, "source_points")?;
    let init = crate::conv::similarity3(
        init_rotation.as_ref(),
        init_scale,
        init_translation.as_ref(),
        "init",
    )?;
    let dflt = IcpOptions::default();
    let opts = IcpOptions {
        scaling: scaling.unwrap_or(dflt.scaling),
        point_to_plane: point_to_plane.unwrap_or(dflt.point_to_plane),
        max_iterations: max_iterations.unwrap_or(dflt.max_iterations),
        trim: trim.or(dflt.trim),
        max_distance: max_distance.unwrap_or(dflt.max_distance),
        tolerance: tolerance.unwrap_or(dflt.tolerance),
    };
    let tp: Option<Vec<[f64; 3]>> = match &target_points {
        Some(a) => Some(crate::conv::points::<3>(a, "target")?),
        None => None,
    };
    let tn: Option<Vec<[f64; 3]>> = match &target_normals {
        Some(a) => Some(crate::conv::points::<3>(a, "target_normals")?),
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
    let (rotation, scale, translation) = crate::conv::similarity_to_py(py, &res.transform)?;
    Ok((
        rotation,
        scale,
        translation,
        res.rms,
        res.iterations,
        res.converged,
        res.fitness,
    ))
}

type NonrigidOut<'py> = (Bound<'py, PyArray2<f64>>, usize, bool, bool, f64, f64);

/// The core's default stiffness schedule: `(stiffness, landmark weight, max iterations)` per
/// level.
#[pyfunction]
fn nonrigid_default_schedule() -> Vec<(f64, f64, usize)> {
    NonrigidOptions::default_steps()
        .iter()
        .map(|s| (s.stiffness, s.landmark_weight, s.max_iterations))
        .collect()
}

/// What `nonrigid_icp` fits to: a mesh, or `(n, 3)` points (with `target_normals`).
#[derive(FromPyObject)]
enum NonrigidTargetArg<'py> {
    Mesh(PyRef<'py, MeshCore>),
    Points(PyReadonlyArray2<'py, f64>),
}

/// Non-rigid ICP of `template` onto `target` (a mesh, or `(n, 3)` points with their unit
/// outward normals `target_normals (n, 3)`); the options are the core's `NonrigidOptions`
/// fields, by keyword, with the core's defaults (`stiffness`: a sequence of
/// `(stiffness, landmark weight, max iterations)`). Returns
/// `(vertices (V, 3), iterations, stopped, converged, mean_distance, matched)`.
#[pyfunction]
#[pyo3(signature = (template, target, *, target_normals=None, template_landmarks=None, target_landmarks=None, stiffness=None, gamma=None, distance_threshold=None, normal_threshold=None, exclude_boundary=None, symmetric=None, symmetric_cell=None, affine_iterations=None, tolerance=None, callback=None))]
#[allow(clippy::too_many_arguments)]
fn nonrigid_icp<'py>(
    py: Python<'py>,
    template: PyRef<'py, MeshCore>,
    target: NonrigidTargetArg<'py>,
    target_normals: Option<PyReadonlyArray2<'py, f64>>,
    template_landmarks: Option<PyReadonlyArray1<'py, u32>>,
    target_landmarks: Option<PyReadonlyArray2<'py, f64>>,
    stiffness: Option<Vec<(f64, f64, usize)>>,
    gamma: Option<f64>,
    distance_threshold: Option<f64>,
    normal_threshold: Option<f64>,
    exclude_boundary: Option<bool>,
    symmetric: Option<bool>,
    symmetric_cell: Option<f64>,
    affine_iterations: Option<usize>,
    tolerance: Option<f64>,
    callback: Option<Py<PyAny>>,
) -> PyResult<NonrigidOut<'py>> {
    let lv: &[u32] = match &template_landmarks {
        Some(a) => slice1(a, "template_landmarks")?,
        None => &[],
    };
    let lp: Vec<[f64; 3]> = match &target_landmarks {
        Some(a) => crate::conv::points::<3>(a, "target_landmarks")?,
        None => Vec::new(),
    };
    if lp.len() != lv.len() {
        return Err(crate::conv::err(format!(
            "Expected `target_landmarks` to have shape ({}, 3) (one per template landmark), got \
             ({}, 3)",
            lv.len(),
            lp.len()
        )));
    }
    let landmarks: Vec<(u32, [f64; 3])> = lv.iter().copied().zip(lp).collect();
    let dflt = NonrigidOptions::default();
    let opts = NonrigidOptions {
        steps: match stiffness {
            Some(v) => v
                .into_iter()
                .map(
                    |(stiffness, landmark_weight, max_iterations)| StiffnessStep {
                        stiffness,
                        landmark_weight,
                        max_iterations,
                    },
                )
                .collect(),
            None => dflt.steps,
        },
        gamma: gamma.unwrap_or(dflt.gamma),
        distance_threshold: distance_threshold.unwrap_or(dflt.distance_threshold),
        normal_threshold: normal_threshold.unwrap_or(dflt.normal_threshold),
        exclude_boundary: exclude_boundary.unwrap_or(dflt.exclude_boundary),
        symmetric: symmetric.unwrap_or(dflt.symmetric),
        symmetric_cell: symmetric_cell.unwrap_or(dflt.symmetric_cell),
        affine_iterations: affine_iterations.unwrap_or(dflt.affine_iterations),
        tolerance: tolerance.unwrap_or(dflt.tolerance),
    };
    let tm = &template.inner;
    // a point cloud: its k-d tree and normals, checked here (the mesh is checked when made)
    let cloud = match &target {
        NonrigidTargetArg::Mesh(_) => {
            if target_normals.is_some() {
                return Err(crate::conv::err(
                    "Expected `target_normals` only with a point-cloud target, got a mesh target",
                ));
            }
            None
        }
        NonrigidTargetArg::Points(p) => {
            let pts = crate::conv::points::<3>(p, "target")?;
            let Some(nrm) = &target_normals else {
                return Err(crate::conv::err(
                    "Expected `target_normals` (n, 3) with a point-cloud target, got None",
                ));
            };
            // counts are checked by the core (`nonrigid_icp_to`)
            Some((pts, crate::conv::points::<3>(nrm, "target_normals")?))
        }
    };
    let mesh_target = match &target {
        NonrigidTargetArg::Mesh(m) => Some(&m.inner),
        NonrigidTargetArg::Points(_) => None,
    };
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
            let tree;
            let tg = match (mesh_target, cloud) {
                (Some(m), _) => NonrigidTarget::Mesh(m),
                (None, Some((pts, normals))) => {
                    tree = (KdTree::new(pts), normals);
                    NonrigidTarget::Points(&tree.0, &tree.1)
                }
                (None, None) => {
                    return Err(shapeatlas::Error::InvalidArgument {
                        name: "target",
                        expected: "a mesh or points".into(),
                        got: "neither".into(),
                    })
                }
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
        res.converged,
        res.mean_distance,
        res.matched,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(icp, m)?)?;
    m.add_function(wrap_pyfunction!(nonrigid_icp, m)?)?;
    m.add_function(wrap_pyfunction!(nonrigid_default_schedule, m)?)?;
    Ok(())
}
