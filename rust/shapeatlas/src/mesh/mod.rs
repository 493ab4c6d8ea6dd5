//! Triangle meshes with a bounding-volume hierarchy (parry3d-f64), built once and queried many
//! times: closest points, ray casts, inside tests, signed distances, normals, topology and
//! subdivision. Float64 throughout.
//!
//! One operation per file: [`closest_points`](TriMesh::closest_points) in `closest_points.rs`,
//! ray casts in `ray_cast.rs`, inside tests (exact parity, generalized winding number) in
//! `contains.rs`, normals in `normals.rs`, edges / adjacency / boundary loops in `topology.rs`,
//! Loop subdivision in `subdivide.rs`.

mod closest_points;
mod contains;
mod icosphere;
mod normals;
pub(crate) mod parity;
pub(crate) mod patches;
pub(crate) mod ray_cast;
mod subdivide;
mod topology;

pub(crate) use closest_points::morton_order;
pub use closest_points::ClosestPoints;
pub use contains::WINDING_THRESHOLD;
pub use normals::vertex_normals_of;
pub use ray_cast::RayHits;
pub use topology::{Topology, NO_FACE};

use crate::error::{shape_str, Error, Result};
use faer::MatRef;
use parry3d_f64::math::Point;
use parry3d_f64::shape::TriMesh as ParryTriMesh;

pub use crate::vec3::P3;
pub(crate) use crate::vec3::{cross, dot, norm, sub};

/// An immutable triangle mesh with its BVH and topology.
#[derive(Clone)]
pub struct TriMesh {
    vertices: Vec<P3>,
    faces: Vec<[u32; 3]>,
    bvh: ParryTriMesh,
    topology: Topology,
    face_normals: Vec<P3>,
    /// `[n, n · v₀]` per face: the plane of each face
    face_planes: Vec<[f64; 4]>,
    /// built on first use by the inside tests
    columns: std::sync::OnceLock<contains::ColumnIndex>,
    /// built on first use by the silhouettes
    patches: std::sync::OnceLock<patches::FacePatches>,
}

impl std::fmt::Debug for TriMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TriMesh({} vertices, {} faces)",
            self.vertices.len(),
            self.faces.len()
        )
    }
}

impl TriMesh {
    /// Builds a mesh (and its BVH) from `vertices (V, 3)` and `faces (F, 3)` vertex indices.
    ///
    /// # Errors
    /// [`Error::Shape`] if `vertices` does not have 3 columns, [`Error::TooFew`] for an empty
    /// mesh, [`Error::NonFinite`] for NaN or infinite vertices, [`Error::InvalidArgument`] for
    /// coordinates beyond [`MAX_COORDINATE`], face indices out of range, faces that repeat a vertex, or faces of zero area.
    pub fn new(vertices: MatRef<'_, f64>, faces: &[[u32; 3]]) -> Result<Self> {
        if vertices.ncols() != 3 {
            return Err(Error::Shape {
                name: "vertices",
                expected: "(V, 3)".into(),
                got: shape_str(&[vertices.nrows(), vertices.ncols()]),
            });
        }
        let nv = vertices.nrows();
        let verts: Vec<P3> = (0..nv)
            .map(|i| [vertices[(i, 0)], vertices[(i, 1)], vertices[(i, 2)]])
            .collect();
        Self::from_vec(verts, faces.to_vec())
    }

    /// As [`new`](Self::new), taking ownership of the buffers.
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn from_vec(vertices: Vec<P3>, faces: Vec<[u32; 3]>) -> Result<Self> {
        let nv = vertices.len();
        if nv < 3 {
            return Err(Error::TooFew {
                name: "vertices",
                min: 3,
                what: "vertices",
                got: nv,
            });
        }
        if let Some(i) = vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(Error::NonFinite {
                name: "vertices",
                row: i,
            });
        }
        check_magnitude("vertices", &vertices)?;
        check_faces(&faces, nv)?;
        for (fi, f) in faces.iter().enumerate() {
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                return Err(Error::InvalidArgument {
                    name: "faces",
                    expected: "faces with three distinct vertices".into(),
                    got: format!("face {fi} = {f:?}"),
                });
            }
        }
        let mut face_normals = Vec::with_capacity(faces.len());
        for (fi, f) in faces.iter().enumerate() {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            let n = cross(sub(b, a), sub(c, a));
            let len = norm(n);
            let scale = norm(sub(b, a)).max(norm(sub(c, a))).max(f64::MIN_POSITIVE);
            if !(len > 1e-14 * scale * scale) {
                return Err(Error::InvalidArgument {
                    name: "faces",
                    expected: "faces of non-zero area (remove degenerate faces first, e.g. \
                               trimesh's `update_faces(mesh.nondegenerate_faces())`)"
                        .into(),
                    got: format!("face {fi} = {f:?} with zero area"),
                });
            }
            face_normals.push([n[0] / len, n[1] / len, n[2] / len]);
        }
        let pts: Vec<Point<f64>> = vertices
            .iter()
            .map(|v| Point::new(v[0], v[1], v[2]))
            .collect();
        let bvh = ParryTriMesh::new(pts, faces.clone()).map_err(|e| Error::InvalidArgument {
            name: "faces",
            expected: "a valid triangle mesh".into(),
            got: format!("{e:?}"),
        })?;
        let topology = Topology::new(nv, &faces);
        let face_planes = faces
            .iter()
            .zip(&face_normals)
            .map(|(f, n)| [n[0], n[1], n[2], dot(*n, vertices[f[0] as usize])])
            .collect();
        Ok(Self {
            vertices,
            faces,
            bvh,
            topology,
            face_normals,
            face_planes,
            columns: std::sync::OnceLock::new(),
            patches: std::sync::OnceLock::new(),
        })
    }

    /// The vertices, `(V, 3)`.
    pub fn vertices(&self) -> &[P3] {
        &self.vertices
    }
    /// The faces, `(F, 3)`.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    /// Unit face normals (right-hand rule on the vertex order), `(F, 3)`.
    pub fn face_normals(&self) -> &[P3] {
        &self.face_normals
    }
    /// The plane `[n, n · v₀]` of each face (unit normal `n`): a point `p` is in front of face
    /// `f` iff `n · p > n · v₀`.
    pub fn face_planes(&self) -> &[[f64; 4]] {
        &self.face_planes
    }
    /// Edges, adjacency and boundary of the mesh.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }
    /// Whether every edge has exactly two faces that traverse it in opposite directions
    /// (a closed, consistently oriented surface).
    pub fn is_watertight(&self) -> bool {
        self.topology.is_closed() && self.topology.is_consistently_oriented()
    }
    /// Face patches with normal cones (built on first use).
    pub(crate) fn face_patches(&self) -> &patches::FacePatches {
        self.patches.get_or_init(|| patches::FacePatches::new(self))
    }
    /// The parry mesh (with its BVH).
    pub fn parry(&self) -> &ParryTriMesh {
        &self.bvh
    }
    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> (P3, P3) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in &self.vertices {
            for d in 0..3 {
                lo[d] = lo[d].min(v[d]);
                hi[d] = hi[d].max(v[d]);
            }
        }
        (lo, hi)
    }
    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize]);
                0.5 * norm(cross(sub(b, a), sub(c, a)))
            })
            .sum()
    }
    /// Signed volume enclosed (positive for outward-oriented closed meshes).
    pub fn volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize]);
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }
}

/// Checks that there is at least one face and that every vertex index of `faces` is below
/// `n_vertices` (the faces of a surface).
///
/// # Errors
/// [`Error::TooFew`] naming `faces` when there is none; as [`check_face_indices`].
pub(crate) fn check_faces(faces: &[[u32; 3]], n_vertices: usize) -> Result<()> {
    if faces.is_empty() {
        return Err(Error::TooFew {
            name: "faces",
            min: 1,
            what: "faces",
            got: 0,
        });
    }
    check_face_indices(faces, n_vertices)
}

/// Checks that every vertex index of `faces` is below `n_vertices`.
///
/// # Errors
/// [`Error::InvalidArgument`] naming `faces`, with the first index out of range and its face.
pub(crate) fn check_face_indices(faces: &[[u32; 3]], n_vertices: usize) -> Result<()> {
    check_indices(faces, n_vertices, "faces", "face", "vertex")
}

/// Checks that every index of the `rows` of an index array (faces, triangles, tetrahedra)
/// is below `n`, the number of the things they index (`of`: "vertex", "point", "node").
///
/// # Errors
/// [`Error::InvalidArgument`] naming `name`, with the first index out of range and its row
/// (`row`: "face", "triangle", "tetrahedron").
pub(crate) fn check_indices<const K: usize>(
    rows: &[[u32; K]],
    n: usize,
    name: &'static str,
    row: &str,
    of: &str,
) -> Result<()> {
    for (i, r) in rows.iter().enumerate() {
        if let Some(&bad) = r.iter().find(|&&v| v as usize >= n) {
            return Err(Error::InvalidArgument {
                name,
                expected: format!("{of} indices in [0, {n})"),
                got: format!("index {bad} in {row} {i}"),
            });
        }
    }
    Ok(())
}

/// Largest coordinate magnitude of vertices and query points: squared distances and the
/// products of the BVH's tests stay finite below it (`1e150² = 1e300 < f64::MAX`).
pub const MAX_COORDINATE: f64 = 1e150;

fn check_magnitude(name: &'static str, rows: &[P3]) -> Result<()> {
    match rows
        .iter()
        .position(|p| p.iter().any(|c| c.abs() > MAX_COORDINATE))
    {
        Some(i) => Err(Error::InvalidArgument {
            name,
            expected: format!(
                "coordinates of magnitude at most {MAX_COORDINATE:e} (squared distances \
                 would overflow)"
            ),
            got: format!("row {i} = {:?}", rows[i]),
        }),
        None => Ok(()),
    }
}

/// Checks a `(n, 3)` query matrix (finite, magnitude at most [`MAX_COORDINATE`]) and returns
/// its rows.
pub(crate) fn query_points(name: &'static str, points: MatRef<'_, f64>) -> Result<Vec<P3>> {
    let out = query_vectors(name, points)?;
    check_magnitude(name, &out)?;
    Ok(out)
}

/// Checks a `(n, 3)` matrix of finite vectors (directions: any magnitude) and returns its rows.
pub(crate) fn query_vectors(name: &'static str, points: MatRef<'_, f64>) -> Result<Vec<P3>> {
    if points.ncols() != 3 {
        return Err(Error::Shape {
            name,
            expected: "(n, 3)".into(),
            got: shape_str(&[points.nrows(), points.ncols()]),
        });
    }
    let out: Vec<P3> = (0..points.nrows())
        .map(|i| [points[(i, 0)], points[(i, 1)], points[(i, 2)]])
        .collect();
    if let Some(i) = out.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(Error::NonFinite { name, row: i });
    }
    Ok(out)
}

#[cfg(test)]
pub(crate) mod test_meshes {
    use super::*;

    /// An axis-aligned box `[lo, hi]`, outward oriented, 12 triangles.
    pub fn cube(lo: P3, hi: P3) -> TriMesh {
        let v: Vec<P3> = (0..8)
            .map(|i| {
                [
                    if i & 1 == 0 { lo[0] } else { hi[0] },
                    if i & 2 == 0 { lo[1] } else { hi[1] },
                    if i & 4 == 0 { lo[2] } else { hi[2] },
                ]
            })
            .collect();
        let f = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh::from_vec(v, f).unwrap()
    }

    /// An icosphere of radius `r` (subdivided `level` times, projected on the sphere).
    pub fn sphere(r: f64, level: usize) -> TriMesh {
        TriMesh::icosphere(r, level)
    }

    #[test]
    fn constructors_validate() {
        let c = cube([0.0; 3], [1.0; 3]);
        assert!(c.is_watertight());
        assert!((c.volume() - 1.0).abs() < 1e-12);
        assert!((c.area() - 6.0).abs() < 1e-12);
        let s = sphere(2.0, 3);
        assert!(s.is_watertight());
        assert!((s.volume() - 4.0 / 3.0 * std::f64::consts::PI * 8.0).abs() < 0.5);
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(
            TriMesh::from_vec(v.clone(), vec![[0, 1, 3]]),
            Err(Error::InvalidArgument { name: "faces", .. })
        ));
        assert!(TriMesh::from_vec(v.clone(), vec![[0, 1, 1]]).is_err());
        assert!(TriMesh::from_vec(v.clone(), vec![]).is_err());
        let flat = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let e = TriMesh::from_vec(flat, vec![[0, 1, 2]]).unwrap_err();
        assert!(e.to_string().contains("zero area"), "{e}");
        let nan = vec![[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(
            TriMesh::from_vec(nan, vec![[0, 1, 2]]),
            Err(Error::NonFinite { row: 1, .. })
        ));
    }
}
