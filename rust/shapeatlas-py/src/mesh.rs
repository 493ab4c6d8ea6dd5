//! Bindings of `shapeatlas::mesh`.

use crate::conv::{detached, slice2, vec1_to_py, vec2_to_py, view};
use numpy::{PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use shapeatlas::mesh::TriMesh;

/// A triangle mesh with its BVH (immutable).
#[pyclass(frozen, module = "shapeatlas._core")]
pub struct MeshCore {
    pub inner: TriMesh,
}

/// One value per row of `points (m, d)`: `f` on the points as a matrix, with the GIL released.
fn per_point<'py, T: numpy::Element + Send>(
    py: Python<'py>,
    points: &PyReadonlyArray2<'py, f64>,
    f: impl Send + FnOnce(faer::MatRef<'_, f64>) -> shapeatlas::Result<Vec<T>>,
) -> PyResult<Bound<'py, PyArray1<T>>> {
    let (m, d) = (points.shape()[0], points.shape()[1]);
    let p = slice2(points, "points")?;
    let r = detached(py, || f(view(p, m, d)))?;
    Ok(vec1_to_py(py, r))
}

fn p3_to_py(py: Python<'_>, v: Vec<[f64; 3]>) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let n = v.len();
    vec2_to_py(py, v.into_iter().flatten().collect(), n, 3)
}

type Closest<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<f64>>,
);

#[pymethods]
impl MeshCore {
    /// Builds the mesh from `vertices (V, 3)` float64 and `faces (F, 3)` uint32.
    #[new]
    fn new(
        py: Python<'_>,
        vertices: PyReadonlyArray2<'_, f64>,
        faces: PyReadonlyArray2<'_, u32>,
    ) -> PyResult<Self> {
        let (nv, d) = (vertices.shape()[0], vertices.shape()[1]);
        let v = slice2(&vertices, "vertices")?;
        let f = crate::conv::triples(&faces, "faces", "F")?;
        let inner = detached(py, || TriMesh::new(view(v, nv, d), &f))?;
        Ok(Self { inner })
    }

    /// The same faces on new `vertices (V, 3)` float64 (the topology shared, the BVH built on
    /// first use).
    fn with_vertices(&self, py: Python<'_>, vertices: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let v = crate::conv::rows::<3>(&vertices, "vertices")?.to_vec();
        let inner = detached(py, || self.inner.with_vertices(v))?;
        Ok(Self { inner })
    }

    /// `(closest (M, 3), distance (M,), face (M,), barycentric (M, 3))`.
    fn closest_points<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Closest<'py>> {
        let (m, d) = (points.shape()[0], points.shape()[1]);
        let p = slice2(&points, "points")?;
        let r = detached(py, || self.inner.closest_points(view(p, m, d)))?;
        Ok((
            p3_to_py(py, r.points)?,
            vec1_to_py(py, r.distances),
            vec1_to_py(py, r.faces.into_iter().map(i64::from).collect()),
            p3_to_py(py, r.barycentric)?,
        ))
    }

    /// First hits: `(distance (M,), face (M,))`, inf and -1 for misses.
    fn ray_cast<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<i64>>)> {
        let (m, d) = (origins.shape()[0], origins.shape()[1]);
        let (m2, d2) = (directions.shape()[0], directions.shape()[1]);
        let o = slice2(&origins, "origins")?;
        let dir = slice2(&directions, "directions")?;
        let (t, f) = detached(py, || {
            self.inner
                .ray_cast(view(o, m, d), view(dir, m2, d2), max_distance)
        })?;
        let f: Vec<i64> = f
            .into_iter()
            .map(|x| if x == u32::MAX { -1 } else { i64::from(x) })
            .collect();
        Ok((vec1_to_py(py, t), vec1_to_py(py, f)))
    }

    /// Every hit: `(offsets (M+1,), distances (H,), faces (H,))`.
    #[allow(clippy::type_complexity)]
    fn ray_cast_all<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<(
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<i64>>,
    )> {
        let (m, d) = (origins.shape()[0], origins.shape()[1]);
        let (m2, d2) = (directions.shape()[0], directions.shape()[1]);
        let o = slice2(&origins, "origins")?;
        let dir = slice2(&directions, "directions")?;
        let r = detached(py, || {
            self.inner
                .ray_cast_all(view(o, m, d), view(dir, m2, d2), max_distance)
        })?;
        Ok((
            vec1_to_py(py, r.offsets.into_iter().map(|x| x as i64).collect()),
            vec1_to_py(py, r.distances),
            vec1_to_py(py, r.faces.into_iter().map(i64::from).collect()),
        ))
    }

    /// Inside test (exact for watertight meshes, winding number >= 0.5 otherwise).
    fn contains<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        per_point(py, &points, |q| self.inner.contains(q))
    }

    /// Exact inside test; an error for meshes that are not watertight.
    fn contains_exact<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        per_point(py, &points, |q| self.inner.contains_exact(q))
    }

    /// Generalized winding numbers.
    fn winding_number<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        per_point(py, &points, |q| self.inner.winding_number(q))
    }

    /// Signed distances, negative inside.
    fn signed_distance<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        per_point(py, &points, |q| self.inner.signed_distance(q))
    }

    /// Angle-weighted unit vertex normals `(V, 3)`.
    fn vertex_normals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        p3_to_py(py, self.inner.vertex_normals().to_vec())
    }

    /// Unit face normals `(F, 3)`.
    fn face_normals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        p3_to_py(py, self.inner.face_normals().to_vec())
    }

    /// Unique edges `(E, 2)`, sorted, each `(a, b)` with `a < b`.
    fn edges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let e = self.inner.topology().edges();
        let v: Vec<i64> = e
            .iter()
            .flat_map(|x| [i64::from(x[0]), i64::from(x[1])])
            .collect();
        let a = numpy::ndarray::Array2::from_shape_vec((e.len(), 2), v)
            .map_err(|e| crate::conv::err(e.to_string()))?;
        Ok(numpy::IntoPyArray::into_pyarray(a, py))
    }

    /// Vertex adjacency in CSR form: `(indptr (V+1,), indices)`.
    fn adjacency<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i64>>) {
        let t = self.inner.topology();
        let mut ptr = vec![0i64];
        let mut idx = Vec::new();
        for v in 0..t.n_vertices() {
            idx.extend(t.neighbours(v).iter().map(|&x| i64::from(x)));
            ptr.push(idx.len() as i64);
        }
        (vec1_to_py(py, ptr), vec1_to_py(py, idx))
    }

    /// Boundary loops as arrays of vertex indices.
    fn boundary_loops<'py>(&self, py: Python<'py>) -> Vec<Bound<'py, PyArray1<i64>>> {
        self.inner
            .topology()
            .boundary_loops(self.inner.faces())
            .into_iter()
            .map(|l| vec1_to_py(py, l.into_iter().map(i64::from).collect()))
            .collect()
    }

    /// One step of Loop subdivision: `(vertices, faces)`.
    fn loop_subdivide<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>)> {
        let m = detached(py, || self.inner.loop_subdivide())?;
        let f: Vec<i64> = m.faces().iter().flat_map(|x| x.map(i64::from)).collect();
        let nf = m.faces().len();
        let fa = numpy::ndarray::Array2::from_shape_vec((nf, 3), f)
            .map_err(|e| crate::conv::err(e.to_string()))?;
        Ok((
            p3_to_py(py, m.vertices().to_vec())?,
            numpy::IntoPyArray::into_pyarray(fa, py),
        ))
    }

    /// Whether the mesh is closed and consistently oriented.
    #[getter]
    fn is_watertight(&self) -> bool {
        self.inner.is_watertight()
    }
    /// Whether each edge is traversed once in each direction by its two faces.
    #[getter]
    fn is_consistently_oriented(&self) -> bool {
        self.inner.topology().is_consistently_oriented()
    }
    /// Signed enclosed volume.
    #[getter]
    fn volume(&self) -> f64 {
        self.inner.volume()
    }
    /// Surface area.
    #[getter]
    fn area(&self) -> f64 {
        self.inner.area()
    }
    /// Number of vertices.
    #[getter]
    fn n_vertices(&self) -> usize {
        self.inner.vertices().len()
    }
    /// Number of faces.
    #[getter]
    fn n_faces(&self) -> usize {
        self.inner.faces().len()
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<MeshCore>()?;
    Ok(())
}
