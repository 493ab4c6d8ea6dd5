use super::*;
use crate::random::Rng;

fn cloud(n: usize, dim: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..n * dim).map(|_| rng.uniform() * 10.0 - 5.0).collect()
}

fn warp_target(src: &[f64], dim: usize) -> Vec<f64> {
    src.chunks(dim)
        .flat_map(|p| {
            let s: f64 = p.iter().sum();
            p.iter()
                .enumerate()
                .map(move |(d, v)| v + 0.3 * (s + d as f64).sin())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn mat(v: &[f64], n: usize, d: usize) -> MatRef<'_, f64> {
    MatRef::from_row_major_slice(v, n, d)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn options(kernel: Kernel, epsilon: Option<f64>) -> RbfOptions {
    RbfOptions {
        kernel,
        epsilon,
        ..Default::default()
    }
}

#[test]
fn interpolates_exactly_at_the_centres_for_every_kernel() {
    for dim in [1usize, 2, 3, 4] {
        let n = 40;
        let src = cloud(n, dim, 11 + dim as u64);
        let tgt = warp_target(&src, dim);
        for k in Kernel::ALL {
            if k == Kernel::Wendland && dim > 3 {
                continue;
            }
            let mut opts = options(
                k,
                if k.is_scale_invariant() {
                    None
                } else {
                    Some(0.5)
                },
            );
            if k == Kernel::Wendland {
                opts.epsilon = Some(6.0);
            }
            if k == Kernel::Quintic {
                opts.degree = 2;
            }
            let f = Rbf::fit(mat(&src, n, dim), mat(&tgt, n, dim), &opts)
                .unwrap_or_else(|e| panic!("{k} in {dim}D: {e}"));
            let mut out = vec![0.0; n * dim];
            f.evaluate_into(&src, &mut out).unwrap();
            let err = max_abs_diff(&out, &tgt);
            assert!(err < 1e-7, "{k} in {dim}D: {err}");
        }
    }
}

#[test]
fn affine_maps_are_reproduced_exactly() {
    let n = 30;
    let src = cloud(n, 3, 5);
    let a = [[1.1, 0.2, -0.3], [0.1, 0.9, 0.05], [-0.2, 0.3, 1.3]];
    let b = [4.0, -2.0, 7.0];
    let tgt: Vec<f64> = src
        .chunks(3)
        .flat_map(|p| (0..3).map(move |i| b[i] + (0..3).map(|j| a[i][j] * p[j]).sum::<f64>()))
        .collect();
    for k in [Kernel::ThinPlateSpline, Kernel::Linear, Kernel::Cubic] {
        let f = Rbf::fit(mat(&src, n, 3), mat(&tgt, n, 3), &options(k, None)).unwrap();
        assert!(f.coefficients().iter().all(|w| w.abs() < 1e-8), "{k}");
        let aff = f.affine();
        for o in 0..3 {
            assert!((aff[o] - b[o]).abs() < 1e-9);
            for j in 0..3 {
                assert!((aff[(j + 1) * 3 + o] - a[o][j]).abs() < 1e-9);
            }
        }
        let x = cloud(50, 3, 99);
        let y = f.evaluate(mat(&x, 50, 3)).unwrap();
        for i in 0..50 {
            for o in 0..3 {
                let e = b[o] + (0..3).map(|j| a[o][j] * x[i * 3 + j]).sum::<f64>();
                assert!((y[(i, o)] - e).abs() < 1e-8);
            }
        }
    }
}

#[test]
fn sparse_wendland_equals_dense_solve() {
    let n = 300;
    let src = cloud(n, 3, 21);
    let tgt = warp_target(&src, 3);
    let eps = 3.0;
    let poly = PolynomialBasis::new(&src, 3, 1);
    let smoothing = vec![0.0; n];
    let (w_dense, a_dense) =
        dense::solve_exact::<kernel::Wendland>(&src, &tgt, 3, 3, 1.0 / eps, &smoothing, &poly)
            .unwrap();
    let f = Rbf::fit(
        mat(&src, n, 3),
        mat(&tgt, n, 3),
        &options(Kernel::Wendland, Some(eps)),
    )
    .unwrap();
    assert!(max_abs_diff(f.coefficients(), &w_dense) < 1e-8);
    assert!(max_abs_diff(f.polynomial_coefficients(), &a_dense) < 1e-8);
    // compact evaluation equals a brute-force sum
    let x = cloud(20, 3, 4);
    let y = f.evaluate(mat(&x, 20, 3)).unwrap();
    for i in 0..20 {
        let mut mono = vec![0.0; poly.len()];
        poly.eval_into(&x[i * 3..i * 3 + 3], &mut mono);
        for o in 0..3 {
            let mut s: f64 = (0..poly.len()).map(|t| mono[t] * a_dense[t * 3 + o]).sum();
            for j in 0..n {
                let r = (0..3)
                    .map(|d| (x[i * 3 + d] - src[j * 3 + d]).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    / eps;
                s += Kernel::Wendland.eval(r) * w_dense[j * 3 + o];
            }
            assert!((y[(i, o)] - s).abs() < 1e-9);
        }
    }
}

#[test]
fn least_squares_on_all_centres_is_the_interpolant_and_chunking_does_not_matter() {
    let n = 60;
    let src = cloud(n, 2, 8);
    let tgt = warp_target(&src, 2);
    let exact = Rbf::fit(mat(&src, n, 2), mat(&tgt, n, 2), &RbfOptions::default()).unwrap();
    let all: Vec<usize> = (0..n).collect();
    let mut opts = RbfOptions {
        centers: Centers::Indices(all),
        ..Default::default()
    };
    let lsq = Rbf::fit(mat(&src, n, 2), mat(&tgt, n, 2), &opts).unwrap();
    let x = cloud(25, 2, 3);
    let ye = exact.evaluate(mat(&x, 25, 2)).unwrap();
    let yl = lsq.evaluate(mat(&x, 25, 2)).unwrap();
    assert!((ye - &yl).norm_max() < 1e-5);
    opts.chunk_rows = 7;
    let lsq7 = Rbf::fit(mat(&src, n, 2), mat(&tgt, n, 2), &opts).unwrap();
    let y7 = lsq7.evaluate(mat(&x, 25, 2)).unwrap();
    assert!((y7 - &yl).norm_max() < 1e-6);
    // farthest-point subset: a smooth field is approximated well
    let opts = RbfOptions {
        centers: Centers::Count(30),
        ..Default::default()
    };
    let sub = Rbf::fit(mat(&src, n, 2), mat(&tgt, n, 2), &opts).unwrap();
    assert_eq!(sub.center_indices().unwrap().len(), 30);
}

#[test]
fn errors_name_the_argument() {
    let src = cloud(10, 3, 1);
    let tgt = warp_target(&src, 3);
    // duplicate centres
    let mut dup = src.clone();
    dup[9 * 3..].copy_from_slice(&src[2 * 3..3 * 3]);
    let e = Rbf::fit(mat(&dup, 10, 3), mat(&tgt, 10, 3), &RbfOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            Error::DuplicatePoints {
                first: 2,
                second: 9,
                rank: 13,
                expected: 14,
                ..
            }
        ),
        "{e}"
    );
    // ... but fine with smoothing
    let opts = RbfOptions {
        smoothing: vec![0.1],
        ..Default::default()
    };
    assert!(Rbf::fit(mat(&dup, 10, 3), mat(&tgt, 10, 3), &opts).is_ok());
    // coplanar points, degree 1 in 3D
    let flat: Vec<f64> = src.chunks(3).flat_map(|p| [p[0], p[1], 0.0]).collect();
    let e = Rbf::fit(mat(&flat, 10, 3), mat(&tgt, 10, 3), &RbfOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            Error::SingularSystem {
                rank: 13,
                expected: 14,
                ..
            }
        ),
        "{e}"
    );
    // epsilon required
    let e = Rbf::fit(
        mat(&src, 10, 3),
        mat(&tgt, 10, 3),
        &options(Kernel::Gaussian, None),
    )
    .unwrap_err();
    assert!(e.to_string().contains("`epsilon`"));
    // too few points for the polynomial
    let e = Rbf::fit(
        mat(&src[..6], 2, 3),
        mat(&tgt[..6], 2, 3),
        &RbfOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::TooFew { min: 4, got: 2, .. }));
    // wrong evaluation shape
    let f = Rbf::fit(mat(&src, 10, 3), mat(&tgt, 10, 3), &RbfOptions::default()).unwrap();
    let e = f.evaluate(mat(&src[..10], 5, 2)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "Expected `points` to have shape (m, 3), got (5, 2)"
    );
}
