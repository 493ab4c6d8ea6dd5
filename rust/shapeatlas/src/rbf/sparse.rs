//! Exact fit with a compactly supported kernel: `Φ + S` is sparse and positive definite, so it
//! is factored by sparse Cholesky (faer, AMD ordering) and the polynomial block is eliminated
//! through its Schur complement: `a = (Pᵀ Φ⁻¹ P)⁻¹ Pᵀ Φ⁻¹ y`, `w = Φ⁻¹ (y − P a)`. Memory is
//! proportional to the nonzeros of `Φ` and of its factor.

use super::kernel::{RadialFn, Wendland};
use super::{polynomial_matrix, PolynomialBasis};
use crate::error::{Error, Result};
use crate::spatial::UniformGrid;
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use rayon::prelude::*;

/// Lower-triangular entries `(i ≥ j)` of the Wendland kernel matrix of `scaled (n, dim)`
/// (support radius 1), plus `smoothing` on the diagonal, as a sparse matrix.
pub(crate) fn kernel_matrix_lower(
    scaled: &[f64],
    dim: usize,
    smoothing: &[f64],
) -> Result<SparseColMat<usize, f64>> {
    let n = scaled.len() / dim;
    let grid = UniformGrid::new(scaled, dim, 1.0);
    let per_col: Vec<Vec<Triplet<usize, usize, f64>>> = (0..n)
        .into_par_iter()
        .map(|j| {
            let cj = &scaled[j * dim..(j + 1) * dim];
            let mut v = Vec::new();
            grid.for_each_candidate(cj, |i| {
                if i < j {
                    return;
                }
                let ci = &scaled[i * dim..(i + 1) * dim];
                let mut r2 = 0.0;
                for d in 0..dim {
                    let t = ci[d] - cj[d];
                    r2 += t * t;
                }
                if r2 < 1.0 {
                    let mut val = Wendland::phi(r2);
                    if i == j {
                        val += smoothing[j];
                    }
                    v.push(Triplet::new(i, j, val));
                }
            });
            v
        })
        .collect();
    let triplets: Vec<Triplet<usize, usize, f64>> = per_col.into_iter().flatten().collect();
    SparseColMat::try_new_from_triplets(n, n, &triplets).map_err(|e| Error::Numerical {
        what: "sparse kernel matrix",
        detail: format!("{e:?}"),
    })
}

/// Solves the interpolation system of the Wendland kernel. Returns `(w (n, k), a (q, k))`.
pub(crate) fn solve_compact(
    src: &[f64],
    tgt: &[f64],
    dim: usize,
    out_dim: usize,
    coord_scale: f64,
    smoothing: &[f64],
    poly: &PolynomialBasis,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let n = src.len() / dim;
    let q = poly.len();
    let scaled: Vec<f64> = src.iter().map(|v| v * coord_scale).collect();
    let k = kernel_matrix_lower(&scaled, dim, smoothing)?;
    let llt = k
        .sp_cholesky(Side::Lower)
        .map_err(|e| Error::SingularSystem {
            rank: 0,
            expected: n,
            reason: format!(
                "the sparse Wendland kernel matrix is not numerically positive definite ({e:?}); \
             nearly coincident centres?"
            ),
        })?;
    // Right-hand sides: [y | P]
    let pm = polynomial_matrix(src, dim, poly);
    let mut rhs = Mat::<f64>::zeros(n, out_dim + q);
    for i in 0..n {
        for c in 0..out_dim {
            rhs[(i, c)] = tgt[i * out_dim + c];
        }
        for t in 0..q {
            rhs[(i, out_dim + t)] = pm[(i, t)];
        }
    }
    llt.solve_in_place(rhs.as_mut());
    // rhs = [Φ⁻¹y | Φ⁻¹P]
    let mut a = Mat::<f64>::zeros(q, out_dim);
    if q > 0 {
        let kinv_p = rhs.subcols(out_dim, q);
        let kinv_y = rhs.subcols(0, out_dim);
        let s = pm.transpose() * kinv_p; // q × q, SPD
        let b = pm.transpose() * kinv_y; // q × k
        let lu = s.partial_piv_lu();
        a = lu.solve(&b);
    }
    let mut w = vec![0.0; n * out_dim];
    for i in 0..n {
        for c in 0..out_dim {
            let mut v = rhs[(i, c)];
            for t in 0..q {
                v -= rhs[(i, out_dim + t)] * a[(t, c)];
            }
            w[i * out_dim + c] = v;
        }
    }
    let mut pc = vec![0.0; q * out_dim];
    for t in 0..q {
        for c in 0..out_dim {
            pc[t * out_dim + c] = a[(t, c)];
        }
    }
    if !w.iter().chain(&pc).all(|v| v.is_finite()) {
        return Err(Error::Numerical {
            what: "Wendland RBF fit",
            detail: "non-finite solution".into(),
        });
    }
    Ok((w, pc))
}
