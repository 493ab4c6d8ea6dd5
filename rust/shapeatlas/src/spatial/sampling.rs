//! Point-set subsampling: farthest-point sampling (centres for least-squares RBF fits,
//! landmarks spread over a surface).

use crate::error::{check_finite_rows, Error, Result};

/// Farthest-point sampling: `k` indices into `points (n, dim)` row-major, starting from the
/// point farthest from the centroid, each next point the one farthest from those chosen.
///
/// # Errors
/// [`Error::TooFew`] for no points or `dim = 0`, [`Error::InvalidArgument`] for `k` outside
/// `[1, n]`, [`Error::NonFinite`].
pub fn farthest_point_sampling(points: &[f64], dim: usize, k: usize) -> Result<Vec<usize>> {
    use rayon::prelude::*;
    if dim == 0 {
        return Err(Error::TooFew {
            name: "points",
            min: 1,
            what: "coordinates per point",
            got: 0,
        });
    }
    let n = points.len() / dim;
    if n == 0 {
        return Err(Error::TooFew {
            name: "points",
            min: 1,
            what: "points",
            got: 0,
        });
    }
    if k == 0 || k > n {
        return Err(Error::InvalidArgument {
            name: "k",
            expected: format!("an integer in [1, {n}] (at most the number of points)"),
            got: k.to_string(),
        });
    }
    check_finite_rows("points", points, dim)?;
    let mut centroid = vec![0.0; dim];
    for i in 0..n {
        for d in 0..dim {
            centroid[d] += points[i * dim + d] / n as f64;
        }
    }
    let d2 = |i: usize, c: &[f64]| -> f64 {
        (0..dim)
            .map(|d| {
                let t = points[i * dim + d] - c[d];
                t * t
            })
            .sum()
    };
    let first = (0..n)
        .max_by(|&a, &b| {
            d2(a, &centroid)
                .total_cmp(&d2(b, &centroid))
                .then(b.cmp(&a))
        })
        .unwrap_or(0);
    let mut chosen = vec![first];
    let mut dist: Vec<f64> = vec![f64::INFINITY; n];
    let mut last = first;
    while chosen.len() < k {
        let c: Vec<f64> = points[last * dim..(last + 1) * dim].to_vec();
        let (best, _) = dist
            .par_iter_mut()
            .enumerate()
            .map(|(i, di)| {
                let v = d2(i, &c);
                if v < *di {
                    *di = v;
                }
                (i, *di)
            })
            .reduce(
                || (usize::MAX, f64::NEG_INFINITY),
                |a, b| {
                    if b.1 > a.1 || (b.1 == a.1 && b.0 < a.0) {
                        b
                    } else {
                        a
                    }
                },
            );
        chosen.push(best);
        last = best;
    }
    Ok(chosen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_spreads_points() {
        let pts: Vec<f64> = (0..100).map(|i| i as f64).collect();
        let idx = farthest_point_sampling(&pts, 1, 3).unwrap();
        let mut v: Vec<usize> = idx.clone();
        v.sort();
        assert_eq!(v, vec![0, 49, 99]);
    }
}
