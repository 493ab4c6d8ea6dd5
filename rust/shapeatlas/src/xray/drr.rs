//! Digitally reconstructed radiographs: line integrals of attenuation through a volume, for
//! every detector pixel of a view — exact Siddon ray tracing (Siddon 1985, with Jacobs et al.
//! 1998's incremental traversal) for voxel-constant volumes, or trilinear ray marching.

use super::View;
use crate::error::{Error, Result};
use crate::mesh::P3;
use crate::volume::{Grid, VoxelSlice, Voxels};
use rayon::prelude::*;

/// Linear attenuation of water assumed by [`Attenuation::Hounsfield`], per mm (≈ 60–70 keV).
pub const MU_WATER: f64 = 0.02;

/// How voxel values become attenuation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Attenuation {
    /// Values are Hounsfield units: `μ = μ_water · max(0, 1 + HU / 1000)`.
    Hounsfield(f64),
    /// Values are integrated as they are.
    Identity,
}

/// Ray integration scheme.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DrrMethod {
    /// Exact path lengths through voxels (voxel values constant, centres at integer indices).
    Siddon,
    /// Trilinear samples every `step` world units.
    Trilinear {
        /// Sampling step along the ray (world units).
        step: f64,
    },
}

/// Options of [`drr`].
#[derive(Debug, Clone, PartialEq)]
pub struct DrrOptions {
    /// Ray integration scheme.
    pub method: DrrMethod,
    /// Value → attenuation.
    pub attenuation: Attenuation,
}

fn mu(a: Attenuation, v: f64) -> f64 {
    match a {
        // not `.max(0.0)`, which would turn a NaN voxel into air: NaN propagates to the
        // pixel and is reported
        Attenuation::Hounsfield(w) => {
            let x = 1.0 + v / 1000.0;
            if x < 0.0 {
                0.0
            } else {
                w * x
            }
        }
        Attenuation::Identity => v,
    }
}

/// The DRR of `data` (on `grid`, `f32` or `f64`, C or Fortran order, read in place) in
/// `view`: `(height, width)` row-major line integrals (value × world length). `include`:
/// optional per-voxel mask in the same memory layout as `data` (only those voxels contribute,
/// e.g. one bone's labels).
///
/// # Errors
/// [`Error::Shape`] when `data` or `include` do not match the grid,
/// [`Error::InvalidArgument`] for a non-positive trilinear step, or when a ray meets NaN,
/// infinite or overflowing voxel values (`volume`).
pub fn drr(
    grid: &Grid,
    data: Voxels<'_>,
    include: Option<&[bool]>,
    view: &View,
    options: &DrrOptions,
) -> Result<Vec<f32>> {
    if data.shape() != grid.shape() {
        return Err(Error::Shape {
            name: "volume",
            expected: format!("{:?}", grid.shape()),
            got: format!("{:?}", data.shape()),
        });
    }
    let values = data.values();
    if let Some(m) = include {
        if m.len() != values.len() {
            return Err(Error::Shape {
                name: "labels",
                expected: format!("{:?}", grid.shape()),
                got: format!("{} values", m.len()),
            });
        }
    }
    if let Attenuation::Hounsfield(w) = options.attenuation {
        if !(w > 0.0 && w.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "mu_water",
                expected: "a positive finite attenuation of water (per mm)".into(),
                got: format!("{w}"),
            });
        }
    }
    if let DrrMethod::Trilinear { step } = options.method {
        if !(step > 0.0 && step.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "step",
                expected: "a positive step".into(),
                got: format!("{step}"),
            });
        }
    }
    // a volume wholly behind the source renders nothing: say so rather than return zeros
    let [n0, n1, n2] = grid.shape();
    let corners = (0..8).map(|c| {
        let e = |bit: usize, n: usize| if c & bit != 0 { n as f64 - 0.5 } else { -0.5 };
        grid.index_to_world([e(1, n0), e(2, n1), e(4, n2)])
    });
    view.check_sees("view", corners)?;
    // attenuation read on the fly along each ray, in the data's own type and memory order
    // (no per-call copy of the volume)
    let strides = data.strides();
    let mut out = crate::error::try_vec("width", view.width() * view.height(), 0.0f32)?;
    let a = options.attenuation;
    let m = options.method;
    match (values, include) {
        (VoxelSlice::F32(v), None) => {
            render(grid, view, m, strides, &mut out, |i| mu(a, f64::from(v[i])))
        }
        (VoxelSlice::F32(v), Some(inc)) => render(grid, view, m, strides, &mut out, |i| {
            if inc[i] {
                mu(a, f64::from(v[i]))
            } else {
                0.0
            }
        }),
        (VoxelSlice::F64(v), None) => render(grid, view, m, strides, &mut out, |i| mu(a, v[i])),
        (VoxelSlice::F64(v), Some(inc)) => render(grid, view, m, strides, &mut out, |i| {
            if inc[i] {
                mu(a, v[i])
            } else {
                0.0
            }
        }),
    }
    // NaN or infinite voxels (or values so large that a line integral overflows f32) make
    // those pixels meaningless: an error rather than an image users would trust
    let bad = out.iter().filter(|x| !x.is_finite()).count();
    if bad > 0 {
        return Err(Error::InvalidArgument {
            name: "volume",
            expected: "finite voxel values whose line integrals fit in float32".into(),
            got: format!("NaN, infinite or huge values on the rays of {bad} pixels"),
        });
    }
    Ok(out)
}

/// One ray per pixel of `view`, rows in parallel; `att(offset)` is the attenuation of the
/// voxel at buffer offset `offset`.
fn render<F: Fn(usize) -> f64 + Sync>(
    grid: &Grid,
    view: &View,
    method: DrrMethod,
    strides: [usize; 3],
    out: &mut [f32],
    att: F,
) {
    let w = view.width();
    let s = view.source();
    let s_idx = grid.world_to_index(s);
    out.par_chunks_mut(w).enumerate().for_each(|(i, row)| {
        for (j, px) in row.iter_mut().enumerate() {
            let d = view.ray_direction([j as f64, i as f64]);
            let e = grid.world_to_index([s[0] + d[0], s[1] + d[1], s[2] + d[2]]);
            let d_idx = [e[0] - s_idx[0], e[1] - s_idx[1], e[2] - s_idx[2]];
            *px = match method {
                DrrMethod::Siddon => siddon(grid.shape(), strides, &att, s_idx, d_idx) as f32,
                DrrMethod::Trilinear { step } => {
                    march(grid.shape(), strides, &att, s_idx, d_idx, step) as f32
                }
            };
        }
    });
}

/// Parameter range `[t0, t1]` (world distance from the source, `t ≥ 0`) inside the box
/// `[lo, hi]` in index space, if any.
fn clip(s: P3, d: P3, lo: P3, hi: P3) -> Option<(f64, f64)> {
    let mut t0 = 0.0f64;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        if d[a] == 0.0 {
            if s[a] < lo[a] || s[a] > hi[a] {
                return None;
            }
        } else {
            let (u, v) = ((lo[a] - s[a]) / d[a], (hi[a] - s[a]) / d[a]);
            t0 = t0.max(u.min(v));
            t1 = t1.min(u.max(v));
        }
    }
    (t1 > t0).then_some((t0, t1))
}

/// Exact line integral through voxel-constant data (voxel `(i, j, k)` spans `± 0.5` around
/// its index).
fn siddon<F: Fn(usize) -> f64>(
    shape: [usize; 3],
    strides: [usize; 3],
    att: &F,
    s: P3,
    d: P3,
) -> f64 {
    let n = shape;
    let hi = [n[0] as f64 - 0.5, n[1] as f64 - 0.5, n[2] as f64 - 0.5];
    let Some((t0, t1)) = clip(s, d, [-0.5; 3], hi) else {
        return 0.0;
    };
    // voxel at the entry (midpoint of the first sliver avoids boundary ambiguity)
    let tm = t0 + 1e-9 * (t1 - t0).max(1e-300);
    let mut idx = [0i64; 3];
    let mut step = [0i64; 3];
    let mut t_next = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for a in 0..3 {
        let x = s[a] + tm * d[a];
        idx[a] = (x + 0.5).floor().clamp(0.0, (n[a] - 1) as f64) as i64;
        if d[a] > 0.0 {
            step[a] = 1;
            t_next[a] = (idx[a] as f64 + 0.5 - s[a]) / d[a];
            t_delta[a] = 1.0 / d[a];
        } else if d[a] < 0.0 {
            step[a] = -1;
            t_next[a] = (idx[a] as f64 - 0.5 - s[a]) / d[a];
            t_delta[a] = -1.0 / d[a];
        }
    }
    let st = strides.map(|x| x as i64);
    let mut t = t0;
    let mut sum = 0.0f64;
    loop {
        let a = if t_next[0] <= t_next[1] && t_next[0] <= t_next[2] {
            0
        } else if t_next[1] <= t_next[2] {
            1
        } else {
            2
        };
        let t_end = t_next[a].min(t1);
        let v = att((idx[0] * st[0] + idx[1] * st[1] + idx[2] * st[2]) as usize);
        sum += v * (t_end - t);
        if t_next[a] >= t1 {
            break;
        }
        t = t_next[a];
        t_next[a] += t_delta[a];
        idx[a] += step[a];
        if idx[a] < 0 || idx[a] >= n[a] as i64 {
            break;
        }
    }
    sum
}

/// Trilinear samples every `step` (world) between the outer voxel centres.
fn march<F: Fn(usize) -> f64>(
    shape: [usize; 3],
    strides: [usize; 3],
    att: &F,
    s: P3,
    d: P3,
    step: f64,
) -> f64 {
    let n = shape;
    let hi = [(n[0] - 1) as f64, (n[1] - 1) as f64, (n[2] - 1) as f64];
    let Some((t0, t1)) = clip(s, d, [0.0; 3], hi) else {
        return 0.0;
    };
    let at = |i: usize, j: usize, k: usize| att(i * strides[0] + j * strides[1] + k * strides[2]);
    let count = ((t1 - t0) / step).floor() as usize + 1;
    let mut sum = 0.0;
    for m in 0..count {
        let t = t0 + (m as f64 + 0.5) * step;
        if t > t1 {
            break;
        }
        let mut i0 = [0usize; 3];
        let mut f = [0.0f64; 3];
        for a in 0..3 {
            let x = (s[a] + t * d[a]).clamp(0.0, hi[a]);
            let b = (x.floor() as usize).min(n[a].saturating_sub(2));
            i0[a] = b;
            f[a] = x - b as f64;
        }
        let i1 = [
            (i0[0] + 1).min(n[0] - 1),
            (i0[1] + 1).min(n[1] - 1),
            (i0[2] + 1).min(n[2] - 1),
        ];
        let mut v = 0.0;
        for (a, wa) in [(i0[0], 1.0 - f[0]), (i1[0], f[0])] {
            for (b, wb) in [(i0[1], 1.0 - f[1]), (i1[1], f[1])] {
                for (c, wc) in [(i0[2], 1.0 - f[2]), (i1[2], f[2])] {
                    v += wa * wb * wc * at(a, b, c);
                }
            }
        }
        let seg = step.min(t1 - (t - 0.5 * step)).min(step);
        sum += v * seg;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn siddon_of_a_homogeneous_box_is_the_path_length() {
        // 20 × 30 × 40 voxels of 1 mm, value 2: a ray through the box integrates 2 × length
        let g = Grid::new(
            [20, 30, 40],
            [1.0; 3],
            [0.0; 3],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let values = vec![2.0; g.len()];
        let data = Voxels::c_f64("volume", &values, g.shape()).unwrap();
        let k = [[500.0, 0.0, 31.5], [0.0, 500.0, 31.5], [0.0, 0.0, 1.0]];
        let r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        // source at (9.5, 14.5, -200) looking along +z
        let t = [-9.5, -14.5, 200.0];
        let view = View::from_intrinsics(k, r, t, 64, 64).unwrap();
        let img = drr(
            &g,
            data,
            None,
            &view,
            &DrrOptions {
                method: DrrMethod::Siddon,
                attenuation: Attenuation::Identity,
            },
        )
        .unwrap();
        let s = view.source();
        for (i, j) in [(31, 31), (10, 40), (50, 5), (0, 0)] {
            let d = view.ray_direction([j as f64, i as f64]);
            let si = g.world_to_index(s);
            let e = g.world_to_index([s[0] + d[0], s[1] + d[1], s[2] + d[2]]);
            let di = [e[0] - si[0], e[1] - si[1], e[2] - si[2]];
            let len = clip(si, di, [-0.5; 3], [19.5, 29.5, 39.5]).map_or(0.0, |(a, b)| b - a);
            let got = img[i * 64 + j] as f64;
            assert!(
                (got - 2.0 * len).abs() <= 1e-6 * (2.0 * len).max(1.0),
                "{i},{j}: {got} vs {}",
                2.0 * len
            );
        }
    }
    #[test]
    fn fortran_f32_volume_gives_the_c_f64_image() {
        // the same random volume, C-ordered f64 and Fortran-ordered f32 (as nibabel gives
        // it): identical DRRs (the attenuation is f32 either way)
        let shape = [13, 17, 11];
        let g = Grid::new(
            shape,
            [1.5, 1.0, 2.0],
            [-9.0, -8.0, -11.0],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let mut rng = crate::random::Rng::new(3);
        let n = g.len();
        let c: Vec<f64> = (0..n)
            .map(|_| (rng.uniform() * 2000.0 - 1000.0) as f32 as f64)
            .collect();
        let mut f = vec![0.0f32; n];
        let (nx, ny, nz) = (shape[0], shape[1], shape[2]);
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    f[i + nx * (j + ny * k)] = c[(i * ny + j) * nz + k] as f32;
                }
            }
        }
        let k = [[300.0, 0.0, 15.5], [0.0, 300.0, 15.5], [0.0, 0.0, 1.0]];
        let r = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
        let view = View::from_intrinsics(k, r, [0.0, 0.0, 200.0], 32, 32).unwrap();
        let mask_c: Vec<bool> = c.iter().map(|v| *v > 0.0).collect();
        let mut mask_f = vec![false; n];
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    mask_f[i + nx * (j + ny * k)] = mask_c[(i * ny + j) * nz + k];
                }
            }
        }
        for method in [DrrMethod::Siddon, DrrMethod::Trilinear { step: 0.7 }] {
            let opts = DrrOptions {
                method,
                attenuation: Attenuation::Hounsfield(MU_WATER),
            };
            let a = drr(
                &g,
                Voxels::c_f64("volume", &c, shape).unwrap(),
                Some(&mask_c),
                &view,
                &opts,
            )
            .unwrap();
            let fv = Voxels::new(
                "volume",
                crate::volume::VoxelSlice::F32(&f),
                shape,
                crate::volume::Order::F,
            )
            .unwrap();
            let b = drr(&g, fv, Some(&mask_f), &view, &opts).unwrap();
            assert!(a.iter().any(|v| *v > 0.0));
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() <= 1e-5 * x.abs().max(1.0), "{x} vs {y}");
            }
        }
    }
}
