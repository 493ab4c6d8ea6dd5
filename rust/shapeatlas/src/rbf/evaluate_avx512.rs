//! AVX-512 evaluation of the square-root kernels (`linear`, `cubic`, `quintic`,
//! `multiquadric`, `inverse_multiquadric`) and of `thin_plate_spline`, two points per pass over
//! the centres.
//!
//! Square-root kernels: `√r²` from the `vrsqrt14pd` estimate refined by two Newton steps
//! (relative error ~1e-16, as `vsqrtpd`). `vsqrtpd` throughput is what bounds the portable loop;
//! this path is about 1.7× faster.
//!
//! `thin_plate_spline`: `½ r² ln r²` (`0` at `r = 0`, as `Tps::phi`) with a vectorized natural
//! log ([`half_ln8`]: `vgetmantpd`/`vgetexppd` reduction, a 16-entry table read by `vpermt2pd`,
//! a degree-10 polynomial, no division; within 1 ulp of libm's `ln` over all positive doubles,
//! subnormals included) instead of a libm call per pair: about 7× faster than the portable loop,
//! 1.4–1.5× the time of `linear`.

use super::evaluate::L;
use super::kernel::{RadialFn, VecFamily};
use std::arch::x86_64::*;

const _: () = assert!(L == 8, "one block row is one 512-bit register");

/// Whether the CPU has AVX-512F and FMA (and `SHAPEATLAS_NO_AVX512` is not set).
pub(crate) fn available() -> bool {
    crate::simd::avx512_available()
}

/// `1/(2c)` for the 16 table points `c` of [`half_ln8`]: `c = 1` for the two intervals that
/// touch 1, else a double `1/c` next to 1/(the interval's centre) chosen so that `½ ln c` rounds
/// to within 0.11 ulp (the tables and [`Q`] were computed with mpmath at 50 digits).
const INVC_HALF: [f64; 16] = [
    0.5,
    0.4571428571428572,
    0.43243243243243257,
    0.41025641025530013,
    0.3902439024390245,
    0.37209302325692384,
    0.3555555555555557,
    0.3404255319148935,
    0.6530612244897951,
    0.6274509803921572,
    0.6037735849056614,
    0.5818181818159626,
    0.5614035087741501,
    0.5423728813537135,
    0.5245901639322066,
    0.5,
];

/// `½ (ln 2 − ln(2·INVC_HALF))` for the intervals below 1 (`i ≥ 8`, the `ln 2` being the
/// double `LN_2`, so that it cancels `e·½LN_2` exactly), `−½ ln(2·INVC_HALF)` above.
const LOGC_HALF: [f64; 16] = [
    0.0,
    0.04480607934484352,
    0.07259100492224879,
    0.09891287166631291,
    0.12391808195229047,
    0.14773210644542653,
    0.17046329348529643,
    0.1922058494551662,
    0.21304219765545065,
    0.23304486496229934,
    0.2522780053761968,
    0.27079864121827935,
    0.28865768251543433,
    0.3059007705550418,
    0.32256898068890794,
    0.5 * std::f64::consts::LN_2,
];

/// `Q(u) ≈ (½ ln(1 + 2u) − u)/u²` on `2u ∈ [−1/32, 1/16]` (Chebyshev fit, lowest degree first):
/// `u + u² Q(u)` has a relative error < 0.1 ulp there.
const Q: [f64; 9] = [
    -0.9999999999999999,
    1.3333333333336137,
    -2.0000000000075056,
    3.1999999924818305,
    -5.333333077371644,
    9.142906674649993,
    -16.002362079052357,
    28.369560750187045,
    -45.27490633339342,
];

/// `½ ln x` for 8 positive doubles, normal or subnormal (the lanes where `x ≤ 0` or `x` is not
/// finite hold garbage, which the caller masks). Within 1 ulp of libm (see the tests).
///
/// `x = 2ᵉ M` with `M ∈ [1, 2)` (`vgetexppd`), and `m = M` or `M/2`, in `[0.75, 1.5)`
/// (`vgetmantpd`; both normalize subnormals). The top 4 bits of `m`'s mantissa pick one of 16
/// intervals (width 1/16 above 1, 1/32 below) and its table point `c` (two `vpermt2pd`
/// lookups), so that `r = m/c − 1 ∈ [−1/32, 1/16]` and
/// `½ ln x = e·½ln2 + (½ ln c + [m < 1]·½ln2) + ½ ln(1 + r)`, the bracket read from the table.
/// With `u = r/2` (one FMA, exact where `c = 1`), `½ ln(1 + r) = u + u² Q(u)`. `c = 1` on both
/// sides of 1, and just below 1 (`e = −1`) the table's `½ln2` cancels `e·½ln2` exactly, so
/// there is no cancellation error near `x = 1`. No division (fdlibm's `s = f/(2 + f)` scheme
/// was 1.3× slower here).
#[inline]
#[target_feature(enable = "avx512f,fma")]
fn half_ln8(x: __m512d) -> __m512d {
    // SAFETY: the tables are 16 contiguous f64.
    let (ic0, ic1, lc0, lc1) = unsafe {
        (
            _mm512_loadu_pd(INVC_HALF.as_ptr()),
            _mm512_loadu_pd(INVC_HALF[8..].as_ptr()),
            _mm512_loadu_pd(LOGC_HALF.as_ptr()),
            _mm512_loadu_pd(LOGC_HALF[8..].as_ptr()),
        )
    };
    let m = _mm512_getmant_pd::<_MM_MANT_NORM_P75_1P5, _MM_MANT_SIGN_ZERO>(x);
    let e = _mm512_getexp_pd(x);
    // vpermt2pd reads the low 4 bits of each index: the top 4 bits of m's mantissa
    let i = _mm512_srli_epi64::<48>(_mm512_castpd_si512(m));
    let invc_half = _mm512_permutex2var_pd(ic0, i, ic1);
    let logc_half = _mm512_permutex2var_pd(lc0, i, lc1);
    let u = _mm512_fmsub_pd(m, invc_half, _mm512_set1_pd(0.5));
    let mut q = _mm512_set1_pd(Q[8]);
    for &c in Q[..8].iter().rev() {
        q = _mm512_fmadd_pd(q, u, _mm512_set1_pd(c));
    }
    let log1p_half = _mm512_fmadd_pd(_mm512_mul_pd(u, u), q, u);
    let scale_half = _mm512_fmadd_pd(e, _mm512_set1_pd(0.5 * std::f64::consts::LN_2), logc_half);
    _mm512_add_pd(scale_half, log1p_half)
}

/// `φ(r)` for 8 squared distances of a kernel with a vectorized form.
#[inline]
#[target_feature(enable = "avx512f,fma")]
fn phi8<K: RadialFn>(r2: __m512d) -> __m512d {
    let zero = _mm512_setzero_pd();
    if K::FAMILY == VecFamily::ThinPlate {
        // ½ r² ln r², and exactly 0 where r² = 0 (as `Tps::phi`)
        let positive = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(r2, zero);
        return _mm512_maskz_mul_pd(positive, r2, half_ln8(r2));
    }
    let arg = match K::FAMILY {
        VecFamily::Multiquadric | VecFamily::InverseMultiquadric => {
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
        VecFamily::Linear | VecFamily::Multiquadric => _mm512_sub_pd(zero, r),
        VecFamily::Cubic => _mm512_mul_pd(r2, r),
        VecFamily::Quintic => _mm512_sub_pd(zero, _mm512_mul_pd(_mm512_mul_pd(r2, r2), r)),
        VecFamily::InverseMultiquadric => y,
        // handled above / not instantiated for other kernels (see `available` callers)
        VecFamily::ThinPlate | VecFamily::None => r,
    }
}

/// `φ(r²)` in place for every value of `r2`, 8 lanes at a time (the kernel matrix of a
/// fit, the residual of its refinement).
///
/// # Safety
/// The CPU must support AVX-512F and FMA, and `K::FAMILY` must not be `VecFamily::None`.
#[target_feature(enable = "avx512f,fma")]
pub(crate) unsafe fn phi_in_place<K: RadialFn>(r2: &mut [f64]) {
    let mut it = r2.chunks_exact_mut(8);
    for c in &mut it {
        // SAFETY: `c` holds 8 contiguous f64.
        let v = unsafe { _mm512_loadu_pd(c.as_ptr()) };
        let p = phi8::<K>(v);
        // SAFETY: as above.
        unsafe { _mm512_storeu_pd(c.as_mut_ptr(), p) };
    }
    for x in it.into_remainder() {
        *x = K::phi(*x);
    }
}

/// Adds the kernel sums of the points `xs (m, DI)` to `out (m, DO)`, both row-major.
///
/// # Safety
/// The CPU must support AVX-512F and FMA, and `K::FAMILY` must not be `VecFamily::None`.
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
    use super::super::kernel::{
        Cubic, InverseMultiquadric, Linear, Multiquadric, Quintic, RadialFn, Tps,
    };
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
        compare::<Tps, 3, 3>();
        compare::<Tps, 2, 2>();
        compare::<Tps, 1, 1>();
        compare::<Tps, 3, 1>();
    }

    /// `f` applied to `xs` 8 lanes at a time (the tail padded with 1).
    fn lanes(xs: &[f64], f: impl Fn(__m512d) -> __m512d) -> Vec<f64> {
        let mut out = Vec::with_capacity(xs.len());
        for c in xs.chunks(L) {
            let mut v = [1.0; L];
            v[..c.len()].copy_from_slice(c);
            let mut r = [0.0; L];
            // SAFETY: 8 contiguous f64 each.
            unsafe { _mm512_storeu_pd(r.as_mut_ptr(), f(_mm512_loadu_pd(v.as_ptr()))) };
            out.extend_from_slice(&r[..c.len()]);
        }
        out
    }

    /// `ln x` from the vectorized `½ ln x`.
    fn ln8(xs: &[f64]) -> Vec<f64> {
        // SAFETY (of the closure's call): the callers checked `available()`.
        lanes(xs, |v| unsafe {
            let h = half_ln8(v);
            _mm512_add_pd(h, h)
        })
    }

    /// The largest `|y − ln x| / |ln x|` over `xs`, and the largest `|y − ln x|` in ulps of
    /// `ln x`; `y` must be exactly 0 where `x = 1`.
    fn max_err(xs: &[f64]) -> (f64, f64) {
        let (mut rel, mut ulps) = (0.0f64, 0.0f64);
        for (&x, &y) in xs.iter().zip(&ln8(xs)) {
            let want = x.ln();
            if want == 0.0 {
                assert_eq!(y, 0.0, "ln({x:e})");
            } else {
                let ulp = f64::from_bits(want.abs().to_bits() + 1) - want.abs();
                rel = rel.max((y - want).abs() / want.abs());
                ulps = ulps.max((y - want).abs() / ulp);
            }
        }
        (rel, ulps)
    }

    #[test]
    fn vectorized_ln_matches_libm() {
        if !available() {
            return;
        }
        // bound on the relative error vs libm's `f64::ln` (itself < 1 ulp), everywhere, near
        // x = 1 included (no cancellation there, see `half_ln8`): 2e-15 ≈ 9 ulp, the measured
        // maximum being 1 ulp
        const TOL: f64 = 2e-15;
        let mut rng = Rng::new(7);
        // log-uniform over the normal range and beyond: 2^-1074 (subnormals) .. f64::MAX
        let decades: Vec<f64> = (0..200_000)
            .map(|_| {
                let d = (rng.uniform() * 2.0 - 1.0) * 300.0;
                10f64.powf(d) * (1.0 + rng.uniform() * 1e-3)
            })
            .collect();
        let subnormal: Vec<f64> = (0..20_000)
            .map(|_| f64::MIN_POSITIVE * rng.uniform().powi(40))
            .chain([
                f64::from_bits(1),
                f64::from_bits(2),
                f64::MIN_POSITIVE * 0.5,
            ])
            .chain([f64::MIN_POSITIVE, f64::MAX, 1e300, 1e-300])
            .collect();
        let mut near_one = vec![1.0];
        for d in [1e-15, 1e-12, 1e-9, 1e-6, 1e-3] {
            for k in 1..=1000 {
                let t = d * k as f64 / 1000.0;
                near_one.extend([1.0 + t, 1.0 - t]);
            }
        }
        for k in 1..=64u64 {
            near_one.extend([
                f64::from_bits(1.0f64.to_bits() + k),
                f64::from_bits(1.0f64.to_bits() - k),
            ]);
        }
        near_one.extend((0..100_000).map(|_| 0.7 + 0.7 * rng.uniform()));
        // both sides of every table interval's edges (m = 0.75 + k/32, 1 + k/16), for several
        // exponents
        let mut edges = Vec::new();
        for e in [-1000, -3, -1, 0, 1, 5, 1000] {
            for k in 0..=8 {
                for b in [0.75 + k as f64 / 32.0, 1.0 + k as f64 / 16.0] {
                    let b = b.to_bits();
                    for d in 0..16 {
                        for v in [f64::from_bits(b + d), f64::from_bits(b - d)] {
                            edges.push(v * 2f64.powi(e));
                        }
                    }
                }
            }
        }
        let powers: Vec<f64> = (-1074..=1023).map(|k| 2f64.powi(k)).collect();
        for (name, xs) in [
            ("1e-300..1e300 log-uniform", &decades),
            ("subnormal and extreme", &subnormal),
            ("near 1, 0.7..1.4", &near_one),
            ("table interval edges", &edges),
            ("powers of two", &powers),
        ] {
            let (err, ulps) = max_err(xs);
            println!("ln8 {name}: max relative error {err:.3e}, {ulps:.2} ulp");
            assert!(err <= TOL, "{name}: {err:e}");
        }
    }

    #[test]
    fn thin_plate_phi_matches_the_scalar_kernel() {
        if !available() {
            return;
        }
        let mut rng = Rng::new(8);
        let mut r2: Vec<f64> = (0..10_000)
            .map(|_| 10f64.powf((rng.uniform() * 2.0 - 1.0) * 150.0))
            .collect();
        r2.extend([0.0, 0.0, 1.0, f64::from_bits(1), 0.25, 4.0]);
        r2.extend((0..1000).map(|_| 4.0 * rng.uniform()));
        // SAFETY (of the closure's call): `available()` checked the CPU.
        let got = lanes(&r2, |v| unsafe { phi8::<Tps>(v) });
        for (&x, &y) in r2.iter().zip(&got) {
            let want = Tps::phi(x);
            if x == 0.0 || x == 1.0 {
                assert_eq!(y, 0.0, "φ at r² = {x:e}");
            }
            // relative, except where φ is subnormal: there the scalar `0.5 * r2 * ln r2` loses
            // bits in `0.5 * r2` (at r² = 5e-324 it gives 0, the vector path −1.8e-321)
            let tol = 2e-15 * want.abs() + f64::MIN_POSITIVE;
            assert!((y - want).abs() <= tol, "{x:e}: {y:e} vs {want:e}");
        }
    }
}
