//! Bindings of `shapeatlas::xray`.

use crate::conv::{
    detached, err, fixed1, fixed2, slice2, to_py_err, vec1_to_py, vec2_to_py, VolumeData,
};
use crate::mesh::MeshCore;
use crate::volume::GridCore;
use numpy::{
    PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shapeatlas::xray::{self, Attenuation, DrrMethod, DrrOptions, View};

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
    /// A view from its `(3, 4)` projection matrix and image size.
    #[new]
    fn new(matrix: PyReadonlyArray2<'_, f64>, width: usize, height: usize) -> PyResult<Self> {
        let p = fixed2::<3, 4>(&matrix, "matrix")?;
        let inner = View::new(p, width, height).map_err(to_py_err)?;
        Ok(Self { inner })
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

/// Silhouette contours as a list of dicts.
#[pyfunction]
fn silhouette<'py>(
    py: Python<'py>,
    mesh: &MeshCore,
    view: &ViewCore,
    outer_only: bool,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let v = &view.inner;
    let inner = &mesh.inner;
    let contours = detached(py, || Ok(xray::silhouette(inner, v, outer_only)))?;
    contours
        .into_iter()
        .map(|c| {
            let d = PyDict::new(py);
            let m = c.vertices.len();
            d.set_item(
                "vertices",
                vec1_to_py(py, c.vertices.iter().map(|&x| i64::from(x)).collect()),
            )?;
            d.set_item(
                "points",
                vec2_to_py(py, c.points.into_iter().flatten().collect(), m, 2)?,
            )?;
            d.set_item(
                "points3d",
                vec2_to_py(py, c.points3d.into_iter().flatten().collect(), m, 3)?,
            )?;
            let e: Vec<i64> = c
                .mesh_edges
                .iter()
                .flat_map(|x| [i64::from(x[0]), i64::from(x[1])])
                .collect();
            let ea = numpy::ndarray::Array2::from_shape_vec((m, 2), e)
                .map_err(|e| crate::conv::err(e.to_string()))?;
            d.set_item("mesh_edges", numpy::IntoPyArray::into_pyarray(ea, py))?;
            d.set_item("closed", c.closed)?;
            d.set_item("on_boundary", vec1_to_py(py, c.on_boundary))?;
            d.set_item("gap", vec1_to_py(py, c.gap))?;
            Ok(d)
        })
        .collect()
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

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ViewCore>()?;
    m.add_function(wrap_pyfunction!(silhouette, m)?)?;
    m.add_function(wrap_pyfunction!(project_mask, m)?)?;
    m.add_function(wrap_pyfunction!(drr, m)?)?;
    m.add_function(wrap_pyfunction!(ncc, m)?)?;
    m.add_function(wrap_pyfunction!(gradient_correlation, m)?)?;
    m.add_function(wrap_pyfunction!(mutual_information, m)?)?;
    Ok(())
}
