//! Fitting a shape model to a patient's data: a surface, or points covering part of it.
//!
//! The model `x(β) = μ + Φ β` (`Φ = U diag(√λ)`, standardized coefficients `β`) is placed in
//! the target's space by a similarity `T` and fitted by alternating (the "ICP" of a
//! statistical model, as in Chintalapani et al. and Albrecht et al.):
//!
//! 1. correspondences for the current surface `T(x(β))`: every model vertex to its closest
//!    target point (a mesh target), and every target point to its closest point on the model
//!    surface (barycentric, so the residual stays linear in `β`) — both directions for a
//!    surface, target → model only for points (partial data); robust weights (trimming of the
//!    worst matches, or Huber);
//! 2. the pose: the weighted least-squares similarity (or rigid) transform of the matched
//!    model points onto their targets (Umeyama);
//! 3. the shape: the closed-form MAP update of `β` under the model's prior, i.e. the
//!    posterior mean of the coefficients given the matches with noise variance
//!    `regularization`: `(s²/σ² Σ w Φ_oᵀ Φ_o + I) β = s²/σ² Σ w Φ_oᵀ (T⁻¹(t_o) − μ_o)`.
//!
//! The first iterations take the pose in closed form (point-to-point); then pose and shape
//! move together by Gauss–Newton steps on point-to-plane residuals (plus a small
//! point-to-point term), until the objective stops decreasing.
//!
//! - `options.rs`: [`FitOptions`], [`Pose`], [`Robust`];
//! - `pose_prior.rs`: [`PosePrior`], a Gaussian on the pose about the start;
//! - `matches.rs`: correspondences in both directions and their robust weights;
//! - `surface.rs`: closest points on the deforming model surface (k-d tree + one-rings).

mod matches;
mod options;
mod pose_prior;
mod surface;

pub use options::{FitOptions, Pose, Robust};
pub use pose_prior::PosePrior;

use crate::error::{check_finite_rows, Error, Result};
use crate::mesh::{TriMesh, P3};
use crate::pca::PcaModel;
use crate::procrustes::{fit_similarity, ProcrustesOptions, Similarity};
use faer::MatRef;
use matches::Matches;
pub(crate) use matches::Observation;
use rayon::prelude::*;

/// What the model is fitted to.
#[derive(Clone, Copy)]
pub enum FitTarget<'a> {
    /// A surface: distances in both directions.
    Mesh(&'a TriMesh),
    /// Points on part of the surface (a depth scan, a partial segmentation): each point is
    /// matched to the model surface; model parts with no data follow the prior.
    Points(&'a [P3]),
}

/// Result of [`fit`].
#[derive(Debug, Clone)]
pub struct FitResult {
    /// Model → target similarity.
    pub transform: Similarity,
    /// Standardized coefficients of the fitted modes, `(k,)`.
    pub beta: Vec<f64>,
    /// The fitted shape in model space, `(V, 3)`.
    pub model_points: Vec<P3>,
    /// The fitted shape in the target's space, `(V, 3)`.
    pub vertices: Vec<P3>,
    /// Objective after each iteration (`J = Σ w ‖r‖² / σ² + ‖β‖²`).
    pub history: Vec<f64>,
    /// Iterations performed.
    pub iterations: usize,
    /// Whether the objective's relative change fell below the tolerance.
    pub converged: bool,
    /// The final correspondences in model space, one per matched vertex (targets averaged):
    /// `(vertex, point)`, for the posterior of the fit.
    pub correspondences: Vec<(usize, P3)>,
}

/// Fits `model` (points `(V, 3)`, point-interleaved) with the surface `faces` to `target`,
/// starting from the pose `init`; `landmarks` are `(model vertex, target point)` pairs that
/// pull with weight `options.landmark_weight`.
///
/// # Errors
/// [`Error::InvalidArgument`] for a model that is not 3D points, faces out of range, bad
/// options, an `init` that is not a similarity, landmark vertices out of range; [`Error::TooFew`] for a target with fewer than 4
/// points; [`Error::NonFinite`] for non-finite target points or landmarks;
/// [`Error::Numerical`] when the fit diverges (non-finite pose or coefficients).
pub fn fit(
    model: &PcaModel,
    faces: &[[u32; 3]],
    target: FitTarget<'_>,
    init: &Similarity,
    landmarks: &[(u32, P3)],
    options: &FitOptions,
) -> Result<FitResult> {
    options.check()?;
    // a finite 3D similarity with a positive scale and an orthogonal rotation
    Similarity::new(init.rotation.clone(), init.scale, init.translation.clone())?;
    let v = check_surface_model(model, faces)?;
    if let Some((i, _)) = landmarks.iter().find(|(i, _)| *i as usize >= v) {
        return Err(Error::InvalidArgument {
            name: "landmarks",
            expected: format!("model vertex indices in [0, {v})"),
            got: i.to_string(),
        });
    }
    if landmarks
        .iter()
        .any(|(_, q)| !q.iter().all(|c| c.is_finite()))
    {
        return Err(Error::NonFinite {
            name: "landmarks",
            row: 0,
        });
    }
    let k = options
        .n_modes
        .unwrap_or(model.n_modes())
        .min(model.n_modes());
    let phi = Phi::new(model, k);
    let target_points: Vec<P3> = match target {
        FitTarget::Mesh(m) => m.vertices().to_vec(),
        FitTarget::Points(pts) => pts.to_vec(),
    };
    if target_points.len() < 4 {
        return Err(Error::TooFew {
            name: "target",
            min: 4,
            what: "points",
            got: target_points.len(),
        });
    }
    check_finite_rows("target", target_points.as_flattened(), 3)?;
    let mut backward = matches::Backward::new(&target_points, options.max_target_points);
    let rings = surface::OneRings::new(v, faces);
    let mut t = init.clone();
    let mut beta = vec![0.0; k];
    let mut history = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    let mut last = f64::INFINITY;
    let sigma2 = options.regularization;
    let mut last_matches: Option<Matches> = None;
    let prior = match options.pose_prior {
        Some(p) if options.pose != Pose::Fixed => {
            let centre = phi.mean.iter().fold([0.0; 3], |a, q| {
                std::array::from_fn(|d| a[d] + q[d] / phi.mean.len() as f64)
            });
            Some(pose_prior::Anchored::new(p, init, centre))
        }
        _ => None,
    };
    while iterations < options.max_iterations {
        iterations += 1;
        let x = phi.instance(&beta);
        let y: Vec<P3> = x.iter().map(|q| t.apply_point(*q)).collect();
        let m = Matches::find(&y, faces, &rings, target, &mut backward, landmarks, options)?;
        if m.observations.len() < 4 {
            return Err(Error::TooFew {
                name: "target",
                min: 4,
                what: "matches left after trimming (is the target far from the model?)",
                got: m.observations.len(),
            });
        }
        // the pose in closed form for the current shape (robust to large rotations), then a
        // joint Gauss–Newton step of pose and coefficients (they are coupled: translation
        // and size trade off against the modes, and alternating alone converges slowly); with
        // a pose prior the start is trusted, and the closed form (which ignores it) skipped
        if options.pose != Pose::Fixed
            && prior.is_none()
            && iterations <= CLOSED_FORM_POSE_ITERATIONS
        {
            t = fit_pose(&x, &m.observations, options.pose)?;
        }
        (t, beta) = phi.joint_step(
            &t,
            &beta,
            &m.observations,
            sigma2,
            options.pose,
            prior.as_ref(),
        )?;
        let x = phi.instance(&beta);
        let j = objective(&t, &x, &m.observations, &beta, sigma2)
            + prior.as_ref().map_or(0.0, |p| p.energy(&t));
        if !j.is_finite() {
            return Err(Error::Numerical {
                what: "fit",
                detail: "the objective became non-finite (the fit diverged)".into(),
            });
        }
        history.push(j);
        last_matches = Some(m);
        if (last - j).abs() <= options.tolerance * j.max(f64::MIN_POSITIVE) {
            converged = true;
            break;
        }
        last = j;
    }
    // the matches of the last iteration, in the final pose: the posterior's data
    let correspondences = last_matches.map_or_else(Vec::new, |m| m.per_vertex_model_space(&t, v));
    let model_points = phi.instance(&beta);
    let vertices: Vec<P3> = model_points.iter().map(|q| t.apply_point(*q)).collect();
    Ok(FitResult {
        transform: t,
        beta,
        model_points,
        vertices,
        history,
        iterations,
        converged,
        correspondences,
    })
}

/// Iterations that start with the closed-form (point-to-point) pose; later ones refine
/// pose and shape together with the point-to-plane term.
/// Distance of each of `points (N, 3)` to the surface `(vertices (V, 3), faces (F, 3))`: the
/// closest point on the faces around the point's nearest vertex (a k-d tree of the vertices,
/// each search bounded by the previous point's answer: points in scan or mesh order search
/// little). As in the fit's matching, this is the exact closest point whenever that lies on a
/// face of the nearest vertex (well-shaped meshes), and never less than it otherwise.
///
/// # Errors
/// [`Error::InvalidArgument`] for face indices out of range or no faces;
/// [`Error::NonFinite`] for a non-finite vertex or point.
pub fn surface_distances(vertices: &[P3], faces: &[[u32; 3]], points: &[P3]) -> Result<Vec<f64>> {
    let v = vertices.len();
    crate::mesh::check_faces(faces, v)?;
    for (name, pts) in [("vertices", vertices), ("points", points)] {
        if let Some(row) = pts.iter().position(|q| !q.iter().all(|c| c.is_finite())) {
            return Err(Error::NonFinite { name, row });
        }
    }
    let rings = surface::OneRings::new(v, faces);
    let mut hints = vec![u32::MAX; points.len()];
    Ok(
        surface::closest_on_surface(vertices, faces, &rings, points, &mut hints)
            .into_iter()
            .map(|c| c.2)
            .collect(),
    )
}

/// Checks that `model` is a model of 3D points and `faces` index its vertices; the number of
/// vertices.
pub(crate) fn check_surface_model(model: &PcaModel, faces: &[[u32; 3]]) -> Result<usize> {
    let p = model.dim();
    if !p.is_multiple_of(3) {
        return Err(Error::InvalidArgument {
            name: "model",
            expected: "a model of 3D points".into(),
            got: format!("shape vectors of length {p}"),
        });
    }
    let v = p / 3;
    crate::mesh::check_face_indices(faces, v)?;
    Ok(v)
}

const CLOSED_FORM_POSE_ITERATIONS: usize = 3;

/// Weight of the point-to-point term next to the point-to-plane one (it keeps sliding along
/// flat parts determined).
pub(crate) const POINT_WEIGHT: f64 = 0.1;

/// `w (nᵀ r)² + POINT_WEIGHT · w ‖r‖²` for a match with a normal, `w ‖r‖²` without.
fn residual2(o: &Observation, r: [f64; 3]) -> f64 {
    let rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let n = o.normal;
    if n == [0.0; 3] {
        return o.weight * rr;
    }
    let rn = n[0] * r[0] + n[1] * r[1] + n[2] * r[2];
    o.weight * (rn * rn + o.point_weight * rr)
}

/// The weighted similarity (or rigid) fit of the matched model points onto their targets.
pub(crate) fn fit_pose(x: &[P3], obs: &[Observation], pose: Pose) -> Result<Similarity> {
    let n = obs.len();
    let mut src = Vec::with_capacity(3 * n);
    let mut dst = Vec::with_capacity(3 * n);
    let mut w = Vec::with_capacity(n);
    for o in obs {
        let q = o.model_point(x);
        src.extend_from_slice(&q);
        dst.extend_from_slice(&o.target);
        w.push(o.weight);
    }
    let opts = ProcrustesOptions {
        scaling: pose == Pose::Similarity,
        reflection: false,
    };
    let (t, _) = fit_similarity(
        MatRef::from_row_major_slice(&src, n, 3),
        MatRef::from_row_major_slice(&dst, n, 3),
        Some(&w),
        &opts,
    )?;
    Ok(t)
}

/// `J = Σ ρ_o(T(x_o) − t_o) / σ² + ‖β‖²` (see [`residual2`]).
pub(crate) fn objective(
    t: &Similarity,
    x: &[P3],
    obs: &[Observation],
    beta: &[f64],
    sigma2: f64,
) -> f64 {
    let data: f64 = obs
        .iter()
        .map(|o| {
            let y = t.apply_point(o.model_point(x));
            residual2(
                o,
                [y[0] - o.target[0], y[1] - o.target[1], y[2] - o.target[2]],
            )
        })
        .sum();
    data / sigma2 + beta.iter().map(|b| b * b).sum::<f64>()
}

/// The first `k` scaled modes `Φ = U diag(√λ)` and the mean, as `(V, 3)`-indexed rows.
pub(crate) struct Phi {
    pub(crate) mean: Vec<P3>,
    /// `(3V, k)` row-major
    rows: Vec<f64>,
    pub(crate) k: usize,
}

impl Phi {
    pub(crate) fn new(model: &PcaModel, k: usize) -> Self {
        let p = model.dim();
        let b = model.basis();
        let sd: Vec<f64> = model.variance()[..k].iter().map(|l| l.sqrt()).collect();
        let mut rows = vec![0.0; p * k];
        for i in 0..p {
            for c in 0..k {
                rows[i * k + c] = b[(i, c)] * sd[c];
            }
        }
        let m = model.mean();
        let mean = (0..p / 3)
            .map(|i| [m[3 * i], m[3 * i + 1], m[3 * i + 2]])
            .collect();
        Self { mean, rows, k }
    }

    pub(crate) fn instance(&self, beta: &[f64]) -> Vec<P3> {
        let k = self.k;
        self.mean
            .iter()
            .enumerate()
            .map(|(i, m)| {
                std::array::from_fn(|d| {
                    let row = &self.rows[(3 * i + d) * k..(3 * i + d + 1) * k];
                    m[d] + row.iter().zip(beta).map(|(a, b)| a * b).sum::<f64>()
                })
            })
            .collect()
    }

    /// One Gauss–Newton step on `J = Σ ρ_o(s R x_o(β) + t − t_o) / σ² + ‖β‖²` (point-to-plane
    /// plus a small point-to-point term, [`residual2`]) in the pose
    /// (a rotation `ω` and a log-scale about the matched points' centroid, a translation) and
    /// the coefficients jointly; with the pose fixed it is the exact MAP update of `β`.
    /// `prior` adds a Gaussian on the pose about the start ([`PosePrior`]).
    pub(crate) fn joint_step(
        &self,
        t: &Similarity,
        beta: &[f64],
        obs: &[Observation],
        sigma2: f64,
        pose: Pose,
        prior: Option<&pose_prior::Anchored>,
    ) -> Result<(Similarity, Vec<f64>)> {
        use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
        let k = self.k;
        let x = self.instance(beta);
        // unknowns: [ω (3), δt (3), δlog s (1)] as the pose allows, then δβ (k)
        let np = match pose {
            Pose::Similarity => 7,
            Pose::Rigid => 6,
            Pose::Fixed => 0,
        };
        let n = np + k;
        let r = Matrix3::from_fn(|i, j| t.rotation[(i, j)]);
        let tr = Vector3::new(t.translation[0], t.translation[1], t.translation[2]);
        let sr = r * t.scale;
        let wsum: f64 = obs
            .iter()
            .map(|o| o.weight)
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        let mut c = Vector3::zeros();
        for o in obs {
            let q = o.model_point(&x);
            c += (sr * Vector3::new(q[0], q[1], q[2]) + tr) * (o.weight / wsum);
        }
        // the normal equations A δ = −g with A = Jᵀ W J, g = Jᵀ W r over the matches, where
        // W = w (pw I + n nᵀ) (point-to-point plus point-to-plane; n a unit normal, or zero):
        // the rows S J and S r with S = W^½ = √w (√pw I + (√(pw + 1) − √pw) n nᵀ) are built in
        // parallel (3 per match), then A = (S J)ᵀ (S J) and g = (S J)ᵀ (S r) are one matrix
        // product each (in a fixed order: the same result on any number of threads)
        let srm: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| sr[(i, j)]));
        let m = obs.len();
        let mut jm = vec![0.0; 3 * m * n];
        let mut rv = vec![0.0; 3 * m];
        jm.par_chunks_mut(3 * n)
            .zip(rv.par_chunks_mut(3))
            .zip(obs.par_iter())
            .with_min_len(256)
            .for_each(|((jac, rr), o)| {
                let q = o.model_point(&x);
                let y = sr * Vector3::new(q[0], q[1], q[2]) + tr;
                let res = [y[0] - o.target[0], y[1] - o.target[1], y[2] - o.target[2]];
                let rel = [y[0] - c[0], y[1] - c[1], y[2] - c[2]];
                // row d of J: [∂y_d/∂ω, ∂y_d/∂δt, ∂y_d/∂δlog s, ∂y_d/∂β]
                if np > 0 {
                    // ∂y/∂ω = −[y − c]ₓ
                    let skew = [
                        [0.0, rel[2], -rel[1]],
                        [-rel[2], 0.0, rel[0]],
                        [rel[1], -rel[0], 0.0],
                    ];
                    for d in 0..3 {
                        jac[d * n..d * n + 3].copy_from_slice(&skew[d]);
                        jac[d * n + 3 + d] = 1.0;
                        if np == 7 {
                            jac[d * n + 6] = rel[d];
                        }
                    }
                }
                for (&vi, &wb) in o.vertices.iter().zip(&o.barycentric) {
                    if wb == 0.0 {
                        continue;
                    }
                    for e in 0..3 {
                        let src =
                            &self.rows[(3 * vi as usize + e) * k..(3 * vi as usize + e + 1) * k];
                        for d in 0..3 {
                            let f = wb * srm[d][e];
                            let dst = &mut jac[d * n + np..d * n + np + k];
                            for (dv, sv) in dst.iter_mut().zip(src) {
                                *dv += f * sv;
                            }
                        }
                    }
                }
                let w = o.weight / sigma2;
                let nv = o.normal;
                let pw = if nv == [0.0; 3] { 1.0 } else { o.point_weight };
                let (a, b) = ((w * pw).sqrt(), w.sqrt() * ((pw + 1.0).sqrt() - pw.sqrt()));
                let sm: [[f64; 3]; 3] = std::array::from_fn(|i| {
                    std::array::from_fn(|j| if i == j { a } else { 0.0 } + b * nv[i] * nv[j])
                });
                let apply = |v: [f64; 3]| -> [f64; 3] {
                    std::array::from_fn(|i| sm[i][0] * v[0] + sm[i][1] * v[1] + sm[i][2] * v[2])
                };
                rr.copy_from_slice(&apply(res));
                for i in 0..n {
                    let sv = apply([jac[i], jac[n + i], jac[2 * n + i]]);
                    (jac[i], jac[n + i], jac[2 * n + i]) = (sv[0], sv[1], sv[2]);
                }
            });
        let jr = MatRef::from_row_major_slice(&jm, 3 * m, n);
        let mut am = faer::Mat::<f64>::zeros(n, n);
        faer::linalg::matmul::matmul(
            am.as_mut(),
            faer::Accum::Replace,
            jr.transpose(),
            jr,
            1.0,
            faer::Par::Seq,
        );
        let mut gm = faer::Mat::<f64>::zeros(n, 1);
        faer::linalg::matmul::matmul(
            gm.as_mut(),
            faer::Accum::Replace,
            jr.transpose(),
            MatRef::from_column_major_slice(&rv, 3 * m, 1),
            1.0,
            faer::Par::Seq,
        );
        let mut a = DMatrix::<f64>::from_fn(n, n, |i, j| am[(i, j)]);
        let mut g = DVector::<f64>::from_fn(n, |i, _| gm[(i, 0)]);
        for cc in 0..k {
            a[(np + cc, np + cc)] += 1.0;
            g[np + cc] += beta[cc];
        }
        if let (Some(p), true) = (prior, np > 0) {
            p.add_normal_equations(t, c, np, &mut a, &mut g);
        }
        let delta = a
            .cholesky()
            .ok_or_else(|| Error::Numerical {
                what: "fit",
                detail: "the normal equations are not positive definite (too few matches?)".into(),
            })?
            .solve(&(-g));
        if !delta.iter().all(|v| v.is_finite()) {
            return Err(Error::Numerical {
                what: "fit",
                detail: "non-finite update (the fit diverged)".into(),
            });
        }
        let new_beta: Vec<f64> = (0..k).map(|cc| beta[cc] + delta[np + cc]).collect();
        if np == 0 {
            return Ok((t.clone(), new_beta));
        }
        let e = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2])).into_inner();
        let ds = if np == 7 { delta[6].exp() } else { 1.0 };
        let dt = Vector3::new(delta[3], delta[4], delta[5]);
        let new_r = e * r;
        let new_t = (e * (tr - c)) * ds + c + dt;
        let t = Similarity {
            rotation: DMatrix::from_fn(3, 3, |i, j| new_r[(i, j)]),
            scale: t.scale * ds,
            translation: DVector::from_column_slice(new_t.as_slice()),
        };
        Ok((t, new_beta))
    }
}

#[cfg(test)]
mod tests;
