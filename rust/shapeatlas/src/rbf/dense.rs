//! Exact fit: the dense symmetric saddle-point system, factored by Bunch–Kaufman (`LBLᵀ`).

use super::kernel::RadialFn;
use super::{polynomial_matrix, PolynomialBasis};
use crate::error::{Error, Result};
use faer::{Mat, MatRef, Side};
use rayon::prelude::*;

/// Solves `[Φ + S, P; Pᵀ, 0] [w; a] = [y; 0]`. Returns `(w (n, k), a (q, k))` row-major.
pub(crate) fn solve_exact<K: RadialFn>(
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
    let size = n + q;
    let scaled: Vec<f64> = src.iter().map(|v| v * coord_scale).collect();
    // column-major, lower triangle only
    let mut a = vec![0.0f64; size * size];
    let pm = polynomial_matrix(src, dim, poly);
    a.par_chunks_mut(size).enumerate().for_each(|(j, col)| {
        if j < n {
            let cj = &scaled[j * dim..(j + 1) * dim];
            for i in j..n {
                let ci = &scaled[i * dim..(i + 1) * dim];
                let mut r2 = 0.0;
                for d in 0..dim {
                    let t = ci[d] - cj[d];
                    r2 += t * t;
                }
                col[i] = K::phi(r2);
            }
            col[j] += smoothing[j];
            for t in 0..q {
                col[n + t] = pm[(j, t)];
            }
        }
    });
    let mat = MatRef::from_column_major_slice(&a, size, size);
    let lblt = mat.lblt(Side::Lower);
    let mut rhs = Mat::<f64>::zeros(size, out_dim);
    for i in 0..n {
        for k in 0..out_dim {
            rhs[(i, k)] = tgt[i * out_dim + k];
        }
    }
    use faer::linalg::solvers::Solve;
    lblt.solve_in_place(rhs.as_mut());
    let mut w = vec![0.0; n * out_dim];
    let mut c = vec![0.0; q * out_dim];
    for k in 0..out_dim {
        for i in 0..n {
            w[i * out_dim + k] = rhs[(i, k)];
        }
        for t in 0..q {
            c[t * out_dim + k] = rhs[(n + t, k)];
        }
    }
    if !w.iter().chain(&c).all(|v| v.is_finite()) {
        return Err(Error::Numerical {
            what: "RBF fit",
            detail: "the factorization produced non-finite values (the kernel matrix is \
                     numerically singular: nearly coincident points or a too small `epsilon`?)"
                .into(),
        });
    }
    // Residual check on the full (symmetric) system, using the lower triangle.
    let mut res_max = 0.0f64;
    let mut y_max = 0.0f64;
    let res: Vec<(f64, f64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut rmax = 0.0f64;
            let mut ymax = 0.0f64;
            for k in 0..out_dim {
                let mut s = 0.0;
                for j in 0..n {
                    let v = if i >= j {
                        a[j * size + i]
                    } else {
                        a[i * size + j]
                    };
                    s += v * w[j * out_dim + k];
                }
                for t in 0..q {
                    s += pm[(i, t)] * c[t * out_dim + k];
                }
                let y = tgt[i * out_dim + k];
                rmax = rmax.max((s - y).abs());
                ymax = ymax.max(y.abs());
            }
            (rmax, ymax)
        })
        .collect();
    for (r, y) in res {
        res_max = res_max.max(r);
        y_max = y_max.max(y);
    }
    if res_max > 1e-6 * y_max.max(1e-300) * (n as f64).sqrt().max(1.0) {
        return Err(Error::Numerical {
            what: "RBF fit",
            detail: format!(
                "the solution does not satisfy the system (relative residual {:.1e}): the \
                 kernel matrix is numerically singular (nearly coincident points, or a shape \
                 parameter `epsilon` that makes the kernel too flat)",
                res_max / y_max.max(1e-300)
            ),
        });
    }
    Ok((w, c))
}
