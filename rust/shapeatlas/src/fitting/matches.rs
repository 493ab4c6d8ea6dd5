//! Correspondences between the current model surface and the target, with robust weights.

use super::surface::{closest_on_surface, OneRings};
use super::{FitOptions, FitTarget, Robust};
use crate::error::Result;
use crate::mesh::P3;
use crate::procrustes::Similarity;

/// One match: a point of the model surface (a barycentric combination of up to three model
/// vertices) and the target point it should move to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Observation {
    pub vertices: [u32; 3],
    pub barycentric: [f64; 3],
    pub target: P3,
    pub weight: f64,
    /// Unit normal of the surface the match lies on (the target's for model → target, the
    /// model's for target → model) for the point-to-plane term; zero for landmarks.
    pub normal: P3,
    /// Weight of the point-to-point term next to the point-to-plane one (where `normal` is
    /// set; [`super::POINT_WEIGHT`] for surface matches).
    pub point_weight: f64,
}

impl Observation {
    /// The matched model point for the model points `x`.
    pub fn model_point(&self, x: &[P3]) -> P3 {
        std::array::from_fn(|d| {
            (0..3)
                .map(|j| self.barycentric[j] * x[self.vertices[j] as usize][d])
                .sum()
        })
    }
}

/// The matches of one iteration.
pub(super) struct Matches {
    pub observations: Vec<Observation>,
}

/// Robust weights of matches at `distances` (0 for rejected ones).
fn robust_weights(distances: &[f64], options: &FitOptions) -> Vec<f64> {
    let mut w: Vec<f64> = distances
        .iter()
        .map(|&d| if d <= options.max_distance { 1.0 } else { 0.0 })
        .collect();
    match options.robust {
        Robust::None => {}
        Robust::Huber(delta) => {
            for (wi, &d) in w.iter_mut().zip(distances) {
                if *wi > 0.0 && d > delta {
                    *wi = delta / d;
                }
            }
        }
        Robust::Trimmed(f) => {
            let mut kept: Vec<f64> = distances
                .iter()
                .zip(&w)
                .filter(|(_, &wi)| wi > 0.0)
                .map(|(&d, _)| d)
                .collect();
            if !kept.is_empty() {
                let n = ((kept.len() as f64 * f).ceil() as usize).clamp(1, kept.len());
                let (_, cut, _) = kept.select_nth_unstable_by(n - 1, f64::total_cmp);
                let cut = *cut;
                for (wi, &d) in w.iter_mut().zip(distances) {
                    if d > cut {
                        *wi = 0.0;
                    }
                }
            }
        }
    }
    w
}

impl Matches {
    /// Matches of the model surface `y (V, 3)` (with `faces`) and the target.
    pub fn find(
        y: &[P3],
        faces: &[[u32; 3]],
        rings: &OneRings,
        target: FitTarget<'_>,
        backward: &mut Backward,
        landmarks: &[(u32, P3)],
        options: &FitOptions,
    ) -> Result<Self> {
        let mut obs = Vec::new();
        // model → target: every model vertex to its closest target point
        let mut forward_weight = 0.0;
        if let FitTarget::Mesh(m) = target {
            let cp = m.closest_points_of(y);
            let w = robust_weights(&cp.distances, options);
            for (i, (p, wi)) in cp.points.iter().zip(&w).enumerate() {
                if *wi > 0.0 {
                    forward_weight += wi;
                    obs.push(Observation {
                        vertices: [i as u32; 3],
                        barycentric: [1.0, 0.0, 0.0],
                        target: *p,
                        weight: *wi,
                        normal: m.face_normals()[cp.faces[i] as usize],
                        point_weight: super::POINT_WEIGHT,
                    });
                }
            }
        }
        // target → model: every (sampled) target point to its closest model surface point
        let match_back = matches!(target, FitTarget::Points(_)) || options.symmetric;
        if match_back && !faces.is_empty() {
            let cp = closest_on_surface(y, faces, rings, &backward.points, &mut backward.hints);
            let dist: Vec<f64> = cp.iter().map(|c| c.2).collect();
            let w = robust_weights(&dist, options);
            let total: f64 = w.iter().sum();
            // both directions weigh the same in all
            let scale = if forward_weight > 0.0 && total > 0.0 {
                forward_weight / total
            } else {
                1.0
            };
            for (j, wj) in w.iter().enumerate() {
                if *wj > 0.0 {
                    let f = faces[cp[j].0 as usize];
                    obs.push(Observation {
                        vertices: f,
                        barycentric: cp[j].1,
                        target: backward.points[j],
                        weight: wj * scale,
                        normal: face_normal(y, f),
                        point_weight: super::POINT_WEIGHT,
                    });
                }
            }
        }
        for (v, q) in landmarks {
            if options.landmark_weight > 0.0 {
                obs.push(Observation {
                    vertices: [*v; 3],
                    barycentric: [1.0, 0.0, 0.0],
                    target: *q,
                    weight: options.landmark_weight,
                    normal: [0.0; 3],
                    point_weight: super::POINT_WEIGHT,
                });
            }
        }
        Ok(Self { observations: obs })
    }

    /// One model-space target per matched vertex (the vertex of largest barycentric weight;
    /// several matches of a vertex averaged), for the posterior of the fit.
    pub fn per_vertex_model_space(&self, t: &Similarity, v: usize) -> Vec<(usize, P3)> {
        let mut sum = vec![([0.0; 3], 0.0f64); v];
        for o in &self.observations {
            let j = (0..3)
                .max_by(|&a, &b| o.barycentric[a].total_cmp(&o.barycentric[b]))
                .unwrap_or(0);
            let i = o.vertices[j] as usize;
            let q = t.unapply_point(o.target);
            for d in 0..3 {
                sum[i].0[d] += o.weight * q[d];
            }
            sum[i].1 += o.weight;
        }
        sum.into_iter()
            .enumerate()
            .filter(|(_, (_, w))| *w > 0.0)
            .map(|(i, (s, w))| (i, [s[0] / w, s[1] / w, s[2] / w]))
            .collect()
    }
}

/// The unit normal of face `f` of the surface with vertices `y` (zero if degenerate).
fn face_normal(y: &[P3], f: [u32; 3]) -> P3 {
    let [a, b, c] = f.map(|i| y[i as usize]);
    let n = crate::vec3::cross(crate::vec3::sub(b, a), crate::vec3::sub(c, a));
    let l = crate::vec3::norm(n);
    if l > 0.0 {
        [n[0] / l, n[1] / l, n[2] / l]
    } else {
        [0.0; 3]
    }
}

/// The target points matched to the model surface each iteration: at most
/// `FitOptions::max_target_points` of them, evenly strided, with each one's nearest model
/// vertex in the last iteration (a hint that bounds the next search: the model moves little
/// between iterations).
pub(super) struct Backward {
    pub points: Vec<P3>,
    /// `u32::MAX`: none yet
    pub hints: Vec<u32>,
}

impl Backward {
    pub fn new(target_points: &[P3], max: usize) -> Self {
        let n = target_points.len();
        let points: Vec<P3> = if n <= max {
            target_points.to_vec()
        } else {
            let step = n as f64 / max as f64;
            (0..max)
                .map(|i| target_points[((i as f64 * step) as usize).min(n - 1)])
                .collect()
        };
        let hints = vec![u32::MAX; points.len()];
        Self { points, hints }
    }
}
