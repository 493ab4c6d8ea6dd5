//! Least-squares fit on a subset of centres (a "random sample of the basis
//! functions"): minimize `‖Φ_xc w + P_x a − y‖² + λ wᵀ Φ_cc w` subject to `P_cᵀ w = 0`, from the
//! normal equations accumulated over chunks of rows, so memory stays bounded.

use super::kernel::{dispatch_kernel, RadialFn};
use super::{find_duplicate_rows, polynomial_matrix, Kernel, PolynomialBasis};
use crate::error::{Error, Result};
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

const DEFAULT_BUDGET_BYTES: usize = 256 << 20;

fn fill_design<K: RadialFn>(
    rows: &[f64],
    centres: &[f64],
    dim: usize,
    out: &mut [f64], // column-major (r, m + q); the first m columns are filled
) {
    let r = rows.len() / dim;
    let m = centres.len() / dim;
    out.par_chunks_mut(r).enumerate().for_each(|(j, col)| {
        if j < m {
            let cj = &centres[j * dim..(j + 1) * dim];
            for i in 0..r {
                let xi = &rows[i * dim..(i + 1) * dim];
                let mut r2 = 0.0;
                for d in 0..dim {
                    let t = xi[d] - cj[d];
                    r2 += t * t;
                }
                col[i] = K::phi(r2);
            }
        }
    });
}

fn design_block<K: RadialFn>(
    scaled_rows: &[f64],
    raw_rows: &[f64],
    centres: &[f64],
    dim: usize,
    poly: &PolynomialBasis,
) -> Mat<f64> {
    let r = scaled_rows.len() / dim;
    let m = centres.len() / dim;
    let q = poly.len();
    let mut buf = vec![0.0; r * (m + q)];
    fill_design::<K>(scaled_rows, centres, dim, &mut buf);
    let pm = polynomial_matrix(raw_rows, dim, poly);
    for t in 0..q {
        for i in 0..r {
            buf[(m + t) * r + i] = pm[(i, t)];
        }
    }
    MatRef::from_column_major_slice(&buf, r, m + q).to_owned()
}

#[allow(clippy::too_many_arguments)]
fn accumulate<K: RadialFn>(
    src: &[f64],
    scaled: &[f64],
    tgt: &[f64],
    dim: usize,
    out_dim: usize,
    centres_scaled: &[f64],
    poly: &PolynomialBasis,
    chunk_rows: usize,
) -> (Mat<f64>, Mat<f64>) {
    let n = src.len() / dim;
    let m = centres_scaled.len() / dim;
    let q = poly.len();
    let mut g = Mat::<f64>::zeros(m + q, m + q);
    let mut h = Mat::<f64>::zeros(m + q, out_dim);
    let mut start = 0;
    while start < n {
        let end = (start + chunk_rows).min(n);
        let b = design_block::<K>(
            &scaled[start * dim..end * dim],
            &src[start * dim..end * dim],
            centres_scaled,
            dim,
            poly,
        );
        let y = Mat::from_fn(end - start, out_dim, |i, c| tgt[(start + i) * out_dim + c]);
        faer::linalg::matmul::matmul(
            g.as_mut(),
            Accum::Add,
            b.transpose(),
            b.as_ref(),
            1.0,
            Par::rayon(0),
        );
        faer::linalg::matmul::matmul(
            h.as_mut(),
            Accum::Add,
            b.transpose(),
            y.as_ref(),
            1.0,
            Par::rayon(0),
        );
        start = end;
    }
    (g, h)
}

fn kernel_square<K: RadialFn>(centres_scaled: &[f64], dim: usize) -> Mat<f64> {
    let m = centres_scaled.len() / dim;
    Mat::from_fn(m, m, |i, j| {
        let mut r2 = 0.0;
        for d in 0..dim {
            let t = centres_scaled[i * dim + d] - centres_scaled[j * dim + d];
            r2 += t * t;
        }
        K::phi(r2)
    })
}

/// Fits weights at the centres `idx` to all points. Returns `(w (m, k), a (q, k), centres (m, D))`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_subset(
    kernel: Kernel,
    src: &[f64],
    tgt: &[f64],
    dim: usize,
    out_dim: usize,
    coord_scale: f64,
    smoothing: f64,
    poly: &PolynomialBasis,
    idx: &[usize],
    degree: i32,
    chunk_rows: usize,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let n = src.len() / dim;
    let m = idx.len();
    let q = poly.len();
    if m == 0 {
        return Err(Error::InvalidArgument {
            name: "centers",
            expected: "at least one centre".into(),
            got: "none".into(),
        });
    }
    if let Some(&bad) = idx.iter().find(|&&i| i >= n) {
        return Err(Error::InvalidArgument {
            name: "centers",
            expected: format!("indices into `source` in [0, {n})"),
            got: bad.to_string(),
        });
    }
    let centres: Vec<f64> = idx
        .iter()
        .flat_map(|&i| src[i * dim..(i + 1) * dim].iter().copied())
        .collect();
    if let Some((a, b, n_dup)) = find_duplicate_rows(&centres, dim, |_, _| false) {
        return Err(Error::DuplicatePoints {
            name: "centers",
            first: a,
            second: b,
            rank: m + q - n_dup,
            expected: m + q,
        });
    }
    if m < q {
        return Err(Error::TooFew {
            name: "centers",
            min: q,
            what: "centres (one per monomial of the polynomial part)",
            got: m,
        });
    }
    super::check_polynomial_rank(&centres, dim, poly, m, degree)?;
    let scaled: Vec<f64> = src.iter().map(|v| v * coord_scale).collect();
    let centres_scaled: Vec<f64> = centres.iter().map(|v| v * coord_scale).collect();
    let chunk = if chunk_rows > 0 {
        chunk_rows
    } else {
        (DEFAULT_BUDGET_BYTES / (8 * (m + q).max(1))).max(1)
    };
    let (g, h) = dispatch_kernel!(
        kernel,
        accumulate::<_>(
            src,
            &scaled,
            tgt,
            dim,
            out_dim,
            &centres_scaled,
            poly,
            chunk
        )
    );
    // KKT system [[G + λ[Φcc 0; 0 0], Cᵀ], [C, 0]] with C = [P_cᵀ 0].
    let size = m + q + q;
    let mut kkt = Mat::<f64>::zeros(size, size);
    kkt.submatrix_mut(0, 0, m + q, m + q).copy_from(&g);
    if smoothing > 0.0 {
        let kc = dispatch_kernel!(kernel, kernel_square::<_>(&centres_scaled, dim));
        for i in 0..m {
            for j in 0..m {
                kkt[(i, j)] += smoothing * kc[(i, j)];
            }
        }
    }
    let pc = polynomial_matrix(&centres, dim, poly);
    for i in 0..m {
        for t in 0..q {
            kkt[(m + q + t, i)] = pc[(i, t)];
            kkt[(i, m + q + t)] = pc[(i, t)];
        }
    }
    let mut rhs = Mat::<f64>::zeros(size, out_dim);
    rhs.submatrix_mut(0, 0, m + q, out_dim).copy_from(&h);
    let lblt = kkt.lblt(Side::Lower);
    lblt.solve_in_place(rhs.as_mut());
    let mut w = vec![0.0; m * out_dim];
    let mut a = vec![0.0; q * out_dim];
    for c in 0..out_dim {
        for i in 0..m {
            w[i * out_dim + c] = rhs[(i, c)];
        }
        for t in 0..q {
            a[t * out_dim + c] = rhs[(m + t, c)];
        }
    }
    if !w.iter().chain(&a).all(|v| v.is_finite()) {
        return Err(Error::Numerical {
            what: "least-squares RBF fit",
            detail: "non-finite solution (too few source points around some centres?)".into(),
        });
    }
    Ok((w, a, centres))
}
