//! Bindings of `shapeatlas::xray`.

use crate::conv::{
    detached, err, fixed1, fixed2, rows, slice2, to_py_err, vec1_to_py, vec2_to_py, VolumeData,
};
use crate::mesh::MeshCore;
use crate::volume::GridCore;
use numpy::{
    PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::fitting::Pose;
use shapeatlas::xray::{
    self, Attenuation, Contour, DrrMethod, DrrOptions, ExtractOptions, ExtractedContour,
    ImageGradient, Orientation, Polarity, ReconstructOptions, View, XrayImage,
};

/// A calibrated view (`shapeatlas::xray::View`), validated once; `shapeatlas.View` wraps it.
#[pyclass(name = "ViewCore", module = "shapeatlas._core", frozen)]
pub struct ViewCore {
    pub inner: View,
}

fn flat3(m: [[f64; 3]; 3]) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}

#[pymethods]
impl ViewCore {
    /// A view from its `(3, 4)` projection matrix and image size; `mirrored` (a bool) or
    /// `front` (a `(3,)` point in front of the source) chooses the sign of the matrix (default:
    /// a standard, unmirrored camera).
    #[new]
    #[pyo3(signature = (matrix, width, height, *, mirrored=None, front=None))]
    fn new(
        matrix: PyReadonlyArray2<'_, f64>,
        width: usize,
        height: usize,
        mirrored: Option<bool>,
        front: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Self> {
        let p = fixed2::<3, 4>(&matrix, "matrix")?;
        let orientation =
            match (mirrored, &front) {
                (Some(_), Some(_)) => return Err(err(
                    "Expected `mirrored` or `front`, not both (`front` detects the orientation)",
                )),
                (Some(true), None) => Orientation::Mirrored,
                (Some(false), None) | (None, None) => Orientation::Standard,
                (None, Some(x)) => Orientation::InFront(fixed1::<3>(x, "front")?),
            };
        let inner = View::with_orientation(p, width, height, orientation).map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Whether the image is mirrored (`det P[:, :3] < 0` with positive depth in front).
    #[getter]
    fn mirrored(&self) -> bool {
        self.inner.mirrored()
    }

    /// `P = K [R | t]` from intrinsics `K (3, 3)`, a rotation `R (3, 3)` and `t (3,)`.
    #[staticmethod]
    #[allow(non_snake_case)]
    fn from_intrinsics(
        K: PyReadonlyArray2<'_, f64>,
        R: PyReadonlyArray2<'_, f64>,
        t: PyReadonlyArray1<'_, f64>,
        width: usize,
        height: usize,
    ) -> PyResult<Self> {
        let k = fixed2::<3, 3>(&K, "K")?;
        let r = fixed2::<3, 3>(&R, "R")?;
        let t = fixed1::<3>(&t, "t")?;
        let inner = View::from_intrinsics(k, r, t, width, height).map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// `(3, 4)` projection matrix, sign normalized (positive depth in front).
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        vec2_to_py(
            py,
            self.inner.matrix().iter().flatten().copied().collect(),
            3,
            4,
        )
    }

    /// Image width.
    #[getter]
    fn width(&self) -> usize {
        self.inner.width()
    }

    /// Image height.
    #[getter]
    fn height(&self) -> usize {
        self.inner.height()
    }

    /// `(3,)` X-ray source.
    #[getter]
    fn source<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1_to_py(py, self.inner.source().to_vec())
    }

    /// `(K (3, 3), R (3, 3), t (3,))` with `P ∝ K [R | t]`.
    fn decompose<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
    )> {
        let (k, r, t) = self.inner.decompose();
        Ok((
            vec2_to_py(py, flat3(k), 3, 3)?,
            vec2_to_py(py, flat3(r), 3, 3)?,
            vec1_to_py(py, t.to_vec()),
        ))
    }

    /// Pixels `(M, 2)` and depths `(M,)` of world `points (M, 3)`.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
        let p = crate::conv::points::<3>(&points, "points")?;
        let v = &self.inner;
        let (uv, w): (Vec<[f64; 2]>, Vec<f64>) =
            detached(py, || Ok(p.iter().map(|&x| v.project_point(x)).unzip()))?;
        let n = uv.len();
        Ok((
            vec2_to_py(py, uv.into_iter().flatten().collect(), n, 2)?,
            vec1_to_py(py, w),
        ))
    }

    /// Unit ray directions `(M, 3)` from the source through `pixels (M, 2)`.
    fn ray_directions<'py>(
        &self,
        py: Python<'py>,
        pixels: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = crate::conv::points::<2>(&pixels, "pixels")?;
        let v = &self.inner;
        let d: Vec<f64> = detached(py, || {
            Ok(p.iter().flat_map(|&uv| v.ray_direction(uv)).collect())
        })?;
        vec2_to_py(py, d, p.len(), 3)
    }
}

/// Silhouette contours, packed: one dict of flat arrays for all contours together —
/// `offsets (n + 1,)` (contour `i` holds points `offsets[i]..offsets[i + 1]`), `vertices (P,)`,
/// `points (P, 2)`, `points3d (P, 3)`, `mesh_edges (P, 2)`, `closed (n,)`, and per segment
/// `segment_offsets (n + 1,)`, `on_boundary (S,)`, `gap (S,)` — so that thousands of contour
/// fragments cost a handful of arrays, not a Python object each.
#[pyfunction]
fn silhouette<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    view: &ViewCore,
    outer_only: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let v = &view.inner;
    let inner = &mesh.inner;
    let p = detached(py, || xray::silhouette_packed(inner, v, outer_only))?;
    let n_points = p.vertices.len();
    let to_i64 = |x: &[usize]| x.iter().map(|&o| o as i64).collect::<Vec<i64>>();
    let offsets = to_i64(&p.offsets);
    let seg_offsets = to_i64(&p.segment_offsets);
    let vertices: Vec<i64> = p.vertices.iter().map(|&x| i64::from(x)).collect();
    // moved, not copied (the rows are contiguous)
    let points: Vec<f64> = p.points.into_flattened();
    let points3d: Vec<f64> = p.points3d.into_flattened();
    let edges: Vec<i64> = p
        .mesh_edges
        .iter()
        .flat_map(|e| [i64::from(e[0]), i64::from(e[1])])
        .collect();
    let (closed, on_boundary, gap) = (p.closed, p.on_boundary, p.gap);
    let d = PyDict::new(py);
    d.set_item("offsets", vec1_to_py(py, offsets))?;
    d.set_item("segment_offsets", vec1_to_py(py, seg_offsets))?;
    d.set_item("vertices", vec1_to_py(py, vertices))?;
    d.set_item("points", vec2_to_py(py, points, n_points, 2)?)?;
    d.set_item("points3d", vec2_to_py(py, points3d, n_points, 3)?)?;
    let ea = numpy::ndarray::Array2::from_shape_vec((n_points, 2), edges)
        .map_err(|e| crate::conv::err(e.to_string()))?;
    d.set_item("mesh_edges", numpy::IntoPyArray::into_pyarray(ea, py))?;
    d.set_item("closed", vec1_to_py(py, closed))?;
    d.set_item("on_boundary", vec1_to_py(py, on_boundary))?;
    d.set_item("gap", vec1_to_py(py, gap))?;
    Ok(d)
}

/// `(height, width)` mask of the projected triangles.
#[pyfunction]
fn project_mask<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    view: &ViewCore,
) -> PyResult<Bound<'py, PyArray2<bool>>> {
    let v = &view.inner;
    let inner = &mesh.inner;
    let m = detached(py, || xray::project_mask(inner, v))?;
    let a = numpy::ndarray::Array2::from_shape_vec((v.height(), v.width()), m)
        .map_err(|e| crate::conv::err(e.to_string()))?;
    Ok(numpy::IntoPyArray::into_pyarray(a, py))
}

/// DRR `(height, width)` float32 of the uniform solid bounded by `mesh`: `mu` times each
/// pixel's ray's path length inside it.
#[pyfunction]
#[pyo3(signature = (mesh, view, mu=1.0))]
fn mesh_drr<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    view: &ViewCore,
    mu: f64,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let v = &view.inner;
    let inner = &mesh.inner;
    let img = detached(py, || xray::mesh_drr(inner, v, mu))?;
    let img: Vec<f32> = img.into_iter().map(|x| x as f32).collect();
    if img.iter().any(|x| x.is_infinite()) {
        return Err(crate::conv::err(format!(
            "Expected `mu` small enough for float32 line integrals, got {mu} (a path length \
             times it exceeds 3.4e38)"
        )));
    }
    let a = numpy::ndarray::Array2::from_shape_vec((v.height(), v.width()), img)
        .map_err(|e| crate::conv::err(e.to_string()))?;
    Ok(numpy::IntoPyArray::into_pyarray(a, py))
}

/// DRR `(height, width)` float32 of `data` (float32 or float64, C or Fortran order, read in
/// place) on `grid`; `include`: optional bool mask in the same memory order as `data`.
#[pyfunction]
#[pyo3(signature = (data, grid, view, *, include=None, method="siddon", step=1.0, mu_water=None))]
#[allow(clippy::too_many_arguments)]
fn drr<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    grid: &GridCore,
    view: &ViewCore,
    include: Option<PyReadonlyArray3<'py, bool>>,
    method: &str,
    step: f64,
    mu_water: Option<f64>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let vd = VolumeData::extract(data, "volume")?;
    let vox = vd.voxels("volume")?;
    let inc = match &include {
        Some(m) => {
            if m.shape() != vox.shape() {
                let (a, b) = (m.shape(), vox.shape());
                return Err(err(format!(
                    "Expected `labels` to have shape ({}, {}, {}) (the volume's), got ({}, {}, {})",
                    b[0], b[1], b[2], a[0], a[1], a[2]
                )));
            }
            let same = if vd.is_fortran() {
                m.is_fortran_contiguous()
            } else {
                m.is_c_contiguous()
            };
            if !same {
                return Err(err(
                    "Expected `labels` to be stored in the same memory order as the volume's data",
                ));
            }
            Some(
                m.as_slice()
                    .map_err(|_| err("Expected `labels` to be a contiguous array"))?,
            )
        }
        None => None,
    };
    let method = match method {
        "siddon" => DrrMethod::Siddon,
        "trilinear" => DrrMethod::Trilinear { step },
        other => {
            return Err(err(format!(
                "Expected `method` to be 'siddon' or 'trilinear', got '{other}'"
            )))
        }
    };
    let opts = DrrOptions {
        method,
        attenuation: mu_water.map_or(Attenuation::Identity, Attenuation::Hounsfield),
    };
    let (g, v) = (&grid.inner, &view.inner);
    let img = detached(py, || xray::drr(g, vox, inc, v, &opts))?;
    let a = numpy::ndarray::Array2::from_shape_vec((v.height(), v.width()), img).map_err(|e| {
        err(format!(
            "internal error in shapeatlas (please report it): {e}"
        ))
    })?;
    Ok(numpy::IntoPyArray::into_pyarray(a, py))
}

/// Normalized cross-correlation.
#[pyfunction]
#[pyo3(signature = (a, b, mask=None))]
fn ncc(
    py: Python<'_>,
    a: PyReadonlyArray1<'_, f64>,
    b: PyReadonlyArray1<'_, f64>,
    mask: Option<PyReadonlyArray1<'_, bool>>,
) -> PyResult<f64> {
    let (a, b) = (crate::conv::slice1(&a, "a")?, crate::conv::slice1(&b, "b")?);
    let m = match &mask {
        Some(m) => Some(crate::conv::slice1(m, "mask")?),
        None => None,
    };
    detached(py, || xray::normalized_cross_correlation(a, b, m))
}

/// Gradient correlation of two `(H, W)` images.
#[pyfunction]
fn gradient_correlation(
    py: Python<'_>,
    a: PyReadonlyArray2<'_, f64>,
    b: PyReadonlyArray2<'_, f64>,
) -> PyResult<f64> {
    if a.shape() != b.shape() {
        return Err(err(format!(
            "Expected `b` to have shape ({}, {}) (the shape of `a`), got ({}, {})",
            a.shape()[0],
            a.shape()[1],
            b.shape()[0],
            b.shape()[1]
        )));
    }
    let w = a.shape()[1];
    let (sa, sb) = (slice2(&a, "a")?, slice2(&b, "b")?);
    detached(py, || xray::gradient_correlation(sa, sb, w))
}

/// Mutual information (nats).
#[pyfunction]
#[pyo3(signature = (a, b, bins, mask=None))]
fn mutual_information(
    py: Python<'_>,
    a: PyReadonlyArray1<'_, f64>,
    b: PyReadonlyArray1<'_, f64>,
    bins: usize,
    mask: Option<PyReadonlyArray1<'_, bool>>,
) -> PyResult<f64> {
    let (a, b) = (crate::conv::slice1(&a, "a")?, crate::conv::slice1(&b, "b")?);
    let m = match &mask {
        Some(m) => Some(crate::conv::slice1(m, "mask")?),
        None => None,
    };
    detached(py, || xray::mutual_information(a, b, bins, m))
}

fn polarity(s: &str) -> PyResult<Polarity> {
    match s {
        "bright" => Ok(Polarity::BrightInside),
        "dark" => Ok(Polarity::DarkInside),
        "any" => Ok(Polarity::Any),
        other => Err(err(format!(
            "Expected `polarity` to be 'bright', 'dark' or 'any', got '{other}'"
        ))),
    }
}

fn extract_options(
    n_nodes: usize,
    search: f64,
    step: f64,
    smoothness: f64,
    polarity_name: &str,
    sweeps: usize,
) -> PyResult<ExtractOptions> {
    Ok(ExtractOptions {
        n_nodes,
        search,
        step,
        smoothness,
        polarity: polarity(polarity_name)?,
        sweeps,
        outer: true,
    })
}

fn extracted_to_py<'py>(py: Python<'py>, e: ExtractedContour) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let m = e.len();
    d.set_item(
        "points",
        vec2_to_py(py, e.points.into_iter().flatten().collect(), m, 2)?,
    )?;
    d.set_item(
        "template",
        vec2_to_py(py, e.template.into_iter().flatten().collect(), m, 2)?,
    )?;
    d.set_item(
        "normals",
        vec2_to_py(py, e.normals.into_iter().flatten().collect(), m, 2)?,
    )?;
    d.set_item("offsets", vec1_to_py(py, e.offsets))?;
    d.set_item(
        "vertices",
        vec1_to_py(py, e.vertices.iter().map(|&v| i64::from(v)).collect()),
    )?;
    d.set_item(
        "contour",
        vec1_to_py(py, e.contour.iter().map(|&v| i64::from(v)).collect()),
    )?;
    d.set_item("confidence", vec1_to_py(py, e.confidence))?;
    Ok(d)
}

/// Contour extraction along templates `(points (M, 2), vertices (M,), closed)` in the
/// `(H, W)` image; returns a dict of the `ExtractedContour` fields.
#[pyfunction]
#[pyo3(signature = (image, templates, *, n_nodes, search, step, smoothness, polarity, sweeps, sigma))]
#[allow(clippy::too_many_arguments)]
fn extract_contour<'py>(
    py: Python<'py>,
    image: PyReadonlyArray2<'py, f64>,
    templates: Vec<(PyReadonlyArray2<'py, f64>, PyReadonlyArray1<'py, u32>, bool)>,
    n_nodes: usize,
    search: f64,
    step: f64,
    smoothness: f64,
    polarity: &str,
    sweeps: usize,
    sigma: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = extract_options(n_nodes, search, step, smoothness, polarity, sweeps)?;
    let (h, w) = (image.shape()[0], image.shape()[1]);
    let px = slice2(&image, "image")?;
    let mut tpl = Vec::with_capacity(templates.len());
    for (pts, verts, closed) in &templates {
        let p = crate::conv::points::<2>(pts, "contour")?;
        let v = crate::conv::slice1(verts, "contour")?.to_vec();
        if v.len() != p.len() {
            return Err(err(format!(
                "Expected the contour's `vertices` to have shape ({},) (one per point), got ({},)",
                p.len(),
                v.len()
            )));
        }
        let m = p.len();
        tpl.push(Contour {
            mesh_edges: vec![[0, 0]; m],
            points3d: vec![[0.0; 3]; m],
            points: p,
            vertices: v,
            closed: *closed,
            on_boundary: vec![false; m],
            gap: vec![false; m],
        });
    }
    let e = detached(py, || {
        let g = ImageGradient::new(px, w, h, sigma)?;
        xray::extract_contour(&g, &tpl, &opts)
    })?;
    extracted_to_py(py, e)
}

/// Contour-based 2D/3D reconstruction of `model` (surface `faces (F, 3)`) from `images`
/// (`(H, W)` each) seen in `views`, from the pose `init`; returns a dict of the `XrayFit`
/// fields (the transform as `rotation`, `scale`, `translation`).
#[pyfunction]
#[pyo3(signature = (model, faces, images, views, *, init_rotation, init_scale, init_translation, n_modes, pose, regularization, pose_iterations, max_iterations, tolerance, sigma, min_confidence, n_nodes, search, step, smoothness, polarity, sweeps, n_starts, start_spread, centre_search))]
#[allow(clippy::too_many_arguments)]
fn reconstruct_from_contours<'py>(
    py: Python<'py>,
    model: &crate::pca::PyPcaModel,
    faces: PyReadonlyArray2<'py, u32>,
    images: Vec<PyReadonlyArray2<'py, f64>>,
    views: Vec<PyRef<'py, ViewCore>>,
    init_rotation: PyReadonlyArray2<'py, f64>,
    init_scale: f64,
    init_translation: PyReadonlyArray1<'py, f64>,
    n_modes: Option<usize>,
    pose: &str,
    regularization: f64,
    pose_iterations: usize,
    max_iterations: usize,
    tolerance: f64,
    sigma: f64,
    min_confidence: f64,
    n_nodes: usize,
    search: f64,
    step: f64,
    smoothness: f64,
    polarity: &str,
    sweeps: usize,
    n_starts: usize,
    start_spread: (f64, f64),
    centre_search: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let f = crate::conv::triples(&faces, "faces", "F")?;
    if images.len() != views.len() {
        return Err(err(format!(
            "Expected as many `views` as `images` ({}), got {}",
            images.len(),
            views.len()
        )));
    }
    let init = crate::conv::similarity3(
        Some(&init_rotation),
        init_scale,
        Some(&init_translation),
        "init",
    )?;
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
    let opts = ReconstructOptions {
        n_modes,
        pose,
        regularization,
        pose_iterations,
        max_iterations,
        tolerance,
        sigma,
        min_confidence,
        extract: extract_options(n_nodes, search, step, smoothness, polarity, sweeps)?,
        n_starts,
        start_spread,
        centre_search,
    };
    let mut pix = Vec::with_capacity(images.len());
    for (i, (im, v)) in images.iter().zip(&views).enumerate() {
        let want = (v.inner.height(), v.inner.width());
        if (im.shape()[0], im.shape()[1]) != want {
            return Err(err(format!(
                "Expected `images[{i}]` to have shape ({}, {}) (its view's height, width), got ({}, {})",
                want.0,
                want.1,
                im.shape()[0],
                im.shape()[1]
            )));
        }
        pix.push(slice2(im, "images")?);
    }
    let xs: Vec<XrayImage<'_>> = views
        .iter()
        .zip(&pix)
        .map(|(v, p)| XrayImage {
            view: &v.inner,
            pixels: p,
        })
        .collect();
    let inner = &model.inner;
    let res = detached(py, || {
        xray::reconstruct_from_contours(inner, &f, &xs, &init, &opts)
    })?;
    let out = PyDict::new(py);
    crate::conv::set_similarity(&out, &res.transform)?;
    out.set_item("beta", vec1_to_py(py, res.beta))?;
    out.set_item(
        "model_points",
        crate::conv::p3s_to_py(py, &res.model_points)?,
    )?;
    out.set_item("vertices", crate::conv::p3s_to_py(py, &res.vertices)?)?;
    let contours = res
        .contours
        .into_iter()
        .map(|e| extracted_to_py(py, e))
        .collect::<PyResult<Vec<_>>>()?;
    out.set_item("contours", contours)?;
    let rp: Vec<_> = res
        .residuals_px
        .into_iter()
        .map(|r| vec1_to_py(py, r))
        .collect();
    out.set_item("residuals_px", rp)?;
    let rm: Vec<_> = res
        .residuals_mm
        .into_iter()
        .map(|r| vec1_to_py(py, r))
        .collect();
    out.set_item("residuals_mm", rm)?;
    out.set_item("history", vec1_to_py(py, res.history))?;
    out.set_item("iterations", res.iterations)?;
    out.set_item("converged", res.converged)?;
    out.set_item("start", res.start)?;
    out.set_item("start_scores", res.start_scores)?;
    out.set_item("centring", res.centring.to_vec())?;
    Ok(out)
}

/// The world point `(3,)` nearest the rays through `pixels (n, 2)` in `views` (one each).
#[pyfunction]
fn triangulate<'py>(
    py: Python<'py>,
    views: Vec<PyRef<'py, ViewCore>>,
    pixels: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let p = crate::conv::points::<2>(&pixels, "pixels")?;
    let vs: Vec<&View> = views.iter().map(|v| &v.inner).collect();
    let x = detached(py, || xray::triangulate(&vs, &p))?;
    Ok(vec1_to_py(py, x.to_vec()))
}

/// Edge agreement `(N,)` and weight `(N,)` of limb samples `limbs (N, 3)` (lines of
/// `samples` points) against the gradient field `gx, gy (H, W)` seen in `view`; `inner
/// (N, 3)` a point inside each sample, `keep (N,)` the samples on the union's surface
/// (`shapeatlas::xray::limb_agreement`).
#[pyfunction]
#[pyo3(signature = (view, gx, gy, limbs, inner, keep, samples, sign, max_weight))]
#[allow(clippy::too_many_arguments)]
fn limb_agreement<'py>(
    py: Python<'py>,
    view: &ViewCore,
    gx: PyReadonlyArray2<'py, f64>,
    gy: PyReadonlyArray2<'py, f64>,
    limbs: PyReadonlyArray2<'py, f64>,
    inner: PyReadonlyArray2<'py, f64>,
    keep: PyReadonlyArray1<'py, bool>,
    samples: usize,
    sign: f64,
    max_weight: f64,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let (h, w) = (gx.shape()[0], gx.shape()[1]);
    if gy.shape() != gx.shape() {
        return Err(err(format!(
            "Expected `gy` to have shape ({h}, {w}) like `gx`, got ({}, {})",
            gy.shape()[0],
            gy.shape()[1]
        )));
    }
    let field = xray::GradientField {
        gx: slice2(&gx, "gx")?,
        gy: slice2(&gy, "gy")?,
        width: w,
        height: h,
    };
    let (l, c) = (rows::<3>(&limbs, "limbs")?, rows::<3>(&inner, "inner")?);
    let k = crate::conv::slice1(&keep, "keep")?;
    let v = &view.inner;
    let r = detached(py, || {
        xray::limb_agreement(v, &field, l, c, k, samples, sign, max_weight)
    })?;
    Ok((vec1_to_py(py, r.agreement), vec1_to_py(py, r.weight)))
}

/// The two limb lines `(P·2·T, 3)` of tubes seen from `source (3,)` and their axis points:
/// axis `points (P, 3)`, unit `directions (P, 3)`, `stations (P, T)` and `radii (P, T)`
/// (`shapeatlas::xray::tube_limbs`).
#[pyfunction]
fn tube_limbs<'py>(
    py: Python<'py>,
    source: PyReadonlyArray1<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    directions: PyReadonlyArray2<'py, f64>,
    stations: PyReadonlyArray2<'py, f64>,
    radii: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let s = fixed1::<3>(&source, "source")?;
    // (finiteness is the core's check)
    let (a, d) = (
        rows::<3>(&points, "points")?,
        rows::<3>(&directions, "directions")?,
    );
    let t = stations.shape()[1];
    if radii.shape() != stations.shape() {
        return Err(err(format!(
            "Expected `radii` to have shape ({}, {t}) like `stations`, got ({}, {})",
            stations.shape()[0],
            radii.shape()[0],
            radii.shape()[1]
        )));
    }
    let (st, r) = (slice2(&stations, "stations")?, slice2(&radii, "radii")?);
    let out = detached(py, || xray::tube_limbs(s, a, d, st, r, t))?;
    let n = out.limbs.len();
    Ok((
        vec2_to_py(py, out.limbs.into_flattened(), n, 3)?,
        vec2_to_py(py, out.axis.into_flattened(), n, 3)?,
    ))
}

/// Whether each of `points (P·samples, 3)` lies inside its tube (point `k` in tube
/// `k / samples`): truncated cones from `starts (P, 3)` along unit `directions (P, 3)` over
/// `lengths (P,)`, radii `start_radii (P,)` to `end_radii (P,)` plus `margin`
/// (`shapeatlas::xray::inside_tubes`).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn inside_tubes<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    samples: usize,
    starts: PyReadonlyArray2<'py, f64>,
    directions: PyReadonlyArray2<'py, f64>,
    lengths: PyReadonlyArray1<'py, f64>,
    start_radii: PyReadonlyArray1<'py, f64>,
    end_radii: PyReadonlyArray1<'py, f64>,
    margin: f64,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    // (shapes along the tubes and finiteness are the core's checks)
    let x = rows::<3>(&points, "points")?;
    let (a, d) = (
        rows::<3>(&starts, "starts")?,
        rows::<3>(&directions, "directions")?,
    );
    let len = crate::conv::slice1(&lengths, "lengths")?;
    let r0 = crate::conv::slice1(&start_radii, "start_radii")?;
    let r1 = crate::conv::slice1(&end_radii, "end_radii")?;
    let out = detached(py, || {
        xray::inside_tubes(x, samples, a, d, len, r0, r1, margin)
    })?;
    Ok(vec1_to_py(py, out))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ViewCore>()?;
    m.add_function(wrap_pyfunction!(silhouette, m)?)?;
    m.add_function(wrap_pyfunction!(project_mask, m)?)?;
    m.add_function(wrap_pyfunction!(drr, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_drr, m)?)?;
    m.add_function(wrap_pyfunction!(extract_contour, m)?)?;
    m.add_function(wrap_pyfunction!(triangulate, m)?)?;
    m.add_function(wrap_pyfunction!(reconstruct_from_contours, m)?)?;
    m.add_function(wrap_pyfunction!(ncc, m)?)?;
    m.add_function(wrap_pyfunction!(gradient_correlation, m)?)?;
    m.add_function(wrap_pyfunction!(mutual_information, m)?)?;
    m.add_function(wrap_pyfunction!(limb_agreement, m)?)?;
    m.add_function(wrap_pyfunction!(tube_limbs, m)?)?;
    m.add_function(wrap_pyfunction!(inside_tubes, m)?)?;
    Ok(())
}
