//! Non-rigid 2D/3D reconstruction of a bone from calibrated X-ray images by its statistical
//! shape model (Zheng & Nolte 2006; Dong et al., Algorithms 2 and 3).
//!
//! The start is first moved onto the bone ([`ReconstructOptions::centre_search`]: the shift of
//! its projected mask in every view to the nearest best contrast, triangulated). Then each
//! iteration, for the current instance `T(μ + Φ β)`:
//! 1. the outer silhouette of the instance in every view ([`silhouette`], `outer_only`) is
//!    the template, and the image contour is extracted along it ([`extract_contour`]: each
//!    extracted point stays linked to the mesh vertex its template node came from);
//! 2. each extracted point is back-projected as a ray from the view's source; the point on
//!    the ray closest to the linked vertex is that vertex's target, with the plane through
//!    the ray and the contour's tangent as its point-to-plane normal (the vertex may slide
//!    along the contour and along the ray, not across the contour);
//! 3. the pose in closed form (Umeyama on the pairs) for the first iterations, then pose and
//!    shape together by the Gauss–Newton step of [`crate::fitting`] on
//!    `Σ w ρ(r) / σ² + ‖β‖²` — the regularized least squares `ρ Σ d² + (1 − ρ) Σ β²/λ` of
//!    the seed with `σ²` for `(1 − ρ)/ρ`.
//!
//! It stops when the vertices move less than `tolerance` (mean, world units) between two
//! iterations, i.e. when the contours stop moving.

use super::{
    best_mask_shift, extract_contour_oriented, move_to_pixels, project_mask, silhouette,
    ExtractOptions, ExtractedContour, ImageGradient, View,
};
use crate::error::{Error, Result};
use crate::fitting::{check_surface_model, fit_pose, Observation, Phi, Pose};
use crate::mesh::{TriMesh, P3};
use crate::pca::PcaModel;
use crate::procrustes::Similarity;
use rayon::prelude::*;

/// One calibrated image: its view and its pixels (`(height, width)` row-major).
#[derive(Debug, Clone, Copy)]
pub struct XrayImage<'a> {
    /// The view the image was taken from.
    pub view: &'a View,
    /// Pixels, `(view.height(), view.width())` row-major.
    pub pixels: &'a [f64],
}

/// Options of [`reconstruct_from_contours`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructOptions {
    /// Use the first `n_modes` modes (`None`: all).
    pub n_modes: Option<usize>,
    /// Pose estimated with the shape.
    pub pose: Pose,
    /// `σ²` (squared world units) of the shape update: larger keeps the shape nearer the mean.
    pub regularization: f64,
    /// Iterations with the closed-form pose only, before the shape moves; they search twice
    /// as far, in images smoothed twice as much (coarse to fine).
    pub pose_iterations: usize,
    /// Maximum number of iterations.
    pub max_iterations: usize,
    /// Stop when the vertices move less than this (mean, world units) in an iteration.
    pub tolerance: f64,
    /// Gaussian smoothing of the images before their gradient (pixels).
    pub sigma: f64,
    /// Nodes with a lower extraction confidence are not used.
    pub min_confidence: f64,
    /// Contour extraction.
    pub extract: ExtractOptions,
    /// Starts: the given pose and `n_starts − 1` jittered copies of it (run in parallel; the
    /// fit whose contours end closest to their rays is kept). On the VerSe folds 4 starts
    /// helped some starts and hurt others (a wrong pose can fit the outlines as closely), so the
    /// default is 1.
    pub n_starts: usize,
    /// The jitter of the extra starts: a rotation (degrees) about a random axis through the
    /// model's centre, and a shift (world units).
    pub start_spread: (f64, f64),
    /// Before the fit, each start is moved onto the bone: in every view, the shift (at most
    /// this many pixels) of its projected mask to a local maximum of the contrast with a band
    /// around it, by steepest ascent from no shift ([`best_mask_shift`]), and the translation
    /// whose projections make those shifts ([`move_to_pixels`]). The start as given is
    /// fitted too (in parallel), and kept only where its contours end much closer to their
    /// rays. No centring (the start where it is, one fit) under 1 pixel, with
    /// [`Pose::Fixed`] (the pose is not fitted) and with [`super::Polarity::Any`] (no bright
    /// side to move to).
    pub centre_search: f64,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        Self {
            n_modes: None,
            pose: Pose::Similarity,
            regularization: 1.0,
            pose_iterations: 10,
            max_iterations: 40,
            tolerance: 0.02,
            sigma: 1.5,
            min_confidence: 0.05,
            extract: ExtractOptions::default(),
            n_starts: 1,
            start_spread: (6.0, 4.0),
            centre_search: 40.0,
        }
    }
}

impl ReconstructOptions {
    /// The options' domains.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the first option out of its domain.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &'static str, expected: &str, got: String| {
            Err(Error::InvalidArgument {
                name,
                expected: expected.into(),
                got,
            })
        };
        if self.n_modes == Some(0) {
            return bad("n_modes", "a positive integer", "0".into());
        }
        if !(self.regularization > 0.0 && self.regularization.is_finite()) {
            return bad(
                "regularization",
                "a positive finite noise variance",
                self.regularization.to_string(),
            );
        }
        if !(self.centre_search >= 0.0 && self.centre_search.is_finite()) {
            return bad(
                "centre_search",
                "a finite radius ≥ 0 (pixels)",
                self.centre_search.to_string(),
            );
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", "a positive integer", "0".into());
        }
        if !(self.tolerance >= 0.0 && self.tolerance.is_finite()) {
            return bad(
                "tolerance",
                "a finite distance ≥ 0",
                self.tolerance.to_string(),
            );
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return bad(
                "min_confidence",
                "a fraction in [0, 1]",
                self.min_confidence.to_string(),
            );
        }
        if !(self.sigma >= 0.0 && self.sigma.is_finite()) {
            return bad(
                "sigma",
                "a finite smoothing width ≥ 0 (pixels)",
                self.sigma.to_string(),
            );
        }
        if !(1..=64).contains(&self.n_starts) {
            return bad(
                "n_starts",
                "an integer in [1, 64]",
                self.n_starts.to_string(),
            );
        }
        let (deg, mm) = self.start_spread;
        if !(deg >= 0.0 && deg.is_finite() && mm >= 0.0 && mm.is_finite()) {
            return bad(
                "start_spread",
                "finite (degrees, world units) ≥ 0",
                format!("({deg}, {mm})"),
            );
        }
        self.extract.check()
    }
}

/// Result of [`reconstruct_from_contours`].
#[derive(Debug, Clone)]
pub struct XrayFit {
    /// Model → world similarity.
    pub transform: Similarity,
    /// Standardized coefficients of the fitted modes, `(k,)`.
    pub beta: Vec<f64>,
    /// The fitted shape in model space, `(V, 3)`.
    pub model_points: Vec<P3>,
    /// The fitted shape in world space, `(V, 3)`.
    pub vertices: Vec<P3>,
    /// Per view: the contour extracted along the final silhouette.
    pub contours: Vec<ExtractedContour>,
    /// Per view, per extracted node: the distance (pixels) from the extracted point to the
    /// projection of its linked vertex.
    pub residuals_px: Vec<Vec<f64>>,
    /// Per view, per extracted node: the distance (world units) from its linked vertex to
    /// the back-projected ray of the extracted point.
    pub residuals_mm: Vec<Vec<f64>>,
    /// Mean ray-to-vertex distance (world units) of the used nodes, per iteration.
    pub history: Vec<f64>,
    /// Iterations performed.
    pub iterations: usize,
    /// Whether the vertices stopped moving (within `tolerance`).
    pub converged: bool,
    /// Which start of the multi-start was kept (0: the given pose).
    pub start: usize,
    /// The final mean ray-to-vertex distance of every start (`None` where it failed); the
    /// lowest is kept.
    pub start_scores: Vec<Option<f64>>,
    /// The translation (world units) that moved the kept start onto the bone before the fit
    /// ([`ReconstructOptions::centre_search`]; zero where no centring is done, and where the
    /// fit from the start as given was kept).
    pub centring: P3,
}

/// Weight of the point-to-point term of a contour point next to its across-contour term: the
/// vertex may slide along the contour and along its ray (a small weight keeps the
/// Gauss–Newton system determined where one view alone constrains a part).
const RAY_POINT_WEIGHT: f64 = 0.01;

/// The closest point to `y` on the ray from `s` along the unit `d`, and the unit normal of
/// the plane through the ray and the contour tangent (the direction across the contour).
fn ray_target(view: &View, px: [f64; 2], normal2: [f64; 2], y: P3) -> (P3, P3) {
    let s = view.source();
    let d = view.ray_direction(px);
    let lam = (0..3).map(|i| (y[i] - s[i]) * d[i]).sum::<f64>().max(0.0);
    let target = std::array::from_fn(|i| s[i] + lam * d[i]);
    let d2 = view.ray_direction([px[0] + normal2[0], px[1] + normal2[1]]);
    let along = (0..3).map(|i| d2[i] * d[i]).sum::<f64>();
    let n: P3 = std::array::from_fn(|i| d2[i] - along * d[i]);
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let n = if l > 0.0 { n.map(|v| v / l) } else { [0.0; 3] };
    (target, n)
}

/// The similarity a fraction `f` of the way from `a` to `b` (rotation along the geodesic,
/// scale geometrically, translation linearly).
fn blend(a: &Similarity, b: &Similarity, f: f64) -> Similarity {
    use nalgebra::{DMatrix, Matrix3, Rotation3};
    if f >= 1.0 {
        return b.clone();
    }
    let ra = Rotation3::from_matrix_unchecked(Matrix3::from_fn(|i, j| a.rotation[(i, j)]));
    let rb = Rotation3::from_matrix_unchecked(Matrix3::from_fn(|i, j| b.rotation[(i, j)]));
    let d = (rb * ra.inverse()).scaled_axis() * f;
    let r = Rotation3::new(d) * ra;
    Similarity {
        rotation: DMatrix::from_fn(3, 3, |i, j| r[(i, j)]),
        scale: a.scale * (b.scale / a.scale).powf(f),
        translation: &a.translation + (&b.translation - &a.translation) * f,
    }
}

fn distance(a: P3, b: P3) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Edges kept by [`ImageGradient::outer_edges`] relative to the strongest: weak enough to
/// keep the faint outline of thin parts, strong enough to drop the noise.
const EDGE_THRESHOLD: f64 = 0.15;

/// An image's outer edge pixels with their outward directions, in a k-d tree.
struct Edges {
    tree: crate::spatial::KdTree,
    out: Vec<[f64; 2]>,
}

impl Edges {
    fn new(e: Vec<([f64; 2], [f64; 2])>) -> Self {
        let tree = crate::spatial::KdTree::new(e.iter().map(|(p, _)| [p[0], p[1], 0.0]).collect());
        Self {
            tree,
            out: e.into_iter().map(|(_, d)| d).collect(),
        }
    }
}

/// The template nodes `e` (extracted with no search) moved to their nearest edge whose
/// outward direction is within 60° of the node's normal, within `radius` pixels; nodes with
/// no such edge get zero confidence.
fn nearest_edges(mut e: ExtractedContour, edges: &Edges, radius: f64) -> ExtractedContour {
    for i in 0..e.len() {
        let (c, n) = (e.template[i], e.normals[i]);
        let hit = edges
            .tree
            .k_nearest([c[0], c[1], 0.0], 16)
            .into_iter()
            .find(|&(j, d2)| {
                let o = edges.out[j];
                d2 <= radius * radius && o[0] * n[0] + o[1] * n[1] >= 0.5
            });
        match hit {
            Some((j, _)) => {
                let p = edges.tree.points()[j];
                e.points[i] = [p[0], p[1]];
                e.confidence[i] = 1.0;
            }
            None => e.confidence[i] = 0.0,
        }
    }
    e
}

/// The silhouettes of the instance `y` and the contours extracted along them, per view.
fn extract_all(
    y: &[P3],
    base: &TriMesh,
    images: &[XrayImage<'_>],
    gradients: &[ImageGradient],
    options: &ReconstructOptions,
) -> Result<Vec<ExtractedContour>> {
    let mesh = base.with_vertices(y.to_vec())?;
    let normals = mesh.vertex_normals();
    images
        .iter()
        .zip(gradients)
        .map(|(im, g)| {
            let templates = silhouette(&mesh, im.view, true).map_err(|_| Error::Numerical {
                what: "reconstruct_from_xrays",
                detail: "the model moved behind a view's source (the fit diverged)".into(),
            })?;
            // outward at each silhouette vertex: its surface normal, projected (on the
            // contour generator the normal is across the ray)
            let outward: Vec<Vec<[f64; 2]>> = templates
                .iter()
                .map(|c| {
                    c.vertices
                        .iter()
                        .zip(&c.points)
                        .map(|(&v, p)| {
                            let (y0, n) = (y[v as usize], normals[v as usize]);
                            let (q, _) = im
                                .view
                                .project_point(std::array::from_fn(|d| y0[d] + 0.5 * n[d]));
                            [q[0] - p[0], q[1] - p[1]]
                        })
                        .collect()
                })
                .collect();
            extract_contour_oriented(g, &templates, &outward, &options.extract)
        })
        .collect()
}

/// Reconstructs the shape seen in calibrated `images` with `model` (points `(V, 3)`,
/// point-interleaved) and its surface `faces`, from the pose `init`.
///
/// # Errors
/// [`Error::InvalidArgument`] for a model that is not 3D points, faces out of range, bad
/// options, an `init` that is not a similarity, no image, an image whose size is not its
/// view's; [`Error::NonFinite`] for NaN pixels; [`Error::TooFew`] when the model in its
/// initial pose is seen by no view (no contour to extract) or fewer than 6 contour points
/// are found; [`Error::Numerical`] when the fit diverges.
pub fn reconstruct_from_contours(
    model: &PcaModel,
    faces: &[[u32; 3]],
    images: &[XrayImage<'_>],
    init: &Similarity,
    options: &ReconstructOptions,
) -> Result<XrayFit> {
    let nv = check_arguments(model, faces, images, init, options)?;
    let gradients = image_gradients(images, options.sigma)?;
    let coarse = if options.pose_iterations > 0 && options.pose != Pose::Fixed {
        image_gradients(images, 2.0 * options.sigma.max(1.0))?
    } else {
        Vec::new()
    };
    // the coarse stage: the silhouette's nodes matched to the nearest outer edge of the
    // image in any direction (a larger capture range than the search along the normals)
    let coarse_options = ReconstructOptions {
        extract: ExtractOptions {
            search: 0.0,
            ..options.extract.clone()
        },
        ..options.clone()
    };
    let edges: Vec<Edges> = coarse
        .iter()
        .map(|g| Edges::new(g.outer_edges(options.extract.polarity, EDGE_THRESHOLD)))
        .collect();
    let k = options
        .n_modes
        .unwrap_or(model.n_modes())
        .min(model.n_modes());
    let phi = Phi::new(model, k);
    let mean = phi.instance(&vec![0.0; k]);
    for (i, im) in images.iter().enumerate() {
        let start = mean.iter().map(|q| init.apply_point(*q));
        im.view
            .check_sees("init", start)
            .map_err(|_| Error::InvalidArgument {
                name: "init",
                expected: "a pose in which every view sees the model".into(),
                got: format!("the model wholly behind the source of view {i}"),
            })?;
    }
    // the given start, and jittered copies of it: the coarse stage can stop in a wrong pose,
    // and the fit whose contours end closest to their rays is kept
    let centre: P3 = {
        let n = mean.len().max(1) as f64;
        std::array::from_fn(|d| mean.iter().map(|q| init.apply_point(*q)[d]).sum::<f64>() / n)
    };
    let starts: Vec<Similarity> = (0..options.n_starts)
        .map(|s| {
            if s == 0 {
                init.clone()
            } else {
                jitter(init, centre, s as u64, options.start_spread)
            }
        })
        .collect();
    let base = TriMesh::from_vec(mean, faces.to_vec())?;
    let ctx = Context {
        phi: &phi,
        base: &base,
        images,
        gradients: &gradients,
        coarse: &coarse,
        coarse_options: &coarse_options,
        edges: &edges,
        options,
        nv,
    };
    // no shift without a polarity: no second fit
    let centring = options.centre_search >= 1.0
        && options.pose != Pose::Fixed
        && options.extract.polarity != super::Polarity::Any;
    // every start centred, and (where the centring is on) as given too: the pair decided by
    // `centred_or_kept`
    let fits: Vec<Result<XrayFit>> = starts
        .par_iter()
        .map(|s| {
            if centring {
                let (centred, kept) =
                    rayon::join(|| ctx.fit_from(s, true), || ctx.fit_from(s, false));
                centred_or_kept(centred, kept)
            } else {
                ctx.fit_from(s, false)
            }
        })
        .collect();
    best_fit(fits)
}

/// How much closer to their rays (the final mean ray distance) the contours of the start as
/// given must end than the centred start's for the start as given to be kept.
const KEPT_IF_CLOSER_BY: f64 = 2.0;

/// The fit from the centred start, unless the fit from the start as given ends with its
/// contours [`KEPT_IF_CLOSER_BY`] times closer to their rays (or the centred one failed).
/// From a start turned far from the bone (a femur turned 40°, the default start), the mask's
/// best shift can be another part's and that fit fails grossly (mean ray distance 1.6–6.5 mm
/// against 0.14–0.28 mm); on the VerSe folds from 10° / 10 mm the two end within the factor
/// (within 25 % of each other on the 17 starts measured one by one), and the centred one is
/// the better more often (BENCHMARKS.md).
fn centred_or_kept(centred: Result<XrayFit>, kept: Result<XrayFit>) -> Result<XrayFit> {
    match (final_score(&centred), final_score(&kept)) {
        (Some(a), Some(b)) if b * KEPT_IF_CLOSER_BY < a => kept,
        (None, Some(_)) => kept,
        _ => centred,
    }
}

/// The checks of [`reconstruct_from_contours`]'s arguments; the model's number of vertices.
fn check_arguments(
    model: &PcaModel,
    faces: &[[u32; 3]],
    images: &[XrayImage<'_>],
    init: &Similarity,
    options: &ReconstructOptions,
) -> Result<usize> {
    options.check()?;
    Similarity::new(init.rotation.clone(), init.scale, init.translation.clone())?;
    if init.dim() != 3 {
        return Err(Error::InvalidArgument {
            name: "init",
            expected: "a 3D similarity".into(),
            got: format!("a {}D one", init.dim()),
        });
    }
    let nv = check_surface_model(model, faces)?;
    if images.is_empty() {
        return Err(Error::TooFew {
            name: "images",
            min: 1,
            what: "images",
            got: 0,
        });
    }
    Ok(nv)
}

/// The smoothed gradient (scale `sigma` px) of every image, checked against its view's size.
fn image_gradients(images: &[XrayImage<'_>], sigma: f64) -> Result<Vec<ImageGradient>> {
    images
        .iter()
        .enumerate()
        .map(|(i, im)| {
            let (w, h) = (im.view.width(), im.view.height());
            if im.pixels.len() != w * h {
                return Err(Error::InvalidArgument {
                    name: "images",
                    expected: format!("image {i} of its view's size ({h}, {w})"),
                    got: format!("{} pixels", im.pixels.len()),
                });
            }
            ImageGradient::new(im.pixels, w, h, sigma)
        })
        .collect()
}

/// The fit of a multi-start whose contours end closest to their rays, with every start's
/// score (`None`: that start failed); every start failed: the first start's error.
/// A fit's final mean ray-to-vertex distance, `None` where it failed (an error, or not
/// finite).
fn final_score(fit: &Result<XrayFit>) -> Option<f64> {
    fit.as_ref()
        .ok()
        .and_then(|f| f.history.last().copied())
        .filter(|x| x.is_finite())
}

fn best_fit(fits: Vec<Result<XrayFit>>) -> Result<XrayFit> {
    let scores: Vec<Option<f64>> = fits.iter().map(final_score).collect();
    let best = (0..fits.len())
        .filter(|&i| scores[i].is_some())
        .min_by(|&a, &b| {
            scores[a]
                .unwrap_or(f64::INFINITY)
                .total_cmp(&scores[b].unwrap_or(f64::INFINITY))
        });
    let Some(best) = best else {
        // every start failed: the given start's error
        return fits.into_iter().next().unwrap_or(Err(Error::TooFew {
            name: "n_starts",
            min: 1,
            what: "starts",
            got: 0,
        }));
    };
    let mut fit = fits
        .into_iter()
        .nth(best)
        .expect("in range")
        .expect("a scored start");
    fit.start = best;
    fit.start_scores = scores;
    Ok(fit)
}

/// A rotation of `spread.0` degrees about a pseudo-random axis through `centre`, and a shift of
/// `spread.1` world units in a pseudo-random direction, after `t` (start `seed` of a multi-start).
fn jitter(t: &Similarity, centre: P3, seed: u64, spread: (f64, f64)) -> Similarity {
    use nalgebra::{DMatrix, DVector, Rotation3, Vector3};
    let mut rng = crate::random::Rng::new(0x5eed_0000 + seed);
    let mut unit = || {
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        v / v.norm().max(1e-12)
    };
    let axis = unit();
    let shift = unit() * spread.1;
    let r = Rotation3::new(axis * spread.0.to_radians());
    let rm = DMatrix::from_fn(3, 3, |i, j| r[(i, j)]);
    let c = DVector::from_column_slice(&centre);
    let translation =
        &rm * (&t.translation - &c) + &c + DVector::from_column_slice(shift.as_slice());
    Similarity {
        rotation: &rm * &t.rotation,
        scale: t.scale,
        translation,
    }
}

/// What every start of a multi-start reconstruction shares.
struct Context<'a> {
    phi: &'a Phi,
    /// the mean shape: its faces and topology are shared by every iterate
    base: &'a TriMesh,
    images: &'a [XrayImage<'a>],
    gradients: &'a [ImageGradient],
    coarse: &'a [ImageGradient],
    coarse_options: &'a ReconstructOptions,
    edges: &'a [Edges],
    options: &'a ReconstructOptions,
    nv: usize,
}

impl Context<'_> {
    /// One reconstruction from the pose `init`.
    fn fit_from(&self, init: &Similarity, centre: bool) -> Result<XrayFit> {
        let Context {
            phi,
            images,
            gradients,
            options,
            nv,
            ..
        } = *self;
        let k = phi.k;
        let (mut t, centring) = if centre {
            self.centred(init)?
        } else {
            (init.clone(), [0.0; 3])
        };
        let mut beta = vec![0.0; k];
        let mut history = Vec::new();
        let mut converged = false;
        let mut iterations = 0;
        let sigma2 = options.regularization;
        let mut relax: f64 = 1.0;
        let mut x = phi.instance(&beta);
        let mut y: Vec<P3> = x.iter().map(|q| t.apply_point(*q)).collect();
        while iterations < options.max_iterations {
            iterations += 1;
            let shape = iterations > options.pose_iterations || options.pose == Pose::Fixed;
            let extracted = self.extract(&y, shape)?;
            if iterations == 1 {
                if let Some(i) = extracted.iter().position(|e| e.is_empty()) {
                    return Err(Error::InvalidArgument {
                        name: "init",
                        expected: "a pose in which every view sees the model".into(),
                        got: format!("no silhouette of the model in view {i}"),
                    });
                }
            }
            let (mut obs, conf) = self.observations(&y, &extracted);
            if obs.len() < 6 {
                return Err(Error::TooFew {
                    name: "images",
                    min: 6,
                    what:
                        "confident contour points (is there an edge near the model's silhouette?)",
                    got: obs.len(),
                });
            }
            let dsum: f64 = obs
                .iter()
                .map(|o| distance(o.target, y[o.vertices[0] as usize]))
                .sum();
            history.push(dsum / obs.len() as f64);
            if shape {
                robust_weights(&mut obs, &conf, &y);
                // a damped step once the residual stops decreasing (the silhouette's vertices
                // switch as the surface moves, and the full step can cycle between two states)
                let n = history.len();
                if n >= 2
                    && iterations > options.pose_iterations + 1
                    && history[n - 1] > history[n - 2]
                {
                    relax = (relax * 0.5).max(1.0 / 16.0);
                }
                let (nt, nb) = phi.joint_step(&t, &beta, &obs, sigma2, options.pose, None)?;
                t = blend(&t, &nt, relax);
                beta = beta
                    .iter()
                    .zip(&nb)
                    .map(|(a, b)| a + relax * (b - a))
                    .collect();
            } else {
                // rigid: the nearest edges of inner structures pull the outline inwards, which a
                // free scale follows (the scale moves with the shape, in the joint stage)
                let coarse_pose = if options.pose == Pose::Similarity {
                    Pose::Rigid
                } else {
                    options.pose
                };
                t = fit_pose(&x, &obs, coarse_pose)?;
            }
            x = phi.instance(&beta);
            let ny: Vec<P3> = x.iter().map(|q| t.apply_point(*q)).collect();
            if !ny.iter().flatten().all(|c| c.is_finite()) {
                return Err(Error::Numerical {
                    what: "reconstruct_from_xrays",
                    detail: "the pose or shape became non-finite (the fit diverged)".into(),
                });
            }
            let moved = y
                .iter()
                .zip(&ny)
                .map(|(a, b)| distance(*a, *b))
                .sum::<f64>()
                / nv as f64;
            y = ny;
            if shape && moved < options.tolerance {
                converged = true;
                break;
            }
        }
        let contours = extract_all(&y, self.base, images, gradients, options)?;
        let (residuals_px, residuals_mm) = residuals(images, &contours, &y);
        Ok(XrayFit {
            transform: t,
            beta,
            model_points: x,
            vertices: y,
            contours,
            residuals_px,
            residuals_mm,
            history,
            iterations,
            converged,
            start: 0,
            start_scores: Vec::new(),
            centring,
        })
    }

    /// `init` translated so that the mean shape's projection sits on the bone in every view
    /// ([`ReconstructOptions::centre_search`]), and the translation. The caller decides
    /// whether to centre (a search radius of at least 1 px, a pose that is not fixed, a
    /// polarity).
    fn centred(&self, init: &Similarity) -> Result<(Similarity, P3)> {
        let options = self.options;
        let y: Vec<P3> = self
            .base
            .vertices()
            .iter()
            .map(|q| init.apply_point(*q))
            .collect();
        let n = y.len().max(1) as f64;
        let c: P3 = std::array::from_fn(|d| y.iter().map(|q| q[d]).sum::<f64>() / n);
        let mesh = self.base.with_vertices(y)?;
        let mut pixels = Vec::with_capacity(self.images.len());
        for im in self.images {
            let (w, h) = (im.view.width(), im.view.height());
            let mask = project_mask(&mesh, im.view)?;
            let d = best_mask_shift(
                &mask,
                im.pixels,
                w,
                h,
                options.centre_search,
                options.extract.polarity,
            );
            let (p, _) = im.view.project_point(c);
            pixels.push([p[0] + d[0], p[1] + d[1]]);
        }
        let views: Vec<&View> = self.images.iter().map(|im| im.view).collect();
        let moved = move_to_pixels(&views, &pixels, c)?;
        let shift: P3 = std::array::from_fn(|d| moved[d] - c[d]);
        let mut t = init.clone();
        for d in 0..3 {
            t.translation[d] += shift[d];
        }
        Ok((t, shift))
    }

    /// The contours of the silhouette of the surface `y` in every image: searched along the
    /// normals (the `shape` stage), or (the coarse pose stage) matched to the nearest outer
    /// edge in any direction, on the coarser gradients.
    fn extract(&self, y: &[P3], shape: bool) -> Result<Vec<ExtractedContour>> {
        if shape {
            return extract_all(y, self.base, self.images, self.gradients, self.options);
        }
        let nodes = extract_all(y, self.base, self.images, self.coarse, self.coarse_options)?;
        Ok(nodes
            .into_iter()
            .zip(self.edges)
            .map(|(e, ed)| nearest_edges(e, ed, 2.0 * self.options.extract.search))
            .collect())
    }

    /// The confident contour points of every image as observations of their silhouette
    /// vertices (each pulled to its image point's ray, along the contour's normal), and
    /// their confidences.
    fn observations(
        &self,
        y: &[P3],
        extracted: &[ExtractedContour],
    ) -> (Vec<Observation>, Vec<f64>) {
        let mut obs = Vec::new();
        let mut conf = Vec::new();
        for (im, e) in self.images.iter().zip(extracted) {
            for i in 0..e.len() {
                if e.confidence[i] < self.options.min_confidence {
                    continue;
                }
                let v = e.vertices[i];
                let (target, normal) =
                    ray_target(im.view, e.points[i], e.normals[i], y[v as usize]);
                conf.push(e.confidence[i]);
                obs.push(Observation {
                    vertices: [v, v, v],
                    barycentric: [1.0, 0.0, 0.0],
                    target,
                    weight: 1.0,
                    normal,
                    point_weight: RAY_POINT_WEIGHT,
                });
            }
        }
        (obs, conf)
    }
}

/// Robust weights of the observations of the vertices `y`: the extraction's confidence `conf`,
/// times Huber weights beyond twice the median distance (a node that latched onto another
/// structure's edge).
fn robust_weights(obs: &mut [Observation], conf: &[f64], y: &[P3]) {
    let mut d: Vec<f64> = obs
        .iter()
        .map(|o| distance(o.target, y[o.vertices[0] as usize]))
        .collect();
    let mid = d.len() / 2;
    let delta = (2.0 * *d.select_nth_unstable_by(mid, f64::total_cmp).1).max(1e-6);
    for (o, c) in obs.iter_mut().zip(conf) {
        let r = distance(o.target, y[o.vertices[0] as usize]);
        o.weight = c * if r > delta { delta / r } else { 1.0 };
    }
}

/// Per image, the distance of each contour point to its silhouette vertex's projection (px)
/// and of the vertex to the point's ray (world units).
fn residuals(
    images: &[XrayImage<'_>],
    contours: &[ExtractedContour],
    y: &[P3],
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    images
        .iter()
        .zip(contours)
        .map(|(im, e)| {
            (0..e.len())
                .map(|i| {
                    let yv = y[e.vertices[i] as usize];
                    let (q, _) = im.view.project_point(yv);
                    let dp =
                        ((q[0] - e.points[i][0]).powi(2) + (q[1] - e.points[i][1]).powi(2)).sqrt();
                    let (target, _) = ray_target(im.view, e.points[i], e.normals[i], yv);
                    (dp, distance(target, yv))
                })
                .unzip()
        })
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::sphere;
    use crate::pca::PcaOptions;
    use crate::xray::project_mask;
    use faer::Mat;
    use nalgebra::{DMatrix, DVector, Rotation3};

    fn ellipsoid(base: &TriMesh, axes: P3) -> Vec<P3> {
        base.vertices()
            .iter()
            .map(|v| [v[0] * axes[0], v[1] * axes[1], v[2] * axes[2]])
            .collect()
    }

    /// A view from `source` looking at the origin.
    fn look_at(source: P3) -> View {
        let l = (source[0].powi(2) + source[1].powi(2) + source[2].powi(2)).sqrt();
        let z = source.map(|v| -v / l);
        let up = if z[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let x = crate::vec3::cross(z, up);
        let xl = crate::vec3::norm(x);
        let x = x.map(|v| v / xl);
        let y = crate::vec3::cross(z, x);
        let r = [x, y, z];
        let t: P3 = [0, 1, 2].map(|k| -crate::vec3::dot(r[k], source));
        View::from_intrinsics(
            [[2000.0, 0.0, 127.5], [0.0, 2000.0, 127.5], [0.0, 0.0, 1.0]],
            r,
            t,
            256,
            256,
        )
        .unwrap()
    }

    /// Each view with its image's pixels.
    fn xray_images<'a>(views: &'a [View], pixels: &'a [Vec<f64>]) -> Vec<XrayImage<'a>> {
        views
            .iter()
            .zip(pixels)
            .map(|(view, p)| XrayImage { view, pixels: p })
            .collect()
    }

    #[test]
    fn recovers_an_ellipsoid_from_three_silhouette_images() {
        let base = sphere(1.0, 3);
        let nv = base.vertices().len();
        // a population of ellipsoids → a 3-mode model
        let mut rng = crate::random::Rng::new(7);
        let n = 30;
        let mut data = Mat::<f64>::zeros(n, 3 * nv);
        for s in 0..n {
            let axes = [0, 1, 2].map(|_| 20.0 + 3.0 * rng.normal());
            for (i, v) in ellipsoid(&base, axes).iter().enumerate() {
                for d in 0..3 {
                    data[(s, 3 * i + d)] = v[d];
                }
            }
        }
        let model = PcaModel::fit(
            data.as_ref(),
            &PcaOptions {
                n_modes: Some(3),
                ..Default::default()
            },
        )
        .unwrap();
        let truth = ellipsoid(&base, [24.0, 17.0, 21.0]);
        let true_mesh = TriMesh::from_vec(truth.clone(), base.faces().to_vec()).unwrap();
        // three views: two outlines leave a one-parameter family of quadrics (8 independent
        // constraints for 9 unknowns)
        let views = [
            look_at([-480.0, -480.0, 150.0]),
            look_at([480.0, -480.0, -150.0]),
            look_at([0.0, 150.0, 680.0]),
        ];
        let pixels: Vec<Vec<f64>> = views
            .iter()
            .map(|v| {
                project_mask(&true_mesh, v)
                    .unwrap()
                    .iter()
                    .map(|&b| if b { 1.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        let images = xray_images(&views, &pixels);
        let r = Rotation3::from_euler_angles(0.05, -0.04, 0.06);
        let init = Similarity::new(
            DMatrix::from_fn(3, 3, |i, j| r[(i, j)]),
            1.0,
            DVector::from_column_slice(&[3.0, -2.0, 4.0]),
        )
        .unwrap();
        let opts = ReconstructOptions {
            pose: Pose::Rigid,
            regularization: 0.1,
            ..Default::default()
        };
        let fit = reconstruct_from_contours(&model, base.faces(), &images, &init, &opts).unwrap();
        let err = fit
            .vertices
            .iter()
            .zip(&truth)
            .map(|(a, b)| distance(*a, *b))
            .sum::<f64>()
            / nv as f64;
        let start = ellipsoid(&base, [20.0; 3]);
        let err0 = start
            .iter()
            .map(|q| init.apply_point(*q))
            .zip(&truth)
            .map(|(a, b)| distance(a, *b))
            .sum::<f64>()
            / nv as f64;
        let rot = Rotation3::from_matrix(&nalgebra::Matrix3::from_fn(|i, j| {
            fit.transform.rotation[(i, j)]
        }));
        let inst = model.instance(&fit.beta).unwrap();
        eprintln!(
            "angle {:?} t {:?} s {} hist {:?} v0 {:?} {:?}",
            rot.euler_angles(),
            fit.transform.translation.as_slice(),
            fit.transform.scale,
            fit.history,
            &inst[..3],
            truth[0]
        );
        assert!(fit.converged, "{:?}", fit.history);
        assert!(err < 0.2, "mean vertex error {err} mm (start {err0})");
        let rpx: Vec<f64> = fit.residuals_px.iter().flatten().copied().collect();
        assert!(rpx.iter().sum::<f64>() / (rpx.len() as f64) < 0.5);
    }

    /// A ball of radius 10 (icosphere `level`) and a model of it with one mode (the first
    /// vertex's x), for the tests that need a model but not its shape.
    fn one_mode_ball(level: usize) -> (TriMesh, PcaModel) {
        let base = sphere(10.0, level);
        let nv = base.vertices().len();
        let mean: Vec<f64> = base.vertices().iter().flatten().copied().collect();
        let basis = Mat::<f64>::from_fn(3 * nv, 1, |i, _| if i == 0 { 1.0 } else { 0.0 });
        let model = PcaModel::from_parts(mean, basis.as_ref(), vec![1.0], 1.0, 0.0).unwrap();
        (base, model)
    }

    #[test]
    fn a_start_off_the_bone_is_moved_onto_it() {
        let (base, model) = one_mode_ball(3);
        let views = [look_at([0.0, -700.0, 0.0]), look_at([700.0, 0.0, 0.0])];
        // a bright ball on a ramp, and a brighter one 30 mm away that the search must not take
        let truth: P3 = [2.0, -1.0, 3.0];
        let other: P3 = [2.0, -1.0, 33.0];
        let ball = |c: P3| {
            let v = base
                .vertices()
                .iter()
                .map(|q| [0, 1, 2].map(|d| q[d] + c[d]))
                .collect();
            TriMesh::from_vec(v, base.faces().to_vec()).unwrap()
        };
        let pixels: Vec<Vec<f64>> = views
            .iter()
            .map(|v| {
                let (a, b) = (
                    project_mask(&ball(truth), v).unwrap(),
                    project_mask(&ball(other), v).unwrap(),
                );
                (0..a.len())
                    .map(|k| {
                        0.002 * (k % 256) as f64
                            + f64::from(u8::from(a[k]))
                            + 3.0 * f64::from(u8::from(b[k]))
                    })
                    .collect()
            })
            .collect();
        let images = xray_images(&views, &pixels);
        let off: P3 = [9.0, -6.0, -5.0];
        let init = Similarity::new(
            DMatrix::identity(3, 3),
            1.0,
            DVector::from_column_slice(&[0, 1, 2].map(|d| truth[d] + off[d])),
        )
        .unwrap();
        // a search wide enough to reach the brighter ball (86 px away)
        let opts = ReconstructOptions {
            pose: Pose::Rigid,
            max_iterations: 1,
            pose_iterations: 1,
            centre_search: 120.0,
            ..Default::default()
        };
        let fit = reconstruct_from_contours(&model, base.faces(), &images, &init, &opts).unwrap();
        // the centring undoes the offset to within a pixel (0.35 mm here) in each direction
        for d in 0..3 {
            assert!(
                (fit.centring[d] + off[d]).abs() < 0.75,
                "centring {:?} for an offset {off:?}",
                fit.centring
            );
        }
        let none = ReconstructOptions {
            centre_search: 0.0,
            ..opts
        };
        let fit = reconstruct_from_contours(&model, base.faces(), &images, &init, &none).unwrap();
        assert_eq!(fit.centring, [0.0; 3]);
    }

    #[test]
    fn the_start_as_given_is_kept_only_where_it_ends_much_closer() {
        let fit = |score: f64, shift: f64| XrayFit {
            transform: Similarity::identity(3),
            beta: Vec::new(),
            model_points: Vec::new(),
            vertices: Vec::new(),
            contours: Vec::new(),
            residuals_px: Vec::new(),
            residuals_mm: Vec::new(),
            history: vec![9.0, score],
            iterations: 2,
            converged: true,
            start: 0,
            start_scores: Vec::new(),
            centring: [shift, 0.0, 0.0],
        };
        let pick =
            |a: Result<XrayFit>, b: Result<XrayFit>| centred_or_kept(a, b).map(|f| f.centring[0]);
        // within a factor 2: the centred fit
        assert_eq!(pick(Ok(fit(1.0, 5.0)), Ok(fit(0.6, 0.0))).unwrap(), 5.0);
        assert_eq!(pick(Ok(fit(1.0, 5.0)), Ok(fit(1.4, 0.0))).unwrap(), 5.0);
        // more than twice closer: the start as given
        assert_eq!(pick(Ok(fit(2.1, 5.0)), Ok(fit(1.0, 0.0))).unwrap(), 0.0);
        // one failed: the other
        let failed = || {
            Err(Error::TooFew {
                name: "images",
                min: 6,
                what: "points",
                got: 0,
            })
        };
        assert_eq!(pick(failed(), Ok(fit(1.0, 0.0))).unwrap(), 0.0);
        assert_eq!(pick(Ok(fit(1.0, 5.0)), failed()).unwrap(), 5.0);
        assert_eq!(
            pick(Ok(fit(f64::NAN, 5.0)), Ok(fit(1.0, 0.0))).unwrap(),
            0.0
        );
        assert!(pick(failed(), failed()).is_err());
    }

    #[test]
    fn a_view_that_does_not_see_the_model_is_named() {
        let (base, model) = one_mode_ball(2);
        let view = look_at([0.0, -700.0, 0.0]);
        let px = vec![0.0; 256 * 256];
        let images = [XrayImage {
            view: &view,
            pixels: &px,
        }];
        // behind the source
        let init = Similarity::new(
            DMatrix::identity(3, 3),
            1.0,
            DVector::from_column_slice(&[0.0, -1400.0, 0.0]),
        )
        .unwrap();
        let e = reconstruct_from_contours(
            &model,
            base.faces(),
            &images,
            &init,
            &ReconstructOptions::default(),
        )
        .unwrap_err();
        assert!(
            matches!(e, Error::InvalidArgument { name: "init", .. }),
            "{e}"
        );
        let short = [XrayImage {
            view: &view,
            pixels: &px[..100],
        }];
        let e = reconstruct_from_contours(
            &model,
            base.faces(),
            &short,
            &Similarity::identity(3),
            &ReconstructOptions::default(),
        )
        .unwrap_err();
        assert!(
            matches!(e, Error::InvalidArgument { name: "images", .. }),
            "{e}"
        );
    }
}
