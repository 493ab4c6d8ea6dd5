//! Exact fit of the dense saddle-point system
//!
//! ```text
//! [ Φ + S  P ] [w]   [y]
//! [ Pᵀ     0 ] [a] = [0]
//! ```
//!
//! The constraint `Pᵀ w = 0` is eliminated with the Householder QR factorization
//! `P = Q [R; 0]`, `Q = I − V T Vᵀ` (compact WY form): with `w = Q₂ γ` the system becomes
//! `(Q₂ᵀ (Φ + S) Q₂) γ = Q₂ᵀ y`, whose matrix is positive definite for every kernel that is
//! conditionally positive definite of the order the polynomial degree covers (all of scipy's
//! kernels at their minimum degree). It is factored by Cholesky — half the work of LU and well
//! parallelized — and `R a = Q₁ᵀ (y − (Φ + S) w)` gives the polynomial part. When Cholesky
//! fails (a kernel used below its minimum degree), the full system is factored by
//! Bunch–Kaufman (`LBLᵀ`) instead.

use super::kernel::{RadialFn, VecFamily};
use super::{polynomial_matrix, PolynomialBasis};
use crate::error::{Error, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::solvers::Solve;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;

/// The full symmetric matrix `Φ + S`, `(n, n)`, column-major in a flat buffer.
fn kernel_matrix<K: RadialFn>(scaled: &[f64], dim: usize, smoothing: &[f64]) -> Vec<f64> {
    let n = scaled.len() / dim;
    let mut buf = vec![0.0f64; n * n];
    buf.par_chunks_mut(n).enumerate().for_each(|(j, col)| {
        squared_distances(scaled, dim, &scaled[j * dim..(j + 1) * dim], col);
        phi_in_place::<K>(col);
        col[j] += smoothing[j];
    });
    buf
}

/// `out[i] = ‖c_i − x‖²` for the rows `c_i` of `scaled (n, dim)`.
fn squared_distances(scaled: &[f64], dim: usize, x: &[f64], out: &mut [f64]) {
    for (o, c) in out.iter_mut().zip(scaled.chunks_exact(dim)) {
        let mut r2 = 0.0;
        for d in 0..dim {
            let t = c[d] - x[d];
            r2 += t * t;
        }
        *o = r2;
    }
}

/// `φ(r²)` in place. The thin-plate kernel takes the AVX-512 `ln` where the CPU has it (its
/// scalar `ln` made the fit 10× slower than the other kernels'); the square-root kernels keep
/// the correctly rounded scalar `sqrt` (their ill-conditioned systems, quintic's, amplify
/// the last-bit differences of the vector path beyond 1e-9 at the centres).
fn phi_in_place<K: RadialFn>(r2: &mut [f64]) {
    if K::FAMILY == VecFamily::ThinPlate && super::evaluate_avx512::available() {
        // SAFETY: `available()` checked the CPU, and the thin-plate family has a vector form.
        unsafe { super::evaluate_avx512::phi_in_place::<K>(r2) };
    } else {
        for x in r2 {
            *x = K::phi(*x);
        }
    }
}

/// Householder QR of `p (n, q)`: returns `(V (n, q), T (q, q) upper, R (q, q) upper)` with
/// `Q = I − V T Vᵀ` and `P = Q [R; 0]`.
fn householder_qr(p: &Mat<f64>) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let (n, q) = p.shape();
    let mut a = p.clone();
    let mut v = Mat::<f64>::zeros(n, q);
    let mut tau = vec![0.0; q];
    let mut r = Mat::<f64>::zeros(q, q);
    for k in 0..q {
        let norm: f64 = (k..n).map(|i| a[(i, k)] * a[(i, k)]).sum::<f64>().sqrt();
        let x0 = a[(k, k)];
        let alpha = if x0 >= 0.0 { -norm } else { norm };
        for i in k..n {
            v[(i, k)] = a[(i, k)];
        }
        v[(k, k)] -= alpha;
        let vv: f64 = (k..n).map(|i| v[(i, k)] * v[(i, k)]).sum();
        tau[k] = if vv > 0.0 { 2.0 / vv } else { 0.0 };
        // apply H_k to the remaining columns
        for j in k..q {
            let s: f64 = (k..n).map(|i| v[(i, k)] * a[(i, j)]).sum();
            let f = tau[k] * s;
            for i in k..n {
                a[(i, j)] -= f * v[(i, k)];
            }
        }
        for j in k..q {
            r[(k, j)] = a[(k, j)];
        }
    }
    // T (forward, columnwise), LAPACK dlarft
    let mut t = Mat::<f64>::zeros(q, q);
    for i in 0..q {
        t[(i, i)] = tau[i];
        if i > 0 {
            // z = V[:, 0..i]ᵀ v_i
            let z: Vec<f64> = (0..i)
                .map(|j| (0..n).map(|r_| v[(r_, j)] * v[(r_, i)]).sum())
                .collect();
            for row in 0..i {
                let s: f64 = (row..i).map(|c| t[(row, c)] * z[c]).sum();
                t[(row, i)] = -tau[i] * s;
            }
        }
    }
    (v, t, r)
}

fn matmul(dst: MatMut<'_, f64>, accum: Accum, a: MatRef<'_, f64>, b: MatRef<'_, f64>, alpha: f64) {
    faer::linalg::matmul::matmul(dst, accum, a, b, alpha, Par::rayon(0));
}

/// Solves the interpolation system. Returns `(w (n, k), a (q, k))` row-major.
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
    let scaled: Vec<f64> = src.iter().map(|v| v * coord_scale).collect();
    let mut buf = kernel_matrix::<K>(&scaled, dim, smoothing);
    let mut phi = MatMut::from_column_major_slice_mut(&mut buf, n, n);
    let y = Mat::from_fn(n, out_dim, |i, c| tgt[i * out_dim + c]);
    let pm = polynomial_matrix(src, dim, poly);

    let (v, t, r) = householder_qr(&pm);
    // Φ ← Qᵀ Φ Q
    if q > 0 {
        let mut w = Mat::<f64>::zeros(n, q);
        matmul(w.as_mut(), Accum::Replace, phi.rb(), v.as_ref(), 1.0);
        let mut m = Mat::<f64>::zeros(q, q);
        matmul(m.as_mut(), Accum::Replace, v.transpose(), w.as_ref(), 1.0);
        let tmt = t.transpose() * &m * &t;
        let x = &w * &t - (&v * &tmt) * faer::Scale(0.5);
        // Φ −= [V X] [X V]ᵀ
        let mut left = Mat::<f64>::zeros(n, 2 * q);
        let mut right = Mat::<f64>::zeros(n, 2 * q);
        left.subcols_mut(0, q).copy_from(&v);
        left.subcols_mut(q, q).copy_from(&x);
        right.subcols_mut(0, q).copy_from(&x);
        right.subcols_mut(q, q).copy_from(&v);
        matmul(
            phi.rb_mut(),
            Accum::Add,
            left.as_ref(),
            right.transpose(),
            -1.0,
        );
    }
    let nq = n - q;
    let par = Par::rayon(0);
    let mut mem = MemBuffer::new(
        llt::factor::cholesky_in_place_scratch::<f64>(nq, par, Default::default())
            .or(llt::solve::solve_in_place_scratch::<f64>(nq, out_dim, par)),
    );
    let stack = MemStack::new(&mut mem);
    if llt::factor::cholesky_in_place(
        phi.rb_mut().submatrix_mut(q, q, nq, nq),
        Default::default(),
        par,
        stack,
        Default::default(),
    )
    .is_err()
    {
        drop(buf);
        return solve_indefinite::<K>(&scaled, &pm, &y, smoothing);
    }
    let phi = phi.rb();
    // Solves the system for right-hand side `rhs (n, k)` (and 0 for the constraints).
    let solve = |rhs: &Mat<f64>, stack: &mut MemStack| -> (Mat<f64>, Mat<f64>) {
        let rt = if q > 0 {
            let vty = v.transpose() * rhs;
            rhs - &v * (t.transpose() * vty)
        } else {
            rhs.clone()
        };
        let mut gamma = rt.subrows(q, nq).to_owned();
        llt::solve::solve_in_place(phi.submatrix(q, q, nq, nq), gamma.as_mut(), par, stack);
        // w = Q [0; γ]
        let mut wt = Mat::<f64>::zeros(n, out_dim);
        wt.subrows_mut(q, nq).copy_from(&gamma);
        let w = if q > 0 {
            let vtw = v.transpose() * &wt;
            &wt - &v * (&t * vtw)
        } else {
            wt
        };
        // R a = (Qᵀ rhs)[0..q] − (QᵀΦQ)[0..q, q..] γ
        let mut a = Mat::<f64>::zeros(q, out_dim);
        if q > 0 {
            let b = rt.subrows(0, q) - phi.submatrix(0, q, q, nq) * &gamma;
            for c in 0..out_dim {
                for i in (0..q).rev() {
                    let mut acc = b[(i, c)];
                    for j in i + 1..q {
                        acc -= r[(i, j)] * a[(j, c)];
                    }
                    a[(i, c)] = acc / r[(i, i)];
                }
            }
        }
        (w, a)
    };
    let (mut w, mut a) = solve(&y, stack);
    // One step of iterative refinement against the original equations.
    let res = residual::<K>(&scaled, dim, smoothing, &pm, &y, &w, &a);
    let (dw, da) = solve(&res, stack);
    w += &dw;
    a += &da;
    pack(&w, &a)
}

/// `y − (Φ + S) w − P a`, with `Φ` evaluated on the fly.
fn residual<K: RadialFn>(
    scaled: &[f64],
    dim: usize,
    smoothing: &[f64],
    pm: &Mat<f64>,
    y: &Mat<f64>,
    w: &Mat<f64>,
    a: &Mat<f64>,
) -> Mat<f64> {
    let n = y.nrows();
    let k = y.ncols();
    let pa = pm * a;
    let wr: Vec<f64> = (0..n * k).map(|i| w[(i / k, i % k)]).collect();
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map_init(
            || vec![0.0; n],
            |phi, i| {
                squared_distances(scaled, dim, &scaled[i * dim..(i + 1) * dim], phi);
                phi_in_place::<K>(phi);
                let mut acc = vec![0.0; k];
                for (j, f) in phi.iter().enumerate() {
                    for c in 0..k {
                        acc[c] += f * wr[j * k + c];
                    }
                }
                (0..k)
                    .map(|c| y[(i, c)] - acc[c] - smoothing[i] * wr[i * k + c] - pa[(i, c)])
                    .collect()
            },
        )
        .collect();
    Mat::from_fn(n, k, |i, c| rows[i][c])
}

fn pack(w: &Mat<f64>, a: &Mat<f64>) -> Result<(Vec<f64>, Vec<f64>)> {
    let (n, k) = w.shape();
    let q = a.nrows();
    let wv: Vec<f64> = (0..n * k).map(|i| w[(i / k, i % k)]).collect();
    let av: Vec<f64> = (0..q * k).map(|i| a[(i / k, i % k)]).collect();
    if !wv.iter().chain(&av).all(|v| v.is_finite()) {
        return Err(Error::Numerical {
            what: "RBF fit",
            detail: "the factorization produced non-finite values (the kernel matrix is \
                     numerically singular: nearly coincident points or a too small `epsilon`?)"
                .into(),
        });
    }
    Ok((wv, av))
}

/// Fallback: the full saddle-point system by Bunch–Kaufman.
fn solve_indefinite<K: RadialFn>(
    scaled: &[f64],
    pm: &Mat<f64>,
    y: &Mat<f64>,
    smoothing: &[f64],
) -> Result<(Vec<f64>, Vec<f64>)> {
    let (n, q) = pm.shape();
    let dim = scaled.len() / n;
    let buf = kernel_matrix::<K>(scaled, dim, smoothing);
    let phi = MatRef::from_column_major_slice(&buf, n, n);
    let size = n + q;
    let mut a = Mat::<f64>::zeros(size, size);
    a.submatrix_mut(0, 0, n, n).copy_from(phi);
    a.submatrix_mut(0, n, n, q).copy_from(pm);
    a.submatrix_mut(n, 0, q, n).copy_from(pm.transpose());
    let lblt = a.lblt(Side::Lower);
    let mut rhs = Mat::<f64>::zeros(size, y.ncols());
    rhs.subrows_mut(0, n).copy_from(y);
    lblt.solve_in_place(rhs.as_mut());
    pack(&rhs.subrows(0, n).to_owned(), &rhs.subrows(n, q).to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn householder_qr_reconstructs_p() {
        let p = Mat::from_fn(7, 3, |i, j| {
            ((i * 5 + j * 3) as f64 * 0.37).sin() + j as f64
        });
        let (v, t, r) = householder_qr(&p);
        let q = Mat::<f64>::identity(7, 7) - &v * &t * v.transpose();
        // orthogonal
        let qtq = q.transpose() * &q;
        assert!((qtq - Mat::<f64>::identity(7, 7)).norm_max() < 1e-12);
        // P = Q [R; 0]
        let mut r_full = Mat::<f64>::zeros(7, 3);
        r_full.subrows_mut(0, 3).copy_from(&r);
        assert!((q * r_full - &p).norm_max() < 1e-12);
    }
}
