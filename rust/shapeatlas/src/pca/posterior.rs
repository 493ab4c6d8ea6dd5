//! The posterior of a shape model given observed point positions, and per-point uncertainty.
//!
//! The model is a low-rank Gaussian `x = μ + Φ β`, `Φ = U diag(√λ)`, `β ~ N(0, I)`. Observing
//! points `y (M, D)` of the vertices `indices (M,)` with isotropic noise `σ²` gives (Albrecht et
//! al. 2013; Lüthi et al. 2018) a Gaussian posterior over `β` with
//! `Σ_β = (I + Φ_oᵀ Φ_o / σ²)⁻¹` and mean `β̂ = Σ_β Φ_oᵀ (y − μ_o) / σ²`, all in the `K × K`
//! coefficient space (never `V·D × V·D`). The posterior shape covariance
//! `Φ Σ_β Φᵀ = U (diag(√λ) Σ_β diag(√λ)) Uᵀ` is diagonalized by the eigenvectors `Q` of that
//! `K × K` matrix: the posterior model has the orthonormal basis `U Q`, the variances its
//! eigenvalues, and the mean `μ + Φ β̂` (the MAP reconstruction).

use super::PcaModel;
use crate::error::{check_finite_mat, shape_str, Error, Result};
use faer::{Mat, MatRef, Side};

impl PcaModel {
    /// The posterior model given observed positions `points (M, dim)` of the points
    /// `indices (M,)` (point indices, `p = V · dim`), with observation noise variance
    /// `noise_variance > 0` (squared world units).
    ///
    /// The posterior's mean is the MAP reconstruction of the whole shape; its modes span the
    /// remaining uncertainty. Its `noise_variance` is the prior model's, its `total_variance`
    /// the sum of its variances, and it has no training scores.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for `dim` not dividing `p`, a non-positive or non-finite
    /// `noise_variance`, indices out of range or repeated; [`Error::Shape`] if `points` is not
    /// `(M, dim)` with `M = indices.len()`; [`Error::TooFew`] for no observation;
    /// [`Error::NonFinite`]; [`Error::Numerical`] if the `K × K` eigenproblem fails.
    pub fn posterior(
        &self,
        indices: &[usize],
        points: MatRef<'_, f64>,
        dim: usize,
        noise_variance: f64,
    ) -> Result<PcaModel> {
        let v = self.check_point_dim(dim)?;
        if !(noise_variance > 0.0 && noise_variance.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "noise_variance",
                expected: "a positive finite variance".into(),
                got: format!("{noise_variance}"),
            });
        }
        let m = indices.len();
        if m == 0 {
            return Err(Error::TooFew {
                name: "indices",
                min: 1,
                what: "observed points",
                got: 0,
            });
        }
        if points.nrows() != m || points.ncols() != dim {
            return Err(Error::Shape {
                name: "points",
                expected: shape_str(&[m, dim]),
                got: shape_str(&[points.nrows(), points.ncols()]),
            });
        }
        check_finite_mat("points", points)?;
        let mut seen = vec![false; v];
        for &i in indices {
            if i >= v {
                return Err(Error::InvalidArgument {
                    name: "indices",
                    expected: format!("point indices in [0, {v})"),
                    got: i.to_string(),
                });
            }
            if std::mem::replace(&mut seen[i], true) {
                return Err(Error::InvalidArgument {
                    name: "indices",
                    expected: "distinct point indices".into(),
                    got: format!("{i} more than once"),
                });
            }
        }
        let k = self.n_modes();
        let sd: Vec<f64> = self.variance().iter().map(|l| l.sqrt()).collect();
        let basis = self.basis();
        let mean = self.mean();
        // A = Φ_oᵀ Φ_o + σ² I and b = Φ_oᵀ (y − μ_o), accumulated over the observed rows
        let mut a = Mat::<f64>::zeros(k, k);
        let mut b = vec![0.0; k];
        let mut row = vec![0.0; k];
        for (r, &i) in indices.iter().enumerate() {
            for d in 0..dim {
                let q = i * dim + d;
                for c in 0..k {
                    row[c] = basis[(q, c)] * sd[c];
                }
                let res = points[(r, d)] - mean[q];
                for c1 in 0..k {
                    b[c1] += row[c1] * res;
                    for c2 in 0..=c1 {
                        a[(c1, c2)] += row[c1] * row[c2];
                    }
                }
            }
        }
        for c1 in 0..k {
            a[(c1, c1)] += noise_variance;
            for c2 in 0..c1 {
                a[(c2, c1)] = a[(c1, c2)];
            }
        }
        // β̂ = A⁻¹ b and Σ_β = σ² A⁻¹, both from the eigendecomposition of the SPD matrix A
        let eig = a
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| Error::Numerical {
                what: "posterior",
                detail: format!("eigendecomposition failed: {e:?}"),
            })?;
        let (w, s) = (eig.U(), eig.S().column_vector());
        let solve = |rhs: &[f64]| -> Vec<f64> {
            let mut out = vec![0.0; k];
            for j in 0..k {
                let proj: f64 = (0..k).map(|c| w[(c, j)] * rhs[c]).sum::<f64>() / s[j];
                for c in 0..k {
                    out[c] += w[(c, j)] * proj;
                }
            }
            out
        };
        let beta = solve(&b);
        // B = diag(√λ) Σ_β diag(√λ) = σ² diag(√λ) A⁻¹ diag(√λ)
        let mut cov = Mat::<f64>::zeros(k, k);
        for j in 0..k {
            for c1 in 0..k {
                let f = noise_variance * w[(c1, j)] * sd[c1] / s[j];
                for c2 in 0..k {
                    cov[(c1, c2)] += f * w[(c2, j)] * sd[c2];
                }
            }
        }
        let post = cov
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| Error::Numerical {
                what: "posterior",
                detail: format!("eigendecomposition failed: {e:?}"),
            })?;
        let (q, lam) = (post.U(), post.S().column_vector());
        // descending variances; modes whose posterior variance vanishes are dropped
        let floor = lam.iter().fold(0.0f64, |x, &y| x.max(y)) * 1e-14;
        let order: Vec<usize> = (0..k).rev().filter(|&j| lam[j] > floor).collect();
        let p = self.dim();
        let new_mean: Vec<f64> = (0..p)
            .map(|r| mean[r] + (0..k).map(|c| basis[(r, c)] * sd[c] * beta[c]).sum::<f64>())
            .collect();
        let qk = Mat::from_fn(k, order.len(), |c, j| q[(c, order[j])]);
        let mut new_basis = Mat::<f64>::zeros(p, order.len());
        faer::linalg::matmul::matmul(
            new_basis.as_mut(),
            faer::Accum::Replace,
            basis,
            qk.as_ref(),
            1.0,
            faer::Par::rayon(0),
        );
        let variance: Vec<f64> = order.iter().map(|&j| lam[j]).collect();
        let total = variance.iter().sum();
        PcaModel::from_parts(
            new_mean,
            new_basis.as_ref(),
            variance,
            total,
            self.noise_variance(),
        )
    }

    /// The standard deviation of each point, `(V,)`: `sqrt(trace(C_i) / dim)` with `C_i` the
    /// point's `dim × dim` covariance under the model (noise excluded), i.e. the RMS over the
    /// coordinates of the per-coordinate standard deviations.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when `dim` does not divide `p`.
    pub fn point_std(&self, dim: usize) -> Result<Vec<f64>> {
        let v = self.check_point_dim(dim)?;
        let basis = self.basis();
        let var = self.variance();
        Ok((0..v)
            .map(|i| {
                let mut t = 0.0;
                for d in 0..dim {
                    for (c, l) in var.iter().enumerate() {
                        let u = basis[(i * dim + d, c)];
                        t += l * u * u;
                    }
                }
                (t / dim as f64).sqrt()
            })
            .collect())
    }

    /// The `dim × dim` covariance of point `index` under the model (noise excluded),
    /// row-major.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when `dim` does not divide `p` or `index` is out of range.
    pub fn point_covariance(&self, index: usize, dim: usize) -> Result<Vec<f64>> {
        let v = self.check_point_dim(dim)?;
        if index >= v {
            return Err(Error::InvalidArgument {
                name: "index",
                expected: format!("a point index in [0, {v})"),
                got: index.to_string(),
            });
        }
        let basis = self.basis();
        let var = self.variance();
        let mut c = vec![0.0; dim * dim];
        for a in 0..dim {
            for b in 0..dim {
                c[a * dim + b] = var
                    .iter()
                    .enumerate()
                    .map(|(k, l)| l * basis[(index * dim + a, k)] * basis[(index * dim + b, k)])
                    .sum();
            }
        }
        Ok(c)
    }

    /// `V = p / dim`, or an error when `dim` does not divide `p`.
    fn check_point_dim(&self, dim: usize) -> Result<usize> {
        let p = self.dim();
        if dim == 0 || !p.is_multiple_of(dim) {
            return Err(Error::InvalidArgument {
                name: "dim",
                expected: format!("a point dimension dividing the shape length {p}"),
                got: dim.to_string(),
            });
        }
        Ok(p / dim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pca::PcaOptions;
    use crate::random::Rng;

    fn model(n: usize, v: usize) -> PcaModel {
        let mut rng = Rng::new(11);
        let data = Mat::from_fn(n, 3 * v, |_, _| rng.normal());
        PcaModel::fit(data.as_ref(), &PcaOptions::default()).unwrap()
    }

    /// Dense Gaussian conditioning: `μ + C_{:,o} (C_oo + σ² I)⁻¹ (y − μ_o)` and
    /// `C − C_{:,o} (C_oo + σ² I)⁻¹ C_{o,:}`.
    #[test]
    fn equals_dense_conditioning() {
        let m = model(8, 12);
        let p = m.dim();
        let b = m.basis();
        let var = m.variance();
        let cov = Mat::from_fn(p, p, |i, j| {
            (0..m.n_modes())
                .map(|k| var[k] * b[(i, k)] * b[(j, k)])
                .sum::<f64>()
        });
        let idx = [2usize, 7, 9];
        let obs: Vec<usize> = idx
            .iter()
            .flat_map(|&i| (0..3).map(move |d| 3 * i + d))
            .collect();
        let mut rng = Rng::new(5);
        let y = Mat::from_fn(3, 3, |r, d| m.mean()[3 * idx[r] + d] + rng.normal());
        let s2 = 0.3;
        let post = m.posterior(&idx, y.as_ref(), 3, s2).unwrap();
        use nalgebra::DMatrix;
        let no = obs.len();
        let coo = DMatrix::from_fn(no, no, |a, c| {
            cov[(obs[a], obs[c])] + if a == c { s2 } else { 0.0 }
        });
        let inv = coo.try_inverse().unwrap();
        let covn = DMatrix::from_fn(p, p, |i, j| cov[(i, j)]);
        let cxo = DMatrix::from_fn(p, no, |i, a| cov[(i, obs[a])]);
        let res = DMatrix::from_fn(no, 1, |a, _| y[(a / 3, a % 3)] - m.mean()[obs[a]]);
        let mean = &cxo * &inv * &res;
        let pc = &covn - &cxo * &inv * cxo.transpose();
        let scale = pc.amax();
        for i in 0..p {
            assert!((post.mean()[i] - (m.mean()[i] + mean[(i, 0)])).abs() < 1e-8 * scale.sqrt());
        }
        let pb = post.basis();
        let pv = post.variance();
        for i in 0..p {
            for j in 0..p {
                let c: f64 = (0..post.n_modes())
                    .map(|k| pv[k] * pb[(i, k)] * pb[(j, k)])
                    .sum();
                assert!(
                    (c - pc[(i, j)]).abs() < 1e-8 * scale,
                    "{i},{j}: {c} vs {}",
                    pc[(i, j)]
                );
            }
        }
        let sd = post.point_std(3).unwrap();
        let c0 = post.point_covariance(4, 3).unwrap();
        assert!((sd[4] - ((c0[0] + c0[4] + c0[8]) / 3.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_observations() {
        let m = model(6, 5);
        let y = Mat::<f64>::zeros(2, 3);
        assert!(m.posterior(&[0, 0], y.as_ref(), 3, 1.0).is_err());
        assert!(m.posterior(&[0, 5], y.as_ref(), 3, 1.0).is_err());
        assert!(m.posterior(&[0, 1], y.as_ref(), 3, 0.0).is_err());
        assert!(m.posterior(&[0, 1], y.as_ref(), 4, 1.0).is_err());
        assert!(m.posterior(&[0], y.as_ref(), 3, 1.0).is_err());
        assert!(m
            .posterior(&[], Mat::<f64>::zeros(0, 3).as_ref(), 3, 1.0)
            .is_err());
    }
}
