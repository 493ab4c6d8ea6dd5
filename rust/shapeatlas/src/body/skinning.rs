//! Linear blend skinning: smooth, normalized vertex–bone weights of a mesh and the blend of
//! per-bone affine transforms (skeletal subspace deformation), as the skeleton-driven
//! initialization of seed 001 and the posing of test targets use them.
//!
//! The weights follow the seed's recipe (each vertex goes with its closest bone, after a
//! segmentation that keeps an arm's vertices off the torso's bones): the distance of a vertex
//! to a bone segment is measured in units of the limb's radius there, so that a vertex on the
//! side of the chest is nearer, in those units, to the thick spine than to the thin upper arm
//! a few centimetres away. Each vertex is first given to its nearest bone, then the weights are
//! diffused over the mesh's edges so that they blend smoothly across the joints.

use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use rayon::prelude::*;

type P3 = [f64; 3];

/// A bone: the segment from `head` to `tail` and the radius of the limb around it at each end
/// (the radius varies linearly in between).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bone {
    /// Start of the segment (the joint that drives the bone).
    pub head: P3,
    /// End of the segment.
    pub tail: P3,
    /// Limb radius at `head` (world units, > 0).
    pub head_radius: f64,
    /// Limb radius at `tail` (world units, > 0).
    pub tail_radius: f64,
    /// The bone goes on past its tail (the bone of a leaf joint: the hand's bone holds the
    /// fingers, the head's the top of the head), with the tail's radius.
    pub open_end: bool,
}

impl Bone {
    /// Distance of `p` to the segment divided by the limb radius at the closest point.
    fn relative_distance(&self, p: P3) -> f64 {
        let d: P3 = std::array::from_fn(|i| self.tail[i] - self.head[i]);
        let l2: f64 = d.iter().map(|x| x * x).sum();
        let t = if l2 > 0.0 {
            let t = (0..3).map(|i| (p[i] - self.head[i]) * d[i]).sum::<f64>() / l2;
            t.clamp(0.0, if self.open_end { f64::INFINITY } else { 1.0 })
        } else {
            0.0
        };
        let q: P3 = std::array::from_fn(|i| self.head[i] + t * d[i]);
        let dist = (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt();
        let u = t.min(1.0);
        dist / (self.head_radius + u * (self.tail_radius - self.head_radius))
    }
}

/// Skinning weights `(V, B)` row-major of `mesh` for `bones`: each vertex starts with weight 1
/// on the bone nearest in units of the limb radius (past the tail of an open-ended bone, the
/// distance to the bone's line in units of the tail's radius), then `smoothing` rounds of
/// `w ← (w + mean of the neighbours' w) / 2` over the mesh's edges blend them across the
/// joints. Each row sums to 1.
///
/// # Errors
/// [`Error::InvalidArgument`] for no bones, a bone with a non-finite end or a radius that is
/// not positive and finite.
pub fn skinning_weights(mesh: &TriMesh, bones: &[Bone], smoothing: usize) -> Result<Vec<f64>> {
    if bones.is_empty() {
        return Err(Error::InvalidArgument {
            name: "bones",
            expected: "at least one bone".into(),
            got: "none".into(),
        });
    }
    for (i, b) in bones.iter().enumerate() {
        let finite = b.head.iter().chain(&b.tail).all(|c| c.is_finite());
        let radius = |r: f64| r > 0.0 && r.is_finite();
        if !(finite && radius(b.head_radius) && radius(b.tail_radius)) {
            return Err(Error::InvalidArgument {
                name: "bones",
                expected: "finite segments with positive finite radii".into(),
                got: format!("bone {i} = {b:?}"),
            });
        }
    }
    let nb = bones.len();
    let n = mesh.vertices().len();
    let mut w: Vec<f64> = mesh
        .vertices()
        .par_iter()
        .flat_map_iter(|&p| {
            let mut best = (f64::INFINITY, 0usize);
            for (b, bone) in bones.iter().enumerate() {
                let d = bone.relative_distance(p);
                if d < best.0 {
                    best = (d, b);
                }
            }
            (0..nb).map(move |b| if b == best.1 { 1.0 } else { 0.0 })
        })
        .collect();
    let topo = mesh.topology();
    for _ in 0..smoothing {
        let prev = &w;
        let next: Vec<f64> = (0..n)
            .into_par_iter()
            .flat_map_iter(|i| {
                let nbrs = topo.neighbours(i);
                let mut row: Vec<f64> = prev[i * nb..(i + 1) * nb].to_vec();
                if !nbrs.is_empty() {
                    let k = 0.5 / nbrs.len() as f64;
                    for x in row.iter_mut() {
                        *x *= 0.5;
                    }
                    for &j in nbrs {
                        let j = j as usize;
                        for (x, y) in row.iter_mut().zip(&prev[j * nb..(j + 1) * nb]) {
                            *x += k * y;
                        }
                    }
                }
                row
            })
            .collect();
        w = next;
    }
    Ok(w)
}

/// The vertices blended by linear blend skinning: `v'ᵢ = Σ_b wᵢ_b (A_b vᵢ + t_b)` for the
/// per-bone affine maps `transforms` (`(B, 3, 4)`: `[A_b | t_b]`) and the weights `(V, B)`
/// row-major.
///
/// # Errors
/// [`Error::Shape`] when `weights` does not hold `V · B` values; [`Error::NonFinite`] for a
/// non-finite weight; [`Error::InvalidArgument`] for non-finite transforms.
pub fn blend(vertices: &[P3], weights: &[f64], transforms: &[[[f64; 4]; 3]]) -> Result<Vec<P3>> {
    let nb = transforms.len();
    if nb == 0 || weights.len() != vertices.len() * nb {
        return Err(Error::Shape {
            name: "weights",
            expected: format!("({}, {nb})", vertices.len()),
            got: format!("{} values", weights.len()),
        });
    }
    if let Some(i) = weights.iter().position(|w| !w.is_finite()) {
        return Err(Error::NonFinite {
            name: "weights",
            row: i / nb,
        });
    }
    if !transforms.iter().flatten().flatten().all(|x| x.is_finite()) {
        return Err(Error::InvalidArgument {
            name: "transforms",
            expected: "finite affine maps".into(),
            got: "a non-finite entry".into(),
        });
    }
    Ok(vertices
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let mut out = [0.0; 3];
            for (b, t) in transforms.iter().enumerate() {
                let wb = weights[i * nb + b];
                if wb == 0.0 {
                    continue;
                }
                for (r, o) in out.iter_mut().enumerate() {
                    *o += wb * (t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3]);
                }
            }
            out
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bar() -> TriMesh {
        // a thin box along x from 0 to 2
        crate::mesh::test_meshes::cube([0.0, -0.1, -0.1], [2.0, 0.1, 0.1])
            .loop_subdivide()
            .unwrap()
    }

    #[test]
    fn weights_follow_the_nearest_bone_and_sum_to_one() {
        let m = bar();
        let bones = [
            Bone {
                head: [0.0, 0.0, 0.0],
                tail: [1.0, 0.0, 0.0],
                head_radius: 0.1,
                tail_radius: 0.1,
                open_end: false,
            },
            Bone {
                head: [1.0, 0.0, 0.0],
                tail: [2.0, 0.0, 0.0],
                head_radius: 0.1,
                tail_radius: 0.1,
                open_end: false,
            },
        ];
        for smoothing in [0, 5] {
            let w = skinning_weights(&m, &bones, smoothing).unwrap();
            for (i, p) in m.vertices().iter().enumerate() {
                let row = &w[2 * i..2 * i + 2];
                assert!((row[0] + row[1] - 1.0).abs() < 1e-12);
                // the ends stay with their bone (the coarse bar's smoothing reaches the
                // middle only)
                let lim = if smoothing == 0 { 0.99 } else { 0.5 };
                if p[0] < 0.3 {
                    assert!(row[0] > lim, "{p:?} {row:?}");
                } else if p[0] > 1.7 {
                    assert!(row[1] > lim, "{p:?} {row:?}");
                }
            }
        }
        assert!(skinning_weights(&m, &[], 1).is_err());
        let mut bad = bones;
        bad[0].head_radius = 0.0;
        assert!(skinning_weights(&m, &bad, 1).is_err());
    }

    #[test]
    fn blend_of_one_transform_is_that_transform() {
        let m = bar();
        let n = m.vertices().len();
        let t = [
            [0.0, -1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 2.0],
            [0.0, 0.0, 1.0, 3.0],
        ];
        let out = blend(m.vertices(), &vec![0.5; 2 * n], &[t, t]).unwrap();
        for (p, q) in m.vertices().iter().zip(&out) {
            let want = [1.0 - p[1], 2.0 + p[0], 3.0 + p[2]];
            for d in 0..3 {
                assert!((q[d] - want[d]).abs() < 1e-12);
            }
        }
        assert!(blend(m.vertices(), &[1.0], &[t]).is_err());
    }
}
