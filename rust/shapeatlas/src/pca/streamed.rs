//! The model of a population too large to hold in memory, built from column blocks.
//!
//! The Gram route of [`PcaModel::fit`] needs the data only through `X Xᵀ = Σ_b X_b X_bᵀ`
//! over column blocks `X_b (N, c)`, and the modes `U_b = (X_b − μ_b)ᵀ W Σ⁻¹` block by block.
//! A block holds every shape, so its column means (and so its centring) are known from the
//! block alone. Two passes over the blocks, in order, give the model with memory
//! `O(N² + N c + p K)`: [`GramAccumulator`] (first pass: mean, Gram matrix, total variance),
//! then [`StreamedModes`] (second pass: the modes). The result equals
//! `PcaModel::fit(X, PcaMethod::Gram)` up to rounding.

use super::{
    check_options, check_population, gram_eigen, select_modes, KeptModes, PcaModel, PcaOptions,
};
use crate::error::{check_finite_mat, Error, Result};
use faer::{Accum, Mat, MatRef, Par};

fn check_block(
    name: &'static str,
    block: MatRef<'_, f64>,
    n: usize,
    next: usize,
    p: usize,
) -> Result<()> {
    if block.nrows() != n || next + block.ncols() > p || block.ncols() == 0 {
        return Err(Error::Shape {
            name,
            expected: format!(
                "({n}, c) with 1 <= c <= {} (columns {next}.. of {p})",
                p - next
            ),
            got: format!("({}, {})", block.nrows(), block.ncols()),
        });
    }
    check_finite_mat(name, block)
}

fn centred(block: MatRef<'_, f64>, mean: &[f64]) -> Mat<f64> {
    Mat::from_fn(block.nrows(), block.ncols(), |i, j| block[(i, j)] - mean[j])
}

/// First pass of the streamed build: the mean, the centred Gram matrix `(N, N)` and the total
/// sum of squares, accumulated over column blocks given in order.
#[derive(Debug, Clone)]
pub struct GramAccumulator {
    n: usize,
    p: usize,
    gram: Mat<f64>,
    mean: Vec<f64>,
    ss: f64,
    max_abs: f64,
}

impl GramAccumulator {
    /// An empty accumulator for `n_shapes` shapes of `n_coords = V·D` coordinates each.
    ///
    /// # Errors
    /// [`Error::TooFew`] for fewer than 2 shapes or no coordinates, [`Error::TooLarge`] when
    /// the `(N, N)` Gram matrix cannot be allocated.
    pub fn new(n_shapes: usize, n_coords: usize) -> Result<Self> {
        check_population(n_shapes, n_coords)?;
        // a request too large for memory is an error here, not an abort in `Mat::zeros`
        drop(crate::error::try_vec(
            "shapes",
            n_shapes.saturating_mul(n_shapes),
            0.0f64,
        )?);
        Ok(Self {
            n: n_shapes,
            p: n_coords,
            gram: Mat::zeros(n_shapes, n_shapes),
            mean: Vec::with_capacity(n_coords),
            ss: 0.0,
            max_abs: 0.0,
        })
    }

    /// An accumulator holding a Gram matrix computed elsewhere (e.g. blockwise on a cluster):
    /// `gram (N, N)` of the centred data (its lower triangle is read), the column means
    /// `mean (p,)`, the total sum of squares of the centred data and the largest magnitude
    /// of the data (for the rank tolerance).
    ///
    /// # Errors
    /// [`Error::Shape`] for a non-square `gram`, [`Error::TooFew`] as in [`new`](Self::new),
    /// [`Error::NonFinite`], [`Error::InvalidArgument`] for a negative `total_ss`.
    pub fn from_gram(
        gram: MatRef<'_, f64>,
        mean: Vec<f64>,
        total_ss: f64,
        max_abs: f64,
    ) -> Result<Self> {
        let n = gram.nrows();
        if gram.ncols() != n {
            return Err(Error::Shape {
                name: "gram",
                expected: "(N, N)".into(),
                got: format!("({}, {})", n, gram.ncols()),
            });
        }
        let mut acc = Self::new(n, mean.len())?;
        check_finite_mat("gram", gram)?;
        if let Some(j) = mean.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                name: "mean",
                row: j,
            });
        }
        if !(total_ss >= 0.0 && total_ss.is_finite() && max_abs.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "total_ss",
                expected: "a finite non-negative sum of squares".into(),
                got: format!("{total_ss}"),
            });
        }
        acc.gram.copy_from(gram);
        acc.mean = mean;
        acc.ss = total_ss;
        acc.max_abs = max_abs.abs();
        Ok(acc)
    }

    /// Columns accumulated so far.
    pub fn columns_done(&self) -> usize {
        self.mean.len()
    }

    /// Adds the next block of columns, `block (N, c)`: every shape's coordinates
    /// `columns_done() .. columns_done() + c`.
    ///
    /// # Errors
    /// [`Error::Shape`] for a block of the wrong height or past the last column,
    /// [`Error::NonFinite`].
    pub fn add_columns(&mut self, block: MatRef<'_, f64>) -> Result<()> {
        use faer::linalg::matmul::triangular::{matmul, BlockStructure};
        check_block("block", block, self.n, self.columns_done(), self.p)?;
        let (n, c) = block.shape();
        let lo = self.mean.len();
        for j in 0..c {
            let col = block.col(j);
            let m = col.iter().sum::<f64>() / n as f64;
            self.mean.push(m);
            self.max_abs = col.iter().fold(self.max_abs, |a, v| a.max(v.abs()));
        }
        let b = centred(block, &self.mean[lo..]);
        self.ss += b
            .col_iter()
            .map(|col| col.iter().map(|v| v * v).sum::<f64>())
            .sum::<f64>();
        matmul(
            self.gram.as_mut(),
            BlockStructure::TriangularLower,
            Accum::Add,
            b.as_ref(),
            BlockStructure::Rectangular,
            b.transpose(),
            BlockStructure::Rectangular,
            1.0,
            Par::rayon(0),
        );
        Ok(())
    }

    /// The eigendecomposition of the Gram matrix and the modes kept under `options` (its
    /// `method` is ignored: this is the Gram route); the second pass fills their basis.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when not every column was added, or for `n_modes = 0` /
    /// `variance_kept` outside `(0, 1]`; [`Error::Numerical`] if the decomposition fails.
    pub fn finish(self, options: &PcaOptions) -> Result<StreamedModes> {
        if self.columns_done() != self.p {
            return Err(Error::InvalidArgument {
                name: "shapes",
                expected: format!("all {} columns before the modes", self.p),
                got: format!("{} columns", self.columns_done()),
            });
        }
        check_options(options)?;
        let (n, p) = (self.n, self.p);
        // at most this many modes are kept: only their eigenvectors are copied out (a full
        // (N, N) copy would double the memory of the largest cohorts)
        let k_max = options.n_modes.unwrap_or(n).min(n);
        // a few modes of a large cohort: the Krylov–Schur partial eigendecomposition (memory
        // O(N k) beyond the Gram matrix, instead of the dense solver's ~4 N²), else dense
        let mut gram = self.gram;
        let (sigma, mut w) = match partial_eigen(&mut gram, k_max, self.ss) {
            Some(top) => top,
            None => gram_eigen(gram, k_max)?,
        };
        let kept = select_modes(&sigma, &mut w, n, p, self.ss, self.max_abs, true, options);
        let k = kept.k;
        let w = if w.ncols() == k {
            w
        } else {
            w.subcols(0, k).to_owned()
        };
        let weights = Mat::from_fn(n, k, |i, c| w[(i, c)] / sigma[c]);
        Ok(StreamedModes {
            n,
            p,
            mean: self.mean,
            kept,
            w,
            weights,
            basis: Vec::with_capacity(p * k),
        })
    }
}

/// The `k` largest eigenpairs of the Gram matrix `g` (lower triangle) by faer's partial
/// self-adjoint eigensolver, as `(σ (n,), W (n, k))` (σ beyond `k` set to 0): `None` when the
/// dense solver is the better choice (`k > n / 8` or a small matrix) or the iteration did not
/// converge. `trace` (the total sum of squares) scales the convergence tolerance.
fn partial_eigen(g: &mut Mat<f64>, k: usize, trace: f64) -> Option<(Vec<f64>, Mat<f64>)> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::matrix_free::eigen::{
        partial_self_adjoint_eigen, partial_self_adjoint_eigen_scratch, PartialEigenParams,
    };
    let n = g.nrows();
    if n < 256 || k == 0 || 8 * k > n {
        return None;
    }
    // the solver applies the full matrix: the lower triangle mirrored in place (the dense
    // fallback reads the lower triangle, which this leaves as it is)
    for j in 0..n {
        for i in 0..j {
            g[(i, j)] = g[(j, i)];
        }
    }
    let full = &*g;
    let par = Par::rayon(0);
    let params = PartialEigenParams {
        min_dim: (2 * k).max(32).min(n),
        max_dim: (4 * k).max(64).min(n),
        // a spectrum without a gap after mode k converges slowly: give up early and let the
        // dense solver do it
        max_restarts: 64,
        ..Default::default()
    };
    let mut mem =
        MemBuffer::try_new(partial_self_adjoint_eigen_scratch(full, k, par, params)).ok()?;
    let mut rng = crate::random::Rng::new(0x5eed);
    let mut v0 = faer::Col::<f64>::from_fn(n, |_| 1.0 + 0.1 * rng.normal());
    let norm = v0.norm_l2();
    v0 /= norm;
    let mut vecs = Mat::<f64>::zeros(n, k);
    let mut vals = vec![0.0f64; k];
    let tol = f64::EPSILON * 1024.0 * trace.max(f64::MIN_POSITIVE);
    let info = partial_self_adjoint_eigen(
        vecs.as_mut(),
        &mut vals,
        full,
        v0.as_ref(),
        tol,
        par,
        MemStack::new(&mut mem),
        params,
    );
    if info.n_converged_eigen < k {
        return None;
    }
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
    let mut sigma = vec![0.0; n];
    for (c, &o) in order.iter().enumerate() {
        sigma[c] = vals[o].max(0.0).sqrt();
    }
    let w = Mat::from_fn(n, k, |i, c| vecs[(i, order[c])]);
    Some((sigma, w))
}

/// Second pass of the streamed build: the modes `U = (X − μ)ᵀ W Σ⁻¹`, block by block.
#[derive(Debug, Clone)]
pub struct StreamedModes {
    n: usize,
    p: usize,
    mean: Vec<f64>,
    kept: KeptModes,
    w: Mat<f64>,
    weights: Mat<f64>,
    /// `(p, k)` row-major, filled block by block
    basis: Vec<f64>,
}

impl StreamedModes {
    /// Number of modes kept.
    pub fn n_modes(&self) -> usize {
        self.kept.k
    }

    /// Columns whose modes are computed so far.
    pub fn columns_done(&self) -> usize {
        self.basis.len() / self.kept.k.max(1)
    }

    /// Adds the next block of columns (the same blocks as the first pass, in order).
    ///
    /// # Errors
    /// As [`GramAccumulator::add_columns`].
    pub fn add_columns(&mut self, block: MatRef<'_, f64>) -> Result<()> {
        let k = self.kept.k;
        let lo = if k == 0 { self.p } else { self.columns_done() };
        check_block("block", block, self.n, lo, self.p)?;
        let c = block.ncols();
        let b = centred(block, &self.mean[lo..lo + c]);
        let mut u = Mat::<f64>::zeros(c, k);
        faer::linalg::matmul::matmul(
            u.as_mut(),
            Accum::Replace,
            b.transpose(),
            self.weights.as_ref(),
            1.0,
            Par::rayon(0),
        );
        for i in 0..c {
            self.basis.extend((0..k).map(|j| u[(i, j)]));
        }
        Ok(())
    }

    /// The model, once every block has been added.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when not every column was added.
    pub fn finish(self) -> Result<PcaModel> {
        if self.kept.k > 0 && self.columns_done() != self.p {
            return Err(Error::InvalidArgument {
                name: "shapes",
                expected: format!("all {} columns before the model", self.p),
                got: format!("{} columns", self.columns_done()),
            });
        }
        let (n, p) = (self.n, self.p);
        Ok(self.kept.into_model(self.mean, self.basis, &self.w, n, p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pca::PcaMethod;

    fn data(n: usize, p: usize) -> Mat<f64> {
        let mut rng = crate::random::Rng::new(11);
        Mat::from_fn(n, p, |_, j| 100.0 + (j % 7) as f64 + rng.normal())
    }

    fn streamed(x: &Mat<f64>, block: usize, options: &PcaOptions) -> PcaModel {
        let (n, p) = x.shape();
        let mut acc = GramAccumulator::new(n, p).unwrap();
        for lo in (0..p).step_by(block) {
            acc.add_columns(x.subcols(lo, block.min(p - lo))).unwrap();
        }
        let mut modes = acc.finish(options).unwrap();
        for lo in (0..p).step_by(block) {
            modes.add_columns(x.subcols(lo, block.min(p - lo))).unwrap();
        }
        modes.finish().unwrap()
    }

    #[test]
    fn equals_the_in_memory_gram_build() {
        let x = data(12, 301);
        let opts = PcaOptions {
            method: PcaMethod::Gram,
            ..Default::default()
        };
        let full = PcaModel::fit(x.as_ref(), &opts).unwrap();
        for block in [1, 7, 64, 301] {
            let s = streamed(&x, block, &opts);
            assert_eq!(s.n_modes(), full.n_modes());
            let tol = 1e-9 * full.variance()[0];
            for (a, b) in s.variance().iter().zip(full.variance()) {
                assert!((a - b).abs() <= tol, "{a} vs {b}");
            }
            for (a, b) in s.mean().iter().zip(full.mean()) {
                assert!((a - b).abs() <= 1e-12 * 100.0);
            }
            let (sb, fb) = (s.basis(), full.basis());
            for c in 0..full.n_modes() - 1 {
                for i in 0..301 {
                    assert!((sb[(i, c)] - fb[(i, c)]).abs() < 1e-7, "mode {c} row {i}");
                }
            }
            assert!((s.total_variance() - full.total_variance()).abs() <= 1e-9 * tol.max(1.0));
            assert!((s.noise_variance() - full.noise_variance()).abs() <= 1e-9);
        }
    }

    #[test]
    fn few_modes_of_a_large_cohort_by_the_partial_solver_equal_the_dense_ones() {
        let x = data(400, 1200);
        let opts = PcaOptions {
            n_modes: Some(12),
            method: PcaMethod::Gram,
            ..Default::default()
        };
        let full = PcaModel::fit(x.as_ref(), &opts).unwrap();
        let s = streamed(&x, 500, &opts); // 8 k <= n: the partial eigensolver
        assert_eq!(s.n_modes(), 12);
        for (a, b) in s.variance().iter().zip(full.variance()) {
            assert!((a - b).abs() <= 1e-9 * full.variance()[0], "{a} vs {b}");
        }
        let (sb, fb) = (s.basis(), full.basis());
        for c in 0..12 {
            let d: f64 = (0..1200)
                .map(|i| (sb[(i, c)] - fb[(i, c)]).abs())
                .fold(0.0, f64::max);
            assert!(d < 1e-6, "mode {c}: {d}");
        }
        let (ss, fs) = (s.scores(), full.scores());
        for i in 0..400 {
            assert!((ss[(i, 0)] - fs[(i, 0)]).abs() < 1e-6);
        }
    }

    #[test]
    fn from_gram_equals_accumulated() {
        let x = data(8, 90);
        let mut acc = GramAccumulator::new(8, 90).unwrap();
        acc.add_columns(x.as_ref()).unwrap();
        let other =
            GramAccumulator::from_gram(acc.gram.as_ref(), acc.mean.clone(), acc.ss, acc.max_abs)
                .unwrap();
        let opts = PcaOptions::default();
        let (mut a, mut b) = (acc.finish(&opts).unwrap(), other.finish(&opts).unwrap());
        a.add_columns(x.as_ref()).unwrap();
        b.add_columns(x.as_ref()).unwrap();
        assert_eq!(a.finish().unwrap(), b.finish().unwrap());
        assert!(GramAccumulator::from_gram(x.subcols(0, 7), vec![0.0; 9], 1.0, 1.0).is_err());
    }

    #[test]
    fn options_and_errors() {
        let x = data(6, 40);
        let s = streamed(
            &x,
            16,
            &PcaOptions {
                n_modes: Some(2),
                ..Default::default()
            },
        );
        assert_eq!(s.n_modes(), 2);
        assert_eq!(s.scores().ncols(), 2);
        assert!(GramAccumulator::new(1, 10).is_err());
        assert!(GramAccumulator::new(4, 0).is_err());
        let mut acc = GramAccumulator::new(6, 40).unwrap();
        assert!(acc.add_columns(x.subrows(0, 5)).is_err()); // wrong height
        acc.add_columns(x.subcols(0, 30)).unwrap();
        assert!(acc.add_columns(x.subcols(0, 11)).is_err()); // past the end
        assert!(acc.clone().finish(&PcaOptions::default()).is_err()); // incomplete
        acc.add_columns(x.subcols(30, 10)).unwrap();
        let mut m = acc.finish(&PcaOptions::default()).unwrap();
        m.add_columns(x.subcols(0, 20)).unwrap();
        assert!(m.clone().finish().is_err());
        let mut bad = x.subcols(20, 20).to_owned();
        bad[(0, 0)] = f64::NAN;
        assert!(matches!(
            m.add_columns(bad.as_ref()),
            Err(Error::NonFinite { .. })
        ));
    }
}
