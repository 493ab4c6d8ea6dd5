//! Bernstein polynomials of degree `d` over a tetrahedron:
//! `B_α(λ) = d! / (α₀! α₁! α₂! α₃!) · λ₀^α₀ λ₁^α₁ λ₂^α₂ λ₃^α₃` for the multi-indices
//! `|α| = d`; they are non-negative and sum to 1, and a density `Σ c_α B_α` takes the value
//! of its corner coefficient `c_{d e_i}` at corner `i`.

use crate::error::{Error, Result};

fn check_degree(degree: usize) -> Result<()> {
    if !(1..=6).contains(&degree) {
        return Err(Error::InvalidArgument {
            name: "degree",
            expected: "an integer in [1, 6]".into(),
            got: degree.to_string(),
        });
    }
    Ok(())
}

/// The multi-indices `α` with `|α| = degree`, in a fixed order (lexicographic, descending
/// in `α₀`): `(d+1)(d+2)(d+3)/6` of them.
///
/// # Errors
/// [`Error::InvalidArgument`] unless `1 <= degree <= 6`.
pub fn multi_indices(degree: usize) -> Result<Vec<[u8; 4]>> {
    check_degree(degree)?;
    let d = degree as u8;
    let mut out = Vec::new();
    for a in (0..=d).rev() {
        for b in (0..=d - a).rev() {
            for c in (0..=d - a - b).rev() {
                out.push([a, b, c, d - a - b - c]);
            }
        }
    }
    Ok(out)
}

fn factorial(n: u8) -> f64 {
    (1..=n as u64).product::<u64>() as f64
}

/// The basis values `(n, m)` row-major at `n` barycentric coordinates `(n, 4)`, one column
/// per multi-index of [`multi_indices`].
///
/// # Errors
/// [`Error::InvalidArgument`] for a degree outside `[1, 6]`; [`Error::NonFinite`].
pub fn bernstein_basis(barycentric: &[[f64; 4]], degree: usize) -> Result<Vec<f64>> {
    let idx = multi_indices(degree)?;
    if let Some(row) = barycentric
        .iter()
        .position(|l| l.iter().any(|v| !v.is_finite()))
    {
        return Err(Error::NonFinite {
            name: "barycentric",
            row,
        });
    }
    let fd = factorial(degree as u8);
    let coef: Vec<f64> = idx
        .iter()
        .map(|a| fd / a.iter().map(|&k| factorial(k)).product::<f64>())
        .collect();
    let m = idx.len();
    let mut out = vec![0.0; barycentric.len() * m];
    for (row, l) in barycentric.iter().enumerate() {
        // powers λ_i^k for k = 0..=degree
        let mut pw = [[1.0f64; 7]; 4];
        for i in 0..4 {
            for k in 1..=degree {
                pw[i][k] = pw[i][k - 1] * l[i];
            }
        }
        let o = &mut out[row * m..(row + 1) * m];
        for (j, a) in idx.iter().enumerate() {
            o[j] = coef[j]
                * pw[0][a[0] as usize]
                * pw[1][a[1] as usize]
                * pw[2][a[2] as usize]
                * pw[3][a[3] as usize];
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_partition_of_unity_and_corners() {
        for d in 1..=3 {
            let idx = multi_indices(d).unwrap();
            assert_eq!(idx.len(), (d + 1) * (d + 2) * (d + 3) / 6);
            let l = [[0.1, 0.2, 0.3, 0.4], [1.0, 0.0, 0.0, 0.0]];
            let b = bernstein_basis(&l, d).unwrap();
            let m = idx.len();
            assert!((b[..m].iter().sum::<f64>() - 1.0).abs() < 1e-14);
            // at corner 0 only α = (d, 0, 0, 0) (the first) is non-zero
            assert!((b[m] - 1.0).abs() < 1e-15 && b[m + 1..].iter().all(|&v| v == 0.0));
        }
        assert!(multi_indices(0).is_err() && multi_indices(7).is_err());
    }
}
