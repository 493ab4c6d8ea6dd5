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
//!   `U = Xᵀ W Σ⁻¹` (`M = D V diag(σ)⁻¹` in the usual statistical-atlas notation): much cheaper, since it
//!   costs `O(N² p)` instead of `O(N p min(N, p))` with a far smaller constant.

mod posterior;
mod streamed;

pub use streamed::{GramAccumulator, StreamedModes};

use crate::error::{check_finite_mat, shape_str, Error, Result};
use crate::random::Rng;
use faer::reborrow::ReborrowMut;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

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
    /// `(p, K)` row-major
    basis: Vec<f64>,
    n_modes: usize,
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
    /// precision are dropped. The sign of each mode is fixed so that the training shape with
    /// the largest-magnitude coefficient on it has a positive one (scikit-learn's convention).
    ///
    /// # Errors
    /// [`Error::TooFew`] for fewer than 2 shapes or `p = 0`, [`Error::NonFinite`],
    /// [`Error::InvalidArgument`] for `n_modes = 0` or `variance_kept` outside `(0, 1]`,
    /// [`Error::Numerical`] if the decomposition fails.
    pub fn fit(data: MatRef<'_, f64>, options: &PcaOptions) -> Result<Self> {
        let (n, p) = data.shape();
        check_population(n, p)?;
        check_options(options)?;
        let (mean, max_abs) = column_stats(data);
        // a NaN makes its column's mean NaN and an infinity the largest magnitude infinite:
        // only then is the data searched for the row to name
        if !(max_abs.is_finite() && mean.iter().all(|m| m.is_finite())) {
            check_finite_mat("shapes", data)?;
        }
        let use_gram = match options.method {
            PcaMethod::Auto => p >= 4 * n,
            PcaMethod::Gram => true,
            PcaMethod::Svd => false,
        };
        // σ (descending), left vectors W (n, r), total sum of squares, and for the SVD the
        // right vectors U (p, r); the Gram route computes U later, for the kept modes only.
        let (sigma, mut w, total_ss, svd_basis) = if use_gram {
            let (g, ss) = gram_matrix(data, &mean);
            let (sigma, w) = gram_eigen(g, n)?;
            (sigma, w, ss, None)
        } else {
            let xt = centred_transposed(data, &mean);
            let ss: f64 = (0..n)
                .into_par_iter()
                .map(|i| xt.col(i).iter().map(|v| v * v).sum::<f64>())
                .sum();
            let (sigma, u, w) = svd_decomposition(xt.transpose())?;
            (sigma, w, ss, Some(u))
        };
        let kept = select_modes(&sigma, &mut w, n, p, total_ss, max_abs, use_gram, options);
        let basis = match svd_basis {
            Some(u) => {
                let k = kept.k;
                let mut b = vec![0.0; p * k];
                b.par_chunks_mut(k.max(1)).enumerate().for_each(|(i, row)| {
                    for c in 0..k {
                        row[c] = if kept.flip[c] { -u[(i, c)] } else { u[(i, c)] };
                    }
                });
                b
            }
            None => gram_basis(data, &mean, w.subcols(0, kept.k), &sigma[..kept.k]),
        };
        Ok(kept.into_model(mean, basis, &w, n, p))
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
        basis: MatRef<'_, f64>,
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
        check_finite_mat("basis", basis)?;
        for (name, v) in [
            ("total_variance", total_variance),
            ("noise_variance", noise_variance),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Error::InvalidArgument {
                    name,
                    expected: "a finite non-negative number".into(),
                    got: format!("{v}"),
                });
            }
        }
        // orthonormal modes: unit columns to 1e-3 (float32 files pass; a basis scaled by the
        // standard deviations, or zeros, do not); an O(p K) check, full orthogonality is O(p K²)
        for c in 0..basis.ncols() {
            let n2: f64 = (0..p).map(|i| basis[(i, c)] * basis[(i, c)]).sum();
            if !((n2 - 1.0).abs() <= 1e-3) {
                return Err(Error::InvalidArgument {
                    name: "basis",
                    expected: "orthonormal columns (unit length)".into(),
                    got: format!("column {c} of squared norm {n2:.6e}"),
                });
            }
        }
        if let Some(i) = variance.iter().position(|v| !(*v > 0.0 && v.is_finite())) {
            return Err(Error::InvalidArgument {
                name: "variance",
                expected: "positive finite values".into(),
                got: format!("{} at index {i}", variance[i]),
            });
        }
        let k = variance.len();
        let basis = (0..p)
            .flat_map(|i| (0..k).map(move |c| basis[(i, c)]))
            .collect();
        Ok(Self {
            mean,
            basis,
            n_modes: k,
            variance,
            total_variance,
            noise_variance,
            n_samples: 0,
            scores: Mat::zeros(0, k),
        })
    }

    /// Takes the model apart without copying: `(mean (p,), basis (p, K) row-major,
    /// variance (K,))`.
    pub fn into_parts(self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        (self.mean, self.basis, self.variance)
    }

    /// The mean shape, `(p,)` point-interleaved.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// The orthonormal modes, `(p, K)`.
    pub fn basis(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.basis, self.mean.len(), self.n_modes)
    }
    /// The modes as the row-major `(p, K)` buffer they are stored in.
    pub fn basis_row_major(&self) -> &[f64] {
        &self.basis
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
        if k > 0 {
            for (i, row) in self.basis.chunks_exact(k).enumerate() {
                let d = shape[i] - self.mean[i];
                for (b, u) in beta.iter_mut().zip(row) {
                    *b += u * d;
                }
            }
        }
        for (b, v) in beta.iter_mut().zip(&self.variance) {
            *b /= v.sqrt();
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
        let a: Vec<f64> = beta
            .iter()
            .zip(&self.variance)
            .map(|(b, v)| b * v.sqrt())
            .collect();
        let k = self.n_modes();
        let mut x = self.mean.clone();
        if k > 0 {
            for (xi, row) in x.iter_mut().zip(self.basis.chunks_exact(k)) {
                *xi += row.iter().zip(&a).map(|(u, c)| u * c).sum::<f64>();
            }
        }
        Ok(x)
    }

    /// The model with the standardized coefficients of its training shapes, `scores (N, K)`
    /// (e.g. read back from a file with the rest of the model).
    ///
    /// # Errors
    /// [`Error::Shape`] if `scores` does not have `K` columns, [`Error::NonFinite`].
    pub fn with_scores(mut self, scores: MatRef<'_, f64>) -> Result<Self> {
        if scores.ncols() != self.n_modes() {
            return Err(Error::Shape {
                name: "scores",
                expected: format!("(N, {})", self.n_modes()),
                got: shape_str(&[scores.nrows(), scores.ncols()]),
            });
        }
        check_finite_mat("scores", scores)?;
        self.n_samples = scores.nrows();
        self.scores = scores.to_owned();
        Ok(self)
    }

    /// Standardized coefficients of every row of `shapes (M, p)`: `(M, K)`, the batch form of
    /// [`project`](Self::project) (one matrix product).
    ///
    /// # Errors
    /// [`Error::Shape`] if `shapes` does not have `p` columns, [`Error::NonFinite`].
    pub fn project_rows(&self, shapes: MatRef<'_, f64>) -> Result<Mat<f64>> {
        if shapes.ncols() != self.dim() {
            return Err(Error::Shape {
                name: "shape",
                expected: format!("(M, {})", self.dim()),
                got: shape_str(&[shapes.nrows(), shapes.ncols()]),
            });
        }
        check_finite_mat("shape", shapes)?;
        let (m, k) = (shapes.nrows(), self.n_modes());
        let centred = Mat::from_fn(m, self.dim(), |i, j| shapes[(i, j)] - self.mean[j]);
        let mut beta = Mat::<f64>::zeros(m, k);
        faer::linalg::matmul::matmul(
            beta.as_mut(),
            Accum::Replace,
            centred.as_ref(),
            self.basis(),
            1.0,
            Par::rayon(0),
        );
        for c in 0..k {
            let s = 1.0 / self.variance[c].sqrt();
            for i in 0..m {
                beta[(i, c)] *= s;
            }
        }
        Ok(beta)
    }

    /// The shapes `(M, p)` of every row of standardized coefficients `beta (M, k)`, `k ≤ K`
    /// (missing trailing coefficients are zero): the batch form of
    /// [`instance`](Self::instance).
    ///
    /// # Errors
    /// [`Error::Shape`] if `beta` has more than `K` columns, [`Error::NonFinite`].
    pub fn instance_rows(&self, beta: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let (m, k) = beta.shape();
        if k > self.n_modes() {
            return Err(Error::Shape {
                name: "beta",
                expected: format!("(k,) with k <= {}", self.n_modes()),
                got: shape_str(&[k]),
            });
        }
        check_finite_mat("beta", beta)?;
        let coef = Mat::from_fn(k, m, |c, i| beta[(i, c)] * self.variance[c].sqrt());
        let mut out = Mat::from_fn(m, self.dim(), |_, j| self.mean[j]);
        if k > 0 {
            faer::linalg::matmul::matmul(
                out.as_mut(),
                Accum::Add,
                coef.transpose(),
                self.basis().subcols(0, k).transpose(),
                1.0,
                Par::rayon(0),
            );
        }
        Ok(out)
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
            basis: self
                .basis
                .chunks_exact(self.n_modes)
                .flat_map(|row| row[..k].iter().copied())
                .collect(),
            n_modes: k,
            variance: self.variance[..k].to_vec(),
            total_variance: self.total_variance,
            noise_variance,
            n_samples: self.n_samples,
            scores: self.scores.subcols(0, k).to_owned(),
        })
    }

    /// `n` random shapes with `β ~ N(0, I)`, `(n, p)`, reproducible for a given `seed`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for `n = 0`, [`Error::TooLarge`] when `n × p` values cannot
    /// be allocated.
    pub fn sample(&self, n: usize, seed: u64) -> Result<Mat<f64>> {
        if n == 0 {
            return Err(Error::InvalidArgument {
                name: "n",
                expected: "a positive integer".into(),
                got: "0".into(),
            });
        }
        crate::error::check_alloc("n", crate::error::checked_count("n", n, self.dim())?, 8)?;
        crate::error::check_alloc("n", crate::error::checked_count("n", n, self.n_modes())?, 8)?;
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
            self.basis().transpose(),
            1.0,
            Par::rayon(0),
        );
        Ok(out)
    }
}

/// `n` shapes of `p` coordinates make a population: at least 2 shapes, at least 1 coordinate.
pub(crate) fn check_population(n: usize, p: usize) -> Result<()> {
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
    Ok(())
}

/// `n_modes` positive and `variance_kept` in `(0, 1]` when given.
pub(crate) fn check_options(options: &PcaOptions) -> Result<()> {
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
    Ok(())
}

/// The modes kept from a decomposition: their count, variances and sign flips, and the
/// population's total variance (shared by [`PcaModel::fit`] and the streamed build).
#[derive(Debug, Clone)]
pub(crate) struct KeptModes {
    pub(crate) k: usize,
    pub(crate) flip: Vec<bool>,
    pub(crate) variance: Vec<f64>,
    pub(crate) total_variance: f64,
}

impl KeptModes {
    /// The model of these modes: `basis (p, k)` row-major, scores from the (sign-fixed) left
    /// vectors `w (n, ≥ k)`.
    pub(crate) fn into_model(
        self,
        mean: Vec<f64>,
        basis: Vec<f64>,
        w: &Mat<f64>,
        n: usize,
        p: usize,
    ) -> PcaModel {
        let k = self.k;
        let sqrt_dof = ((n - 1) as f64).sqrt();
        let scores = Mat::from_fn(n, k, |i, c| w[(i, c)] * sqrt_dof);
        let kept: f64 = self.variance.iter().sum();
        let noise_variance = if p > k {
            ((self.total_variance - kept) / (p - k) as f64).max(0.0)
        } else {
            0.0
        };
        PcaModel {
            mean,
            basis,
            n_modes: k,
            variance: self.variance,
            total_variance: self.total_variance,
            noise_variance,
            n_samples: n,
            scores,
        }
    }
}

/// Chooses the modes of singular values `sigma` (descending) with left vectors `w (n, r)`:
/// drops those at working precision, applies `variance_kept` and `n_modes`, and fixes the
/// sign of each kept mode (flipping its column of `w` in place) so that its largest-magnitude
/// training score is positive (scikit-learn's `svd_flip` convention).
#[allow(clippy::too_many_arguments)]
pub(crate) fn select_modes(
    sigma: &[f64],
    w: &mut Mat<f64>,
    n: usize,
    p: usize,
    total_ss: f64,
    max_abs: f64,
    use_gram: bool,
    options: &PcaOptions,
) -> KeptModes {
    let dof = (n - 1) as f64;
    let total_variance = total_ss / dof;

    // Drop modes with zero variance to working precision.
    let max_modes = (n - 1).min(p).min(w.ncols());
    let s0 = sigma.first().copied().unwrap_or(0.0);
    let rel_tol = if use_gram {
        // eigenvalues of the Gram matrix carry an absolute error ~ eps·n·σ₀²
        s0 * (f64::EPSILON * 64.0 * n as f64).sqrt()
    } else {
        s0 * f64::EPSILON * 8.0 * (n.max(p) as f64)
    };
    // Centring data far from the origin leaves rounding noise ~ eps·max|x| in every
    // entry, i.e. singular values up to ~ eps·max|x|·√(n p) that are not shape variation.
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

    // Deterministic signs: the largest-magnitude training score of each mode is positive
    // (scikit-learn's `svd_flip` convention).
    let mut flip = vec![false; k];
    for (c, f) in flip.iter_mut().enumerate() {
        let col = w.col(c);
        let mut best = 0.0f64;
        for i in 0..n {
            if col[i].abs() > best.abs() {
                best = col[i];
            }
        }
        *f = best < 0.0;
        if *f {
            w.col_mut(c).iter_mut().for_each(|v| *v = -*v);
        }
    }
    let variance = variance_all[..k].to_vec();
    KeptModes {
        k,
        flip,
        variance,
        total_variance,
    }
}

/// Columns per chunk in the passes over the data.
const CHUNK: usize = 2048;

/// The rows of `data` as slices when it is row-major.
fn row_slices<'a>(data: MatRef<'a, f64>) -> Option<Vec<&'a [f64]>> {
    (0..data.nrows())
        .map(|i| data.row(i).try_as_row_major().map(|r| r.as_slice()))
        .collect()
}

/// The centred columns `lo..hi` of the data as a row-major `(n, hi − lo)` buffer.
fn centred_block(
    data: MatRef<'_, f64>,
    rows: &Option<Vec<&[f64]>>,
    mean: &[f64],
    lo: usize,
    hi: usize,
    buf: &mut Vec<f64>,
) {
    let (n, c) = (data.nrows(), hi - lo);
    buf.clear();
    buf.reserve(n * c);
    for i in 0..n {
        match rows {
            Some(r) => buf.extend(r[i][lo..hi].iter().zip(&mean[lo..hi]).map(|(v, m)| v - m)),
            None => buf.extend((lo..hi).map(|j| data[(i, j)] - mean[j])),
        }
    }
}

/// Column means `(p,)` and the largest magnitude of the data, in one parallel pass.
fn column_stats(data: MatRef<'_, f64>) -> (Vec<f64>, f64) {
    let (n, p) = data.shape();
    let rows = row_slices(data);
    let parts: Vec<(Vec<f64>, f64)> = (0..p.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(p));
            let mut m = vec![0.0; hi - lo];
            // the largest magnitude per column, reduced at the end (vectorizes)
            let mut mx = vec![0.0f64; hi - lo];
            for i in 0..n {
                let mut add = |k: usize, v: f64| {
                    m[k] += v;
                    mx[k] = mx[k].max(v.abs());
                };
                match &rows {
                    Some(r) => r[i][lo..hi]
                        .iter()
                        .enumerate()
                        .for_each(|(k, &v)| add(k, v)),
                    None => (lo..hi).for_each(|j| add(j - lo, data[(i, j)])),
                }
            }
            m.iter_mut().for_each(|v| *v /= n as f64);
            (m, mx.iter().fold(0.0f64, |a, &b| a.max(b)))
        })
        .collect();
    let max_abs = parts.iter().map(|(_, m)| *m).fold(0.0, f64::max);
    (parts.into_iter().flat_map(|(m, _)| m).collect(), max_abs)
}

/// The centred data transposed, `(p, n)` column-major (the thin-SVD route).
fn centred_transposed(data: MatRef<'_, f64>, mean: &[f64]) -> Mat<f64> {
    let (n, p) = data.shape();
    let rows = row_slices(data);
    let mut xt = Mat::<f64>::zeros(p, n);
    xt.par_col_chunks_mut(1)
        .enumerate()
        .for_each(|(i, mut col)| {
            let mut col = col.rb_mut().col_mut(0);
            for j in 0..p {
                let v = match &rows {
                    Some(r) => r[i][j],
                    None => data[(i, j)],
                };
                col[j] = v - mean[j];
            }
        });
    xt
}

/// The Gram matrix `x xᵀ (n, n)` of the centred data (lower triangle) and `‖x‖²`, accumulated
/// over column chunks in parallel without materializing the centred data.
fn gram_matrix(data: MatRef<'_, f64>, mean: &[f64]) -> (Mat<f64>, f64) {
    use faer::linalg::matmul::triangular::{matmul, BlockStructure};
    let (n, p) = data.shape();
    let rows = row_slices(data);
    let (g, ss) = (0..p.div_ceil(CHUNK))
        .into_par_iter()
        .fold(
            || (Mat::<f64>::zeros(n, n), 0.0f64, Vec::new()),
            |(mut g, mut ss, mut buf), c| {
                let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(p));
                centred_block(data, &rows, mean, lo, hi, &mut buf);
                ss += buf.iter().map(|v| v * v).sum::<f64>();
                let b = MatRef::from_row_major_slice(&buf, n, hi - lo);
                matmul(
                    g.as_mut(),
                    BlockStructure::TriangularLower,
                    Accum::Add,
                    b,
                    BlockStructure::Rectangular,
                    b.transpose(),
                    BlockStructure::Rectangular,
                    1.0,
                    Par::Seq,
                );
                (g, ss, buf)
            },
        )
        .map(|(g, ss, _)| (g, ss))
        .reduce(
            || (Mat::<f64>::zeros(n, n), 0.0),
            |(a, sa), (b, sb)| (a + b, sa + sb),
        );
    (g, ss)
}

/// Eigendecomposition of the Gram matrix (lower triangle): `(σ descending (n,), W (n, m))`
/// with the eigenvectors of the `m = min(k_max, n)` largest eigenvalues.
pub(crate) fn gram_eigen(g: Mat<f64>, k_max: usize) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = g.nrows();
    let m = k_max.min(n);
    let evd = g
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| Error::Numerical {
            what: "Gram eigendecomposition",
            detail: format!("{e:?}"),
        })?;
    let vals = evd.S().column_vector();
    let vecs = evd.U();
    // ascending → descending
    let sigma: Vec<f64> = (0..n).rev().map(|i| vals[i].max(0.0).sqrt()).collect();
    let w = Mat::from_fn(n, m, |i, c| vecs[(i, n - 1 - c)]);
    Ok((sigma, w))
}

/// The modes `U = xᵀ W Σ⁻¹`, `(p, k)` row-major, chunk by chunk of the centred data.
fn gram_basis(data: MatRef<'_, f64>, mean: &[f64], w: MatRef<'_, f64>, sigma: &[f64]) -> Vec<f64> {
    let (n, p) = data.shape();
    let k = sigma.len();
    let mut out = vec![0.0; p * k];
    if k == 0 {
        return out;
    }
    let ws = Mat::from_fn(n, k, |i, c| w[(i, c)] / sigma[c]);
    let rows = row_slices(data);
    out.par_chunks_mut(CHUNK * k)
        .enumerate()
        .for_each_init(Vec::new, |buf, (c, dst)| {
            let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(p));
            centred_block(data, &rows, mean, lo, hi, buf);
            let b = MatRef::from_row_major_slice(buf, n, hi - lo);
            let dst = faer::MatMut::from_row_major_slice_mut(dst, hi - lo, k);
            faer::linalg::matmul::matmul(
                dst,
                Accum::Replace,
                b.transpose(),
                ws.as_ref(),
                1.0,
                Par::Seq,
            );
        });
    out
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
        let s = m.sample(4000, 42).unwrap();
        let mut var0 = 0.0;
        for i in 0..4000 {
            let shape: Vec<f64> = (0..m.dim()).map(|j| s[(i, j)]).collect();
            let b = m.project(&shape).unwrap();
            var0 += b[0] * b[0];
        }
        var0 /= 4000.0;
        assert!((var0 - 1.0).abs() < 0.1, "{var0}");
        assert_eq!(s, m.sample(4000, 42).unwrap());
    }
}
