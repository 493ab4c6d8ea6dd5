//! Radial-basis-function warps and interpolants in any dimension.
//!
//! An interpolant of `target (n, k)` values at `source (n, D)` centres is
//!
//! ```text
//! f(x) = Σ_j φ(‖x − c_j‖) w_j + Σ_q a_q m_q(x̂)
//! ```
//!
//! with a radial kernel `φ` ([`Kernel`]), weights `w (n, k)`, and a polynomial part of degree
//! `≤ degree` (monomials `m_q` of the normalized coordinates `x̂`, see
//! [`PolynomialBasis`]). The exact fit solves the symmetric saddle-point system
//!
//! ```text
//! [ Φ + diag(smoothing)  P ] [w]   [y]
//! [ Pᵀ                   0 ] [a] = [0]
//! ```
//!
//! (what scipy's `RBFInterpolator` solves); with a compactly supported kernel (Wendland) `Φ` is
//! sparse and positive definite, and the system is solved through its sparse Cholesky factor and
//! the Schur complement of the polynomial block. For very many points, a subset of `m` centres
//! is fitted to all points in least squares (normal equations accumulated in bounded memory).

pub(crate) mod dense;
pub(crate) mod evaluate;
#[cfg(target_arch = "x86_64")]
pub(crate) mod evaluate_avx512;
pub mod kernel;
pub(crate) mod lstsq;
pub mod polynomial;
pub(crate) mod sparse;

pub use kernel::Kernel;
pub use polynomial::{monomial_powers, PolynomialBasis};

use crate::error::{check_finite_mat, shape_str, Error, Result};
use evaluate::{BlockedCentres, GriddedCentres};
use faer::{Mat, MatMut, MatRef};
use kernel::dispatch_kernel;

/// Which points carry a basis function.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Centers {
    /// Every source point (exact interpolation when `smoothing = 0`).
    #[default]
    All,
    /// These rows of the source, fitted to all source points in least squares.
    Indices(Vec<usize>),
    /// This many rows of the source chosen by farthest-point sampling, fitted in least squares.
    Count(usize),
}

/// Options of [`Rbf::fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct RbfOptions {
    /// The radial function.
    pub kernel: Kernel,
    /// Shape parameter: distances are multiplied by `ε` (scipy's convention); for
    /// [`Kernel::Wendland`] it is the support radius and distances are divided by it.
    /// `None` is allowed for the scale-invariant kernels (then `ε = 1`).
    pub epsilon: Option<f64>,
    /// Smoothing added to the diagonal of the kernel matrix: empty (0), one value, or one per
    /// source point. With a subset of centres, one value: the weight of the bending-energy
    /// penalty `wᵀ Φ_cc w`.
    pub smoothing: Vec<f64>,
    /// Degree of the polynomial part, `-1` for none.
    pub degree: i32,
    /// Which points carry basis functions.
    pub centers: Centers,
    /// Rows of the least-squares design matrix held in memory at once (`0`: as many as fit
    /// in 256 MiB).
    pub chunk_rows: usize,
}

impl Default for RbfOptions {
    fn default() -> Self {
        Self {
            kernel: Kernel::ThinPlateSpline,
            epsilon: None,
            smoothing: Vec::new(),
            degree: 1,
            centers: Centers::All,
            chunk_rows: 0,
        }
    }
}

#[derive(Debug, Clone)]
enum Evaluator {
    Dense(BlockedCentres),
    Compact(GriddedCentres),
}

/// A fitted radial-basis-function interpolant `f: R^D → R^k`. Immutable; evaluate it as
/// often as needed.
#[derive(Debug, Clone)]
pub struct Rbf {
    kernel: Kernel,
    epsilon: f64,
    dim: usize,
    out_dim: usize,
    centers: Vec<f64>,
    center_indices: Option<Vec<usize>>,
    coefficients: Vec<f64>,
    poly: PolynomialBasis,
    poly_coef: Vec<f64>,
    evaluator: Evaluator,
}

/// Copies a matrix into a row-major buffer.
pub(crate) fn to_row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    let (n, d) = m.shape();
    let mut v = Vec::with_capacity(n * d);
    for i in 0..n {
        for j in 0..d {
            v.push(m[(i, j)]);
        }
    }
    v
}

/// Rows `i < j` of a row-major `(n, dim)` buffer that are exactly equal (first pair found in
/// sorted order), if any.
pub(crate) fn find_duplicate_rows(
    pts: &[f64],
    dim: usize,
    allowed: impl Fn(usize, usize) -> bool,
) -> Option<(usize, usize, usize)> {
    let n = pts.len() / dim.max(1);
    let mut idx: Vec<usize> = (0..n).collect();
    let row = |i: usize| &pts[i * dim..(i + 1) * dim];
    idx.sort_unstable_by(|&a, &b| {
        row(a)
            .iter()
            .zip(row(b))
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut first = None;
    let mut n_dup = 0;
    for w in idx.windows(2) {
        if row(w[0]) == row(w[1]) && !allowed(w[0], w[1]) {
            n_dup += 1;
            if first.is_none() {
                first = Some((w[0].min(w[1]), w[0].max(w[1])));
            }
        }
    }
    first.map(|(a, b)| (a, b, n_dup))
}

impl Rbf {
    /// Fits the interpolant of `target` at `source`.
    ///
    /// * `source`: `(n, D)` float64, the points where values are known.
    /// * `target`: `(n, k)` float64, the values there (for a warp, `k = D` and the values are
    ///   the displaced points).
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`], [`Error::TooFew`] (fewer points than
    /// monomials), [`Error::InvalidArgument`] (bad `epsilon`, `smoothing`, `degree`,
    /// `centers`), [`Error::DuplicatePoints`] (equal centres without smoothing: the system is
    /// singular), [`Error::SingularSystem`] (the polynomial part is not determined by the
    /// points, or the kernel matrix is not positive definite), [`Error::Numerical`].
    pub fn fit(
        source: MatRef<'_, f64>,
        target: MatRef<'_, f64>,
        options: &RbfOptions,
    ) -> Result<Self> {
        let epsilon = check_fit_arguments(source, target, options)?;
        let dim = source.ncols();
        let kernel = options.kernel;
        let sm = &options.smoothing;
        let coord_scale = if kernel.is_compact() {
            1.0 / epsilon
        } else {
            epsilon
        };
        let src = to_row_major(source);
        let tgt = to_row_major(target);
        let out_dim = target.ncols();
        let poly = PolynomialBasis::new(&src, dim, options.degree);
        let problem = Problem {
            src: &src,
            tgt: &tgt,
            dim,
            out_dim,
            coord_scale,
            poly: &poly,
        };
        let Solution {
            center_indices,
            centers,
            coefficients,
            poly_coef,
        } = match &options.centers {
            Centers::All => problem.solve_interpolation(options)?,
            Centers::Indices(_) | Centers::Count(_) => problem.solve_least_squares(options)?,
        };
        let evaluator = build_evaluator(kernel, &centers, &coefficients, dim, out_dim, coord_scale);
        let fitted = Self {
            kernel,
            epsilon,
            dim,
            out_dim,
            centers,
            center_indices,
            coefficients,
            poly,
            poly_coef,
            evaluator,
        };
        if fitted.center_indices.is_none() {
            fitted.check_residual(&src, &tgt, sm)?;
        }
        Ok(fitted)
    }

    /// Checks that the exact fit satisfies its equations `f(xᵢ) + sᵢ wᵢ = yᵢ`.
    fn check_residual(&self, src: &[f64], tgt: &[f64], sm: &[f64]) -> Result<()> {
        let n = src.len() / self.dim;
        let k = self.out_dim;
        let mut f = vec![0.0; n * k];
        self.evaluate_into(src, &mut f)?;
        let mut res = 0.0f64;
        let mut scale = 0.0f64;
        for i in 0..n {
            let s = match sm.len() {
                0 => 0.0,
                1 => sm[0],
                _ => sm[i],
            };
            for c in 0..k {
                let y = tgt[i * k + c];
                res = res.max((f[i * k + c] + s * self.coefficients[i * k + c] - y).abs());
                scale = scale.max(y.abs());
            }
        }
        if res > 1e-6 * scale.max(f64::MIN_POSITIVE) * (n as f64).sqrt().max(1.0) {
            return Err(Error::Numerical {
                what: "RBF fit",
                detail: format!(
                    "the solution does not satisfy the interpolation conditions (relative \
                     residual {:.1e}): the kernel matrix is numerically singular (nearly \
                     coincident points, or a shape parameter `epsilon` that makes the kernel \
                     too flat)",
                    res / scale.max(f64::MIN_POSITIVE)
                ),
            });
        }
        Ok(())
    }

    /// The kernel.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
    /// The shape parameter (support radius for Wendland) in use.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }
    /// Input dimension `D`.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Output dimension `k`.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
    /// The centres, `(m, D)` row-major.
    pub fn centers(&self) -> &[f64] {
        &self.centers
    }
    /// Indices of the centres into the source (when a subset was used).
    pub fn center_indices(&self) -> Option<&[usize]> {
        self.center_indices.as_deref()
    }
    /// Kernel weights `w`, `(m, k)` row-major.
    pub fn coefficients(&self) -> &[f64] {
        &self.coefficients
    }
    /// The polynomial basis.
    pub fn polynomial(&self) -> &PolynomialBasis {
        &self.poly
    }
    /// Polynomial coefficients `a`, `(q, k)` row-major, in the normalized monomial basis.
    pub fn polynomial_coefficients(&self) -> &[f64] {
        &self.poly_coef
    }
    /// The affine part of the polynomial in world coordinates, `(D+1, k)` row-major: first
    /// row the constant `b`, then `A` such that the polynomial's affine part is
    /// `b + x A` (the Taylor expansion at the origin for degree ≥ 2).
    pub fn affine(&self) -> Vec<f64> {
        self.poly.affine_part(&self.poly_coef, self.out_dim)
    }

    /// Evaluates at `points (M, D)`; returns `(M, k)`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `points` does not have `D` columns, [`Error::NonFinite`].
    pub fn evaluate(&self, points: MatRef<'_, f64>) -> Result<Mat<f64>> {
        if points.ncols() != self.dim {
            return Err(Error::Shape {
                name: "points",
                expected: format!("(m, {})", self.dim),
                got: shape_str(&[points.nrows(), points.ncols()]),
            });
        }
        let x = to_row_major(points);
        let mut out = vec![0.0; points.nrows() * self.out_dim];
        self.evaluate_into(&x, &mut out)?;
        Ok(Mat::from_fn(points.nrows(), self.out_dim, |i, j| {
            out[i * self.out_dim + j]
        }))
    }

    /// Evaluates at `points (M, D)` row-major, writing `(M, k)` row-major into `out`.
    ///
    /// # Errors
    /// [`Error::Shape`] on inconsistent lengths, [`Error::NonFinite`].
    pub fn evaluate_into(&self, points: &[f64], out: &mut [f64]) -> Result<()> {
        if !points.len().is_multiple_of(self.dim) {
            return Err(Error::Shape {
                name: "points",
                expected: format!("(m, {})", self.dim),
                got: format!("{} values", points.len()),
            });
        }
        let m = points.len() / self.dim;
        if out.len() != m * self.out_dim {
            return Err(Error::Shape {
                name: "out",
                expected: shape_str(&[m, self.out_dim]),
                got: format!("{} values", out.len()),
            });
        }
        crate::error::check_finite_rows("points", points, self.dim)?;
        self.add_polynomial(points, out);
        let coord_scale = if self.kernel.is_compact() {
            1.0 / self.epsilon
        } else {
            self.epsilon
        };
        match &self.evaluator {
            Evaluator::Dense(c) => {
                dispatch_kernel!(self.kernel, dense_eval::<_>(c, coord_scale, points, out))
            }
            Evaluator::Compact(c) => {
                dispatch_kernel!(self.kernel, compact_eval::<_>(c, coord_scale, points, out))
            }
        }
        Ok(())
    }

    fn add_polynomial(&self, points: &[f64], out: &mut [f64]) {
        use rayon::prelude::*;
        let q = self.poly.len();
        let (d, k) = (self.dim, self.out_dim);
        if q == 0 {
            out.iter_mut().for_each(|o| *o = 0.0);
            return;
        }
        out.par_chunks_mut(256 * k)
            .zip(points.par_chunks(256 * d))
            .for_each(|(o, x)| {
                let mut mono = vec![0.0; q];
                for (xi, oi) in x.chunks_exact(d).zip(o.chunks_exact_mut(k)) {
                    self.poly.eval_into(xi, &mut mono);
                    for (j, oj) in oi.iter_mut().enumerate() {
                        let mut s = 0.0;
                        for t in 0..q {
                            s += mono[t] * self.poly_coef[t * k + j];
                        }
                        *oj = s;
                    }
                }
            });
    }
}

fn dense_eval<K: kernel::RadialFn>(c: &BlockedCentres, s: f64, x: &[f64], out: &mut [f64]) {
    evaluate::add_dense::<K>(c, s, x, out)
}

fn compact_eval<K: kernel::RadialFn>(c: &GriddedCentres, s: f64, x: &[f64], out: &mut [f64]) {
    evaluate::add_compact::<K>(c, s, x, out)
}

fn dense_solve<K: kernel::RadialFn>(
    src: &[f64],
    tgt: &[f64],
    dim: usize,
    out_dim: usize,
    coord_scale: f64,
    smoothing: &[f64],
    poly: &PolynomialBasis,
) -> Result<(Vec<f64>, Vec<f64>)> {
    dense::solve_exact::<K>(src, tgt, dim, out_dim, coord_scale, smoothing, poly)
}

fn build_evaluator(
    kernel: Kernel,
    centers: &[f64],
    coef: &[f64],
    dim: usize,
    out_dim: usize,
    coord_scale: f64,
) -> Evaluator {
    let scaled: Vec<f64> = centers.iter().map(|v| v * coord_scale).collect();
    if kernel.is_compact() {
        Evaluator::Compact(GriddedCentres::new(scaled, coef.to_vec(), dim, out_dim))
    } else {
        Evaluator::Dense(BlockedCentres::new(&scaled, coef, dim, out_dim))
    }
}

/// Checks that the monomials are linearly independent on the points (`P` has full column rank).
pub(crate) fn check_polynomial_rank(
    pts: &[f64],
    dim: usize,
    poly: &PolynomialBasis,
    n_sys: usize,
    degree: i32,
) -> Result<()> {
    let q = poly.len();
    if q == 0 {
        return Ok(());
    }
    let n = pts.len() / dim;
    let p = polynomial_matrix(pts, dim, poly);
    let sv = p.singular_values().map_err(|e| Error::Numerical {
        what: "rank of the polynomial part",
        detail: format!("{e:?}"),
    })?;
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    let tol = smax * (n.max(q) as f64) * f64::EPSILON * 16.0;
    let rank = sv.iter().filter(|&&s| s > tol).count();
    if rank < q {
        return Err(Error::SingularSystem {
            rank: n_sys + rank,
            expected: n_sys + q,
            reason: format!(
                "the degree-{degree} polynomial part has {q} monomials but they span only \
                 {rank} dimensions on the points of `source` (are they collinear or coplanar?); \
                 use more spread-out points or a lower `degree`"
            ),
        });
    }
    Ok(())
}

/// The `(n, q)` matrix of the monomials at the points.
pub(crate) fn polynomial_matrix(pts: &[f64], dim: usize, poly: &PolynomialBasis) -> Mat<f64> {
    let n = pts.len() / dim;
    let q = poly.len();
    let mut p = Mat::<f64>::zeros(n, q);
    let mut mono = vec![0.0; q];
    for i in 0..n {
        poly.eval_into(&pts[i * dim..(i + 1) * dim], &mut mono);
        for t in 0..q {
            p[(i, t)] = mono[t];
        }
    }
    p
}

/// Writes `(n, k)` row-major values into a matrix view.
pub fn copy_row_major_into(values: &[f64], mut out: MatMut<'_, f64>) {
    let k = out.ncols();
    for i in 0..out.nrows() {
        for j in 0..k {
            out[(i, j)] = values[i * k + j];
        }
    }
}

/// The checks of [`Rbf::fit`]'s arguments; returns the kernel's `ε` (1 for a scale-invariant
/// kernel given none).
fn check_fit_arguments(
    source: MatRef<'_, f64>,
    target: MatRef<'_, f64>,
    options: &RbfOptions,
) -> Result<f64> {
    let (n, dim) = source.shape();
    if dim == 0 {
        return Err(Error::Shape {
            name: "source",
            expected: "(n, D) with D >= 1".into(),
            got: shape_str(&[n, dim]),
        });
    }
    if n == 0 {
        return Err(Error::TooFew {
            name: "source",
            min: 1,
            what: "points",
            got: 0,
        });
    }
    if target.nrows() != n || target.ncols() == 0 {
        return Err(Error::Shape {
            name: "target",
            expected: format!("({n}, k) with k >= 1"),
            got: shape_str(&[target.nrows(), target.ncols()]),
        });
    }
    check_finite_mat("source", source)?;
    check_finite_mat("target", target)?;
    let kernel = options.kernel;
    let epsilon = match options.epsilon {
        None if kernel.is_scale_invariant() => 1.0,
        None => {
            return Err(Error::InvalidArgument {
                name: "epsilon",
                expected: format!(
                    "a positive number for the '{}' kernel ({})",
                    kernel.name(),
                    if kernel.is_compact() {
                        "its support radius"
                    } else {
                        "its shape parameter"
                    }
                ),
                got: "None".into(),
            })
        }
        Some(e) if e.is_finite() && e > 0.0 => e,
        Some(e) => {
            return Err(Error::InvalidArgument {
                name: "epsilon",
                expected: "a positive finite number".into(),
                got: format!("{e}"),
            })
        }
    };
    if options.degree < -1 {
        return Err(Error::InvalidArgument {
            name: "degree",
            expected: "an integer >= -1".into(),
            got: options.degree.to_string(),
        });
    }
    let sm = &options.smoothing;
    if !(sm.is_empty() || sm.len() == 1 || sm.len() == n) {
        return Err(Error::Shape {
            name: "smoothing",
            expected: format!("a scalar or ({n},)"),
            got: shape_str(&[sm.len()]),
        });
    }
    if let Some(i) = sm.iter().position(|s| !(s.is_finite() && *s >= 0.0)) {
        return Err(Error::InvalidArgument {
            name: "smoothing",
            expected: "finite non-negative values".into(),
            got: format!("{} at index {i}", sm[i]),
        });
    }
    if kernel.is_compact() && dim > 3 {
        return Err(Error::InvalidArgument {
            name: "kernel",
            expected: "a dimension of at most 3 for 'wendland' (positive definite up to 3D)".into(),
            got: format!("points in {dim} dimensions"),
        });
    }
    Ok(epsilon)
}

/// The centres and coefficients of a fit.
struct Solution {
    /// the source points used as centres (`None`: all of them)
    center_indices: Option<Vec<usize>>,
    /// `(m, dim)` row-major
    centers: Vec<f64>,
    /// `(m, out_dim)` row-major
    coefficients: Vec<f64>,
    /// `(q, out_dim)` row-major
    poly_coef: Vec<f64>,
}

/// The data of a fit, in the solvers' layout.
struct Problem<'a> {
    /// `(n, dim)` and `(n, out_dim)` row-major
    src: &'a [f64],
    tgt: &'a [f64],
    dim: usize,
    out_dim: usize,
    coord_scale: f64,
    poly: &'a PolynomialBasis,
}

impl Problem<'_> {
    /// Every source point a centre: the (smoothed) interpolation system, dense or, for a
    /// compact kernel, sparse.
    fn solve_interpolation(&self, options: &RbfOptions) -> Result<Solution> {
        let Self {
            src,
            tgt,
            dim,
            out_dim,
            coord_scale,
            poly,
        } = *self;
        let n = src.len() / dim;
        let q = poly.len();
        let kernel = options.kernel;
        let sm = &options.smoothing;
        if n < q {
            return Err(Error::TooFew {
                name: "source",
                min: q,
                what: "points (one per monomial of the polynomial part)",
                got: n,
            });
        }
        let smooth = |i: usize| match sm.len() {
            0 => 0.0,
            1 => sm[0],
            _ => sm[i],
        };
        if let Some((a, b, n_dup)) =
            find_duplicate_rows(src, dim, |a, b| smooth(a) + smooth(b) > 0.0)
        {
            return Err(Error::DuplicatePoints {
                name: "source",
                first: a,
                second: b,
                rank: n + q - n_dup,
                expected: n + q,
            });
        }
        check_polynomial_rank(src, dim, poly, n, options.degree)?;
        let smoothing: Vec<f64> = (0..n).map(smooth).collect();
        let (w, a) = if kernel.is_compact() {
            sparse::solve_compact(src, tgt, dim, out_dim, coord_scale, &smoothing, poly)?
        } else {
            dispatch_kernel!(
                kernel,
                dense_solve::<_>(src, tgt, dim, out_dim, coord_scale, &smoothing, poly)
            )?
        };
        Ok(Solution {
            center_indices: None,
            centers: src.to_vec(),
            coefficients: w,
            poly_coef: a,
        })
    }

    /// A subset of the points as centres (given, or by farthest-point sampling): least
    /// squares over all points.
    fn solve_least_squares(&self, options: &RbfOptions) -> Result<Solution> {
        let n = self.src.len() / self.dim;
        let sm = &options.smoothing;
        let idx = match &options.centers {
            Centers::Indices(v) => v.clone(),
            Centers::Count(m) => {
                if *m == 0 || *m > n {
                    return Err(Error::InvalidArgument {
                        name: "centers",
                        expected: format!("a number of centres in [1, {n}]"),
                        got: m.to_string(),
                    });
                }
                crate::spatial::farthest_point_sampling(self.src, self.dim, *m)?
            }
            Centers::All => (0..n).collect(),
        };
        if sm.len() > 1 {
            return Err(Error::Shape {
                name: "smoothing",
                expected: "a scalar when `centers` is given".into(),
                got: shape_str(&[sm.len()]),
            });
        }
        let (w, a, c) = lstsq::solve_subset(
            options.kernel,
            self.src,
            self.tgt,
            self.dim,
            self.out_dim,
            self.coord_scale,
            sm.first().copied().unwrap_or(0.0),
            self.poly,
            &idx,
            options.degree,
            options.chunk_rows,
        )?;
        Ok(Solution {
            center_indices: Some(idx),
            centers: c,
            coefficients: w,
            poly_coef: a,
        })
    }
}

#[cfg(test)]
mod tests;
