//! Principal component analysis of shape populations: the statistical shape model.
//!
//! A population of `N` shapes with `V` points in `D` dimensions is a data matrix `X` of shape
//! `(N, p)` with `p = V·D`, one shape per row, point-interleaved (column `v·D + d` holds coordinate
//! `d` of point `v`, as Statismo stores it). The model is the mean `μ (p,)`, an orthonormal basis
//! `U (p, K)` and variances `λ (K,)` with `λ_k = σ_k² / (N − 1)`, `σ_k` the singular values of the
//! centred data. A shape is `x = μ + U diag(√λ) β` for standardized coefficients `β (K,)`.
//!
//! Two algorithms give the same model (up to the sign of each mode):
//! - the thin SVD of the centred data (`p × N`), or
//! - when `p ≫ N`, the `N × N` Gram eigenproblem `X Xᵀ = W Σ² Wᵀ`, from which
//!   `U = Xᵀ W Σ⁻¹` (the lecture notes' `M = D V diag(σ)⁻¹`): much cheaper, since it
//!   costs `O(N² p)` instead of `O(N p min(N, p))` with a far smaller constant.

use crate::error::{check_finite_mat, shape_str, Error, Result};
use crate::random::Rng;
use faer::{Accum, Mat, MatRef, Par, Side};

/// Which decomposition [`PcaModel::fit`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcaMethod {
    /// Gram eigenproblem when `p ≥ 4 N`, thin SVD otherwise.
    #[default]
    Auto,
    /// Thin SVD of the centred data.
    Svd,
    /// Eigendecomposition of the `N × N` Gram matrix.
    Gram,
}

/// Options of [`PcaModel::fit`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PcaOptions {
    /// Keep at most this many modes (`None`: every mode with non-zero variance).
    pub n_modes: Option<usize>,
    /// Keep the fewest modes whose variances add up to at least this fraction of the total
    /// variance, in `(0, 1]` (`None`: no limit). Combined with `n_modes`, the smaller count wins.
    pub variance_kept: Option<f64>,
    /// Decomposition to use.
    pub method: PcaMethod,
}

/// A linear statistical shape model: mean, orthonormal modes and their variances.
#[derive(Debug, Clone, PartialEq)]
pub struct PcaModel {
    mean: Vec<f64>,
    basis: Mat<f64>,
    variance: Vec<f64>,
    total_variance: f64,
    noise_variance: f64,
    n_samples: usize,
    scores: Mat<f64>,
}

impl PcaModel {
    /// Builds the model of the rows of `data`.
    ///
    /// * `data`: `(N, p)` float64, one shape per row, point-interleaved; `N ≥ 2`.
    ///
    /// Modes are sorted by decreasing variance; modes whose variance is zero to working
    /// precision are dropped. The sign of each mode is fixed so that its entry of largest
    /// magnitude is positive.
    ///
    /// # Errors
    /// [`Error::TooFew`] for fewer than 2 shapes or `p = 0`, [`Error::NonFinite`],
    /// [`Error::InvalidArgument`] for `n_modes = 0` or `variance_kept` outside `(0, 1]`,
    /// [`Error::Numerical`] if the decomposition fails.
    pub fn fit(data: MatRef<'_, f64>, options: &PcaOptions) -> Result<Self> {
        let (n, p) = data.shape();
        if n < 2 {
            return Err(Error::TooFew {
                name: "shapes",
                min: 2,
                what: "shapes",
                got: n,
            });
        }
        if p == 0 {
            return Err(Error::TooFew {
                name: "shapes",
                min: 1,
                what: "coordinates per shape",
                got: 0,
            });
        }
        if options.n_modes == Some(0) {
            return Err(Error::InvalidArgument {
                name: "n_modes",
                expected: "a positive integer".into(),
                got: "0".into(),
            });
        }
        if let Some(f) = options.variance_kept {
            if !(f > 0.0 && f <= 1.0) {
                return Err(Error::InvalidArgument {
                    name: "variance_kept",
                    expected: "a fraction in (0, 1]".into(),
                    got: format!("{f}"),
                });
            }
        }
        check_finite_mat("shapes", data)?;

        // Mean and centred data, column-major (n, p).
        let mut mean = vec![0.0; p];
        let mut x = Mat::<f64>::zeros(n, p);
        for j in 0..p {
            let mut s = 0.0;
            for i in 0..n {
                s += data[(i, j)];
            }
            let m = s / n as f64;
            mean[j] = m;
            for i in 0..n {
                x[(i, j)] = data[(i, j)] - m;
            }
        }
        let total_ss: f64 = x.norm_l2().powi(2);
        let dof = (n - 1) as f64;
        let total_variance = total_ss / dof;

        let use_gram = match options.method {
            PcaMethod::Auto => p >= 4 * n,
            PcaMethod::Gram => true,
            PcaMethod::Svd => false,
        };
        // sigma (descending), basis columns (p, r), left vectors w (n, r)
        let (sigma, mut basis, mut w) = if use_gram {
            gram_decomposition(x.as_ref())?
        } else {
            svd_decomposition(x.as_ref())?
        };

        // Drop modes with zero variance to working precision.
        let max_modes = (n - 1).min(p);
        let s0 = sigma.first().copied().unwrap_or(0.0);
        let rel_tol = if use_gram {
            // eigenvalues of the Gram matrix carry an absolute error ~ eps·n·σ₀²
            s0 * (f64::EPSILON * 64.0 * n as f64).sqrt()
        } else {
            s0 * f64::EPSILON * 8.0 * (n.max(p) as f64)
        };
        // Centring data far from the origin leaves rounding noise ~ eps·max|x| in every
        // entry, i.e. singular values up to ~ eps·max|x|·√(n p) that are not shape variation.
        let mut max_abs = 0.0f64;
        for j in 0..p {
            for i in 0..n {
                max_abs = max_abs.max(data[(i, j)].abs());
            }
        }
        let noise_floor = 16.0 * f64::EPSILON * max_abs * ((n * p) as f64).sqrt();
        let tol = rel_tol.max(noise_floor);
        let mut k = sigma
            .iter()
            .take(max_modes)
            .take_while(|&&s| s > tol && s > 0.0)
            .count();
        let variance_all: Vec<f64> = sigma[..k].iter().map(|s| s * s / dof).collect();
        if let Some(f) = options.variance_kept {
            let target = f * total_variance * (1.0 - 1e-12);
            let mut acc = 0.0;
            let mut kk = 0;
            for v in &variance_all {
                acc += v;
                kk += 1;
                if acc >= target {
                    break;
                }
            }
            k = k.min(kk);
        }
        if let Some(m) = options.n_modes {
            k = k.min(m);
        }

        // Deterministic signs.
        for c in 0..k {
            let col = basis.col(c);
            let mut best = 0usize;
            let mut best_abs = -1.0;
            for i in 0..p {
                let a = col[i].abs();
                if a > best_abs {
                    best_abs = a;
                    best = i;
                }
            }
            if col[best] < 0.0 {
                for i in 0..p {
                    basis[(i, c)] = -basis[(i, c)];
                }
                for i in 0..n {
                    w[(i, c)] = -w[(i, c)];
                }
            }
        }
        let basis = basis.subcols(0, k).to_owned();
        let sqrt_dof = dof.sqrt();
        let scores = Mat::from_fn(n, k, |i, c| w[(i, c)] * sqrt_dof);
        let variance: Vec<f64> = variance_all[..k].to_vec();
        let kept: f64 = variance.iter().sum();
        let noise_variance = if p > k {
            ((total_variance - kept) / (p - k) as f64).max(0.0)
        } else {
            0.0
        };
        Ok(Self {
            mean,
            basis,
            variance,
            total_variance,
            noise_variance,
            n_samples: n,
            scores,
        })
    }

    /// Assembles a model from its parts (for models read from files).
    ///
    /// * `mean`: `(p,)`; `basis`: `(p, K)` with orthonormal columns; `variance`: `(K,)`, positive.
    /// * `total_variance`: the population's total variance (used by
    ///   [`explained_variance_ratio`](Self::explained_variance_ratio)); pass the sum of
    ///   `variance` when unknown.
    ///
    /// # Errors
    /// [`Error::Shape`] on inconsistent sizes, [`Error::NonFinite`], [`Error::InvalidArgument`]
    /// on non-positive variances.
    pub fn from_parts(
        mean: Vec<f64>,
        basis: Mat<f64>,
        variance: Vec<f64>,
        total_variance: f64,
        noise_variance: f64,
    ) -> Result<Self> {
        let p = mean.len();
        if basis.nrows() != p || basis.ncols() != variance.len() {
            return Err(Error::Shape {
                name: "basis",
                expected: shape_str(&[p, variance.len()]),
                got: shape_str(&[basis.nrows(), basis.ncols()]),
            });
        }
        crate::error::check_finite_rows("mean", &mean, 1)?;
        check_finite_mat("basis", basis.as_ref())?;
        if let Some(i) = variance.iter().position(|v| !(*v > 0.0 && v.is_finite())) {
            return Err(Error::InvalidArgument {
                name: "variance",
                expected: "positive finite values".into(),
                got: format!("{} at index {i}", variance[i]),
            });
        }
        let k = variance.len();
        Ok(Self {
            mean,
            basis,
            variance,
            total_variance,
            noise_variance,
            n_samples: 0,
            scores: Mat::zeros(0, k),
        })
    }

    /// The mean shape, `(p,)` point-interleaved.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// The orthonormal modes, `(p, K)`.
    pub fn basis(&self) -> MatRef<'_, f64> {
        self.basis.as_ref()
    }
    /// The variance of each mode, `(K,)`, decreasing.
    pub fn variance(&self) -> &[f64] {
        &self.variance
    }
    /// Number of modes `K`.
    pub fn n_modes(&self) -> usize {
        self.variance.len()
    }
    /// Dimension `p` of a shape vector.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    /// Total variance of the training data (trace of the sample covariance).
    pub fn total_variance(&self) -> f64 {
        self.total_variance
    }
    /// Probabilistic-PCA estimate of the isotropic noise variance: the variance not explained
    /// by the kept modes, averaged over the `p − K` remaining dimensions.
    pub fn noise_variance(&self) -> f64 {
        self.noise_variance
    }
    /// Number of training shapes (0 for a model assembled with [`from_parts`](Self::from_parts)).
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }
    /// Standardized coefficients of the training shapes, `(N, K)`.
    pub fn scores(&self) -> MatRef<'_, f64> {
        self.scores.as_ref()
    }
    /// Fraction of the total variance explained by each mode, `(K,)`.
    pub fn explained_variance_ratio(&self) -> Vec<f64> {
        let t = if self.total_variance > 0.0 {
            self.total_variance
        } else {
            1.0
        };
        self.variance.iter().map(|v| v / t).collect()
    }

    fn check_shape_vec(&self, name: &'static str, x: &[f64]) -> Result<()> {
        if x.len() != self.dim() {
            return Err(Error::Shape {
                name,
                expected: shape_str(&[self.dim()]),
                got: shape_str(&[x.len()]),
            });
        }
        crate::error::check_finite_rows(name, x, 1)
    }

    /// Standardized coefficients `β = diag(λ)^{-1/2} Uᵀ (x − μ)` of a shape `x (p,)`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `x` is not `(p,)`, [`Error::NonFinite`].
    pub fn project(&self, shape: &[f64]) -> Result<Vec<f64>> {
        self.check_shape_vec("shape", shape)?;
        let k = self.n_modes();
        let mut beta = vec![0.0; k];
        for (c, b) in beta.iter_mut().enumerate() {
            let col = self.basis.col(c);
            let mut s = 0.0;
            for i in 0..self.dim() {
                s += col[i] * (shape[i] - self.mean[i]);
            }
            *b = s / self.variance[c].sqrt();
        }
        Ok(beta)
    }

    /// The shape `μ + U diag(√λ) β`, `(p,)`, for standardized coefficients `beta (k,)`, `k ≤ K`
    /// (missing trailing coefficients are zero).
    ///
    /// # Errors
    /// [`Error::Shape`] if `beta` has more than `K` entries, [`Error::NonFinite`].
    pub fn instance(&self, beta: &[f64]) -> Result<Vec<f64>> {
        if beta.len() > self.n_modes() {
            return Err(Error::Shape {
                name: "beta",
                expected: format!("(k,) with k <= {}", self.n_modes()),
                got: shape_str(&[beta.len()]),
            });
        }
        crate::error::check_finite_rows("beta", beta, 1)?;
        let mut x = self.mean.clone();
        for (c, &b) in beta.iter().enumerate() {
            let a = b * self.variance[c].sqrt();
            let col = self.basis.col(c);
            for (i, xi) in x.iter_mut().enumerate() {
                *xi += a * col[i];
            }
        }
        Ok(x)
    }

    /// The closest shape of the model to `shape`: `instance(project(shape))`.
    ///
    /// # Errors
    /// As [`project`](Self::project).
    pub fn reconstruct(&self, shape: &[f64]) -> Result<Vec<f64>> {
        self.instance(&self.project(shape)?)
    }

    /// Mahalanobis distance `‖β‖` of a shape's standardized coefficients (within the model space).
    ///
    /// # Errors
    /// As [`project`](Self::project).
    pub fn mahalanobis(&self, shape: &[f64]) -> Result<f64> {
        Ok(self
            .project(shape)?
            .iter()
            .map(|b| b * b)
            .sum::<f64>()
            .sqrt())
    }

    /// The model restricted to its first `k` modes, `1 ≤ k ≤ K`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] if `k` is 0 or larger than `K`.
    pub fn truncate(&self, k: usize) -> Result<Self> {
        if k == 0 || k > self.n_modes() {
            return Err(Error::InvalidArgument {
                name: "k",
                expected: format!("an integer in [1, {}]", self.n_modes()),
                got: k.to_string(),
            });
        }
        let kept: f64 = self.variance[..k].iter().sum();
        let p = self.dim();
        let noise_variance = if p > k {
            ((self.total_variance - kept) / (p - k) as f64).max(0.0)
        } else {
            0.0
        };
        Ok(Self {
            mean: self.mean.clone(),
            basis: self.basis.subcols(0, k).to_owned(),
            variance: self.variance[..k].to_vec(),
            total_variance: self.total_variance,
            noise_variance,
            n_samples: self.n_samples,
            scores: self.scores.subcols(0, k).to_owned(),
        })
    }

    /// `n` random shapes with `β ~ N(0, I)`, `(n, p)`, reproducible for a given `seed`.
    pub fn sample(&self, n: usize, seed: u64) -> Mat<f64> {
        let mut rng = Rng::new(seed);
        let k = self.n_modes();
        let mut coef = Mat::<f64>::zeros(k, n);
        for s in 0..n {
            for c in 0..k {
                coef[(c, s)] = rng.normal() * self.variance[c].sqrt();
            }
        }
        let mut out = Mat::<f64>::zeros(n, self.dim());
        for s in 0..n {
            for i in 0..self.dim() {
                out[(s, i)] = self.mean[i];
            }
        }
        // out += coefᵀ Uᵀ
        faer::linalg::matmul::matmul(
            out.as_mut(),
            Accum::Add,
            coef.transpose(),
            self.basis.transpose(),
            1.0,
            Par::rayon(0),
        );
        out
    }
}

/// Thin SVD of the centred data `x (n, p)`: returns `(σ descending, U (p, r), W (n, r))` with
/// `x = W Σ Uᵀ`.
fn svd_decomposition(x: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>, Mat<f64>)> {
    let svd = x.transpose().thin_svd().map_err(|e| Error::Numerical {
        what: "thin SVD",
        detail: format!("{e:?}"),
    })?;
    let s = svd.S().column_vector();
    let r = s.nrows();
    let sigma: Vec<f64> = (0..r).map(|i| s[i]).collect();
    // faer returns singular values in nonincreasing order
    Ok((sigma, svd.U().to_owned(), svd.V().to_owned()))
}

/// Gram route: `x xᵀ = W Σ² Wᵀ`, `U = xᵀ W Σ⁻¹`.
fn gram_decomposition(x: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>, Mat<f64>)> {
    let n = x.nrows();
    let mut g = Mat::<f64>::zeros(n, n);
    faer::linalg::matmul::matmul(
        g.as_mut(),
        Accum::Replace,
        x,
        x.transpose(),
        1.0,
        Par::rayon(0),
    );
    let evd = g
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| Error::Numerical {
            what: "Gram eigendecomposition",
            detail: format!("{e:?}"),
        })?;
    let vals = evd.S().column_vector();
    let vecs = evd.U();
    // ascending → descending
    let order: Vec<usize> = (0..n).rev().collect();
    let sigma: Vec<f64> = order.iter().map(|&i| vals[i].max(0.0).sqrt()).collect();
    let w = Mat::from_fn(n, n, |i, c| vecs[(i, order[c])]);
    // keep the columns with positive sigma for the basis; the rest are zero
    let r = sigma.iter().take_while(|&&s| s > 0.0).count();
    let mut basis = Mat::<f64>::zeros(x.ncols(), r);
    faer::linalg::matmul::matmul(
        basis.as_mut(),
        Accum::Replace,
        x.transpose(),
        w.subcols(0, r),
        1.0,
        Par::rayon(0),
    );
    for c in 0..r {
        let inv = 1.0 / sigma[c];
        for i in 0..basis.nrows() {
            basis[(i, c)] *= inv;
        }
    }
    // pad to the length of sigma with zero columns so the caller can index uniformly
    let mut full = Mat::<f64>::zeros(x.ncols(), n);
    full.subcols_mut(0, r).copy_from(&basis);
    Ok((sigma, full, w))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn population(n: usize, v: usize, seed: u64) -> Mat<f64> {
        let mut rng = Rng::new(seed);
        // three true modes plus small noise
        let modes: Vec<Vec<f64>> = (0..3)
            .map(|_| (0..v * 3).map(|_| rng.normal()).collect())
            .collect();
        Mat::from_fn(n, v * 3, |i, j| {
            let _ = i;
            (j as f64).sin()
                + modes[0][j] * ((i * 7 % 5) as f64 - 2.0)
                + modes[1][j] * ((i * 3 % 4) as f64 - 1.5) * 0.5
                + modes[2][j] * ((i % 3) as f64 - 1.0) * 0.25
                + 1e-3 * ((i * 31 + j * 17) % 13) as f64
        })
    }

    #[test]
    fn gram_and_svd_agree() {
        let x = population(9, 40, 3);
        let a = PcaModel::fit(
            x.as_ref(),
            &PcaOptions {
                method: PcaMethod::Gram,
                ..Default::default()
            },
        )
        .unwrap();
        let b = PcaModel::fit(
            x.as_ref(),
            &PcaOptions {
                method: PcaMethod::Svd,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(a.n_modes(), b.n_modes());
        assert_eq!(a.n_modes(), 8);
        for k in 0..a.n_modes() {
            let rel = (a.variance()[k] - b.variance()[k]).abs() / b.variance()[0];
            assert!(rel < 1e-10, "variance {k}: {rel}");
            // same sign convention → same vectors
            for i in 0..a.dim() {
                assert!((a.basis()[(i, k)] - b.basis()[(i, k)]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn basis_is_orthonormal_and_round_trip_is_exact() {
        let x = population(12, 30, 5);
        let m = PcaModel::fit(x.as_ref(), &PcaOptions::default()).unwrap();
        let k = m.n_modes();
        for a in 0..k {
            for b in 0..k {
                let d: f64 = (0..m.dim())
                    .map(|i| m.basis()[(i, a)] * m.basis()[(i, b)])
                    .sum();
                let e = if a == b { 1.0 } else { 0.0 };
                assert!((d - e).abs() < 1e-9);
            }
        }
        // every training shape is reconstructed exactly by the full model
        for s in 0..12 {
            let shape: Vec<f64> = (0..m.dim()).map(|j| x[(s, j)]).collect();
            let r = m.reconstruct(&shape).unwrap();
            let err = shape
                .iter()
                .zip(&r)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-8, "shape {s}: {err}");
            let beta = m.project(&shape).unwrap();
            for c in 0..k {
                assert!((beta[c] - m.scores()[(s, c)]).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn truncation_by_variance_and_count() {
        let x = population(10, 20, 8);
        let full = PcaModel::fit(x.as_ref(), &PcaOptions::default()).unwrap();
        let ratio = full.explained_variance_ratio();
        let m = PcaModel::fit(
            x.as_ref(),
            &PcaOptions {
                variance_kept: Some(ratio[0] + 0.5 * ratio[1]),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(m.n_modes(), 2);
        let t = full.truncate(2).unwrap();
        assert_eq!(t.variance(), m.variance());
        assert!(full.truncate(0).is_err());
        assert!(full.truncate(full.n_modes() + 1).is_err());
    }

    #[test]
    fn bad_input_is_an_error() {
        let one = Mat::<f64>::zeros(1, 6);
        assert!(matches!(
            PcaModel::fit(one.as_ref(), &PcaOptions::default()),
            Err(Error::TooFew { .. })
        ));
        let mut x = population(4, 5, 1);
        x[(2, 3)] = f64::NAN;
        assert_eq!(
            PcaModel::fit(x.as_ref(), &PcaOptions::default()),
            Err(Error::NonFinite {
                name: "shapes",
                row: 2
            })
        );
    }

    #[test]
    fn samples_have_model_variance() {
        let x = population(8, 10, 2);
        let m = PcaModel::fit(x.as_ref(), &PcaOptions::default()).unwrap();
        let s = m.sample(4000, 42);
        let mut var0 = 0.0;
        for i in 0..4000 {
            let shape: Vec<f64> = (0..m.dim()).map(|j| s[(i, j)]).collect();
            let b = m.project(&shape).unwrap();
            var0 += b[0] * b[0];
        }
        var0 /= 4000.0;
        assert!((var0 - 1.0).abs() < 0.1, "{var0}");
        assert_eq!(s, m.sample(4000, 42));
    }
}
