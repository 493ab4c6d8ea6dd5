//! Non-rigid ICP with per-vertex affine transforms: the energy of Allen, Curless & Popović
//! (2003) — data, stiffness and landmark (marker) terms, zero weight for unreliable matches —
//! minimized the optimal-step way of Amberg, Romdhani & Vetter (2007): for a decreasing
//! sequence of stiffness weights, alternate closest-point correspondences with the exact
//! minimizer of the (quadratic) energy, a sparse linear least-squares problem.
//!
//! Unknowns: a `4 × 3` affine matrix `Xᵢ` per template vertex, `vᵢ' = [vᵢ 1] Xᵢ`. Energy
//!
//! ```text
//! E(X) = α² Σ_{(i,j) ∈ edges} ‖(Xᵢ − Xⱼ) G‖² + Σᵢ wᵢ ‖[vᵢ 1] Xᵢ − uᵢ‖² + β² Σ_l ‖[v_l 1] X_l − u_l‖²
//! ```
//!
//! with `G = diag(1, 1, 1, γ)`, `uᵢ` the closest target point and `wᵢ ∈ {0, 1}`. Its normal
//! equations are a sparse symmetric positive definite `4V × 4V` system with one `4 × 4` block per
//! vertex and a diagonal block per edge: the sparsity pattern never changes, so the symbolic
//! Cholesky factorization (faer) is computed once and refactored numerically each iteration.
//! Coordinates are normalized by the template's mean edge length, so the stiffness weights mean
//! the same for meshes in millimetres or metres.

use crate::error::{Error, Result};
use crate::mesh::{vertex_normals_of, TriMesh, P3};
use crate::sparse_llt::SparseLlt;
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::{Mat, Par};
use rayon::prelude::*;

/// One level of the stiffness schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffnessStep {
    /// Stiffness weight `α` (larger: closer to one global affine map).
    pub stiffness: f64,
    /// Landmark weight `β`.
    pub landmark_weight: f64,
    /// Iterations at most at this level.
    pub max_iterations: usize,
}

/// Options of [`nonrigid_icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct NonrigidOptions {
    /// Stiffness schedule, typically decreasing.
    pub steps: Vec<StiffnessStep>,
    /// Weight `γ` of the translation part in the stiffness term.
    pub gamma: f64,
    /// Matches farther than this (world units) get weight 0.
    pub distance_threshold: f64,
    /// Matches whose normals differ by more than this angle (degrees) get weight 0
    /// (`≥ 180`: no normal test).
    pub normal_threshold: f64,
    /// Matches on the target's boundary get weight 0.
    pub exclude_boundary: bool,
    /// Iterations of a global affine ICP before the first level (0: none).
    pub affine_iterations: usize,
    /// Also pull the template towards every target vertex (the nearest template vertex is
    /// pulled; weights scaled so both directions count equally), so that parts of the target
    /// no template vertex is close to get covered.
    pub symmetric: bool,
    /// Side of the cubes the symmetric term bins the target's vertices in, in mean template
    /// edge lengths (0, the default: every vertex pulls on its own). The vertices of a cube
    /// pull as one: their count, at their centroid, with their mean normal. For a dense scan,
    /// whose vertices far outnumber the template's (108k against 3–7k for a body): the
    /// points of a cube of half an edge nearly always pull the same template vertex.
    pub symmetric_cell: f64,
    /// An iteration whose RMS vertex displacement is below this fraction of the mean
    /// template edge length ends its level.
    pub tolerance: f64,
}

impl NonrigidOptions {
    /// The default schedule: stiffness 50, 20, 5, 2, 0.5 with landmark weights 5, 3, 1,
    /// 0.5, 0, at most 6 iterations each.
    pub fn default_steps() -> Vec<StiffnessStep> {
        [(50.0, 5.0), (20.0, 3.0), (5.0, 1.0), (2.0, 0.5), (0.5, 0.0)]
            .iter()
            .map(|&(stiffness, landmark_weight)| StiffnessStep {
                stiffness,
                landmark_weight,
                max_iterations: 6,
            })
            .collect()
    }
}

impl NonrigidOptions {
    /// The options' domains: a non-empty schedule of finite non-negative stiffness and
    /// landmark weights, finite non-negative `gamma` and `tolerance`, a positive
    /// `distance_threshold` (or infinity), a `normal_threshold` in degrees that is not NaN.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the first option out of its domain.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &'static str, expected: &str, got: String| Error::InvalidArgument {
            name,
            expected: expected.into(),
            got,
        };
        if self.steps.is_empty() {
            return Err(bad(
                "stiffness",
                "at least one stiffness level",
                "an empty schedule".into(),
            ));
        }
        for (i, s) in self.steps.iter().enumerate() {
            let ok = |v: f64| v >= 0.0 && v.is_finite();
            if !(ok(s.stiffness) && ok(s.landmark_weight)) {
                return Err(bad(
                    "stiffness",
                    "levels of finite non-negative (stiffness, landmark weight)",
                    format!("level {i} = ({}, {})", s.stiffness, s.landmark_weight),
                ));
            }
        }
        for (name, v) in [
            ("gamma", self.gamma),
            ("tolerance", self.tolerance),
            ("symmetric_cell", self.symmetric_cell),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(bad(name, "a finite non-negative number", format!("{v}")));
            }
        }
        if !(self.distance_threshold > 0.0) {
            return Err(bad(
                "distance_threshold",
                "a positive distance (or infinity)",
                format!("{}", self.distance_threshold),
            ));
        }
        if self.normal_threshold.is_nan() {
            return Err(bad("normal_threshold", "an angle in degrees", "NaN".into()));
        }
        Ok(())
    }
}

impl Default for NonrigidOptions {
    fn default() -> Self {
        Self {
            steps: Self::default_steps(),
            gamma: 1.0,
            distance_threshold: f64::INFINITY,
            normal_threshold: 60.0,
            exclude_boundary: true,
            symmetric: true,
            symmetric_cell: 0.0,
            affine_iterations: 30,
            tolerance: 1e-2,
        }
    }
}

/// Progress of [`nonrigid_icp`], reported after every iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonrigidProgress {
    /// Index of the stiffness level.
    pub step: usize,
    /// Iteration within the level.
    pub iteration: usize,
    /// Stiffness of the level.
    pub stiffness: f64,
    /// Mean distance of the matched template vertices to the target (world units).
    pub mean_distance: f64,
    /// Fraction of template vertices with a reliable match.
    pub matched: f64,
    /// RMS vertex displacement of the iteration, in mean template edge lengths.
    pub shift: f64,
}

/// Result of [`nonrigid_icp`].
#[derive(Debug, Clone)]
pub struct NonrigidResult {
    /// The deformed template vertices (world units), `(V, 3)`.
    pub vertices: Vec<P3>,
    /// Iterations performed in total.
    pub iterations: usize,
    /// Whether the callback stopped the fit early.
    pub stopped: bool,
    /// Whether the last stiffness level ended by its convergence test (the template stopped
    /// moving or the fit stopped improving) rather than by its iteration cap.
    pub converged: bool,
    /// Mean distance of the matched template vertices to the target in the last iteration
    /// (world units; NaN if no iteration ran).
    pub mean_distance: f64,
    /// Fraction of template vertices with a reliable match in the last iteration.
    pub matched: f64,
}

/// What the template is fitted to.
#[derive(Clone, Copy)]
pub enum NonrigidTarget<'a> {
    /// A surface: closest points on its faces, face normals, and its boundary.
    Mesh(&'a TriMesh),
    /// A point cloud (e.g. a depth sensor's) with a unit normal per point, oriented outwards
    /// (towards the sensor): nearest points, no boundary.
    Points(&'a crate::spatial::KdTree, &'a [P3]),
}

/// The target's match for each template vertex.
struct Matches {
    points: Vec<P3>,
    distances: Vec<f64>,
    normals: Vec<P3>,
    on_boundary: Vec<bool>,
}

impl<'a> NonrigidTarget<'a> {
    fn vertices(&self) -> &[P3] {
        match self {
            Self::Mesh(m) => m.vertices(),
            Self::Points(t, _) => t.points(),
        }
    }

    fn vertex_normals(&self) -> &'a [P3] {
        match *self {
            Self::Mesh(m) => m.vertex_normals(),
            Self::Points(_, n) => n,
        }
    }

    /// Matches of `query`; `bmask` is [`boundary_faces`] of a mesh target. A surface's
    /// matches farther than `max_distance` are not searched for: their distance is infinite
    /// (their point the query's, their normal zero). `hints` (a face per query, or empty)
    /// bound a surface's searches and are set to the faces matched.
    fn matches(
        &self,
        query: &[P3],
        bmask: &[u8],
        max_distance: f64,
        hints: &mut Vec<u32>,
    ) -> Matches {
        match self {
            Self::Mesh(target) => {
                let found = target.closest_points_within(query, max_distance, hints);
                let fnormals = target.face_normals();
                hints.clear();
                let mut m = Matches {
                    points: Vec::with_capacity(query.len()),
                    distances: Vec::with_capacity(query.len()),
                    normals: Vec::with_capacity(query.len()),
                    on_boundary: Vec::with_capacity(query.len()),
                };
                for (q, r) in query.iter().zip(found) {
                    let Some((c, d, f, b)) = r else {
                        hints.push(u32::MAX);
                        m.points.push(*q);
                        m.distances.push(f64::INFINITY);
                        m.normals.push([0.0; 3]);
                        m.on_boundary.push(false);
                        continue;
                    };
                    hints.push(f);
                    let mask = bmask.get(f as usize).copied().unwrap_or(0);
                    // edge k = (k, k+1) is opposite vertex k + 2
                    let edge = (0..3).any(|k| mask & (1 << k) != 0 && b[(k + 2) % 3] < 1e-6);
                    m.points.push(c);
                    m.distances.push(d);
                    m.normals.push(fnormals[f as usize]);
                    m.on_boundary.push(edge);
                }
                m
            }
            Self::Points(tree, normals) => {
                let pts = tree.points();
                let near: Vec<(usize, f64)> = tree
                    .nearest_each(query)
                    .into_iter()
                    .map(|r| r.unwrap_or((0, f64::INFINITY)))
                    .collect();
                Matches {
                    points: near.iter().map(|&(j, _)| pts[j]).collect(),
                    distances: near.iter().map(|&(_, d2)| d2.sqrt()).collect(),
                    normals: near.iter().map(|&(j, _)| normals[j]).collect(),
                    on_boundary: vec![false; query.len()],
                }
            }
        }
    }
}

/// The target's matches in an iterative fit: its boundary faces, and the faces matched last
/// (which bound the next searches).
struct Matcher<'a> {
    target: NonrigidTarget<'a>,
    /// [`boundary_faces`] of a mesh target (empty: no boundary test)
    bmask: Vec<u8>,
    hints: Vec<u32>,
}

impl Matcher<'_> {
    fn matches(&mut self, query: &[P3], max_distance: f64) -> Matches {
        self.target
            .matches(query, &self.bmask, max_distance, &mut self.hints)
    }
}

/// Per target face: which of its three edges `(k, k+1)` lie on the boundary.
fn boundary_faces(target: &TriMesh) -> Vec<u8> {
    let mut mask = vec![0u8; target.faces().len()];
    let t = target.topology();
    for (e, faces) in t.edges().iter().zip(t.edge_faces()) {
        if faces.len() != 1 {
            continue;
        }
        let f = faces[0] as usize;
        let face = target.faces()[f];
        for k in 0..3 {
            let (a, b) = (face[k], face[(k + 1) % 3]);
            if (a.min(b), a.max(b)) == (e[0], e[1]) {
                mask[f] |= 1 << k;
            }
        }
    }
    mask
}

/// Fits `template` to `target`.
///
/// * `landmarks`: pairs `(template vertex, target point)`.
/// * `callback`: called after each iteration; returning `false` stops the fit.
///
/// # Errors
/// [`Error::InvalidArgument`] for an empty schedule, template vertices on no face, landmark
/// vertices out of range or
/// non-finite landmark points; [`Error::Numerical`] if the system is singular (no reliable
/// match on a part of the template).
pub fn nonrigid_icp(
    template: &TriMesh,
    target: &TriMesh,
    landmarks: &[(u32, P3)],
    options: &NonrigidOptions,
    callback: &mut dyn FnMut(&NonrigidProgress) -> bool,
) -> Result<NonrigidResult> {
    nonrigid_icp_to(
        template,
        NonrigidTarget::Mesh(target),
        landmarks,
        options,
        callback,
    )
}

/// [`nonrigid_icp`] to a surface or a point cloud with normals.
///
/// # Errors
/// As [`nonrigid_icp`]; [`Error::InvalidArgument`] for a point cloud with no points or with
/// another number of normals than points.
pub fn nonrigid_icp_to(
    template: &TriMesh,
    target: NonrigidTarget<'_>,
    landmarks: &[(u32, P3)],
    options: &NonrigidOptions,
    callback: &mut dyn FnMut(&NonrigidProgress) -> bool,
) -> Result<NonrigidResult> {
    check_inputs(template, target, landmarks, options)?;
    let n = template.vertices().len();
    let frame = Frame::of(template);
    let d: Vec<[f64; 4]> = template
        .vertices()
        .iter()
        .map(|v| {
            let q = frame.local(*v);
            [q[0], q[1], q[2], 1.0]
        })
        .collect();
    let lm: Vec<(usize, P3)> = landmarks
        .iter()
        .map(|(v, p)| (*v as usize, frame.local(*p)))
        .collect();
    let mut lm_at: Vec<Option<P3>> = vec![None; n];
    for (v, p) in &lm {
        lm_at[*v] = Some(*p);
    }
    let mut matcher = Matcher {
        target,
        bmask: match target {
            NonrigidTarget::Mesh(m) if options.exclude_boundary => boundary_faces(m),
            _ => Vec::new(),
        },
        hints: Vec::new(),
    };
    let cos_thr = if options.normal_threshold >= 180.0 {
        -2.0
    } else {
        options.normal_threshold.to_radians().cos()
    };
    let backward = options
        .symmetric
        .then(|| Backward::new(template, target, &frame, cos_thr, options.symmetric_cell));
    let mut system = StiffnessSystem::new(template, options.gamma)?;

    // X, (4n, 3): identity affine per vertex
    let mut x = Mat::<f64>::zeros(4 * n, 3);
    for i in 0..n {
        for a in 0..3 {
            x[(4 * i + a, a)] = 1.0;
        }
    }
    affine_initialization(&mut x, &d, &lm, &mut matcher, &frame, options);
    let mut iterations = 0;
    let mut stopped = false;
    let mut converged = false;
    let mut last_progress: Option<NonrigidProgress> = None;
    'levels: for (si, step) in options.steps.iter().enumerate() {
        let alpha2 = step.stiffness * step.stiffness;
        let beta2 = step.landmark_weight * step.landmark_weight;
        let mut last_mean = f64::INFINITY;
        for it in 0..step.max_iterations {
            iterations += 1;
            let cur = deform(&d, &x);
            let cur_world: Vec<P3> = cur.iter().map(|p| frame.world(*p)).collect();
            let normals = vertex_normals_of(&cur_world, template.faces());
            let matches = matcher.matches(&cur_world, options.distance_threshold);
            let weights = forward_weights(&matches, &normals, options.distance_threshold, cos_thr);
            let n_w = weights.iter().filter(|&&w| w > 0.0).count();
            let mean_distance = if n_w > 0 {
                (0..n)
                    .filter(|&i| weights[i] > 0.0)
                    .map(|i| matches.distances[i])
                    .sum::<f64>()
                    / n_w as f64
            } else {
                f64::NAN
            };
            let (back_w, back_sum) = match &backward {
                Some(b) => b.pulls(&cur_world, &normals, &frame, options),
                None => (vec![0.0; n], vec![[0.0; 3]; n]),
            };
            let diagonal: Vec<f64> = (0..n)
                .map(|j| weights[j] + back_w[j] + if lm_at[j].is_some() { beta2 } else { 0.0 })
                .collect();
            system
                .factor(&d, &diagonal, alpha2)
                .map_err(|e| Error::Numerical {
                    what: "non-rigid ICP",
                    detail: format!(
                        "the system is singular ({e}): too few reliable matches ({n_w} of {n} \
                     vertices); align the template first, or relax `distance_threshold` / \
                     `normal_threshold`"
                    ),
                })?;
            let mut rhs = Mat::<f64>::zeros(4 * n, 3);
            for i in 0..n {
                let u = frame.local(matches.points[i]);
                for r in 0..4 {
                    for col in 0..3 {
                        let mut v = weights[i] * d[i][r] * u[col] + d[i][r] * back_sum[i][col];
                        if let Some(l) = lm_at[i] {
                            v += beta2 * d[i][r] * l[col];
                        }
                        rhs[(4 * i + r, col)] = v;
                    }
                }
            }
            system.llt.solve_in_place(rhs.as_mut());
            if !rhs.col_iter().all(|c| c.iter().all(|v| v.is_finite())) {
                return Err(Error::Numerical {
                    what: "non-rigid ICP",
                    detail: "non-finite solution".into(),
                });
            }
            let new = deform(&d, &rhs);
            // RMS displacement (a few vertices whose matches switch on and off move every
            // iteration; the bulk of the template settles)
            let shift = (new
                .iter()
                .zip(&cur)
                .map(|(a, b)| crate::mesh::dot(crate::mesh::sub(*a, *b), crate::mesh::sub(*a, *b)))
                .sum::<f64>()
                / n as f64)
                .sqrt();
            x = rhs;
            let progress = NonrigidProgress {
                step: si,
                iteration: it,
                stiffness: step.stiffness,
                mean_distance,
                matched: n_w as f64 / n as f64,
                shift,
            };
            last_progress = Some(progress);
            converged = false;
            if !callback(&progress) {
                stopped = true;
                break 'levels;
            }
            // the level has converged when the template stops moving or the fit stops improving
            let settled = (last_mean - mean_distance).abs() <= 0.01 * mean_distance.abs();
            last_mean = mean_distance;
            if shift < options.tolerance || (it > 0 && settled) {
                converged = true;
                break;
            }
        }
    }
    let vertices: Vec<P3> = deform(&d, &x).into_iter().map(|p| frame.world(p)).collect();
    let (mean_distance, matched) = match last_progress {
        Some(p) => (p.mean_distance, p.matched),
        // no level iterated (a schedule of zero-iteration levels): the distances of the
        // template as it stands
        None => {
            let m = matcher.matches(&vertices, f64::INFINITY);
            let d: f64 = m.distances.iter().sum::<f64>() / n.max(1) as f64;
            (d, 1.0)
        }
    };
    Ok(NonrigidResult {
        vertices,
        iterations,
        stopped,
        converged,
        mean_distance,
        matched,
    })
}

/// The checks of [`nonrigid_icp_to`]'s arguments.
fn check_inputs(
    template: &TriMesh,
    target: NonrigidTarget<'_>,
    landmarks: &[(u32, P3)],
    options: &NonrigidOptions,
) -> Result<()> {
    if let NonrigidTarget::Points(tree, normals) = target {
        if tree.points().is_empty() || normals.len() != tree.points().len() {
            return Err(Error::InvalidArgument {
                name: "target",
                expected: "a non-empty point cloud with one normal per point".into(),
                got: format!("{} points, {} normals", tree.points().len(), normals.len()),
            });
        }
    }
    let n = template.vertices().len();
    options.check()?;
    // a vertex on no face has no stiffness term: its affine transform is undetermined (the
    // solve then fails as "not positive definite", which points at the wrong cause)
    let mut on_face = vec![false; n];
    for f in template.faces() {
        for &v in f {
            on_face[v as usize] = true;
        }
    }
    let unused = on_face.iter().filter(|&&u| !u).count();
    if unused > 0 {
        let first = on_face.iter().position(|&u| !u).unwrap_or(0);
        return Err(Error::InvalidArgument {
            name: "template",
            expected: "every vertex on a face (remove the others first, e.g. trimesh's \
                       `remove_unreferenced_vertices()`)"
                .into(),
            got: format!("{unused} vertices on no face (first: {first})"),
        });
    }
    if let Some((v, _)) = landmarks.iter().find(|(v, _)| *v as usize >= n) {
        return Err(Error::InvalidArgument {
            name: "template_landmarks",
            expected: format!("template vertex indices in [0, {n})"),
            got: v.to_string(),
        });
    }
    if landmarks
        .iter()
        .any(|(_, p)| !p.iter().all(|c| c.is_finite()))
    {
        return Err(Error::InvalidArgument {
            name: "target_landmarks",
            expected: "finite points".into(),
            got: "a non-finite coordinate".into(),
        });
    }
    Ok(())
}

/// The normalized frame of the solve: the template's centroid at the origin, its mean edge
/// length as the unit (so the stiffness weights mean the same in millimetres or metres).
struct Frame {
    centre: P3,
    unit: f64,
}

impl Frame {
    fn of(template: &TriMesh) -> Self {
        let edges = template.topology().edges();
        let h = edges
            .iter()
            .map(|e| {
                crate::mesh::norm(crate::mesh::sub(
                    template.vertices()[e[0] as usize],
                    template.vertices()[e[1] as usize],
                ))
            })
            .sum::<f64>()
            / edges.len().max(1) as f64;
        let n = template.vertices().len();
        let mut c = [0.0; 3];
        for v in template.vertices() {
            for d in 0..3 {
                c[d] += v[d] / n as f64;
            }
        }
        Self {
            centre: c,
            unit: if h > 0.0 { h } else { 1.0 },
        }
    }

    /// World → normalized.
    fn local(&self, p: P3) -> P3 {
        let (c, h) = (self.centre, self.unit);
        [(p[0] - c[0]) / h, (p[1] - c[1]) / h, (p[2] - c[2]) / h]
    }

    /// Normalized → world.
    fn world(&self, p: P3) -> P3 {
        let (c, h) = (self.centre, self.unit);
        [p[0] * h + c[0], p[1] * h + c[1], p[2] * h + c[2]]
    }
}

/// The template vertices `[vᵢ 1] Xᵢ` (normalized frame) for the affine transforms `x (4n, 3)`.
fn deform(d: &[[f64; 4]], x: &Mat<f64>) -> Vec<P3> {
    (0..d.len())
        .into_par_iter()
        .map(|i| {
            let mut p = [0.0; 3];
            for col in 0..3 {
                for r in 0..4 {
                    p[col] += d[i][r] * x[(4 * i + r, col)];
                }
            }
            p
        })
        .collect()
}

/// Affine initialization: the limit of infinite stiffness, one 4 × 4 system per iteration, run
/// to convergence before the first level (cheap, and the first levels then start from the
/// right pose and size). Leaves `x` as it is when the system is singular.
fn affine_initialization(
    x: &mut Mat<f64>,
    d: &[[f64; 4]],
    lm: &[(usize, P3)],
    matcher: &mut Matcher<'_>,
    frame: &Frame,
    options: &NonrigidOptions,
) {
    let n = d.len();
    let mut last_affine = f64::INFINITY;
    for _ in 0..options.affine_iterations {
        let cur = deform(d, x);
        let cur_world: Vec<P3> = cur.iter().map(|p| frame.world(*p)).collect();
        let matches = matcher.matches(&cur_world, options.distance_threshold);
        let mut ata = nalgebra::Matrix4::<f64>::zeros();
        let mut atb = nalgebra::Matrix4x3::<f64>::zeros();
        let mut sum_d = 0.0;
        let mut count = 0usize;
        for i in 0..n {
            if !(matches.distances[i] <= options.distance_threshold) {
                continue;
            }
            let di = nalgebra::Vector4::from(d[i]);
            let u = frame.local(matches.points[i]);
            ata += di * di.transpose();
            atb += di * nalgebra::RowVector3::new(u[0], u[1], u[2]);
            sum_d += matches.distances[i];
            count += 1;
        }
        for (v, p) in lm {
            let dv = nalgebra::Vector4::from(d[*v]);
            let w = options.steps[0].landmark_weight.powi(2);
            ata += dv * dv.transpose() * w;
            atb += dv * nalgebra::RowVector3::new(p[0], p[1], p[2]) * w;
        }
        let Some(a) = ata.cholesky().map(|c| c.solve(&atb)) else {
            break;
        };
        for i in 0..n {
            for r in 0..4 {
                for col in 0..3 {
                    x[(4 * i + r, col)] = a[(r, col)];
                }
            }
        }
        let mean = sum_d / count.max(1) as f64;
        if (last_affine - mean).abs() <= 1e-3 * mean {
            break;
        }
        last_affine = mean;
    }
}

/// The data weight of each template vertex's match: 1 when it is reliable (near enough, the
/// normals agree, not on the target's boundary), else 0.
fn forward_weights(matches: &Matches, normals: &[P3], max_distance: f64, cos_thr: f64) -> Vec<f64> {
    (0..normals.len())
        .map(|i| {
            let reliable = matches.distances[i] <= max_distance
                && crate::mesh::dot(matches.normals[i], normals[i]) >= cos_thr
                && !matches.on_boundary[i];
            if reliable {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

/// The symmetric term: each target vertex pulls its nearest template vertex, the vertices
/// binned in cubes of [`NonrigidOptions::symmetric_cell`] mean template edge lengths.
struct Backward {
    /// (world) centroid, unit mean normal (zero if they cancel) and count per bin
    points: Vec<P3>,
    normals: Vec<P3>,
    counts: Vec<f64>,
    /// the number of target vertices
    total: f64,
    template_boundary: Vec<bool>,
    cos_thr: f64,
}

impl Backward {
    fn new(
        template: &TriMesh,
        target: NonrigidTarget<'_>,
        frame: &Frame,
        cos_thr: f64,
        cell: f64,
    ) -> Self {
        let tv = target.vertices();
        let tn = target.vertex_normals();
        let (points, normals, counts) = if cell > 0.0 {
            // (`as` saturates: a point beyond ±2⁶³ cells shares the outermost ones)
            bin_points(tv, tn, |p| {
                frame.local(p).map(|c| (c / cell).floor() as i64)
            })
        } else {
            (tv.to_vec(), tn.to_vec(), vec![1.0; tv.len()])
        };
        Self {
            points,
            normals,
            counts,
            total: tv.len() as f64,
            template_boundary: template.topology().boundary_vertices(),
            cos_thr,
        }
    }

    /// `(weight (n,), weighted sum of the target points pulling (n, 3))` per template vertex
    /// (normalized frame), with weights scaled so both directions count equally.
    fn pulls(
        &self,
        cur_world: &[P3],
        normals: &[P3],
        frame: &Frame,
        options: &NonrigidOptions,
    ) -> (Vec<f64>, Vec<[f64; 3]>) {
        let n = cur_world.len();
        let mut back_w = vec![0.0f64; n];
        let mut back_sum = vec![[0.0f64; 3]; n];
        let scale = n as f64 / self.total;
        let nearest = crate::spatial::KdTree::new(cur_world.to_vec()).nearest_each(&self.points);
        for (j, t) in self.points.iter().enumerate() {
            let Some((v, d2)) = nearest[j] else { continue };
            if !(d2.sqrt() <= options.distance_threshold)
                || crate::mesh::dot(normals[v], self.normals[j]) < self.cos_thr
                || (options.exclude_boundary && self.template_boundary[v])
            {
                continue;
            }
            let u = frame.local(*t);
            let w = scale * self.counts[j];
            back_w[v] += w;
            for c in 0..3 {
                back_sum[v][c] += w * u[c];
            }
        }
        (back_w, back_sum)
    }
}

/// The points binned by `cell` (the cell coordinates of a point): per occupied cell, in the
/// order of the cells' coordinates, the centroid of its points, their mean unit normal (zero
/// where the normals cancel) and their count.
fn bin_points(
    points: &[P3],
    normals: &[P3],
    cell: impl Fn(P3) -> [i64; 3],
) -> (Vec<P3>, Vec<P3>, Vec<f64>) {
    let mut keyed: Vec<([i64; 3], u32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| (cell(*p), i as u32))
        .collect();
    keyed.sort_unstable();
    let (mut centres, mut mean_normals, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    let mut start = 0;
    while start < keyed.len() {
        let key = keyed[start].0;
        let mut end = start;
        let (mut c, mut nsum) = ([0.0; 3], [0.0; 3]);
        while end < keyed.len() && keyed[end].0 == key {
            let i = keyed[end].1 as usize;
            for a in 0..3 {
                c[a] += points[i][a];
                nsum[a] += normals[i][a];
            }
            end += 1;
        }
        let k = (end - start) as f64;
        let l = crate::mesh::norm(nsum);
        centres.push(c.map(|x| x / k));
        mean_normals.push(if l > 0.0 {
            nsum.map(|x| x / l)
        } else {
            [0.0; 3]
        });
        counts.push(k);
        start = end;
    }
    (centres, mean_normals, counts)
}

/// The normal equations' sparse matrix: the stiffness term (fixed pattern: a 4 × 4 block per
/// vertex and per edge) plus the data terms on the diagonal blocks, with its symbolic Cholesky
/// factorization computed once and refactored numerically each iteration.
struct StiffnessSystem {
    symbolic: SymbolicSparseColMat<usize>,
    /// neighbours `i > j` of each vertex `j`, and each vertex's degree
    upper: Vec<usize>,
    degree: Vec<f64>,
    g2: [f64; 4],
    nnz: usize,
    llt: SparseLlt,
}

impl StiffnessSystem {
    fn new(template: &TriMesh, gamma: f64) -> Result<Self> {
        let n = template.vertices().len();
        // sparsity pattern of the lower triangle: column 4j + a holds the diagonal block rows
        // 4j + a ..= 4j + 3, then 4i + a for the neighbours i > j
        let topo = template.topology();
        let mut col_ptr = Vec::with_capacity(4 * n + 1);
        let mut row_idx: Vec<usize> = Vec::new();
        let mut upper = Vec::with_capacity(n);
        col_ptr.push(0usize);
        for j in 0..n {
            let mut nb: Vec<usize> = topo
                .neighbours(j)
                .iter()
                .map(|&i| i as usize)
                .filter(|&i| i > j)
                .collect();
            nb.sort_unstable();
            upper.push(nb.len());
            for a in 0..4 {
                for r in a..4 {
                    row_idx.push(4 * j + r);
                }
                for &i in &nb {
                    row_idx.push(4 * i + a);
                }
                col_ptr.push(row_idx.len());
            }
        }
        let nnz = row_idx.len();
        let symbolic =
            SymbolicSparseColMat::<usize>::new_checked(4 * n, 4 * n, col_ptr, None, row_idx);
        let llt = SparseLlt::new(symbolic.as_ref(), 3, Par::Seq)?;
        Ok(Self {
            symbolic,
            upper,
            degree: (0..n).map(|j| topo.neighbours(j).len() as f64).collect(),
            g2: [1.0, 1.0, 1.0, gamma * gamma],
            nnz,
            llt,
        })
    }

    /// Factors the matrix for the data weights `diagonal (n,)` of each vertex's
    /// `[vᵢ 1]ᵀ [vᵢ 1]` block and the stiffness `alpha2 = α²`.
    fn factor(&mut self, d: &[[f64; 4]], diagonal: &[f64], alpha2: f64) -> Result<()> {
        // numeric values, in pattern order
        let mut values = Vec::with_capacity(self.nnz);
        for (j, &wj) in diagonal.iter().enumerate() {
            for a in 0..4 {
                for r in a..4 {
                    let mut v = wj * d[j][r] * d[j][a];
                    if r == a {
                        v += alpha2 * self.degree[j] * self.g2[a];
                    }
                    values.push(v);
                }
                for _ in 0..self.upper[j] {
                    values.push(-alpha2 * self.g2[a]);
                }
            }
        }
        let h_mat = SparseColMat::<usize, f64>::new(self.symbolic.clone(), values);
        self.llt.factor(h_mat.as_ref(), "non-rigid ICP")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::sphere;

    #[test]
    fn fits_a_sphere_to_an_ellipsoid() {
        let s = sphere(10.0, 3);
        let e_verts: Vec<P3> = sphere(10.0, 4)
            .vertices()
            .iter()
            .map(|v| [v[0] * 1.3 + 1.0, v[1] * 0.8, v[2] * 1.1 - 0.5])
            .collect();
        let e = TriMesh::from_vec(e_verts, sphere(10.0, 4).faces().to_vec()).unwrap();
        let mut calls = 0;
        let r = nonrigid_icp(&s, &e, &[], &NonrigidOptions::default(), &mut |_| {
            calls += 1;
            true
        })
        .unwrap();
        assert!(calls > 3);
        let flat: Vec<f64> = r.vertices.iter().flatten().copied().collect();
        let cp = e
            .closest_points(faer::MatRef::from_row_major_slice(
                &flat,
                r.vertices.len(),
                3,
            ))
            .unwrap();
        let mean = cp.distances.iter().sum::<f64>() / cp.distances.len() as f64;
        assert!(mean < 0.05, "mean distance {mean}");
    }

    #[test]
    fn bin_points_sums_each_cell() {
        let pts = [
            [0.1, 0.1, 0.1],
            [0.3, 0.2, 0.0],
            [1.5, 0.0, 0.0],
            [0.2, 0.4, 0.3],
        ];
        let nrm = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [-1.0, 0.0, 0.0],
        ];
        let (c, n, k) = bin_points(&pts, &nrm, |p| p.map(|x| x.floor() as i64));
        // two cells, in the order of their coordinates: (0, 0, 0) holds points 0, 1 and 3
        assert_eq!(k, vec![3.0, 1.0]);
        let mean = [0.6 / 3.0, 0.7 / 3.0, 0.4 / 3.0];
        for a in 0..3 {
            assert!((c[0][a] - mean[a]).abs() < 1e-15);
        }
        // normals 0 and 3 cancel: the mean is point 1's
        assert_eq!(n[0], [0.0, 1.0, 0.0]);
        assert_eq!((c[1], n[1]), (pts[2], nrm[2]));
        // cancelling normals give a zero normal
        let (_, n, _) = bin_points(&pts[..1], &[[0.0; 3]], |_| [0; 3]);
        assert_eq!(n[0], [0.0; 3]);
    }

    #[test]
    fn binned_symmetric_term_fits_as_every_point() {
        // a target four times finer than the template: its bins of half an edge hold a few
        // vertices each; the fit ends where the unbinned one does
        let s = sphere(10.0, 3);
        let fine = sphere(10.0, 5);
        let e_verts: Vec<P3> = fine
            .vertices()
            .iter()
            .map(|v| [v[0] * 1.3 + 1.0, v[1] * 0.8, v[2] * 1.1 - 0.5])
            .collect();
        let e = TriMesh::from_vec(e_verts, fine.faces().to_vec()).unwrap();
        let fit = |cell: f64| {
            let options = NonrigidOptions {
                symmetric_cell: cell,
                ..NonrigidOptions::default()
            };
            nonrigid_icp(&s, &e, &[], &options, &mut |_| true).unwrap()
        };
        let (binned, every) = (fit(0.5), fit(0.0));
        // both on the surface, and the target covered as well (its vertices' distances to
        // the fitted template, which the symmetric term is for)
        let back = |r: &NonrigidResult| {
            let m = TriMesh::from_vec(r.vertices.clone(), s.faces().to_vec()).unwrap();
            let d = m.closest_points_of(e.vertices()).distances;
            d.iter().sum::<f64>() / d.len() as f64
        };
        let (b_binned, b_every) = (back(&binned), back(&every));
        assert!(binned.mean_distance < 0.02 && every.mean_distance < 0.02);
        assert!(
            b_binned < 1.2 * b_every + 1e-3,
            "{b_binned} against {b_every}"
        );
        // the vertices slide along the surface a little: on average a tenth of an edge
        let edge = Frame::of(&s).unit;
        let gap = binned
            .vertices
            .iter()
            .zip(&every.vertices)
            .map(|(a, b)| crate::mesh::norm(crate::mesh::sub(*a, *b)))
            .sum::<f64>()
            / s.vertices().len() as f64;
        assert!(gap < 0.15 * edge, "mean gap {gap}, edge {edge}");
        let bad = NonrigidOptions {
            symmetric_cell: -1.0,
            ..NonrigidOptions::default()
        };
        let err = nonrigid_icp(&s, &e, &[], &bad, &mut |_| true).unwrap_err();
        assert!(format!("{err}").contains("symmetric_cell"), "{err}");
    }
}
