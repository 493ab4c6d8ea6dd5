//! Bindings of `shapeatlas::procrustes`.

use crate::conv::{detached, slice1, slice2, slice3, vec1_to_py, vec2_to_py, vec3_to_py, view};
use numpy::PyUntypedArrayMethods;
use numpy::{PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use shapeatlas::faer::MatRef;
use shapeatlas::procrustes::{
    fit_similarity, generalized_procrustes, GpaOptions, ProcrustesOptions, Similarity,
};

fn rot_vec(t: &Similarity) -> Vec<f64> {
    let d = t.dim();
    let mut v = Vec::with_capacity(d * d);
    for i in 0..d {
        for j in 0..d {
            v.push(t.rotation[(i, j)]);
        }
    }
    v
}

type SimilarityParts<'py> = (
    Bound<'py, PyArray2<f64>>,
    f64,
    Bound<'py, PyArray1<f64>>,
    f64,
);

/// Similarity fit of `source (n, D)` onto `target (n, D)`; returns
/// `(rotation (D, D), scale, translation (D,), rms)`.
#[pyfunction]
#[pyo3(signature = (source, target, weights=None, scaling=true, reflection=false))]
fn procrustes_fit<'py>(
    py: Python<'py>,
    source: PyReadonlyArray2<'py, f64>,
    target: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    scaling: bool,
    reflection: bool,
) -> PyResult<SimilarityParts<'py>> {
    let (n, d) = (source.shape()[0], source.shape()[1]);
    let (nt, dt) = (target.shape()[0], target.shape()[1]);
    let s = slice2(&source, "source")?;
    let t = slice2(&target, "target")?;
    let w = match &weights {
        Some(w) => Some(slice1(w, "weights")?),
        None => None,
    };
    let opts = ProcrustesOptions {
        scaling,
        reflection,
    };
    let (tr, rms) = detached(py, || {
        fit_similarity(view(s, n, d), view(t, nt, dt), w, &opts)
    })?;
    Ok((
        vec2_to_py(py, rot_vec(&tr), d, d)?,
        tr.scale,
        vec1_to_py(py, tr.translation.iter().copied().collect()),
        rms,
    ))
}

type GpaParts<'py> = (
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    usize,
    bool,
);

/// Generalized Procrustes analysis of `shapes (N, V, D)`; returns `(aligned (N, V, D),
/// mean (V, D), rotations (N, D, D), scales (N,), translations (N, D), iterations, converged)`.
#[pyfunction]
#[pyo3(signature = (shapes, scaling=true, tol=1e-10, max_iter=100))]
fn gpa<'py>(
    py: Python<'py>,
    shapes: PyReadonlyArray3<'py, f64>,
    scaling: bool,
    tol: f64,
    max_iter: usize,
) -> PyResult<GpaParts<'py>> {
    let sh = shapes.shape();
    let (n, v, d) = (sh[0], sh[1], sh[2]);
    let s = slice3(&shapes, "shapes")?;
    let opts = GpaOptions {
        scaling,
        tol,
        max_iter,
    };
    let r = detached(py, || {
        let views: Vec<MatRef<'_, f64>> = (0..n)
            .map(|i| view(&s[i * v * d..(i + 1) * v * d], v, d))
            .collect();
        generalized_procrustes(&views, &opts)
    })?;
    let mut aligned = Vec::with_capacity(n * v * d);
    for a in &r.aligned {
        for i in 0..v {
            for j in 0..d {
                aligned.push(a[(i, j)]);
            }
        }
    }
    let mut mean = Vec::with_capacity(v * d);
    for i in 0..v {
        for j in 0..d {
            mean.push(r.mean[(i, j)]);
        }
    }
    let rots: Vec<f64> = r.transforms.iter().flat_map(rot_vec).collect();
    let scales: Vec<f64> = r.transforms.iter().map(|t| t.scale).collect();
    let trans: Vec<f64> = r
        .transforms
        .iter()
        .flat_map(|t| t.translation.iter().copied().collect::<Vec<_>>())
        .collect();
    Ok((
        vec3_to_py(py, aligned, (n, v, d))?,
        vec2_to_py(py, mean, v, d)?,
        vec3_to_py(py, rots, (n, d, d))?,
        vec1_to_py(py, scales),
        vec2_to_py(py, trans, n, d)?,
        r.iterations,
        r.converged,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(procrustes_fit, m)?)?;
    m.add_function(wrap_pyfunction!(gpa, m)?)?;
    Ok(())
}
