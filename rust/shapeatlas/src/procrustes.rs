//! Procrustes analysis: least-squares similarity (or rigid) fits between corresponding point
//! sets (Kabsch 1976, Umeyama 1991), weighted, and generalized Procrustes analysis of a
//! population to a converged mean (Gower 1975; Dryden & Mardia, *Statistical Shape Analysis*).

use crate::error::{check_finite_mat, shape_str, Error, Result};
use faer::{Mat, MatRef};
use nalgebra::{DMatrix, DVector};

/// A similarity transform `y = s R x + t` in `D` dimensions.
#[derive(Debug, Clone, PartialEq)]
pub struct Similarity {
    /// Rotation `R`, `(D, D)`, orthogonal (determinant +1 unless a reflection was allowed).
    pub rotation: DMatrix<f64>,
    /// Isotropic scale `s > 0`.
    pub scale: f64,
    /// Translation `t`, `(D,)`.
    pub translation: DVector<f64>,
}

impl Similarity {
    /// The identity in `dim` dimensions.
    pub fn identity(dim: usize) -> Self {
        Self {
            rotation: DMatrix::identity(dim, dim),
            scale: 1.0,
            translation: DVector::zeros(dim),
        }
    }

    /// A similarity from its parts, checked: `rotation (D, D)` orthogonal to 1e-6 (a
    /// reflection is allowed), `scale` positive and finite, `translation (D,)`, all finite.
    ///
    /// # Errors
    /// [`Error::Shape`] on inconsistent sizes, [`Error::NonFinite`],
    /// [`Error::InvalidArgument`] naming `rotation` or `scale`.
    pub fn new(rotation: DMatrix<f64>, scale: f64, translation: DVector<f64>) -> Result<Self> {
        let d = translation.len();
        if rotation.nrows() != d || rotation.ncols() != d {
            return Err(Error::Shape {
                name: "rotation",
                expected: shape_str(&[d, d]),
                got: shape_str(&[rotation.nrows(), rotation.ncols()]),
            });
        }
        if let Some(i) = (0..d).find(|&i| !rotation.row(i).iter().all(|v| v.is_finite())) {
            return Err(Error::NonFinite {
                name: "rotation",
                row: i,
            });
        }
        if !translation.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite {
                name: "translation",
                row: 0,
            });
        }
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "scale",
                expected: "positive".into(),
                got: format!("{scale}"),
            });
        }
        let off = (rotation.transpose() * &rotation - DMatrix::<f64>::identity(d, d))
            .abs()
            .max();
        if !(off <= 1e-6) {
            return Err(Error::InvalidArgument {
                name: "rotation",
                expected: "an orthogonal matrix".into(),
                got: format!("|RᵀR − I| = {off:.3e}"),
            });
        }
        Ok(Self {
            rotation,
            scale,
            translation,
        })
    }

    /// From a `(D+1, D+1)` homogeneous matrix `[[sR, t], [0, 1]]`: `s = |det(sR)|^(1/D)`.
    ///
    /// # Errors
    /// [`Error::Shape`] for a matrix that is not square or smaller than 2 × 2,
    /// [`Error::InvalidArgument`] naming `matrix` when `sR / s` is not orthogonal.
    pub fn from_matrix(m: MatRef<'_, f64>) -> Result<Self> {
        if m.nrows() != m.ncols() || m.nrows() < 2 {
            return Err(Error::Shape {
                name: "matrix",
                expected: "(D+1, D+1)".into(),
                got: shape_str(&[m.nrows(), m.ncols()]),
            });
        }
        check_finite_mat("matrix", m)?;
        let d = m.nrows() - 1;
        let sr = DMatrix::from_fn(d, d, |i, j| m[(i, j)]);
        let scale = sr.determinant().abs().powf(1.0 / d as f64);
        let t = DVector::from_fn(d, |i, _| m[(i, d)]);
        let bad = |got: String| Error::InvalidArgument {
            name: "matrix",
            expected: "a similarity (s·R with R orthogonal)".into(),
            got,
        };
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(bad(format!("scale {scale}")));
        }
        Self::new(sr / scale, scale, t).map_err(|e| match e {
            Error::InvalidArgument { got, .. } => bad(got),
            other => other,
        })
    }

    /// Dimension `D`.
    pub fn dim(&self) -> usize {
        self.translation.len()
    }

    /// The `(D+1, D+1)` homogeneous matrix `[[sR, t], [0, 1]]`.
    pub fn matrix(&self) -> DMatrix<f64> {
        let d = self.dim();
        let mut m = DMatrix::identity(d + 1, d + 1);
        for i in 0..d {
            for j in 0..d {
                m[(i, j)] = self.scale * self.rotation[(i, j)];
            }
            m[(i, d)] = self.translation[i];
        }
        m
    }

    /// The inverse transform `x = (1/s) Rᵀ (y − t)`.
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        let inv_s = 1.0 / self.scale;
        let t = -(&rt * &self.translation) * inv_s;
        Self {
            rotation: rt,
            scale: inv_s,
            translation: t,
        }
    }

    /// The composition `self ∘ other` (apply `other` first).
    pub fn compose(&self, other: &Similarity) -> Self {
        Self {
            rotation: &self.rotation * &other.rotation,
            scale: self.scale * other.scale,
            translation: (&self.rotation * &other.translation) * self.scale + &self.translation,
        }
    }

    /// `s R p + t` of one 3D point.
    ///
    /// # Panics
    /// If the transform is not 3D (a programmer's error: callers hold 3D transforms).
    #[inline]
    pub fn apply_point(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        std::array::from_fn(|a| {
            self.translation[a]
                + self.scale * (r[(a, 0)] * p[0] + r[(a, 1)] * p[1] + r[(a, 2)] * p[2])
        })
    }

    /// `Rᵀ (y − t) / s`: the inverse transform of one 3D point.
    ///
    /// # Panics
    /// As [`apply_point`](Self::apply_point).
    #[inline]
    pub fn unapply_point(&self, y: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let d: [f64; 3] = std::array::from_fn(|a| y[a] - self.translation[a]);
        std::array::from_fn(|a| {
            (r[(0, a)] * d[0] + r[(1, a)] * d[1] + r[(2, a)] * d[2]) / self.scale
        })
    }

    /// Applies the transform to `points (n, D)`; returns `(n, D)`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `points` does not have `D` columns, [`Error::NonFinite`].
    pub fn apply(&self, points: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let d = self.dim();
        if points.ncols() != d {
            return Err(Error::Shape {
                name: "points",
                expected: format!("(n, {d})"),
                got: shape_str(&[points.nrows(), points.ncols()]),
            });
        }
        check_finite_mat("points", points)?;
        let sr = &self.rotation * self.scale;
        Ok(Mat::from_fn(points.nrows(), d, |i, a| {
            let mut s = self.translation[a];
            for b in 0..d {
                s += sr[(a, b)] * points[(i, b)];
            }
            s
        }))
    }
}

/// Options of [`fit_similarity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcrustesOptions {
    /// Fit the scale `s` (otherwise `s = 1`: a rigid fit).
    pub scaling: bool,
    /// Allow `R` to be a reflection (determinant −1) when that fits better.
    pub reflection: bool,
}

impl Default for ProcrustesOptions {
    fn default() -> Self {
        Self {
            scaling: true,
            reflection: false,
        }
    }
}

/// The similarity `T` minimizing `Σ wᵢ ‖T(sourceᵢ) − targetᵢ‖²`, and its weighted RMS residual.
///
/// * `source`, `target`: `(n, D)` float64 corresponding points, `n ≥ 2`.
/// * `weights`: `(n,)` non-negative, not all zero (`None`: all 1).
///
/// # Errors
/// [`Error::Shape`] on mismatched shapes, [`Error::TooFew`] for fewer than 2 points,
/// [`Error::NonFinite`], [`Error::InvalidArgument`] for negative or all-zero weights or a
/// source with no spread when scaling is fitted.
pub fn fit_similarity(
    source: MatRef<'_, f64>,
    target: MatRef<'_, f64>,
    weights: Option<&[f64]>,
    options: &ProcrustesOptions,
) -> Result<(Similarity, f64)> {
    let (n, d) = source.shape();
    if target.shape() != source.shape() {
        return Err(Error::Shape {
            name: "target",
            expected: shape_str(&[n, d]),
            got: shape_str(&[target.nrows(), target.ncols()]),
        });
    }
    if d == 0 {
        return Err(Error::Shape {
            name: "source",
            expected: "(n, D) with D >= 1".into(),
            got: shape_str(&[n, d]),
        });
    }
    if n < 2 {
        return Err(Error::TooFew {
            name: "source",
            min: 2,
            what: "points",
            got: n,
        });
    }
    check_finite_mat("source", source)?;
    check_finite_mat("target", target)?;
    if let Some(w) = weights {
        if w.len() != n {
            return Err(Error::Shape {
                name: "weights",
                expected: shape_str(&[n]),
                got: shape_str(&[w.len()]),
            });
        }
        if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::InvalidArgument {
                name: "weights",
                expected: "finite non-negative values".into(),
                got: format!("{} at index {i}", w[i]),
            });
        }
        if w.iter().sum::<f64>() <= 0.0 {
            return Err(Error::InvalidArgument {
                name: "weights",
                expected: "at least one positive weight".into(),
                got: "all zero".into(),
            });
        }
    }
    let wt = |i: usize| weights.map_or(1.0, |w| w[i]);
    let wsum: f64 = (0..n).map(wt).sum();
    let mut mx = DVector::<f64>::zeros(d);
    let mut my = DVector::<f64>::zeros(d);
    for i in 0..n {
        for a in 0..d {
            mx[a] += wt(i) * source[(i, a)];
            my[a] += wt(i) * target[(i, a)];
        }
    }
    mx /= wsum;
    my /= wsum;
    let mut cov = DMatrix::<f64>::zeros(d, d);
    let mut var_x = 0.0;
    for i in 0..n {
        let w = wt(i);
        for a in 0..d {
            let ya = target[(i, a)] - my[a];
            for b in 0..d {
                cov[(a, b)] += w * ya * (source[(i, b)] - mx[b]);
            }
            let xa = source[(i, a)] - mx[a];
            var_x += w * xa * xa;
        }
    }
    cov /= wsum;
    var_x /= wsum;
    if options.scaling && var_x <= f64::MIN_POSITIVE {
        return Err(Error::InvalidArgument {
            name: "source",
            expected: "points with non-zero spread (to fit a scale)".into(),
            got: "all points equal".into(),
        });
    }
    let (rotation, trace) = optimal_rotation(&cov, options.reflection)?;
    let scale = if options.scaling { trace / var_x } else { 1.0 };
    if options.scaling && (scale.is_nan() || scale <= 0.0) {
        return Err(Error::InvalidArgument {
            name: "target",
            expected: "points whose spread correlates with `source` (a positive scale)".into(),
            got: if cov.iter().all(|c| *c == 0.0) {
                "points with no spread or no correlation with `source` (best scale 0)".into()
            } else {
                format!("a best scale of {scale}")
            },
        });
    }
    let translation = &my - (&rotation * &mx) * scale;
    let t = Similarity {
        rotation,
        scale,
        translation,
    };
    let rms = weighted_rms(&t, source, target, weights);
    Ok((t, rms))
}

/// Rotation `R` maximizing `tr(Rᵀ C)` for the cross-covariance `C = Σ y xᵀ`, and that maximum
/// `tr(S D)` (with the reflection fix `D`).
fn optimal_rotation(cov: &DMatrix<f64>, reflection: bool) -> Result<(DMatrix<f64>, f64)> {
    let d = cov.nrows();
    let svd = cov.clone().svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(Error::Numerical {
            what: "Procrustes SVD",
            detail: "no singular vectors".into(),
        });
    };
    let s = svd.singular_values;
    let mut fix = DVector::<f64>::from_element(d, 1.0);
    if !reflection {
        let det = u.determinant() * vt.determinant();
        if det < 0.0 {
            // flip the direction of the smallest singular value
            let mut imin = 0;
            for i in 1..d {
                if s[i] < s[imin] {
                    imin = i;
                }
            }
            fix[imin] = -1.0;
        }
    }
    let r = &u * DMatrix::from_diagonal(&fix) * &vt;
    let trace: f64 = (0..d).map(|i| s[i] * fix[i]).sum();
    if !r.iter().all(|v| v.is_finite()) {
        return Err(Error::Numerical {
            what: "Procrustes SVD",
            detail: "non-finite rotation".into(),
        });
    }
    Ok((r, trace))
}

fn weighted_rms(
    t: &Similarity,
    source: MatRef<'_, f64>,
    target: MatRef<'_, f64>,
    weights: Option<&[f64]>,
) -> f64 {
    let (n, d) = source.shape();
    let sr = &t.rotation * t.scale;
    let mut ss = 0.0;
    let mut wsum = 0.0;
    for i in 0..n {
        let w = weights.map_or(1.0, |w| w[i]);
        let mut e = 0.0;
        for a in 0..d {
            let mut y = t.translation[a];
            for b in 0..d {
                y += sr[(a, b)] * source[(i, b)];
            }
            let r = y - target[(i, a)];
            e += r * r;
        }
        ss += w * e;
        wsum += w;
    }
    (ss / wsum).sqrt()
}

/// Options of [`generalized_procrustes`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpaOptions {
    /// Fit a scale per shape (full GPA); otherwise rotations and translations only.
    pub scaling: bool,
    /// Stop when the relative change of the Procrustes sum of squares is below `tol`.
    pub tol: f64,
    /// Maximum number of iterations.
    pub max_iter: usize,
}

impl Default for GpaOptions {
    fn default() -> Self {
        Self {
            scaling: true,
            tol: 1e-10,
            max_iter: 100,
        }
    }
}

/// Result of [`generalized_procrustes`].
#[derive(Debug, Clone)]
pub struct GpaResult {
    /// The aligned shapes, each `(V, D)`.
    pub aligned: Vec<Mat<f64>>,
    /// The mean shape, `(V, D)`, centred at the origin.
    pub mean: Mat<f64>,
    /// For each shape, the transform that maps it onto its aligned version.
    pub transforms: Vec<Similarity>,
    /// Iterations performed.
    pub iterations: usize,
    /// Whether the tolerance was met within `max_iter` iterations.
    pub converged: bool,
}

/// Generalized Procrustes analysis of `shapes` (each `(V, D)`, corresponding points).
///
/// Each shape is centred (and, with `scaling`, scaled to unit centroid size), then the
/// shapes are aligned in turn to the current mean, which is recomputed (and renormalized to
/// unit size) until the Procrustes sum of squares stops changing. With `scaling` this is the
/// full GPA whose mean is the full Procrustes mean (the dominant eigenvector of
/// `Σ vec(Xᵢ) vec(Xᵢ)ᵀ / ‖Xᵢ‖²` over rotations), as in Gower (1975) and `shapes::procGPA`.
/// The result is returned in the units of the input: the mean is rescaled to the average
/// centroid size of the inputs and its orientation is that of the first shape.
///
/// # Errors
/// [`Error::TooFew`] for fewer than 2 shapes or points, [`Error::Shape`] when the shapes
/// differ in size, [`Error::NonFinite`], [`Error::InvalidArgument`] for a shape whose points
/// are all equal or a non-positive `tol`.
pub fn generalized_procrustes(
    shapes: &[MatRef<'_, f64>],
    options: &GpaOptions,
) -> Result<GpaResult> {
    let n = shapes.len();
    if n < 2 {
        return Err(Error::TooFew {
            name: "shapes",
            min: 2,
            what: "shapes",
            got: n,
        });
    }
    let (v, d) = shapes[0].shape();
    if v < 2 || d == 0 {
        return Err(Error::TooFew {
            name: "shapes",
            min: 2,
            what: "points per shape",
            got: v,
        });
    }
    if options.max_iter == 0 {
        return Err(Error::InvalidArgument {
            name: "max_iter",
            expected: "a positive integer".into(),
            got: "0".into(),
        });
    }
    if !(options.tol > 0.0 && options.tol.is_finite()) {
        return Err(Error::InvalidArgument {
            name: "tol",
            expected: "a positive number".into(),
            got: format!("{}", options.tol),
        });
    }
    for (i, s) in shapes.iter().enumerate() {
        if s.shape() != (v, d) {
            return Err(Error::Shape {
                name: "shapes",
                expected: format!("every shape {}", shape_str(&[v, d])),
                got: format!("{} for shape {i}", shape_str(&[s.nrows(), s.ncols()])),
            });
        }
        check_finite_mat("shapes", *s).map_err(|_| Error::NonFinite {
            name: "shapes",
            row: i,
        })?;
    }

    // Pre-normalization: centre and (optionally) scale to unit size.
    let mut pre: Vec<Similarity> = Vec::with_capacity(n);
    let mut work: Vec<Mat<f64>> = Vec::with_capacity(n);
    let mut mean_size = 0.0;
    for (i, s) in shapes.iter().enumerate() {
        let c: Vec<f64> = (0..d)
            .map(|a| (0..v).map(|k| s[(k, a)]).sum::<f64>() / v as f64)
            .collect();
        let x = Mat::from_fn(v, d, |k, a| s[(k, a)] - c[a]);
        let size = x.norm_l2();
        if size <= f64::MIN_POSITIVE {
            return Err(Error::InvalidArgument {
                name: "shapes",
                expected: "shapes with non-zero spread".into(),
                got: format!("shape {i} has all its points equal"),
            });
        }
        mean_size += size / n as f64;
        let sc = if options.scaling { 1.0 / size } else { 1.0 };
        pre.push(Similarity {
            rotation: DMatrix::identity(d, d),
            scale: sc,
            translation: DVector::from_iterator(d, c.iter().map(|ci| -ci * sc)),
        });
        work.push(Mat::from_fn(v, d, |k, a| x[(k, a)] * sc));
    }

    let ref_ss: f64 = work.iter().map(|w| w.norm_l2().powi(2)).sum();
    let mut mean = work[0].clone();
    let mut fits: Vec<Similarity> = vec![Similarity::identity(d); n];
    let mut aligned: Vec<Mat<f64>> = work.clone();
    let mut last_ss = f64::INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    let opts = ProcrustesOptions {
        scaling: options.scaling,
        reflection: false,
    };
    while iterations < options.max_iter {
        iterations += 1;
        for i in 0..n {
            let (t, _) = fit_similarity(work[i].as_ref(), mean.as_ref(), None, &opts)?;
            aligned[i] = t.apply(work[i].as_ref())?;
            fits[i] = t;
        }
        let mut new_mean = Mat::<f64>::zeros(v, d);
        for a in &aligned {
            new_mean += a;
        }
        new_mean *= faer::Scale(1.0 / n as f64);
        if options.scaling {
            let sz = new_mean.norm_l2();
            new_mean *= faer::Scale(1.0 / sz);
        }
        let ss: f64 = aligned
            .iter()
            .map(|a| (a - &new_mean).norm_l2().powi(2))
            .sum();
        mean = new_mean;
        // relative change, with a floor at rounding level for populations that align exactly
        if (last_ss - ss).abs() <= options.tol * ss.max(f64::EPSILON * ref_ss) {
            converged = true;
            break;
        }
        last_ss = ss;
    }

    // Express in input units: the mean gets the average input size.
    let post = if options.scaling { mean_size } else { 1.0 };
    let post_t = Similarity {
        rotation: DMatrix::identity(d, d),
        scale: post,
        translation: DVector::zeros(d),
    };
    let transforms: Vec<Similarity> = (0..n)
        .map(|i| post_t.compose(&fits[i].compose(&pre[i])))
        .collect();
    let aligned: Vec<Mat<f64>> = aligned.iter().map(|a| a * faer::Scale(post)).collect();
    let mean = mean * faer::Scale(post);
    Ok(GpaResult {
        aligned,
        mean,
        transforms,
        iterations,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Rng;

    fn rot3(ax: f64, ay: f64, az: f64) -> DMatrix<f64> {
        let r = nalgebra::Rotation3::from_euler_angles(ax, ay, az);
        DMatrix::from_column_slice(3, 3, r.matrix().as_slice())
    }

    fn random_points(n: usize, d: usize, seed: u64) -> Mat<f64> {
        let mut rng = Rng::new(seed);
        Mat::from_fn(n, d, |_, _| rng.normal() * 10.0)
    }

    #[test]
    fn recovers_a_known_similarity() {
        let x = random_points(50, 3, 1);
        let t = Similarity {
            rotation: rot3(0.3, -1.1, 2.0),
            scale: 1.7,
            translation: DVector::from_vec(vec![5.0, -3.0, 12.0]),
        };
        let y = t.apply(x.as_ref()).unwrap();
        let (fit, rms) =
            fit_similarity(x.as_ref(), y.as_ref(), None, &ProcrustesOptions::default()).unwrap();
        assert!(rms < 1e-10);
        assert!((fit.scale - 1.7).abs() < 1e-12);
        assert!((&fit.rotation - &t.rotation).norm() < 1e-12);
        assert!((&fit.translation - &t.translation).norm() < 1e-10);
        let back = fit.inverse().apply(y.as_ref()).unwrap();
        assert!((back - &x).norm_l2() < 1e-9);
    }

    #[test]
    fn never_a_reflection_unless_asked() {
        let x = random_points(20, 3, 2);
        // mirror image
        let y = Mat::from_fn(20, 3, |i, a| if a == 0 { -x[(i, a)] } else { x[(i, a)] });
        let (rigid, rms) =
            fit_similarity(x.as_ref(), y.as_ref(), None, &ProcrustesOptions::default()).unwrap();
        assert!(rigid.rotation.determinant() > 0.0);
        assert!(rms > 1.0);
        let (refl, rms2) = fit_similarity(
            x.as_ref(),
            y.as_ref(),
            None,
            &ProcrustesOptions {
                scaling: true,
                reflection: true,
            },
        )
        .unwrap();
        assert!(refl.rotation.determinant() < 0.0);
        assert!(rms2 < 1e-10);
    }

    #[test]
    fn weights_select_points() {
        let x = random_points(10, 2, 3);
        let mut y = x.clone();
        y[(9, 0)] += 100.0; // an outlier
        let mut w = vec![1.0; 10];
        w[9] = 0.0;
        let (t, rms) = fit_similarity(
            x.as_ref(),
            y.as_ref(),
            Some(&w),
            &ProcrustesOptions::default(),
        )
        .unwrap();
        assert!(rms < 1e-10);
        assert!((t.scale - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gpa_mean_is_invariant_to_similarity_of_inputs() {
        let base = random_points(12, 3, 4);
        let mut rng = Rng::new(9);
        let shapes: Vec<Mat<f64>> = (0..8)
            .map(|_| Mat::from_fn(12, 3, |i, a| base[(i, a)] + rng.normal()))
            .collect();
        let refs: Vec<MatRef<'_, f64>> = shapes.iter().map(|s| s.as_ref()).collect();
        let a = generalized_procrustes(&refs, &GpaOptions::default()).unwrap();
        assert!(a.converged);
        let moved: Vec<Mat<f64>> = shapes
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let t = Similarity {
                    rotation: rot3(i as f64, 0.5 * i as f64, -0.2),
                    scale: 1.0 + 0.1 * i as f64,
                    translation: DVector::from_vec(vec![i as f64, 2.0, -3.0]),
                };
                t.apply(s.as_ref()).unwrap()
            })
            .collect();
        let refs2: Vec<MatRef<'_, f64>> = moved.iter().map(|s| s.as_ref()).collect();
        let b = generalized_procrustes(&refs2, &GpaOptions::default()).unwrap();
        // same mean up to a similarity
        let (_, rms) = fit_similarity(
            a.mean.as_ref(),
            b.mean.as_ref(),
            None,
            &ProcrustesOptions::default(),
        )
        .unwrap();
        assert!(rms < 1e-7, "{rms}");
        // transforms reproduce the aligned shapes
        for i in 0..8 {
            let y = a.transforms[i].apply(shapes[i].as_ref()).unwrap();
            assert!((y - &a.aligned[i]).norm_l2() < 1e-9);
        }
    }
}
