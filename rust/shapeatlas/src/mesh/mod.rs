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

use crate::error::{check_finite_rows, shape_str, Error, Result};
use faer::MatRef;
use parry3d_f64::math::Point;
use parry3d_f64::shape::TriMesh as ParryTriMesh;
use std::sync::Arc;

pub use crate::vec3::P3;
pub(crate) use crate::vec3::{cross, dot, norm, sub};

/// An immutable triangle mesh with its BVH and topology.
///
/// The BVH is built on first use (closest points, rays); the topology is computed once and
/// shared by the meshes made from this one with [`with_vertices`](Self::with_vertices).
#[derive(Clone)]
pub struct TriMesh {
    vertices: Vec<P3>,
    /// shared by the meshes made with [`with_vertices`](Self::with_vertices)
    faces: Arc<Vec<[u32; 3]>>,
    /// built on first use by the closest-point and ray queries
    bvh: std::sync::OnceLock<ParryTriMesh>,
    topology: Arc<Topology>,
    /// the first three columns of `face_planes`, copied on first use
    face_normals: std::sync::OnceLock<Vec<P3>>,
    /// angle-weighted vertex normals, computed on first use
    vertex_normals: std::sync::OnceLock<Vec<P3>>,
    /// `[n, n · v₀]` per face: the plane of each face
    face_planes: Vec<[f64; 4]>,
    /// built on first use by the inside tests
    columns: std::sync::OnceLock<contains::ColumnIndex>,
    /// built by the silhouettes once the mesh has been seen in a few
    patches: std::sync::OnceLock<patches::FacePatches>,
    /// how many silhouettes were asked of this mesh
    silhouettes: Uses,
    /// the grouping of faces and edges into patches of the mesh this one was made from
    /// (combinatorial, so it holds for new vertices; its cones are recomputed)
    patch_layout: Option<Arc<patches::PatchLayout>>,
}

/// How many silhouettes of a mesh are made by a plane test of every face before its face
/// patches are built. A fitting loop's iterate is seen in one or two views; building the
/// patches (their cones alone, for a mesh made by [`TriMesh::with_vertices`]) costs about as
/// much as the patches then save in five to ten silhouettes of a 20–50k-face vertebra.
pub(crate) const SILHOUETTES_BEFORE_PATCHES: u32 = 4;

/// A use counter that a clone copies.
#[derive(Debug, Default)]
struct Uses(std::sync::atomic::AtomicU32);

impl Clone for Uses {
    fn clone(&self) -> Self {
        Self(std::sync::atomic::AtomicU32::new(
            self.0.load(std::sync::atomic::Ordering::Relaxed),
        ))
    }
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
    /// Builds a mesh from `vertices (V, 3)` and `faces (F, 3)` vertex indices (its BVH is built
    /// on the first query that needs it).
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
        check_vertex_values(&vertices)?;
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
        let face_planes = face_geometry(&vertices, &faces, "faces")?;
        let topology = Arc::new(Topology::new(nv, &faces));
        Ok(Self {
            vertices,
            faces: Arc::new(faces),
            bvh: std::sync::OnceLock::new(),
            topology,
            face_normals: std::sync::OnceLock::new(),
            vertex_normals: std::sync::OnceLock::new(),
            face_planes,
            columns: std::sync::OnceLock::new(),
            patches: std::sync::OnceLock::new(),
            silhouettes: Uses::default(),
            patch_layout: None,
        })
    }

    /// The same faces on new vertices: a deformed instance of this mesh (a model instance in
    /// a fitting loop, a registration's iterate). The faces and topology are shared, not
    /// copied or recomputed, and so is the grouping of faces into patches for silhouettes
    /// (only their normal cones are recomputed, when a silhouette needs them); the BVH is
    /// built on first use. Several times cheaper than [`from_vec`](Self::from_vec) (the faces
    /// were checked when this mesh was built). Every query answers exactly as on a mesh built
    /// afresh, silhouettes included.
    ///
    /// # Errors
    /// [`Error::Shape`] naming `vertices` when their count is not this mesh's,
    /// [`Error::NonFinite`] for NaN or infinite vertices, [`Error::InvalidArgument`] for
    /// coordinates beyond [`MAX_COORDINATE`] or a face of zero area on the new vertices.
    pub fn with_vertices(&self, vertices: Vec<P3>) -> Result<Self> {
        let nv = self.vertices.len();
        if vertices.len() != nv {
            return Err(Error::Shape {
                name: "vertices",
                expected: format!("({nv}, 3), the mesh's vertex count"),
                got: shape_str(&[vertices.len(), 3]),
            });
        }
        check_vertex_values(&vertices)?;
        let face_planes = face_geometry(&vertices, &self.faces, "vertices")?;
        let patch_layout = self
            .patches
            .get()
            .map(|p| p.layout().clone())
            .or_else(|| self.patch_layout.clone());
        Ok(Self {
            vertices,
            faces: self.faces.clone(),
            bvh: std::sync::OnceLock::new(),
            topology: self.topology.clone(),
            face_normals: std::sync::OnceLock::new(),
            vertex_normals: std::sync::OnceLock::new(),
            face_planes,
            columns: std::sync::OnceLock::new(),
            patches: std::sync::OnceLock::new(),
            silhouettes: Uses::default(),
            patch_layout,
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
        self.face_normals.get_or_init(|| {
            self.face_planes
                .iter()
                .map(|p| [p[0], p[1], p[2]])
                .collect()
        })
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
        if let Some(p) = self.patches.get() {
            return p;
        }
        // built outside the cell (its cones use rayon: a worker waiting inside `get_or_init`
        // could steal a task that asks for the same cell); two threads may both build it,
        // and the first one set is kept
        let built = match &self.patch_layout {
            Some(layout) => patches::FacePatches::with_layout(self, layout.clone()),
            None => patches::FacePatches::new(self),
        };
        let _ = self.patches.set(built);
        self.patches.get().expect("set just above")
    }
    /// The face patches for a silhouette, or `None` where a plane test of every face is the
    /// cheaper way: building the patches (or only their cones, for a mesh made by
    /// [`with_vertices`](Self::with_vertices)) costs several silhouettes, and pays off only
    /// for a mesh seen in many — its first [`SILHOUETTES_BEFORE_PATCHES`] are made without.
    pub(crate) fn silhouette_patches(&self) -> Option<&patches::FacePatches> {
        use std::sync::atomic::Ordering::Relaxed;
        if let Some(p) = self.patches.get() {
            return Some(p);
        }
        if self.silhouettes.0.fetch_add(1, Relaxed) < SILHOUETTES_BEFORE_PATCHES {
            return None;
        }
        Some(self.face_patches())
    }
    /// Whether the face patches are built.
    #[cfg(test)]
    pub(crate) fn has_face_patches(&self) -> bool {
        self.patches.get().is_some()
    }
    /// The parry mesh (with its BVH), built on first use.
    pub fn parry(&self) -> &ParryTriMesh {
        self.bvh.get_or_init(|| {
            let pts: Vec<Point<f64>> = self
                .vertices
                .iter()
                .map(|v| Point::new(v[0], v[1], v[2]))
                .collect();
            // parry refuses only an empty index buffer (no flags asked for), and a mesh has
            // at least one face (checked when it was built)
            ParryTriMesh::new(pts, self.faces.to_vec()).expect("a mesh has at least one face")
        })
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

/// Checks that `vertices` are finite and within [`MAX_COORDINATE`].
///
/// # Errors
/// [`Error::NonFinite`] or [`Error::InvalidArgument`], naming `vertices`.
fn check_vertex_values(vertices: &[P3]) -> Result<()> {
    check_finite_rows("vertices", vertices.as_flattened(), 3)?;
    check_magnitude("vertices", vertices)
}

/// The planes `[n, n · v₀]` of the faces (unit normals `n`).
///
/// # Errors
/// [`Error::InvalidArgument`] naming `name` for a face of zero area.
fn face_geometry(vertices: &[P3], faces: &[[u32; 3]], name: &'static str) -> Result<Vec<[f64; 4]>> {
    use rayon::prelude::*;
    // written once, not zero-filled first (NaN rows mark the faces of zero area, found
    // after, in face order)
    let mut planes: Vec<[f64; 4]> = Vec::with_capacity(faces.len());
    let out = &mut planes.spare_capacity_mut()[..faces.len()];
    const CHUNK: usize = 8192;
    if faces.len() >= 4 * CHUNK {
        faces
            .par_chunks(CHUNK)
            .zip(out.par_chunks_mut(CHUNK))
            .for_each(|(f, p)| face_geometry_into(vertices, f, p));
    } else {
        face_geometry_into(vertices, faces, out);
    }
    // SAFETY: `face_geometry_into` wrote every row
    unsafe { planes.set_len(faces.len()) };
    if let Some(fi) = planes.iter().position(|p| p[0].is_nan()) {
        return Err(Error::InvalidArgument {
            name,
            expected: "faces of non-zero area (remove degenerate faces first, e.g. \
                       trimesh's `update_faces(mesh.nondegenerate_faces())`)"
                .into(),
            got: format!("face {fi} = {:?} with zero area", faces[fi]),
        });
    }
    Ok(planes)
}

/// The planes of `faces` into `planes` (NaN rows for faces of zero area: |n| ≤ 1e-14 · s²,
/// with s the longer of its two edges from the first vertex).
fn face_geometry_into(
    vertices: &[P3],
    faces: &[[u32; 3]],
    planes: &mut [std::mem::MaybeUninit<[f64; 4]>],
) {
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above); every face's indices are below
        // `vertices.len()` (checked when the mesh was built)
        done = unsafe { face_geometry_avx2(vertices, faces, planes) };
    }
    for k in done..faces.len() {
        planes[k].write(one_face_geometry(vertices, &faces[k]).unwrap_or([f64::NAN; 4]));
    }
}

/// The unit normal and plane of a face, or `None` for zero area.
#[inline]
fn one_face_geometry(vertices: &[P3], f: &[u32; 3]) -> Option<[f64; 4]> {
    let [a, b, c] = f.map(|i| vertices[i as usize]);
    let (u, w) = (sub(b, a), sub(c, a));
    let n = cross(u, w);
    let len_sq = dot(n, n);
    let s_sq = dot(u, u).max(dot(w, w));
    // |n| > 1e-14 s² (on the square root: s⁴ would overflow for large coordinates)
    let len = len_sq.sqrt();
    if !(len > 1e-14 * s_sq) || !(len_sq > 0.0) {
        return None;
    }
    let n = [n[0] / len, n[1] / len, n[2] / len];
    Some([n[0], n[1], n[2], dot(n, a)])
}

/// [`one_face_geometry`] four faces at a time (their divisions and square roots were most of
/// the time, one face at a time), with the same operations in the same order: the same bits.
/// Returns how many faces it did (a multiple of 4; the caller does the rest).
///
/// # Safety
/// The CPU has AVX2; every index of `faces` is below `vertices.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn face_geometry_avx2(
    vertices: &[P3],
    faces: &[[u32; 3]],
    planes: &mut [std::mem::MaybeUninit<[f64; 4]>],
) -> usize {
    use std::arch::x86_64::*;
    let n = faces.len() / 4 * 4;
    let zero = _mm256_setzero_pd();
    let (eps, nan) = (_mm256_set1_pd(1e-14), _mm256_set1_pd(f64::NAN));
    for i in (0..n).step_by(4) {
        let f = &faces[i..i + 4];
        // SAFETY: in bounds (the caller's guarantee)
        let at = |j: usize, k: usize| unsafe { vertices.get_unchecked(f[j][k] as usize) };
        let lane =
            |k: usize, d: usize| _mm256_set_pd(at(3, k)[d], at(2, k)[d], at(1, k)[d], at(0, k)[d]);
        let (ax, ay, az) = (lane(0, 0), lane(0, 1), lane(0, 2));
        let (ux, uy, uz) = (
            _mm256_sub_pd(lane(1, 0), ax),
            _mm256_sub_pd(lane(1, 1), ay),
            _mm256_sub_pd(lane(1, 2), az),
        );
        let (wx, wy, wz) = (
            _mm256_sub_pd(lane(2, 0), ax),
            _mm256_sub_pd(lane(2, 1), ay),
            _mm256_sub_pd(lane(2, 2), az),
        );
        let mul = |a, b| _mm256_mul_pd(a, b);
        let dot3 = |a: [__m256d; 3], b: [__m256d; 3]| {
            _mm256_add_pd(
                _mm256_add_pd(mul(a[0], b[0]), mul(a[1], b[1])),
                mul(a[2], b[2]),
            )
        };
        let nx = _mm256_sub_pd(mul(uy, wz), mul(uz, wy));
        let ny = _mm256_sub_pd(mul(uz, wx), mul(ux, wz));
        let nz = _mm256_sub_pd(mul(ux, wy), mul(uy, wx));
        let len_sq = dot3([nx, ny, nz], [nx, ny, nz]);
        let s_sq = _mm256_max_pd(
            dot3([ux, uy, uz], [ux, uy, uz]),
            dot3([wx, wy, wz], [wx, wy, wz]),
        );
        let len = _mm256_sqrt_pd(len_sq);
        let ok = _mm256_and_pd(
            _mm256_cmp_pd::<_CMP_GT_OQ>(len, mul(eps, s_sq)),
            _mm256_cmp_pd::<_CMP_GT_OQ>(len_sq, zero),
        );

        let unit = [
            _mm256_div_pd(nx, len),
            _mm256_div_pd(ny, len),
            _mm256_div_pd(nz, len),
        ];
        let d = dot3(unit, [ax, ay, az]);
        // the four columns back to rows: a 4 × 4 transpose
        let [c0, c1, c2, c3] = [unit[0], unit[1], unit[2], d].map(|v| _mm256_blendv_pd(nan, v, ok));
        let (t0, t1) = (_mm256_unpacklo_pd(c0, c1), _mm256_unpackhi_pd(c0, c1));
        let (t2, t3) = (_mm256_unpacklo_pd(c2, c3), _mm256_unpackhi_pd(c2, c3));
        let rows = [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ];
        for (l, r) in rows.into_iter().enumerate() {
            // SAFETY: `planes[i + l]` is in bounds and holds four f64
            unsafe { _mm256_storeu_pd(planes[i + l].as_mut_ptr().cast(), r) };
        }
    }
    n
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

    /// A sphere's vertices pushed about by a smooth field (a deformed instance).
    fn wobbled(m: &TriMesh, amp: f64) -> Vec<P3> {
        m.vertices()
            .iter()
            .map(|v| {
                let k = 1.0 + amp * (3.0 * v[0]).sin() * (2.0 * v[1]).cos();
                [v[0] * k, v[1] * k, v[2] * (1.0 + 0.5 * amp)]
            })
            .collect()
    }

    #[test]
    fn face_planes_in_lanes_are_the_planes_one_face_at_a_time() {
        // odd face counts (a partial last block), both sides of the parallel threshold
        for (level, amp) in [(1, 0.0), (3, 0.2), (5, 0.05)] {
            let base = sphere(3.0, level);
            let v = wobbled(&base, amp);
            let faces: Vec<[u32; 3]> = base.faces()[..base.faces().len() - 3].to_vec();
            let m = TriMesh::from_vec(v.clone(), faces.clone()).unwrap();
            for (f, (n, p)) in faces
                .iter()
                .zip(m.face_normals().iter().zip(m.face_planes()))
            {
                let [a, b, c] = f.map(|i| v[i as usize]);
                let n0 = cross(sub(b, a), sub(c, a));
                let len = dot(n0, n0).sqrt();
                let want = [n0[0] / len, n0[1] / len, n0[2] / len];
                assert_eq!(*n, want);
                assert_eq!(*p, [want[0], want[1], want[2], dot(want, a)]);
            }
        }
    }

    #[test]
    fn with_vertices_is_the_mesh_built_afresh() {
        let base = sphere(2.0, 3);
        // the base's patches built first, so the new mesh reuses their layout
        let view = crate::xray::View::from_intrinsics(
            [[800.0, 0.0, 64.0], [0.0, 800.0, 64.0], [0.0, 0.0, 1.0]],
            [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            [0.0, 0.0, 30.0],
            128,
            128,
        )
        .unwrap();
        base.face_patches();
        for amp in [0.0, 0.05, 0.3] {
            let v = wobbled(&base, amp);
            let moved = base.with_vertices(v.clone()).unwrap();
            let fresh = TriMesh::from_vec(v, base.faces().to_vec()).unwrap();
            assert!(std::sync::Arc::ptr_eq(&moved.topology, &base.topology));
            assert!(moved.patch_layout.is_some());
            assert_eq!(moved.face_normals(), fresh.face_normals());
            assert_eq!(moved.face_planes(), fresh.face_planes());
            assert_eq!(moved.is_watertight(), fresh.is_watertight());
            assert!((moved.volume() - fresh.volume()).abs() < 1e-12);
            // queries that use the BVH (built on first use) and the patches
            for q in [[0.3, 2.5, -0.2], [-3.0, 0.1, 0.4], [0.0, 0.0, 0.1]] {
                let (a, b) = (moved.closest_point(q), fresh.closest_point(q));
                assert!((a.1 - b.1).abs() < 1e-12, "amp {amp}: {a:?} vs {b:?}");
            }
            // the same chains, by the shared layout's cones and by every face's plane
            moved.face_patches();
            assert_eq!(
                crate::xray::silhouette_packed(&moved, &view, false).unwrap(),
                crate::xray::silhouette_packed(&fresh, &view, false).unwrap(),
                "amp {amp}"
            );
            // a mesh made from the moved one keeps the layout too
            let again = moved.with_vertices(wobbled(&base, amp / 2.0)).unwrap();
            assert!(again.patch_layout.is_some());
        }
    }

    #[test]
    fn with_vertices_validates() {
        let c = cube([0.0; 3], [1.0; 3]);
        let v = c.vertices().to_vec();
        assert!(matches!(
            c.with_vertices(v[..7].to_vec()),
            Err(Error::Shape {
                name: "vertices",
                ..
            })
        ));
        let mut nan = v.clone();
        nan[3][1] = f64::NAN;
        assert!(matches!(
            c.with_vertices(nan),
            Err(Error::NonFinite {
                name: "vertices",
                row: 3
            })
        ));
        // every vertex on one point: faces of zero area
        let e = c.with_vertices(vec![[1.0, 2.0, 3.0]; 8]).unwrap_err();
        assert!(
            matches!(
                e,
                Error::InvalidArgument {
                    name: "vertices",
                    ..
                }
            ) && e.to_string().contains("zero area"),
            "{e}"
        );
        let mut huge = v.clone();
        huge[2][0] = 1e300;
        assert!(matches!(
            c.with_vertices(huge),
            Err(Error::InvalidArgument {
                name: "vertices",
                ..
            })
        ));
    }
}
