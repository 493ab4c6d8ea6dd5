//! AVX-512 evaluation of the square-root kernels (`linear`, `cubic`, `quintic`,
//! `multiquadric`, `inverse_multiquadric`): `√r²` from the `vrsqrt14pd` estimate refined by two
//! Newton steps (relative error ~1e-16, as `vsqrtpd`), two points per pass over the centres.
//! `vsqrtpd` throughput is what bounds the portable loop; this path is about 1.7× faster.

use super::evaluate::L;
use super::kernel::{RadialFn, SqrtFamily};
use std::arch::x86_64::*;
use std::sync::OnceLock;

const _: () = assert!(L == 8, "one block row is one 512-bit register");

/// Whether the CPU has AVX-512F and FMA (and `SHAPEATLAS_NO_AVX512` is not set).
pub(crate) fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("fma")
            && std::env::var_os("SHAPEATLAS_NO_AVX512").is_none()
    })
}

/// `φ(r)` for 8 squared distances of a square-root kernel.
#[inline]
#[target_feature(enable = "avx512f,fma")]
fn phi8<K: RadialFn>(r2: __m512d) -> __m512d {
    let zero = _mm512_setzero_pd();
    let arg = match K::FAMILY {
        SqrtFamily::Multiquadric | SqrtFamily::InverseMultiquadric => {
            _mm512_add_pd(r2, _mm512_set1_pd(1.0))
        }
        _ => r2,
    };
    // y ≈ 1/√arg to 14 bits, then y ← y (3/2 − arg/2 · y²) twice
    let mut y = _mm512_rsqrt14_pd(arg);
    let half_arg = _mm512_mul_pd(arg, _mm512_set1_pd(0.5));
    let three_halves = _mm512_set1_pd(1.5);
    y = _mm512_mul_pd(
        y,
        _mm512_fnmadd_pd(half_arg, _mm512_mul_pd(y, y), three_halves),
    );
    y = _mm512_mul_pd(
        y,
        _mm512_fnmadd_pd(half_arg, _mm512_mul_pd(y, y), three_halves),
    );
    // √arg = arg · y, and 0 where arg = 0 (the estimate is infinite there)
    let r = _mm512_maskz_mul_pd(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(arg, zero), arg, y);
    match K::FAMILY {
        SqrtFamily::Linear | SqrtFamily::Multiquadric => _mm512_sub_pd(zero, r),
        SqrtFamily::Cubic => _mm512_mul_pd(r2, r),
        SqrtFamily::Quintic => _mm512_sub_pd(zero, _mm512_mul_pd(_mm512_mul_pd(r2, r2), r)),
        SqrtFamily::InverseMultiquadric => y,
        // not instantiated for other kernels (see `available` callers)
        SqrtFamily::None => r,
    }
}

/// Adds the kernel sums of the points `xs (m, DI)` to `out (m, DO)`, both row-major.
///
/// # Safety
/// The CPU must support AVX-512F and FMA, and `K::FAMILY` must not be `SqrtFamily::None`.
#[target_feature(enable = "avx512f,fma")]
pub(crate) unsafe fn chunk<K: RadialFn, const DI: usize, const DO: usize>(
    blocks: &[[f64; L]],
    scale: f64,
    xs: &[f64],
    out: &mut [f64],
) {
    let mut xi = xs.chunks_exact(2 * DI);
    let mut oi = out.chunks_exact_mut(2 * DO);
    for (x, o) in (&mut xi).zip(&mut oi) {
        pass::<K, DI, DO, 2>(blocks, scale, x, o);
    }
    let (x, o) = (xi.remainder(), oi.into_remainder());
    if x.len() == DI {
        pass::<K, DI, DO, 1>(blocks, scale, x, o);
    }
}

#[inline]
#[target_feature(enable = "avx512f,fma")]
fn pass<K: RadialFn, const DI: usize, const DO: usize, const NP: usize>(
    blocks: &[[f64; L]],
    scale: f64,
    x: &[f64],
    o: &mut [f64],
) {
    let zero = _mm512_setzero_pd();
    let mut p = [[zero; DI]; NP];
    for k in 0..NP {
        for d in 0..DI {
            p[k][d] = _mm512_set1_pd(x[k * DI + d] * scale);
        }
    }
    let mut acc = [[zero; DO]; NP];
    for b in blocks.chunks_exact(DI + DO) {
        // SAFETY: every row of a block is L = 8 contiguous f64.
        let c: [__m512d; DI] = std::array::from_fn(|d| unsafe { _mm512_loadu_pd(b[d].as_ptr()) });
        let w: [__m512d; DO] =
            std::array::from_fn(|q| unsafe { _mm512_loadu_pd(b[DI + q].as_ptr()) });
        for k in 0..NP {
            let mut r2 = zero;
            for d in 0..DI {
                let t = _mm512_sub_pd(p[k][d], c[d]);
                r2 = _mm512_fmadd_pd(t, t, r2);
            }
            let phi = phi8::<K>(r2);
            for q in 0..DO {
                acc[k][q] = _mm512_fmadd_pd(phi, w[q], acc[k][q]);
            }
        }
    }
    for k in 0..NP {
        for q in 0..DO {
            o[k * DO + q] += _mm512_reduce_add_pd(acc[k][q]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::evaluate::{chunk_fixed, BlockedCentres};
    use super::super::kernel::{Cubic, InverseMultiquadric, Linear, Multiquadric, Quintic};
    use super::*;
    use crate::random::Rng;

    fn compare<K: RadialFn, const DI: usize, const DO: usize>() {
        if !available() {
            return;
        }
        let mut rng = Rng::new(DI as u64 * 10 + DO as u64);
        let m = 37; // not a multiple of 8: padding lanes are exercised
        let centres: Vec<f64> = (0..m * DI).map(|_| rng.uniform() * 4.0 - 2.0).collect();
        let weights: Vec<f64> = (0..m * DO).map(|_| rng.normal()).collect();
        let c = BlockedCentres::new(&centres, &weights, DI, DO);
        let n = 11; // odd: the one-point pass is exercised
        let mut xs: Vec<f64> = (0..n * DI).map(|_| rng.uniform() * 5.0 - 2.5).collect();
        xs[..DI].copy_from_slice(&centres[..DI]); // r = 0 exactly
        let mut a = vec![0.0; n * DO];
        let mut b = vec![0.0; n * DO];
        chunk_fixed::<K, DI, DO, false>(&c.data, 0.7, &xs, &mut a);
        // SAFETY: `available()` checked the CPU.
        unsafe { chunk::<K, DI, DO>(&c.data, 0.7, &xs, &mut b) };
        let scale = a.iter().map(|v| v.abs()).fold(1.0, f64::max);
        for (u, v) in a.iter().zip(&b) {
            assert!((u - v).abs() <= 1e-13 * scale, "{u} vs {v}");
        }
    }

    #[test]
    fn agrees_with_the_portable_loop() {
        compare::<Linear, 3, 3>();
        compare::<Linear, 2, 2>();
        compare::<Linear, 1, 1>();
        compare::<Cubic, 3, 1>();
        compare::<Quintic, 2, 1>();
        compare::<Multiquadric, 3, 3>();
        compare::<InverseMultiquadric, 2, 2>();
    }
}
