//! Iterative closest point: point-to-point (Besl & McKay 1992, with Umeyama's closed form so
//! a scale can be fitted too) and point-to-plane (Chen & Medioni 1992, linearized), with
//! trimming of the worst matches.

use crate::error::{Error, Result};
use crate::mesh::{cross, dot, norm, TriMesh, P3};
use crate::procrustes::{fit_similarity, ProcrustesOptions, Similarity};
use crate::spatial::KdTree;
use faer::MatRef;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// What the source points are registered to.
#[derive(Clone, Copy)]
pub enum IcpTarget<'a> {
    /// Closest points on a surface (face normals for point-to-plane).
    Mesh(&'a TriMesh),
    /// Nearest points of a cloud, with optional unit normals `(n, 3)` for point-to-plane
    /// (estimated from 10 neighbours when absent).
    Points(&'a KdTree, Option<&'a [P3]>),
}

/// Options of [`icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcpOptions {
    /// Fit an isotropic scale as well.
    pub scaling: bool,
    /// Minimize distances along the target normals instead of point distances.
    pub point_to_plane: bool,
    /// Maximum number of iterations.
    pub max_iterations: usize,
    /// Keep only this fraction of the matches, the closest ones, in `(0, 1]` (`None`: all).
    pub trim: Option<f64>,
    /// Ignore matches farther than this (before trimming).
    pub max_distance: f64,
    /// Stop when the RMS changes by less than this fraction.
    pub tolerance: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            scaling: false,
            point_to_plane: false,
            max_iterations: 50,
            trim: None,
            max_distance: f64::INFINITY,
            tolerance: 1e-10,
        }
    }
}

/// Result of [`icp`].
#[derive(Debug, Clone)]
pub struct IcpResult {
    /// The transform from the source onto the target.
    pub transform: Similarity,
    /// RMS distance of the kept matches after the last iteration.
    pub rms: f64,
    /// Iterations performed.
    pub iterations: usize,
    /// Whether the tolerance was met.
    pub converged: bool,
    /// Fraction of the source points matched in the last iteration.
    pub fitness: f64,
}

fn invalid(name: &'static str, expected: &str, got: String) -> Error {
    Error::InvalidArgument {
        name,
        expected: expected.into(),
        got,
    }
}

/// The options' domains: `trim` in (0, 1], at least one iteration, a finite non-negative
/// tolerance, a positive `max_distance`.
fn check_options(options: &IcpOptions) -> Result<()> {
    if let Some(t) = options.trim {
        if !(t > 0.0 && t <= 1.0) {
            return Err(invalid("trim", "a fraction in (0, 1]", format!("{t}")));
        }
    }
    if options.max_iterations == 0 {
        return Err(invalid("max_iterations", "a positive integer", "0".into()));
    }
    if !(options.tolerance >= 0.0 && options.tolerance.is_finite()) {
        return Err(invalid(
            "tolerance",
            "a finite non-negative fraction",
            format!("{}", options.tolerance),
        ));
    }
    if !(options.max_distance > 0.0) {
        return Err(invalid(
            "max_distance",
            "a positive distance (or infinity)",
            format!("{}", options.max_distance),
        ));
    }
    Ok(())
}

/// The initial transform: a finite 3D rotation (orthonormal to 1e-6, determinant +1), a
/// positive finite scale, a finite translation.
fn check_init(t: &Similarity) -> Result<()> {
    let r = &t.rotation;
    if r.nrows() != 3 || r.ncols() != 3 || t.translation.len() != 3 {
        return Err(invalid(
            "init",
            "a 3D similarity",
            format!("a {}D one", t.translation.len()),
        ));
    }
    if !(r.iter().all(|v| v.is_finite()) && t.translation.iter().all(|v| v.is_finite())) {
        return Err(invalid(
            "init",
            "a finite transform",
            "non-finite entries".into(),
        ));
    }
    if !(t.scale > 0.0 && t.scale.is_finite()) {
        return Err(invalid(
            "init",
            "a positive finite scale",
            format!("{}", t.scale),
        ));
    }
    let off = (r.transpose() * r - DMatrix::<f64>::identity(3, 3))
        .abs()
        .max();
    if !(off <= 1e-6) || !(r.determinant() > 0.0) {
        return Err(invalid(
            "init",
            "a rotation (orthonormal, determinant +1)",
            format!("|RᵀR − I| = {off:.3e}, determinant {:.6}", r.determinant()),
        ));
    }
    Ok(())
}

/// A point-cloud target: finite points, and normals (if given) one per point, finite.
fn check_target(target: &IcpTarget<'_>) -> Result<()> {
    if let IcpTarget::Points(tree, normals) = target {
        if let Some(i) = tree
            .points()
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(Error::NonFinite {
                name: "target",
                row: i,
            });
        }
        if let Some(n) = normals {
            if n.len() != tree.points().len() {
                return Err(Error::Shape {
                    name: "target_normals",
                    expected: format!("({}, 3)", tree.points().len()),
                    got: format!("({}, 3)", n.len()),
                });
            }
            if let Some(i) = n.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
                return Err(Error::NonFinite {
                    name: "target_normals",
                    row: i,
                });
            }
        }
    }
    Ok(())
}

/// Registers `source (n, 3)` to `target`, starting from `init` (identity if `None`).
///
/// # Errors
/// [`Error::Shape`], [`Error::NonFinite`], [`Error::TooFew`] (fewer than 3 points, or fewer
/// than 3 matches left after `max_distance` / trimming), [`Error::InvalidArgument`] for `trim`
/// outside `(0, 1]`, `max_iterations = 0`, a negative or non-finite `tolerance`, an `init`
/// that is not a finite rotation with a positive scale, or an empty target.
pub fn icp(
    source: MatRef<'_, f64>,
    target: IcpTarget<'_>,
    init: Option<&Similarity>,
    options: &IcpOptions,
) -> Result<IcpResult> {
    let src = source_points(source)?;
    check_options(options)?;
    if let Some(t) = init {
        check_init(t)?;
    }
    check_target(&target)?;
    let estimated;
    let target = match target {
        IcpTarget::Points(tree, None) if options.point_to_plane => {
            if tree.points().len() < 3 {
                return Err(Error::TooFew {
                    name: "target",
                    min: 3,
                    what: "points",
                    got: tree.points().len(),
                });
            }
            estimated = crate::spatial::estimate_normals(tree, 10);
            IcpTarget::Points(tree, Some(&estimated))
        }
        IcpTarget::Points(tree, _) if tree.points().is_empty() => {
            return Err(Error::TooFew {
                name: "target",
                min: 1,
                what: "points",
                got: 0,
            })
        }
        t => t,
    };
    let size = rms_radius(&src);
    let mut t = init.cloned().unwrap_or_else(|| Similarity::identity(3));
    let mut last_rms = f64::INFINITY;
    let mut rms = f64::INFINITY;
    let mut converged = false;
    let mut iterations = 0;
    let mut fitness = 0.0;
    while iterations < options.max_iterations {
        iterations += 1;
        let moved: Vec<P3> = src.iter().map(|p| t.apply_point(*p)).collect();
        let pairs = correspondences(&moved, target, options);
        if pairs.len() < 3 {
            return Err(Error::TooFew {
                name: "source_points",
                min: 3,
                what: "matches within `max_distance`",
                got: pairs.len(),
            });
        }
        fitness = pairs.len() as f64 / src.len() as f64;
        rms = (pairs.iter().map(|p| p.3).sum::<f64>() / pairs.len() as f64).sqrt();
        // relative change of the RMS, with a floor at rounding level for exact fits
        if (last_rms - rms).abs() <= options.tolerance * rms.max(1e-12 * size)
            || rms <= 1e-14 * size
        {
            converged = true;
            break;
        }
        last_rms = rms;
        t = if options.point_to_plane {
            let delta = point_to_plane_step(&moved, &pairs, options.scaling)?;
            delta.compose(&t)
        } else {
            point_to_point_step(&src, &pairs, options.scaling)?
        };
    }
    Ok(IcpResult {
        transform: t,
        rms,
        iterations,
        converged,
        fitness,
    })
}

/// A correspondence: (source index, target point, target normal (zero if none), distance²).
type Pair = (usize, P3, P3, f64);

/// The source points `(n, 3)` in Morton order (neighbouring queries then walk the same tree
/// nodes; the fit does not depend on the order of the points), at least 3 of them.
fn source_points(source: MatRef<'_, f64>) -> Result<Vec<P3>> {
    let src = crate::mesh::query_points("source_points", source)?;
    let src: Vec<P3> = crate::mesh::morton_order(&src)
        .into_iter()
        .map(|i| src[i as usize])
        .collect();
    if src.len() < 3 {
        return Err(Error::TooFew {
            name: "source_points",
            min: 3,
            what: "points",
            got: src.len(),
        });
    }
    Ok(src)
}

/// The points' RMS distance to their centroid: the scale of "exact" for the convergence test.
fn rms_radius(src: &[P3]) -> f64 {
    let mut centre = [0.0; 3];
    for p in src {
        for d in 0..3 {
            centre[d] += p[d] / src.len() as f64;
        }
    }
    (src.iter()
        .map(|p| {
            let r = crate::mesh::sub(*p, centre);
            dot(r, r)
        })
        .sum::<f64>()
        / src.len() as f64)
        .sqrt()
        .max(f64::MIN_POSITIVE)
}

/// The closest target point of each moved source point within `max_distance`, the
/// `trim` fraction of the closest kept.
fn correspondences(moved: &[P3], target: IcpTarget<'_>, options: &IcpOptions) -> Vec<Pair> {
    let mut pairs: Vec<Pair> = moved
        .par_iter()
        .enumerate()
        .with_min_len(256)
        .filter_map(|(i, p)| {
            let (q, n, d2) = match target {
                IcpTarget::Mesh(m) => {
                    let (q, d, f, _) = m.closest_point(*p);
                    (q, m.face_normals()[f as usize], d * d)
                }
                IcpTarget::Points(tree, normals) => {
                    let (j, d2) = tree.nearest(*p)?;
                    (tree.points()[j], normals.map_or([0.0; 3], |n| n[j]), d2)
                }
            };
            (d2 <= options.max_distance * options.max_distance).then_some((i, q, n, d2))
        })
        .collect();
    if let Some(frac) = options.trim {
        let keep = ((pairs.len() as f64 * frac).ceil() as usize)
            .max(3)
            .min(pairs.len());
        if keep < pairs.len() {
            pairs.select_nth_unstable_by(keep - 1, |a, b| a.3.total_cmp(&b.3));
            pairs.truncate(keep);
        }
    }
    pairs
}

/// The closed-form (Umeyama) similarity of the matched source points onto their targets.
fn point_to_point_step(src: &[P3], pairs: &[Pair], scaling: bool) -> Result<Similarity> {
    let s: Vec<f64> = pairs.iter().flat_map(|p| src[p.0]).collect();
    let q: Vec<f64> = pairs.iter().flat_map(|p| p.1).collect();
    let n = pairs.len();
    Ok(fit_similarity(
        MatRef::from_row_major_slice(&s, n, 3),
        MatRef::from_row_major_slice(&q, n, 3),
        None,
        &ProcrustesOptions {
            scaling,
            reflection: false,
        },
    )?
    .0)
}

/// One linearized point-to-plane step from the moved points: the small similarity
/// `(ω, t, s)` minimizing `Σ ((1 + s) p + ω × p + t − q) · n)²`.
fn point_to_plane_step(moved: &[P3], pairs: &[Pair], scaling: bool) -> Result<Similarity> {
    let k = if scaling { 7 } else { 6 };
    // centre for conditioning
    let mut c = [0.0; 3];
    for p in pairs {
        for d in 0..3 {
            c[d] += moved[p.0][d] / pairs.len() as f64;
        }
    }
    let mut ata = DMatrix::<f64>::zeros(k, k);
    let mut atb = DVector::<f64>::zeros(k);
    for (i, q, n, _) in pairs {
        let p = crate::mesh::sub(moved[*i], c);
        let qc = crate::mesh::sub(*q, c);
        let pxn = cross(p, *n);
        let mut row = vec![pxn[0], pxn[1], pxn[2], n[0], n[1], n[2]];
        if scaling {
            row.push(dot(p, *n));
        }
        let b = dot(crate::mesh::sub(qc, p), *n);
        for a in 0..k {
            atb[a] += row[a] * b;
            for bb in 0..k {
                ata[(a, bb)] += row[a] * row[bb];
            }
        }
    }
    let x = ata
        .clone()
        .cholesky()
        .map(|ch| ch.solve(&atb))
        .or_else(|| ata.lu().solve(&atb))
        .ok_or(Error::Numerical {
            what: "point-to-plane ICP",
            detail: "the linearized system is singular (a planar target seen from one side?)"
                .into(),
        })?;
    let w = [x[0], x[1], x[2]];
    let theta = norm(w);
    let rot = if theta > 0.0 {
        let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(w[0], w[1], w[2]));
        nalgebra::Rotation3::from_axis_angle(&axis, theta).into_inner()
    } else {
        nalgebra::Matrix3::identity()
    };
    let s = if scaling { 1.0 + x[6] } else { 1.0 };
    let rotation = DMatrix::from_column_slice(3, 3, rot.as_slice());
    // y = s R (x − c) + c + t
    let cv = DVector::from_vec(c.to_vec());
    let t = DVector::from_vec(vec![x[3], x[4], x[5]]) + &cv - (&rotation * &cv) * s;
    Ok(Similarity {
        rotation,
        scale: s,
        translation: t,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::sphere;
    use crate::random::Rng;

    fn rot(ax: f64, ay: f64, az: f64) -> DMatrix<f64> {
        let r = nalgebra::Rotation3::from_euler_angles(ax, ay, az);
        DMatrix::from_column_slice(3, 3, r.matrix().as_slice())
    }

    #[test]
    fn recovers_a_rigid_transform_of_a_cloud() {
        let mut rng = Rng::new(4);
        // an anisotropic blob
        let pts: Vec<P3> = (0..3000)
            .map(|_| [rng.normal() * 30.0, rng.normal() * 15.0, rng.normal() * 6.0])
            .collect();
        let truth = Similarity {
            rotation: rot(0.1, -0.15, 0.2),
            scale: 1.0,
            translation: DVector::from_vec(vec![2.0, -1.0, 3.0]),
        };
        let moved: Vec<P3> = pts.iter().map(|p| truth.apply_point(*p)).collect();
        let tree = KdTree::new(moved);
        let flat: Vec<f64> = pts.iter().flatten().copied().collect();
        for p2p in [false, true] {
            let r = icp(
                MatRef::from_row_major_slice(&flat, 3000, 3),
                IcpTarget::Points(&tree, None),
                None,
                &IcpOptions {
                    point_to_plane: p2p,
                    max_iterations: 200,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(
                (&r.transform.rotation - &truth.rotation).norm() < 1e-6,
                "p2plane={p2p}"
            );
            assert!((&r.transform.translation - &truth.translation).norm() < 1e-6);
        }
    }

    #[test]
    fn registers_points_to_a_mesh_with_scale() {
        let s = sphere(10.0, 4);
        let mut rng = Rng::new(8);
        // points on a scaled, shifted copy of the sphere
        let pts: Vec<f64> = (0..500)
            .flat_map(|_| {
                let v = [rng.normal(), rng.normal(), rng.normal()];
                let n = norm(v);
                [
                    v[0] / n * 5.0 + 1.0,
                    v[1] / n * 5.0 - 2.0,
                    v[2] / n * 5.0 + 0.5,
                ]
            })
            .collect();
        let r = icp(
            MatRef::from_row_major_slice(&pts, 500, 3),
            IcpTarget::Mesh(&s),
            None,
            &IcpOptions {
                scaling: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            (r.transform.scale - 2.0).abs() < 0.02,
            "{}",
            r.transform.scale
        );
        assert!(r.rms < 0.1);
    }
}
