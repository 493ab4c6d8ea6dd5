//! Bindings of `shapeatlas::appearance`.

use crate::conv::{detached, err, slice1, slice2, vec1_to_py, vec2_to_py};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use shapeatlas::appearance::PiecewiseAffine;

/// A piecewise-affine warp onto a triangulated reference shape
/// (`shapeatlas::appearance::PiecewiseAffine`), built once; `shapeatlas.appearance.PiecewiseAffineWarp` wraps it.
#[pyclass(name = "PiecewiseAffineCore", module = "shapeatlas._core", frozen)]
pub struct PiecewiseAffineCore {
    inner: PiecewiseAffine,
}

#[pymethods]
impl PiecewiseAffineCore {
    /// The pixel centres of a `width × height` frame inside the `triangles (T, 3)` of the
    /// reference `points (L, 2)` (`(x, y)` = (column, row)).
    #[new]
    #[pyo3(signature = (points, triangles, width, height))]
    fn new(
        py: Python<'_>,
        points: PyReadonlyArray2<'_, f64>,
        triangles: PyReadonlyArray2<'_, u32>,
        width: usize,
        height: usize,
    ) -> PyResult<Self> {
        let p = crate::conv::points::<2>(&points, "points")?;
        let t = crate::conv::triples(&triangles, "triangles", "T")?;
        let inner = detached(py, || PiecewiseAffine::new(&p, &t, width, height))?;
        Ok(Self { inner })
    }

    /// Number of sampled pixels `P`.
    #[getter]
    fn size(&self) -> usize {
        self.inner.len()
    }

    /// Number of points `L` of the shapes.
    #[getter]
    fn n_points(&self) -> usize {
        self.inner.n_points()
    }

    /// The sampled pixels `(P,)` uint32, `row * width + column`, increasing.
    #[getter]
    fn pixels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        vec1_to_py(py, self.inner.pixels().to_vec())
    }

    /// Where each sampled pixel lies when the triangles are moved onto `points (L, 2)`:
    /// `(P, 2)`.
    fn positions<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let src = crate::conv::points::<2>(&points, "points")?;
        let p = detached(py, || self.inner.positions(&src))?;
        let n = p.len();
        vec2_to_py(py, p.into_iter().flatten().collect(), n, 2)
    }

    /// The `image (H, W)` (float32 or float64, C-contiguous) sampled bilinearly at every
    /// pixel of the frame moved onto `points (L, 2)` (image pixel coordinates): `(P,)`.
    fn warp<'py>(
        &self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        points: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let src = crate::conv::points::<2>(&points, "points")?;
        let out = if let Ok(a) = image.extract::<PyReadonlyArray2<'_, f32>>() {
            let (h, w) = (a.shape()[0], a.shape()[1]);
            let s = slice2(&a, "image")?;
            detached(py, || self.inner.warp(s, w, h, &src))?
        } else if let Ok(a) = image.extract::<PyReadonlyArray2<'_, f64>>() {
            let (h, w) = (a.shape()[0], a.shape()[1]);
            let s = slice2(&a, "image")?;
            detached(py, || self.inner.warp(s, w, h, &src))?
        } else {
            return Err(err(
                "Expected `image` to be a 2D float32 or float64 numpy array",
            ));
        };
        Ok(vec1_to_py(py, out))
    }

    /// The frame `(height, width)` with `values (P,)` at the sampled pixels and `fill`
    /// elsewhere.
    #[pyo3(signature = (values, fill))]
    fn paint<'py>(
        &self,
        py: Python<'py>,
        values: PyReadonlyArray1<'_, f64>,
        fill: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = slice1(&values, "values")?;
        let img = detached(py, || self.inner.paint(v, fill))?;
        let (w, h) = self.inner.frame();
        vec2_to_py(py, img, h, w)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PiecewiseAffineCore>()?;
    Ok(())
}
