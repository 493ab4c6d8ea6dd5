use super::*;
use crate::pca::PcaOptions;
use crate::random::Rng;
use faer::Mat;

/// A model of ellipsoids (axes and a bend vary) on a sphere's tessellation, and that mesh's
/// faces.
fn ellipsoid_model() -> (PcaModel, Vec<[u32; 3]>) {
    let sphere = crate::mesh::test_meshes::sphere(1.0, 3);
    let faces = sphere.faces().to_vec();
    let v = sphere.vertices().len();
    let mut rng = Rng::new(2);
    let data = Mat::from_fn(30, 3 * v, |_, _| 0.0);
    let mut data = data;
    for s in 0..30 {
        let a = [
            20.0 + 3.0 * rng.normal(),
            12.0 + 2.0 * rng.normal(),
            8.0 + 1.5 * rng.normal(),
        ];
        let bend = 0.02 * rng.normal();
        for (i, p) in sphere.vertices().iter().enumerate() {
            let x = [a[0] * p[0], a[1] * p[1], a[2] * p[2]];
            data[(s, 3 * i)] = x[0];
            data[(s, 3 * i + 1)] = x[1] + bend * x[0] * x[0];
            data[(s, 3 * i + 2)] = x[2];
        }
    }
    let m = PcaModel::fit(data.as_ref(), &PcaOptions::default()).unwrap();
    (m, faces)
}

fn pose(angle: f64, t: P3, s: f64) -> Similarity {
    let (c, si) = (angle.cos(), angle.sin());
    Similarity {
        rotation: nalgebra::DMatrix::from_row_slice(
            3,
            3,
            &[c, -si, 0.0, si, c, 0.0, 0.0, 0.0, 1.0],
        ),
        scale: s,
        translation: nalgebra::DVector::from_column_slice(&t),
    }
}

fn instance(m: &PcaModel, beta: &[f64], t: &Similarity) -> Vec<P3> {
    let x = m.instance(beta).unwrap();
    (0..x.len() / 3)
        .map(|i| t.apply_point([x[3 * i], x[3 * i + 1], x[3 * i + 2]]))
        .collect()
}

#[test]
fn recovers_shape_and_pose_of_an_exact_instance() {
    let (m, faces) = ellipsoid_model();
    let beta = [1.2, -0.8, 0.5];
    let truth = pose(0.15, [3.0, -2.0, 1.0], 1.05);
    let verts = instance(&m, &beta, &truth);
    let target = TriMesh::from_vec(verts.clone(), faces.clone()).unwrap();
    let opts = FitOptions {
        regularization: 1e-4,
        ..Default::default()
    };
    let r = fit(
        &m,
        &faces,
        FitTarget::Mesh(&target),
        &Similarity::identity(3),
        &[],
        &opts,
    )
    .unwrap();
    let err = r
        .vertices
        .iter()
        .zip(&verts)
        .map(|(a, b)| crate::mesh::norm(crate::mesh::sub(*a, *b)))
        .fold(0.0f64, f64::max);
    assert!(err < 0.05, "max vertex error {err}");
    // (the scale trades off against the size modes: only the surface is identifiable)
    assert!(r.history.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-9)));
    let fwd = target.closest_points_of(&r.vertices).distances;
    let mean_fwd = fwd.iter().sum::<f64>() / fwd.len() as f64;
    assert!(mean_fwd < 0.01, "{mean_fwd}");
}

#[test]
fn completes_a_half_observed_shape() {
    let (m, faces) = ellipsoid_model();
    let beta = [-1.0, 1.0, 0.7];
    let truth = pose(-0.1, [1.0, 0.5, -2.0], 1.0);
    let verts = instance(&m, &beta, &truth);
    let half: Vec<P3> = verts.iter().copied().filter(|p| p[0] > 1.0).collect();
    // the pose known (a half ellipsoid alone leaves its centre and length coupled)
    let opts = FitOptions {
        pose: Pose::Fixed,
        regularization: 0.01,
        ..Default::default()
    };
    let r = fit(
        &m,
        &faces,
        FitTarget::Points(&half),
        &pose(-0.1, [1.0, 0.5, -2.0], 1.0),
        &[],
        &opts,
    )
    .unwrap();
    let err = r
        .vertices
        .iter()
        .zip(&verts)
        .map(|(a, b)| crate::mesh::norm(crate::mesh::sub(*a, *b)))
        .sum::<f64>()
        / verts.len() as f64;
    assert!(err < 0.3, "mean vertex error over the whole shape {err}");
    assert!(!r.correspondences.is_empty());
    // with the pose free too, the observed half is matched closely
    let free = fit(
        &m,
        &faces,
        FitTarget::Points(&half),
        &pose(-0.1, [1.0, 0.5, -2.0], 1.0),
        &[],
        &FitOptions {
            pose: Pose::Rigid,
            regularization: 0.01,
            ..Default::default()
        },
    )
    .unwrap();
    let fitted = TriMesh::from_vec(free.vertices.clone(), faces.clone()).unwrap();
    let back = fitted
        .closest_points_of(&half)
        .distances
        .iter()
        .sum::<f64>()
        / half.len() as f64;
    assert!(back < 0.1, "mean distance of the observed points {back}");
}

#[test]
fn rejects_bad_inputs() {
    let (m, faces) = ellipsoid_model();
    let target = crate::mesh::test_meshes::sphere(10.0, 2);
    let id = Similarity::identity(3);
    let t = FitTarget::Mesh(&target);
    let bad = |o: FitOptions| fit(&m, &faces, t, &id, &[], &o).is_err();
    assert!(bad(FitOptions {
        regularization: 0.0,
        ..Default::default()
    }));
    assert!(bad(FitOptions {
        robust: Robust::Trimmed(1.5),
        ..Default::default()
    }));
    assert!(bad(FitOptions {
        max_iterations: 0,
        ..Default::default()
    }));
    assert!(fit(
        &m,
        &faces,
        FitTarget::Points(&[[0.0; 3]; 3]),
        &id,
        &[],
        &FitOptions::default()
    )
    .is_err());
    assert!(fit(
        &m,
        &faces,
        t,
        &id,
        &[(1_000_000, [0.0; 3])],
        &FitOptions::default()
    )
    .is_err());
    let nan = [[f64::NAN, 0.0, 0.0]; 5];
    assert!(fit(
        &m,
        &faces,
        FitTarget::Points(&nan),
        &id,
        &[],
        &FitOptions::default()
    )
    .is_err());
}

/// A pose prior: far too wide, the fit is the free fit; very narrow, the pose stays the
/// start's (as [`Pose::Fixed`]); in between, the pose lies between the two.
#[test]
fn pose_prior_moves_the_pose_between_free_and_fixed() {
    let (m, faces) = ellipsoid_model();
    let verts = instance(&m, &[0.8, -0.5, 0.3], &pose(0.12, [2.0, -1.0, 0.5], 1.0));
    let half: Vec<P3> = verts.iter().copied().filter(|p| p[0] > 0.0).collect();
    let start = pose(0.0, [0.0; 3], 1.0);
    let run = |prior: Option<PosePrior>, p: Pose| {
        fit(
            &m,
            &faces,
            FitTarget::Points(&half),
            &start,
            &[],
            &FitOptions {
                pose: p,
                pose_prior: prior,
                regularization: 0.01,
                ..Default::default()
            },
        )
    };
    let prior = |r: f64, t: f64| {
        Some(PosePrior {
            rotation_sd_deg: r,
            translation_sd: t,
        })
    };
    let angle = |s: &Similarity| s.rotation[(1, 0)].atan2(s.rotation[(0, 0)]);
    let free = run(None, Pose::Rigid).unwrap();
    let wide = run(prior(1e4, 1e5), Pose::Rigid).unwrap();
    let narrow = run(prior(1e-6, 1e-6), Pose::Rigid).unwrap();
    let mid = run(prior(2.0, 0.5), Pose::Rigid).unwrap();
    assert!(
        (angle(&free.transform) - 0.12).abs() < 0.02,
        "{}",
        angle(&free.transform)
    );
    assert!((angle(&wide.transform) - angle(&free.transform)).abs() < 2e-3);
    assert!(angle(&narrow.transform).abs() < 1e-4);
    let t_narrow = &narrow.transform.translation;
    assert!(t_narrow.norm() < 1e-3, "{t_narrow}");
    let a = angle(&mid.transform);
    assert!(a > 1e-3 && a < angle(&free.transform) - 1e-3, "{a}");
    // the history is the objective with the prior's term: it does not increase
    assert!(mid.history.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-6)));
    // a bad prior is an argument error (also with the pose fixed, where it is unused)
    for p in [Pose::Rigid, Pose::Fixed] {
        let bad = run(prior(-1.0, 1.0), p);
        assert!(matches!(bad, Err(Error::InvalidArgument { .. })));
    }
}
