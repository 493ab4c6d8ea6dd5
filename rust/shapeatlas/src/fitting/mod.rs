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
//! until the objective `Σ w ‖T(x_o(β)) − t_o‖² / σ² + ‖β‖²` stops decreasing.
//!
//! - `options.rs`: [`FitOptions`], [`Pose`], [`Robust`];
//! - `matches.rs`: correspondences in both directions and their robust weights.

mod matches;
mod options;

pub use options::{FitOptions, Pose, Robust};

use crate::error::{Error, Result};
use crate::mesh::{TriMesh, P3};
use crate::pca::PcaModel;
use crate::procrustes::{fit_similarity, ProcrustesOptions, Similarity};
use crate::spatial::KdTree;
use faer::MatRef;
use matches::{Matches, Observation};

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
    /// Distance of every fitted vertex to the target (`(V,)`; for a point target, to the
    /// nearest target point).
    pub forward_distances: Vec<f64>,
    /// Distance of every target point (a mesh's vertices) to the fitted surface.
    pub backward_distances: Vec<f64>,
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
/// options, landmark vertices out of range; [`Error::TooFew`] for a target with fewer than 4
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
    let p = model.dim();
    if !p.is_multiple_of(3) {
        return Err(Error::InvalidArgument {
            name: "model",
            expected: "a model of 3D points".into(),
            got: format!("shape vectors of length {p}"),
        });
    }
    let v = p / 3;
    if let Some(f) = faces.iter().find(|f| f.iter().any(|&i| i as usize >= v)) {
        return Err(Error::InvalidArgument {
            name: "faces",
            expected: format!("vertex indices in [0, {v})"),
            got: format!("{f:?}"),
        });
    }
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
    if let Some(i) = target_points
        .iter()
        .position(|q| !q.iter().all(|c| c.is_finite()))
    {
        return Err(Error::NonFinite {
            name: "target",
            row: i,
        });
    }
    let tree = match target {
        FitTarget::Points(_) => Some(KdTree::new(target_points.clone())),
        FitTarget::Mesh(_) => None,
    };
    let backward_points = matches::subsample(&target_points, options.max_target_points);
    let mut t = init.clone();
    let mut beta = vec![0.0; k];
    let mut history = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    let mut last = f64::INFINITY;
    let sigma2 = options.regularization;
    while iterations < options.max_iterations {
        iterations += 1;
        let x = phi.instance(&beta);
        let y: Vec<P3> = x.iter().map(|q| apply(&t, *q)).collect();
        let m = Matches::find(&y, faces, target, &backward_points, landmarks, options)?;
        if m.observations.len() < 4 {
            return Err(Error::TooFew {
                name: "target",
                min: 4,
                what: "matches left after trimming (is the target far from the model?)",
                got: m.observations.len(),
            });
        }
        // pose, with the shape fixed
        if options.pose != Pose::Fixed {
            t = fit_pose(&x, &m.observations, options.pose)?;
        }
        // shape, with the pose fixed
        beta = phi.solve(&t, &m.observations, sigma2)?;
        let x = phi.instance(&beta);
        let j = objective(&t, &x, &m.observations, &beta, sigma2);
        if !j.is_finite() {
            return Err(Error::Numerical {
                what: "fit",
                detail: "the objective became non-finite (the fit diverged)".into(),
            });
        }
        history.push(j);
        if (last - j).abs() <= options.tolerance * j.max(f64::MIN_POSITIVE) {
            converged = true;
            break;
        }
        last = j;
    }
    let model_points = phi.instance(&beta);
    let vertices: Vec<P3> = model_points.iter().map(|q| apply(&t, *q)).collect();
    let (forward_distances, backward_distances) =
        matches::distances(&vertices, faces, target, tree.as_ref(), &target_points)?;
    let m = Matches::find(&vertices, faces, target, &backward_points, &[], options)?;
    let correspondences = m.per_vertex_model_space(&t, v);
    Ok(FitResult {
        transform: t,
        beta,
        model_points,
        vertices,
        history,
        iterations,
        converged,
        forward_distances,
        backward_distances,
        correspondences,
    })
}

/// `T(x) = s R x + t` of one point.
fn apply(t: &Similarity, x: P3) -> P3 {
    let r = &t.rotation;
    std::array::from_fn(|a| {
        t.scale * (r[(a, 0)] * x[0] + r[(a, 1)] * x[1] + r[(a, 2)] * x[2]) + t.translation[a]
    })
}

/// `T⁻¹(y) = Rᵀ (y − t) / s`.
fn unapply(t: &Similarity, y: P3) -> P3 {
    let r = &t.rotation;
    let d = [
        y[0] - t.translation[0],
        y[1] - t.translation[1],
        y[2] - t.translation[2],
    ];
    std::array::from_fn(|a| (r[(0, a)] * d[0] + r[(1, a)] * d[1] + r[(2, a)] * d[2]) / t.scale)
}

/// The weighted similarity (or rigid) fit of the matched model points onto their targets.
fn fit_pose(x: &[P3], obs: &[Observation], pose: Pose) -> Result<Similarity> {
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

/// `J = Σ w ‖T(x_o) − t_o‖² / σ² + ‖β‖²`.
fn objective(t: &Similarity, x: &[P3], obs: &[Observation], beta: &[f64], sigma2: f64) -> f64 {
    let data: f64 = obs
        .iter()
        .map(|o| {
            let y = apply(t, o.model_point(x));
            o.weight
                * ((y[0] - o.target[0]).powi(2)
                    + (y[1] - o.target[1]).powi(2)
                    + (y[2] - o.target[2]).powi(2))
        })
        .sum();
    data / sigma2 + beta.iter().map(|b| b * b).sum::<f64>()
}

/// The first `k` scaled modes `Φ = U diag(√λ)` and the mean, as `(V, 3)`-indexed rows.
struct Phi {
    mean: Vec<P3>,
    /// `(3V, k)` row-major
    rows: Vec<f64>,
    k: usize,
}

impl Phi {
    fn new(model: &PcaModel, k: usize) -> Self {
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

    fn instance(&self, beta: &[f64]) -> Vec<P3> {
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

    /// The MAP coefficients given the observations, with the pose fixed.
    fn solve(&self, t: &Similarity, obs: &[Observation], sigma2: f64) -> Result<Vec<f64>> {
        let k = self.k;
        if k == 0 {
            return Ok(Vec::new());
        }
        let f = t.scale * t.scale / sigma2;
        let mut a = nalgebra::DMatrix::<f64>::identity(k, k);
        let mut b = nalgebra::DVector::<f64>::zeros(k);
        let mut row = vec![0.0; k];
        for o in obs {
            let q = unapply(t, o.target);
            for d in 0..3 {
                // the observation's row of Φ and of the mean (barycentric combination)
                row.iter_mut().for_each(|r| *r = 0.0);
                let mut mu = 0.0;
                for (&vi, &wb) in o.vertices.iter().zip(&o.barycentric) {
                    if wb == 0.0 {
                        continue;
                    }
                    let src = &self.rows[(3 * vi as usize + d) * k..(3 * vi as usize + d + 1) * k];
                    for c in 0..k {
                        row[c] += wb * src[c];
                    }
                    mu += wb * self.mean[vi as usize][d];
                }
                let res = q[d] - mu;
                let w = f * o.weight;
                for c1 in 0..k {
                    b[c1] += w * row[c1] * res;
                    for c2 in 0..=c1 {
                        a[(c1, c2)] += w * row[c1] * row[c2];
                    }
                }
            }
        }
        for c1 in 0..k {
            for c2 in 0..c1 {
                a[(c2, c1)] = a[(c1, c2)];
            }
        }
        let beta = a
            .cholesky()
            .ok_or_else(|| Error::Numerical {
                what: "fit",
                detail: "the coefficient system is not positive definite".into(),
            })?
            .solve(&b);
        if !beta.iter().all(|v| v.is_finite()) {
            return Err(Error::Numerical {
                what: "fit",
                detail: "non-finite coefficients (the fit diverged)".into(),
            });
        }
        Ok(beta.iter().copied().collect())
    }
}

#[cfg(test)]
mod tests;
