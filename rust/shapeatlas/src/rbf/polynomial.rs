//! The polynomial part of an RBF interpolant: monomials of total degree `≤ degree` in the
//! centred and scaled coordinates `x̂ = (x − shift) / scale` (as scipy does, for conditioning).

/// Monomial exponents of total degree `≤ degree` in `dim` variables, in order of increasing
/// degree (the constant first, then `x₀ … x_{D−1}`, …). Empty for `degree < 0`.
pub fn monomial_powers(dim: usize, degree: i32) -> Vec<Vec<u32>> {
    fn combos(dim: usize, start: usize, left: u32, cur: &mut Vec<u32>, out: &mut Vec<Vec<u32>>) {
        if left == 0 {
            out.push(cur.clone());
            return;
        }
        for i in start..dim {
            cur[i] += 1;
            combos(dim, i, left - 1, cur, out);
            cur[i] -= 1;
        }
    }
    let mut out = Vec::new();
    for deg in 0..=degree.max(-1) {
        if deg < 0 {
            break;
        }
        let mut cur = vec![0u32; dim];
        combos(dim, 0, deg as u32, &mut cur, &mut out);
    }
    out
}

/// The polynomial space of an interpolant: exponents plus the coordinate normalization.
#[derive(Debug, Clone, PartialEq)]
pub struct PolynomialBasis {
    /// Exponents, one row of length `D` per monomial.
    pub powers: Vec<Vec<u32>>,
    /// Centre of the source bounding box, `(D,)`.
    pub shift: Vec<f64>,
    /// Half-extent of the source bounding box (1 where the extent is 0), `(D,)`.
    pub scale: Vec<f64>,
}

impl PolynomialBasis {
    /// The basis of degree `degree` for points `(n, dim)` given row-major.
    pub fn new(points: &[f64], dim: usize, degree: i32) -> Self {
        let n = points.len().checked_div(dim).unwrap_or(0);
        let mut lo = vec![f64::INFINITY; dim];
        let mut hi = vec![f64::NEG_INFINITY; dim];
        for i in 0..n {
            for d in 0..dim {
                let v = points[i * dim + d];
                lo[d] = lo[d].min(v);
                hi[d] = hi[d].max(v);
            }
        }
        let shift: Vec<f64> = (0..dim).map(|d| 0.5 * (lo[d] + hi[d])).collect();
        let scale: Vec<f64> = (0..dim)
            .map(|d| {
                let s = 0.5 * (hi[d] - lo[d]);
                if s > 0.0 {
                    s
                } else {
                    1.0
                }
            })
            .collect();
        Self {
            powers: monomial_powers(dim, degree),
            shift,
            scale,
        }
    }

    /// Number of monomials `q`.
    pub fn len(&self) -> usize {
        self.powers.len()
    }

    /// Whether there is no polynomial part.
    pub fn is_empty(&self) -> bool {
        self.powers.is_empty()
    }

    /// Writes the `q` monomials at point `x (D,)` into `out (q,)`.
    #[inline]
    pub fn eval_into(&self, x: &[f64], out: &mut [f64]) {
        let dim = self.shift.len();
        let mut xh = [0.0f64; 16];
        let mut xv = Vec::new();
        let xs: &mut [f64] = if dim <= 16 {
            &mut xh[..dim]
        } else {
            xv.resize(dim, 0.0);
            &mut xv
        };
        for d in 0..dim {
            xs[d] = (x[d] - self.shift[d]) / self.scale[d];
        }
        for (k, p) in self.powers.iter().enumerate() {
            let mut v = 1.0;
            for d in 0..dim {
                for _ in 0..p[d] {
                    v *= xs[d];
                }
            }
            out[k] = v;
        }
    }

    /// The constant term and gradient at the origin of `Σ_k a_k m_k(x̂)`, for coefficients
    /// `coef (q, out_dim)` row-major: returns `(D+1, out_dim)` row-major, the first row the
    /// constant, then one row per input coordinate (the affine part of the polynomial).
    pub fn affine_part(&self, coef: &[f64], out_dim: usize) -> Vec<f64> {
        let dim = self.shift.len();
        let mut out = vec![0.0; (dim + 1) * out_dim];
        let z: Vec<f64> = (0..dim).map(|d| -self.shift[d] / self.scale[d]).collect();
        for (k, p) in self.powers.iter().enumerate() {
            // value at the origin
            let mut c0 = 1.0;
            for d in 0..dim {
                c0 *= z[d].powi(p[d] as i32);
            }
            // partial derivatives at the origin
            let mut grad = vec![0.0; dim];
            for (j, g) in grad.iter_mut().enumerate() {
                if p[j] == 0 {
                    continue;
                }
                let mut v = p[j] as f64 / self.scale[j] * z[j].powi(p[j] as i32 - 1);
                for d in 0..dim {
                    if d != j {
                        v *= z[d].powi(p[d] as i32);
                    }
                }
                *g = v;
            }
            for o in 0..out_dim {
                let a = coef[k * out_dim + o];
                out[o] += a * c0;
                for j in 0..dim {
                    out[(j + 1) * out_dim + o] += a * grad[j];
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn powers_count_is_binomial() {
        // C(D + deg, D)
        assert_eq!(monomial_powers(3, 1).len(), 4);
        assert_eq!(monomial_powers(3, 2).len(), 10);
        assert_eq!(monomial_powers(2, 3).len(), 10);
        assert_eq!(monomial_powers(2, 0), vec![vec![0, 0]]);
        assert!(monomial_powers(3, -1).is_empty());
        assert_eq!(
            monomial_powers(2, 1),
            vec![vec![0, 0], vec![1, 0], vec![0, 1]]
        );
        let p = monomial_powers(3, 3);
        let mut uniq = p.clone();
        uniq.sort();
        uniq.dedup();
        assert_eq!(uniq.len(), p.len());
        assert_eq!(p.len(), 20);
    }

    #[test]
    fn affine_part_of_a_quadratic() {
        let pts = [0.0, 0.0, 4.0, 2.0];
        let b = PolynomialBasis::new(&pts, 2, 2);
        // f(x̂) = 1 + 2 x̂0 + 3 x̂0² with x̂0 = (x0 - 2) / 2
        let mut coef = vec![0.0; b.len()];
        coef[0] = 1.0;
        coef[1] = 2.0;
        let i = b.powers.iter().position(|p| p == &vec![2, 0]).unwrap();
        coef[i] = 3.0;
        let a = b.affine_part(&coef, 1);
        // at x = 0: x̂0 = -1 → f = 1 - 2 + 3 = 2; df/dx0 = (2 + 6 x̂0) / 2 = -2
        assert!((a[0] - 2.0).abs() < 1e-14);
        assert!((a[1] + 2.0).abs() < 1e-14);
        assert!(a[2].abs() < 1e-14);
    }
}
