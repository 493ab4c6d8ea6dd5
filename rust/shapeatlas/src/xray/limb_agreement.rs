//! Edge agreement of projected limb lines: how well an image's gradient field supports the
//! silhouette of a geometric primitive (a sphere's rim, a tube's two limb lines) seen in a
//! calibrated view. The observation model of the femur initialization (seed 002 §IV,
//! `shapeatlas.femur_primitives`): each sample scores the edge's presence (its strength,
//! saturating) times how well the edge's direction matches the silhouette's normal.

use super::View;
use crate::error::{check_finite_rows, Error, Result};
use crate::mesh::P3;
use rayon::prelude::*;

/// A gradient field on an image: `(∂I/∂u, ∂I/∂v)` per pixel, row-major `(height, width)`.
#[derive(Clone, Copy, Debug)]
pub struct GradientField<'a> {
    /// `∂I/∂u` (along columns), `height · width` values.
    pub gx: &'a [f64],
    /// `∂I/∂v` (along rows), `height · width` values.
    pub gy: &'a [f64],
    /// Image width (columns).
    pub width: usize,
    /// Image height (rows).
    pub height: usize,
}

impl GradientField<'_> {
    /// Bilinear value of both components at pixel `(u, v)` inside `[0, w−1] × [0, h−1]`
    /// (scipy's `map_coordinates(order=1)`).
    #[inline]
    fn sample(&self, u: f64, v: f64) -> [f64; 2] {
        let (w, h) = (self.width, self.height);
        let j = (u.floor() as usize).min(w - 1);
        let i = (v.floor() as usize).min(h - 1);
        let (fu, fv) = (u - j as f64, v - i as f64);
        let (j1, i1) = ((j + 1).min(w - 1), (i + 1).min(h - 1));
        let at = |g: &[f64]| {
            let (a, b) = (g[i * w + j], g[i * w + j1]);
            let (c, d) = (g[i1 * w + j], g[i1 * w + j1]);
            (1.0 - fv) * ((1.0 - fu) * a + fu * b) + fv * ((1.0 - fu) * c + fu * d)
        };
        [at(self.gx), at(self.gy)]
    }
}

/// Per-sample agreement and weight of limb lines (see [`limb_agreement`]).
#[derive(Clone, Debug, Default)]
pub struct LimbScores {
    /// `(L·T,)` agreement in `[0, 1]`: `max(cos, 0)² · tanh(|g|)` where `cos` is the cosine
    /// between the gradient and the silhouette's inward normal (outward for
    /// `sign = −1`); 0 outside the image.
    pub agreement: Vec<f64>,
    /// `(L·T,)` weight: the sample's length in the image (px, half the distance between its
    /// neighbours, capped at `max_weight`); 0 where not scored (`keep` false, the sample or
    /// its inner point at or behind the source).
    pub weight: Vec<f64>,
}

/// Edge agreement of `L` limb lines of `T = samples` points each, seen in `view`.
///
/// - `limbs`: `(L·T, 3)` world points, line by line (the samples of a line in order along it);
/// - `inner`: `(L·T, 3)` a point on the inside of each sample (its projection fixes the side
///   of the outward normal);
/// - `keep`: `(L·T,)` false for samples that are not on the surface of the union of
///   primitives (inside another part): weight 0;
/// - `sign`: `+1` for a bright inside (the intensity falls outwards, the gradient points
///   inwards), `−1` for a dark one;
/// - `max_weight`: the cap on a sample's length in pixels.
///
/// The silhouette's 2D normal at a sample is perpendicular to the line's tangent (central
/// differences of the projected samples, one-sided at the ends), turned away from the
/// inner point's projection. Lines are scored in parallel.
///
/// # Errors
/// [`Error::Shape`] when `inner` or `keep` do not have one row per limb sample, when the
/// samples are not a whole number of lines, or the gradient field's components do not have
/// `height · width` values; [`Error::TooFew`] for `samples < 2` or an empty image;
/// [`Error::NonFinite`] for a NaN or infinite gradient (the row is the image row);
/// [`Error::InvalidArgument`] for a `sign` other than ±1 or a `max_weight` that is not
/// positive and finite. Non-finite limb or inner points are not errors: such a sample is
/// not in front of the source and weighs 0.
#[allow(clippy::too_many_arguments)]
pub fn limb_agreement(
    view: &View,
    field: &GradientField<'_>,
    limbs: &[P3],
    inner: &[P3],
    keep: &[bool],
    samples: usize,
    sign: f64,
    max_weight: f64,
) -> Result<LimbScores> {
    if samples < 2 {
        return Err(Error::TooFew {
            name: "samples",
            min: 2,
            what: "samples per line",
            got: samples,
        });
    }
    if field.width == 0 || field.height == 0 {
        return Err(Error::TooFew {
            name: "gradient",
            min: 1,
            what: "pixels",
            got: 0,
        });
    }
    let n_px = field.width * field.height;
    for (name, g) in [("gx", field.gx), ("gy", field.gy)] {
        if g.len() != n_px {
            return Err(Error::Shape {
                name,
                expected: format!("({}, {})", field.height, field.width),
                got: format!("{} values", g.len()),
            });
        }
    }
    check_finite_rows("gx", field.gx, field.width)?;
    check_finite_rows("gy", field.gy, field.width)?;
    if !(sign == 1.0 || sign == -1.0) {
        return Err(Error::InvalidArgument {
            name: "sign",
            expected: "1 (bright inside) or -1 (dark inside)".into(),
            got: format!("{sign}"),
        });
    }
    if !(max_weight > 0.0 && max_weight.is_finite()) {
        return Err(Error::InvalidArgument {
            name: "max_weight",
            expected: "a positive finite number of pixels".into(),
            got: format!("{max_weight}"),
        });
    }
    let n = limbs.len();
    if !n.is_multiple_of(samples) {
        return Err(Error::Shape {
            name: "limbs",
            expected: format!("(L·{samples}, 3): whole lines of {samples} samples"),
            got: format!("({n}, 3)"),
        });
    }
    for (name, len) in [("inner", inner.len()), ("keep", keep.len())] {
        if len != n {
            return Err(Error::Shape {
                name,
                expected: format!("({n}, ...) (one row per limb sample)"),
                got: format!("({len}, ...)"),
            });
        }
    }
    let mut agreement = vec![0.0; n];
    let mut weight = vec![0.0; n];
    let lines_per_task = (4096 / samples).max(1);
    let chunk = lines_per_task * samples;
    agreement
        .par_chunks_mut(chunk)
        .zip(weight.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(c, (agr, wt))| {
            let start = c * chunk;
            let mut uv = vec![[0.0f64; 2]; samples];
            let mut front = vec![false; samples];
            for (l, (a_line, w_line)) in agr
                .chunks_mut(samples)
                .zip(wt.chunks_mut(samples))
                .enumerate()
            {
                let base = start + l * samples;
                score_line(
                    view,
                    field,
                    &limbs[base..base + samples],
                    &inner[base..base + samples],
                    &keep[base..base + samples],
                    sign,
                    max_weight,
                    (&mut uv, &mut front),
                    (a_line, w_line),
                );
            }
        });
    Ok(LimbScores { agreement, weight })
}

/// Pixel of a world point, or `None` at or behind the source.
#[inline]
fn pixel(view: &View, x: P3) -> Option<[f64; 2]> {
    let (uv, w) = view.project_point(x);
    (w > 0.0 && uv[0].is_finite() && uv[1].is_finite()).then_some(uv)
}

#[allow(clippy::too_many_arguments)]
fn score_line(
    view: &View,
    field: &GradientField<'_>,
    limb: &[P3],
    inner: &[P3],
    keep: &[bool],
    sign: f64,
    max_weight: f64,
    (uv, front): (&mut [[f64; 2]], &mut [bool]),
    (agr, wt): (&mut [f64], &mut [f64]),
) {
    let t = limb.len();
    for k in 0..t {
        match pixel(view, limb[k]) {
            Some(p) => (uv[k], front[k]) = (p, true),
            None => (uv[k], front[k]) = ([0.0; 2], false),
        }
    }
    let (wf, hf) = ((field.width - 1) as f64, (field.height - 1) as f64);
    for k in 0..t {
        let (a, b) = match k {
            0 => (0, 1),
            _ if k == t - 1 => (t - 2, t - 1),
            _ => (k - 1, k + 1),
        };
        let tan = [uv[b][0] - uv[a][0], uv[b][1] - uv[a][1]];
        let ends = if k == 0 || k == t - 1 { 2.0 } else { 1.0 };
        let tan_len = (tan[0] * tan[0] + tan[1] * tan[1]).sqrt();
        let length = 0.5 * tan_len * ends;
        // the inner point in homogeneous pixels (h₀, h₁, w): its side of the line needs no
        // division (for w > 0, the sign of n·(uv − h/w) is that of n·(uv·w − h))
        let [h0, h1, w] = view.project_homogeneous(inner[k]);
        let h = [h0, h1];
        let inner_seen = w > 0.0 && w.is_finite() && h0.is_finite() && h1.is_finite();
        wt[k] = if front[k] && inner_seen && keep[k] {
            length.min(max_weight)
        } else {
            0.0
        };
        let (c, cw) = if inner_seen { (h, w) } else { ([0.0; 2], 1.0) };
        let mut nrm = [tan[1], -tan[0]];
        if nrm[0] * (uv[k][0] * cw - c[0]) + nrm[1] * (uv[k][1] * cw - c[1]) < 0.0 {
            nrm = [-nrm[0], -nrm[1]];
        }
        let len = tan_len.max(1e-12);
        let (u, v) = (uv[k][0], uv[k][1]);
        agr[k] = if u >= 0.0 && u <= wf && v >= 0.0 && v <= hf {
            let [sx, sy] = field.sample(u, v);
            // the cosine's sign first: a gradient pointing the wrong way scores 0
            let dot = -sign * (sx * nrm[0] + sy * nrm[1]);
            if dot > 0.0 {
                let mag = (sx * sx + sy * sy).sqrt();
                let cos = dot / (len * mag.max(1e-12));
                cos * cos * tanh_positive(mag)
            } else {
                0.0
            }
        } else {
            0.0
        };
    }
}

/// `tanh(x)` for `x ≥ 0` from one `exp` (libm's `tanh` goes through `expm1` and was a third
/// of the scoring): `(1 − e)/(1 + e)` with `e = exp(−2x)`, within 2⁻⁵² of `tanh(x)` in
/// absolute terms (relative near 0 it is coarser, where the agreement is near 0 anyway).
#[inline]
fn tanh_positive(x: f64) -> f64 {
    let e = (-2.0 * x).exp();
    (1.0 - e) / (1.0 + e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_positive_is_tanh() {
        for i in 0..=4000 {
            let x = i as f64 * 0.01;
            assert!((tanh_positive(x) - x.tanh()).abs() < 4e-16, "{x}");
        }
        assert_eq!(tanh_positive(1e3), 1.0);
        assert_eq!(tanh_positive(0.0), 0.0);
    }

    fn view() -> View {
        // source at z = −1000 looking along +z, 100 px focal length... a simple pinhole:
        // u = 100 x / (z + 1000) + 32, v = 100 y / (z + 1000) + 32
        let p = [
            [100.0, 0.0, 32.0, 32_000.0],
            [0.0, 100.0, 32.0, 32_000.0],
            [0.0, 0.0, 1.0, 1000.0],
        ];
        View::new(p, 64, 64).unwrap()
    }

    /// A disc of radius 10 px centred on pixel (32, 32): bright inside, so the gradient
    /// points inwards along the radius with unit strength on the rim.
    fn disc_field() -> (Vec<f64>, Vec<f64>) {
        let (mut gx, mut gy) = (vec![0.0; 64 * 64], vec![0.0; 64 * 64]);
        for i in 0..64 {
            for j in 0..64 {
                let (x, y) = (j as f64 - 32.0, i as f64 - 32.0);
                let r = x.hypot(y).max(1e-9);
                let s = (-(r - 10.0).powi(2) / 2.0).exp();
                gx[i * 64 + j] = -x / r * s * 3.0;
                gy[i * 64 + j] = -y / r * s * 3.0;
            }
        }
        (gx, gy)
    }

    fn field<'a>(gx: &'a [f64], gy: &'a [f64]) -> GradientField<'a> {
        GradientField {
            gx,
            gy,
            width: 64,
            height: 64,
        }
    }

    fn ring(radius_px: f64, t: usize) -> Vec<P3> {
        // points at z = 0 (focal 100 / 1000 = 0.1 px per mm)
        (0..t)
            .map(|k| {
                let a = k as f64 / t as f64 * std::f64::consts::TAU;
                [radius_px * 10.0 * a.cos(), radius_px * 10.0 * a.sin(), 0.0]
            })
            .collect()
    }

    #[test]
    fn rim_on_the_edge_agrees_and_off_it_does_not() {
        let v = view();
        let (gx, gy) = disc_field();
        let f = field(&gx, &gy);
        let t = 48;
        let on = ring(10.0, t);
        let off = ring(16.0, t);
        let inner = vec![[0.0; 3]; t];
        let keep = vec![true; t];
        let a = limb_agreement(&v, &f, &on, &inner, &keep, t, 1.0, 4.0).unwrap();
        let b = limb_agreement(&v, &f, &off, &inner, &keep, t, 1.0, 4.0).unwrap();
        // on the rim: the normal matches the gradient (cos ≈ 1), strength tanh(3)
        for &x in &a.agreement {
            assert!((x - 3f64.tanh()).abs() < 0.02, "{x}");
        }
        assert!(b.agreement.iter().all(|&x| x < 0.01));
        // each sample's length in the image: the chord between neighbours, 2π r / t
        let chord = std::f64::consts::TAU * 10.0 / t as f64;
        for &w in &a.weight[1..t - 1] {
            assert!((w - chord).abs() < 0.01 * chord, "{w} {chord}");
        }
        // dark inside: the same rim disagrees
        let d = limb_agreement(&v, &f, &on, &inner, &keep, t, -1.0, 4.0).unwrap();
        assert!(d.agreement.iter().all(|&x| x < 1e-12));
        // masked samples weigh nothing
        let none = vec![false; t];
        let m = limb_agreement(&v, &f, &on, &inner, &none, t, 1.0, 4.0).unwrap();
        assert!(m.weight.iter().all(|&w| w == 0.0));
    }

    #[test]
    fn behind_the_source_and_outside_the_image() {
        let v = view();
        let (gx, gy) = disc_field();
        let f = field(&gx, &gy);
        let behind: Vec<P3> = (0..4).map(|k| [k as f64, 0.0, -2000.0]).collect();
        let far: Vec<P3> = (0..4).map(|k| [5000.0 + k as f64, 0.0, 0.0]).collect();
        let inner = vec![[0.0; 3]; 4];
        let keep = vec![true; 4];
        let a = limb_agreement(&v, &f, &behind, &inner, &keep, 4, 1.0, 4.0).unwrap();
        assert!(a.weight.iter().all(|&w| w == 0.0));
        let b = limb_agreement(&v, &f, &far, &inner, &keep, 4, 1.0, 4.0).unwrap();
        // outside the image: weight kept (leaving the field of view does not help), no score
        assert!(b.agreement.iter().all(|&x| x == 0.0));
        assert!(b.weight.iter().all(|&w| w > 0.0));
    }

    #[test]
    fn shapes_are_checked() {
        let v = view();
        let (gx, gy) = disc_field();
        let f = field(&gx, &gy);
        let p = ring(10.0, 6);
        let inner = vec![[0.0; 3]; 6];
        let keep = vec![true; 6];
        let e = limb_agreement(&v, &f, &p, &inner, &keep, 4, 1.0, 4.0).unwrap_err();
        assert!(e.to_string().contains("`limbs`"), "{e}");
        let e = limb_agreement(&v, &f, &p, &inner[..5], &keep, 3, 1.0, 4.0).unwrap_err();
        assert!(e.to_string().contains("`inner`"), "{e}");
        let e = limb_agreement(&v, &f, &p, &inner, &keep, 1, 1.0, 4.0).unwrap_err();
        assert!(e.to_string().contains("`samples`"), "{e}");
        let e = limb_agreement(&v, &f, &p, &inner, &keep, 3, 0.5, 4.0).unwrap_err();
        assert!(e.to_string().contains("`sign`"), "{e}");
        let e = limb_agreement(&v, &f, &p, &inner, &keep, 3, 1.0, f64::NAN).unwrap_err();
        assert!(e.to_string().contains("`max_weight`"), "{e}");
        let mut bad = gx.clone();
        bad[64 * 7 + 3] = f64::NAN;
        let nan = GradientField { gx: &bad, ..f };
        let e = limb_agreement(&v, &nan, &p, &inner, &keep, 3, 1.0, 4.0).unwrap_err();
        assert!(
            e.to_string().contains("`gx`") && e.to_string().contains("row 7"),
            "{e}"
        );
        // a NaN limb point is a sample not seen: no NaN comes out
        let mut q = p.clone();
        q[1] = [f64::NAN; 3];
        let r = limb_agreement(&v, &f, &q, &inner, &keep, 3, 1.0, 4.0).unwrap();
        assert!(r.agreement.iter().chain(&r.weight).all(|x| x.is_finite()));
        assert_eq!(r.weight[1], 0.0);
        let small = GradientField { gx: &gx[..10], ..f };
        let e = limb_agreement(&v, &small, &p, &inner, &keep, 3, 1.0, 4.0).unwrap_err();
        assert!(e.to_string().contains("`gx`"), "{e}");
    }
}
