//! A Gaussian prior on the pose of [`super::fit`], centred on the initial pose.
//!
//! The prior adds `‖φ‖² / σ_r² + ‖T(m̄) − T₀(m̄)‖² / σ_t²` to the objective, where
//! `φ = log(R R₀ᵀ)` is the rotation (a rotation vector, radians; `σ_r` is given in degrees) from the initial pose `T₀`
//! to the current one `T`, and `m̄` is the model mean's centroid (model space): how far the
//! model's centre has moved from where `T₀` put it. The scale (a similarity pose) is free.
//! It is the MAP middle between refining the pose from the data alone (no prior) and
//! keeping the initial pose ([`super::Pose::Fixed`]): for a part that fixes its pose poorly
//! (a vertebral body, near-symmetric about its axis), given a start of known accuracy
//! (landmarks digitized to a few millimetres).

use crate::error::{Error, Result};
use crate::mesh::P3;
use crate::procrustes::Similarity;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Standard deviations of the pose about the initial one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePrior {
    /// Of the rotation angle about each axis, in degrees.
    pub rotation_sd_deg: f64,
    /// Of the model centre's displacement along each axis, in world units.
    pub translation_sd: f64,
}

impl PosePrior {
    /// # Errors
    /// [`Error::InvalidArgument`] unless both deviations are positive and finite.
    pub fn check(&self) -> Result<()> {
        for (name, v) in [
            ("pose_prior rotation", self.rotation_sd_deg),
            ("pose_prior translation", self.translation_sd),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::InvalidArgument {
                    name,
                    expected: "a positive finite standard deviation".into(),
                    got: format!("{v}"),
                });
            }
        }
        Ok(())
    }
}

/// The prior about a start pose, for one fit.
pub(crate) struct Anchored {
    prior: PosePrior,
    /// `R₀`
    rotation0: Matrix3<f64>,
    /// `m̄` (model space)
    centre: Vector3<f64>,
    /// `T₀(m̄)`
    centre0: Vector3<f64>,
}

fn matrix3(t: &Similarity) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| t.rotation[(i, j)])
}

fn apply(t: &Similarity, p: Vector3<f64>) -> Vector3<f64> {
    let q = t.apply_point([p[0], p[1], p[2]]);
    Vector3::new(q[0], q[1], q[2])
}

/// The rotation vector of the rotation `r`, stable near the identity, where
/// `acos((tr − 1) / 2)` meets rounding above 1: `θ = atan2(‖v‖, (tr − 1) / 2)` with `v` the
/// skew part (`sin θ` times the axis). Near a half turn, where `v` vanishes, the axis is the
/// largest column of `(R + I) / 2 = a aᵀ` (at `θ = π`), signed by `v`.
fn log_rotation(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let s = v.norm();
    let c = (r.trace() - 1.0) * 0.5;
    let theta = s.atan2(c);
    if c < 0.0 && s < 1e-6 {
        let b = (r + Matrix3::identity()) * 0.5;
        let j = (0..3)
            .max_by(|&i, &k| b[(i, i)].total_cmp(&b[(k, k)]))
            .unwrap_or(0);
        let mut a = b.column(j) / b[(j, j)].max(f64::MIN_POSITIVE).sqrt();
        if a.dot(&v) < 0.0 {
            a = -a;
        }
        return a.normalize() * theta;
    }
    // θ / sin θ → 1 as θ → 0
    v * if s > 1e-300 { theta / s } else { 1.0 }
}

impl Anchored {
    /// The prior about `init`, with the model centre `centre` (model space).
    pub(crate) fn new(prior: PosePrior, init: &Similarity, centre: P3) -> Self {
        let centre = Vector3::new(centre[0], centre[1], centre[2]);
        Self {
            prior,
            rotation0: matrix3(init),
            centre,
            centre0: apply(init, centre),
        }
    }

    /// `φ = log(R R₀ᵀ)` (radians) and `T(m̄) − T₀(m̄)`.
    fn residuals(&self, t: &Similarity) -> (Vector3<f64>, Vector3<f64>) {
        let rel = matrix3(t) * self.rotation0.transpose();
        (log_rotation(&rel), apply(t, self.centre) - self.centre0)
    }

    /// The prior's term of the objective at `t`.
    pub(crate) fn energy(&self, t: &Similarity) -> f64 {
        let (phi, d) = self.residuals(t);
        phi.norm_squared() / self.prior.rotation_sd_deg.to_radians().powi(2)
            + d.norm_squared() / self.prior.translation_sd.powi(2)
    }

    /// Adds the prior's Gauss–Newton terms to the normal equations `a δ = −g` of the joint
    /// step, whose first unknowns are `[ω (3), δt (3), δlog s (1, a similarity)]`: the
    /// rotation `exp(ω)` about the world point `c`, then a translation (`np` pose unknowns,
    /// 6 or 7). To first order `φ' = φ + ω` and `T'(m̄) = y + ω × (y − c) + δt + δlog s (y − c)`
    /// with `y = T(m̄)`.
    pub(crate) fn add_normal_equations(
        &self,
        t: &Similarity,
        c: Vector3<f64>,
        np: usize,
        a: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) {
        debug_assert!(np == 6 || np == 7);
        let (phi, d) = self.residuals(t);
        let wr = 1.0 / self.prior.rotation_sd_deg.to_radians().powi(2);
        for i in 0..3 {
            a[(i, i)] += wr;
            g[i] += wr * phi[i];
        }
        let rel = apply(t, self.centre) - c;
        // rows of ∂T'(m̄)/∂[ω, δt, δlog s]: −[rel]ₓ, I, rel
        let mut jac = DMatrix::<f64>::zeros(3, np);
        let skew = [
            [0.0, rel[2], -rel[1]],
            [-rel[2], 0.0, rel[0]],
            [rel[1], -rel[0], 0.0],
        ];
        for r in 0..3 {
            for j in 0..3 {
                jac[(r, j)] = skew[r][j];
            }
            jac[(r, 3 + r)] = 1.0;
            if np == 7 {
                jac[(r, 6)] = rel[r];
            }
        }
        let wt = 1.0 / self.prior.translation_sd.powi(2);
        let jtj = jac.transpose() * &jac * wt;
        let jtr = jac.transpose() * d * wt;
        for i in 0..np {
            for j in 0..np {
                a[(i, j)] += jtj[(i, j)];
            }
            g[i] += jtr[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn pose(axis: [f64; 3], t: [f64; 3], s: f64) -> Similarity {
        let r = Rotation3::new(Vector3::new(axis[0], axis[1], axis[2])).into_inner();
        Similarity {
            rotation: DMatrix::from_fn(3, 3, |i, j| r[(i, j)]),
            scale: s,
            translation: DVector::from_column_slice(&t),
        }
    }

    /// The joint step's update of `t` by `δ = [ω, δt, δlog s]` about `c`.
    fn stepped(t: &Similarity, c: Vector3<f64>, d: &[f64]) -> Similarity {
        let r = matrix3(t);
        let e = Rotation3::new(Vector3::new(d[0], d[1], d[2])).into_inner();
        let ds = d.get(6).map_or(1.0, |v| v.exp());
        let tr = Vector3::new(t.translation[0], t.translation[1], t.translation[2]);
        let nt = (e * (tr - c)) * ds + c + Vector3::new(d[3], d[4], d[5]);
        let nr = e * r;
        Similarity {
            rotation: DMatrix::from_fn(3, 3, |i, j| nr[(i, j)]),
            scale: t.scale * ds,
            translation: DVector::from_column_slice(nt.as_slice()),
        }
    }

    #[test]
    fn log_rotation_is_the_rotation_vector_and_finite_at_the_identity() {
        for w in [
            [0.0, 0.0, 0.0],
            [1e-12, -2e-12, 0.0],
            [0.3, -0.2, 0.1],
            [1.0, 2.0, -0.5],
            [0.0, 0.0, 3.1],
        ] {
            let w = Vector3::new(w[0], w[1], w[2]);
            let r = Rotation3::new(w).into_inner();
            assert!(
                (log_rotation(&r) - w).norm() < 1e-9 * (1.0 + w.norm()),
                "{w}"
            );
        }
        // an identity rounded off orthogonality (trace above 3): finite, near zero
        let mut r = Matrix3::identity();
        r[(0, 0)] += 4e-16;
        r[(1, 1)] += 4e-16;
        assert!(log_rotation(&r).norm() < 1e-12);
        let half = Rotation3::new(Vector3::new(0.0, std::f64::consts::PI, 0.0)).into_inner();
        assert!((log_rotation(&half).norm() - std::f64::consts::PI).abs() < 1e-9);
        // exact half turns (no skew part at all) about each axis and a diagonal one
        let pi = std::f64::consts::PI;
        for (m, axis) in [
            (
                Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
                [1.0, 0.0, 0.0],
            ),
            (
                Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0)),
                [0.0, 1.0, 0.0],
            ),
            (
                Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0)),
                [0.0, 0.0, 1.0],
            ),
        ] {
            let w = log_rotation(&m);
            let a = Vector3::new(axis[0], axis[1], axis[2]);
            assert!((w.norm() - pi).abs() < 1e-12, "{w}");
            assert!((w.normalize().dot(&a).abs() - 1.0).abs() < 1e-12, "{w}");
        }
        let d = Vector3::new(1.0, 1.0, 0.0).normalize();
        let m = d * d.transpose() * 2.0 - Matrix3::identity();
        let w = log_rotation(&m);
        assert!((w.norm() - pi).abs() < 1e-12 && (w.normalize().dot(&d).abs() - 1.0).abs() < 1e-12);
        // just short of a half turn: the axis keeps its sign
        let w0 = Vector3::new(0.0, 0.0, pi - 1e-8);
        let w = log_rotation(&Rotation3::new(w0).into_inner());
        assert!((w - w0).norm() < 1e-6, "{w}");
    }

    #[test]
    fn energy_is_zero_at_the_start_and_grows_with_angle_and_shift() {
        let init = pose([0.1, -0.2, 0.3], [5.0, -3.0, 2.0], 1.1);
        let prior = PosePrior {
            rotation_sd_deg: 2.0,
            translation_sd: 1.5,
        };
        let a = Anchored::new(prior, &init, [1.0, 2.0, -1.0]);
        assert!(a.energy(&init).abs() < 1e-20);
        // 4° about an axis, the centre unmoved: (4/2)² = 4
        let c = apply(&init, Vector3::new(1.0, 2.0, -1.0));
        let turned = stepped(&init, c, &[0.0, 0.0, 4f64.to_radians(), 0.0, 0.0, 0.0]);
        assert!(
            (a.energy(&turned) - 4.0).abs() < 1e-9,
            "{}",
            a.energy(&turned)
        );
        // a 3-unit shift: (3/1.5)² = 4
        let moved = stepped(&init, c, &[0.0, 0.0, 0.0, 3.0, 0.0, 0.0]);
        assert!((a.energy(&moved) - 4.0).abs() < 1e-9);
        // a scale about the centre changes nothing
        let scaled = stepped(&init, c, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2]);
        assert!(a.energy(&scaled).abs() < 1e-18);
    }

    /// The normal equations are the Gauss–Newton model of the energy:
    /// `E(δ) ≈ E(0) + 2 gᵀδ + δᵀ A δ` to second order in `δ`, checked against the energy of
    /// stepped poses (the residuals are not linear in `ω`, so only to O(δ³) and near the
    /// start, where `log(R R₀ᵀ)` is near zero, to O(|φ| δ²)).
    #[test]
    fn normal_equations_match_the_energy_of_stepped_poses() {
        let init = pose([0.3, 0.1, -0.2], [10.0, 4.0, -7.0], 0.9);
        let centre = [3.0, -2.0, 5.0];
        let prior = PosePrior {
            rotation_sd_deg: 3.0,
            translation_sd: 2.0,
        };
        let a = Anchored::new(prior, &init, centre);
        for np in [6usize, 7] {
            let cur = pose([0.3, 0.11, -0.19], [10.5, 3.8, -6.9], 0.95);
            let c = Vector3::new(1.0, 0.5, -2.0);
            let mut am = DMatrix::zeros(np, np);
            let mut g = DVector::zeros(np);
            a.add_normal_equations(&cur, c, np, &mut am, &mut g);
            let e0 = a.energy(&cur);
            for (k, h) in [1e-3, 5e-4].iter().enumerate() {
                let d: Vec<f64> = (0..np)
                    .map(|i| h * [0.7, -0.4, 0.9, 1.3, -2.1, 0.6, 0.8][i])
                    .collect();
                let dv = DVector::from_column_slice(&d);
                let predicted = e0 + 2.0 * g.dot(&dv) + (dv.transpose() * &am * &dv)[(0, 0)];
                let actual = a.energy(&stepped(&cur, c, &d));
                let first = (2.0 * g.dot(&dv)).abs();
                assert!(
                    (predicted - actual).abs() < 0.02 * first,
                    "np {np} step {k}: predicted {predicted}, actual {actual} (first order {first})"
                );
            }
        }
    }

    #[test]
    fn rejects_deviations_that_are_not_positive_and_finite() {
        for (r, t) in [
            (0.0, 1.0),
            (1.0, -1.0),
            (f64::NAN, 1.0),
            (1.0, f64::INFINITY),
        ] {
            let p = PosePrior {
                rotation_sd_deg: r,
                translation_sd: t,
            };
            assert!(matches!(p.check(), Err(Error::InvalidArgument { .. })));
        }
        assert!(PosePrior {
            rotation_sd_deg: 1.0,
            translation_sd: 1.0
        }
        .check()
        .is_ok());
    }
}
