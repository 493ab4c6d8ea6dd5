//! Evaluation of `Σ_j φ(‖x − c_j‖) w_j` at many points: parallel over points (rayon), centres
//! stored in blocks of `L` lanes (structure of arrays) so that the loop over centres
//! vectorizes. At run time the fastest instantiation the CPU supports is chosen: AVX-512 for
//! the square-root kernels and `thin_plate_spline` (see [`super::evaluate_avx512`]), AVX2+FMA,
//! or portable code. `SHAPEATLAS_NO_AVX512=1` in the environment disables the AVX-512 path.

use super::kernel::{RadialFn, VecFamily};
use crate::spatial::UniformGrid;
use rayon::prelude::*;

/// Lanes per block of centres.
pub(crate) const L: usize = 8;
/// Points per parallel task.
const POINTS_PER_TASK: usize = 128;

/// Centres (already multiplied by the kernel's coordinate scale) and their weights, blocked:
/// block `b` holds `dim` rows of `L` coordinates, then `out_dim` rows of `L` weights.
#[derive(Debug, Clone)]
pub(crate) struct BlockedCentres {
    pub dim: usize,
    pub out_dim: usize,
    pub data: Vec<[f64; L]>,
}

impl BlockedCentres {
    /// Blocks `centres (m, dim)` (scaled) with `weights (m, out_dim)`, row-major. Padding lanes
    /// repeat the first centre with zero weight.
    pub(crate) fn new(centres: &[f64], weights: &[f64], dim: usize, out_dim: usize) -> Self {
        let m = centres.len() / dim;
        let nb = m.div_ceil(L);
        let rows = dim + out_dim;
        let mut data = vec![[0.0; L]; nb * rows];
        for b in 0..nb {
            for l in 0..L {
                let j = b * L + l;
                let (src, w) = if j < m { (j, 1.0) } else { (0, 0.0) };
                for d in 0..dim {
                    data[b * rows + d][l] = centres[src * dim + d];
                }
                for o in 0..out_dim {
                    data[b * rows + dim + o][l] = w * weights[src * out_dim + o];
                }
            }
        }
        Self { dim, out_dim, data }
    }
}

/// `a·b + c`, fused where the instantiation is compiled with FMA.
#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

#[inline(always)]
pub(crate) fn chunk_fixed<K: RadialFn, const DI: usize, const DO: usize, const FMA: bool>(
    blocks: &[[f64; L]],
    scale: f64,
    xs: &[f64],
    out: &mut [f64],
) {
    for (x, o) in xs.chunks_exact(DI).zip(out.chunks_exact_mut(DO)) {
        let mut p = [0.0f64; DI];
        for d in 0..DI {
            p[d] = x[d] * scale;
        }
        let mut acc = [[0.0f64; L]; DO];
        for b in blocks.chunks_exact(DI + DO) {
            let mut r2 = [0.0f64; L];
            for d in 0..DI {
                let c = &b[d];
                for l in 0..L {
                    let t = p[d] - c[l];
                    r2[l] = madd::<FMA>(t, t, r2[l]);
                }
            }
            let mut phi = [0.0f64; L];
            for l in 0..L {
                phi[l] = K::phi(r2[l]);
            }
            for q in 0..DO {
                let w = &b[DI + q];
                for l in 0..L {
                    acc[q][l] = madd::<FMA>(phi[l], w[l], acc[q][l]);
                }
            }
        }
        for q in 0..DO {
            o[q] += acc[q].iter().sum::<f64>();
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn chunk_fixed_avx2<K: RadialFn, const DI: usize, const DO: usize>(
    blocks: &[[f64; L]],
    scale: f64,
    xs: &[f64],
    out: &mut [f64],
) {
    chunk_fixed::<K, DI, DO, true>(blocks, scale, xs, out)
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn run_fixed<K: RadialFn, const DI: usize, const DO: usize>(
    c: &BlockedCentres,
    scale: f64,
    points: &[f64],
    out: &mut [f64],
) {
    let avx = has_avx2();
    #[cfg(target_arch = "x86_64")]
    let avx512 = K::FAMILY != VecFamily::None && super::evaluate_avx512::available();
    out.par_chunks_mut(POINTS_PER_TASK * DO)
        .zip(points.par_chunks(POINTS_PER_TASK * DI))
        .for_each(|(o, x)| {
            #[cfg(target_arch = "x86_64")]
            {
                if avx512 {
                    // SAFETY: the CPU supports AVX-512F and FMA (checked by `available`).
                    unsafe { super::evaluate_avx512::chunk::<K, DI, DO>(&c.data, scale, x, o) };
                    return;
                }
                if avx {
                    // SAFETY: the CPU supports AVX2 and FMA (checked above).
                    unsafe { chunk_fixed_avx2::<K, DI, DO>(&c.data, scale, x, o) };
                    return;
                }
            }
            let _ = avx;
            chunk_fixed::<K, DI, DO, false>(&c.data, scale, x, o)
        });
}

fn run_dynamic<K: RadialFn>(c: &BlockedCentres, scale: f64, points: &[f64], out: &mut [f64]) {
    let (di, dout) = (c.dim, c.out_dim);
    let rows = di + dout;
    out.par_chunks_mut(POINTS_PER_TASK * dout)
        .zip(points.par_chunks(POINTS_PER_TASK * di))
        .for_each(|(o, x)| {
            let mut p = vec![0.0; di];
            let mut acc = vec![0.0; dout];
            for (xi, oi) in x.chunks_exact(di).zip(o.chunks_exact_mut(dout)) {
                for d in 0..di {
                    p[d] = xi[d] * scale;
                }
                acc.iter_mut().for_each(|a| *a = 0.0);
                for b in c.data.chunks_exact(rows) {
                    for l in 0..L {
                        let mut r2 = 0.0;
                        for d in 0..di {
                            let t = p[d] - b[d][l];
                            r2 += t * t;
                        }
                        let phi = K::phi(r2);
                        for q in 0..dout {
                            acc[q] += phi * b[di + q][l];
                        }
                    }
                }
                for q in 0..dout {
                    oi[q] += acc[q];
                }
            }
        });
}

/// Adds `Σ_j φ(scale · ‖x − c_j‖) w_j` to `out (n, out_dim)` for `points (n, dim)`, row-major.
pub(crate) fn add_dense<K: RadialFn>(
    c: &BlockedCentres,
    scale: f64,
    points: &[f64],
    out: &mut [f64],
) {
    match (c.dim, c.out_dim) {
        (1, 1) => run_fixed::<K, 1, 1>(c, scale, points, out),
        (2, 1) => run_fixed::<K, 2, 1>(c, scale, points, out),
        (2, 2) => run_fixed::<K, 2, 2>(c, scale, points, out),
        (3, 1) => run_fixed::<K, 3, 1>(c, scale, points, out),
        (3, 3) => run_fixed::<K, 3, 3>(c, scale, points, out),
        _ => run_dynamic::<K>(c, scale, points, out),
    }
}

/// Centres of a compactly supported kernel, bucketed by a grid of cell 1 in scaled units.
#[derive(Debug, Clone)]
pub(crate) struct GriddedCentres {
    pub dim: usize,
    pub out_dim: usize,
    /// scaled centres (m, dim)
    pub centres: Vec<f64>,
    /// weights (m, out_dim)
    pub weights: Vec<f64>,
    pub grid: UniformGrid,
}

impl GriddedCentres {
    pub(crate) fn new(centres: Vec<f64>, weights: Vec<f64>, dim: usize, out_dim: usize) -> Self {
        let grid = UniformGrid::new(&centres, dim, 1.0);
        Self {
            dim,
            out_dim,
            centres,
            weights,
            grid,
        }
    }
}

/// Adds `Σ_j φ(scale · ‖x − c_j‖) w_j` for a kernel that is zero beyond scaled distance 1.
pub(crate) fn add_compact<K: RadialFn>(
    c: &GriddedCentres,
    scale: f64,
    points: &[f64],
    out: &mut [f64],
) {
    let (di, dout) = (c.dim, c.out_dim);
    out.par_chunks_mut(POINTS_PER_TASK * dout)
        .zip(points.par_chunks(POINTS_PER_TASK * di))
        .for_each(|(o, x)| {
            let mut p = [0.0f64; 3];
            for (xi, oi) in x.chunks_exact(di).zip(o.chunks_exact_mut(dout)) {
                for d in 0..di {
                    p[d] = xi[d] * scale;
                }
                c.grid.for_each_candidate(&p[..di], |j| {
                    let cj = &c.centres[j * di..(j + 1) * di];
                    let mut r2 = 0.0;
                    for d in 0..di {
                        let t = p[d] - cj[d];
                        r2 += t * t;
                    }
                    if r2 < 1.0 {
                        let phi = K::phi(r2);
                        for q in 0..dout {
                            oi[q] += phi * c.weights[j * dout + q];
                        }
                    }
                });
            }
        });
}
