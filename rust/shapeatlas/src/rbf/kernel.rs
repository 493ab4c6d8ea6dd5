//! Radial kernels `φ(r)`, written as functions of the squared distance `r²` so that the
//! kernels that need no square root avoid it, and monomorphized per kernel so that the
//! evaluation loops vectorize.

use std::fmt;
use std::str::FromStr;

use crate::error::Error;

/// The radial basis functions, with the names and formulas of scipy's `RBFInterpolator`
/// (`r` is the distance scaled by the shape parameter `ε`: `r = ε‖x − c‖`), plus the compactly
/// supported Wendland function (`r = ‖x − c‖ / ε`, `ε` the support radius).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// `r² log r` (2D thin-plate spline; conditionally positive definite of order 2).
    ThinPlateSpline,
    /// `−r` (the 3D biharmonic spline up to sign; order 1).
    Linear,
    /// `r³` (order 2).
    Cubic,
    /// `−r⁵` (order 3).
    Quintic,
    /// `exp(−r²)` (positive definite).
    Gaussian,
    /// `−√(1 + r²)` (order 1).
    Multiquadric,
    /// `1/√(1 + r²)` (positive definite).
    InverseMultiquadric,
    /// `1/(1 + r²)` (positive definite).
    InverseQuadratic,
    /// Wendland ψ₃,₁ `(1 − r)₊⁴ (4r + 1)` (Fornefett, Rohr & Stiehl 2001): positive definite in
    /// up to 3 dimensions, zero beyond the support radius.
    Wendland,
}

impl Kernel {
    /// Every kernel, in the order of scipy's documentation, then `Wendland`.
    pub const ALL: [Kernel; 9] = [
        Kernel::Linear,
        Kernel::ThinPlateSpline,
        Kernel::Cubic,
        Kernel::Quintic,
        Kernel::Multiquadric,
        Kernel::InverseMultiquadric,
        Kernel::InverseQuadratic,
        Kernel::Gaussian,
        Kernel::Wendland,
    ];

    /// The scipy-style name, e.g. `"thin_plate_spline"`.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::ThinPlateSpline => "thin_plate_spline",
            Kernel::Linear => "linear",
            Kernel::Cubic => "cubic",
            Kernel::Quintic => "quintic",
            Kernel::Gaussian => "gaussian",
            Kernel::Multiquadric => "multiquadric",
            Kernel::InverseMultiquadric => "inverse_multiquadric",
            Kernel::InverseQuadratic => "inverse_quadratic",
            Kernel::Wendland => "wendland",
        }
    }

    /// Whether `φ(εr)` gives the same interpolant for every `ε` (so `ε` may be omitted).
    pub fn is_scale_invariant(self) -> bool {
        matches!(
            self,
            Kernel::ThinPlateSpline | Kernel::Linear | Kernel::Cubic | Kernel::Quintic
        )
    }

    /// The smallest polynomial degree for which the interpolation problem is well posed
    /// (scipy's `_NAME_TO_MIN_DEGREE`; `-1`: no polynomial needed).
    pub fn min_degree(self) -> i32 {
        match self {
            Kernel::Multiquadric | Kernel::Linear => 0,
            Kernel::ThinPlateSpline | Kernel::Cubic => 1,
            Kernel::Quintic => 2,
            _ => -1,
        }
    }

    /// Whether the kernel vanishes beyond a finite radius.
    pub fn is_compact(self) -> bool {
        matches!(self, Kernel::Wendland)
    }

    /// `φ` at the scaled distance `r ≥ 0`.
    pub fn eval(self, r: f64) -> f64 {
        let r2 = r * r;
        match self {
            Kernel::ThinPlateSpline => Tps::phi(r2),
            Kernel::Linear => Linear::phi(r2),
            Kernel::Cubic => Cubic::phi(r2),
            Kernel::Quintic => Quintic::phi(r2),
            Kernel::Gaussian => Gaussian::phi(r2),
            Kernel::Multiquadric => Multiquadric::phi(r2),
            Kernel::InverseMultiquadric => InverseMultiquadric::phi(r2),
            Kernel::InverseQuadratic => InverseQuadratic::phi(r2),
            Kernel::Wendland => Wendland::phi(r2),
        }
    }
}

impl fmt::Display for Kernel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Kernel {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        Kernel::ALL
            .iter()
            .copied()
            .find(|k| k.name() == s)
            .ok_or_else(|| Error::InvalidArgument {
                name: "kernel",
                expected: format!(
                    "one of {}",
                    Kernel::ALL
                        .iter()
                        .map(|k| format!("'{}'", k.name()))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                got: format!("'{s}'"),
            })
    }
}

/// How the AVX-512 evaluation path ([`super::evaluate_avx512`]) computes a kernel: from a
/// square root, from a logarithm (`thin_plate_spline`), or not at all.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum VecFamily {
    /// No vectorized form (evaluated lane by lane by the portable or AVX2 loop).
    None,
    /// `−r`.
    Linear,
    /// `r³`.
    Cubic,
    /// `−r⁵`.
    Quintic,
    /// `−√(1 + r²)`.
    Multiquadric,
    /// `1/√(1 + r²)`.
    InverseMultiquadric,
    /// `r² log r = ½ r² ln r²` (`0` at `r = 0`).
    ThinPlate,
}

/// A radial function of the squared scaled distance.
pub(crate) trait RadialFn: Copy + Send + Sync + 'static {
    /// How the AVX-512 path evaluates the kernel.
    const FAMILY: VecFamily;
    /// `φ(√r2)`.
    fn phi(r2: f64) -> f64;
}

macro_rules! radial {
    ($name:ident, $family:ident, $r2:ident => $body:expr) => {
        #[derive(Clone, Copy)]
        pub(crate) struct $name;
        impl RadialFn for $name {
            const FAMILY: VecFamily = VecFamily::$family;
            #[inline(always)]
            fn phi($r2: f64) -> f64 {
                $body
            }
        }
    };
}

radial!(Tps, ThinPlate, r2 => if r2 > 0.0 { 0.5 * r2 * r2.ln() } else { 0.0 });
radial!(Linear, Linear, r2 => -r2.sqrt());
radial!(Cubic, Cubic, r2 => r2 * r2.sqrt());
radial!(Quintic, Quintic, r2 => -(r2 * r2 * r2.sqrt()));
radial!(Gaussian, None, r2 => (-r2).exp());
radial!(Multiquadric, Multiquadric, r2 => -(1.0 + r2).sqrt());
radial!(InverseMultiquadric, InverseMultiquadric, r2 => 1.0 / (1.0 + r2).sqrt());
radial!(InverseQuadratic, None, r2 => 1.0 / (1.0 + r2));
radial!(Wendland, None, r2 => {
    let r = r2.sqrt();
    let t = (1.0 - r).max(0.0);
    let t2 = t * t;
    t2 * t2 * (4.0 * r + 1.0)
});

/// Calls `$f::<K>($args)` with the zero-sized radial function type of `$kernel`.
macro_rules! dispatch_kernel {
    ($kernel:expr, $f:ident :: <_ $(, $g:tt)*> ($($args:expr),* $(,)?)) => {
        match $kernel {
            $crate::rbf::Kernel::ThinPlateSpline => $f::<$crate::rbf::kernel::Tps $(, $g)*>($($args),*),
            $crate::rbf::Kernel::Linear => $f::<$crate::rbf::kernel::Linear $(, $g)*>($($args),*),
            $crate::rbf::Kernel::Cubic => $f::<$crate::rbf::kernel::Cubic $(, $g)*>($($args),*),
            $crate::rbf::Kernel::Quintic => $f::<$crate::rbf::kernel::Quintic $(, $g)*>($($args),*),
            $crate::rbf::Kernel::Gaussian => $f::<$crate::rbf::kernel::Gaussian $(, $g)*>($($args),*),
            $crate::rbf::Kernel::Multiquadric => $f::<$crate::rbf::kernel::Multiquadric $(, $g)*>($($args),*),
            $crate::rbf::Kernel::InverseMultiquadric => $f::<$crate::rbf::kernel::InverseMultiquadric $(, $g)*>($($args),*),
            $crate::rbf::Kernel::InverseQuadratic => $f::<$crate::rbf::kernel::InverseQuadratic $(, $g)*>($($args),*),
            $crate::rbf::Kernel::Wendland => $f::<$crate::rbf::kernel::Wendland $(, $g)*>($($args),*),
        }
    };
}
pub(crate) use dispatch_kernel;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_match_scipy() {
        let r: f64 = 0.7;
        let close = |a: f64, b: f64| (a - b).abs() < 1e-14;
        assert!(close(Kernel::ThinPlateSpline.eval(r), r * r * r.ln()));
        assert!(close(Kernel::Linear.eval(r), -r));
        assert!(close(Kernel::Cubic.eval(r), r.powi(3)));
        assert!(close(Kernel::Quintic.eval(r), -r.powi(5)));
        assert!(close(Kernel::Gaussian.eval(r), (-r * r).exp()));
        assert!(close(Kernel::Multiquadric.eval(r), -(1.0 + r * r).sqrt()));
        assert!(close(
            Kernel::InverseMultiquadric.eval(r),
            1.0 / (1.0 + r * r).sqrt()
        ));
        assert!(close(Kernel::InverseQuadratic.eval(r), 1.0 / (1.0 + r * r)));
        assert!(close(
            Kernel::Wendland.eval(r),
            (0.3f64).powi(4) * (4.0 * r + 1.0)
        ));
        assert_eq!(Kernel::Wendland.eval(1.5), 0.0);
        assert_eq!(Kernel::ThinPlateSpline.eval(0.0), 0.0);
    }

    #[test]
    fn names_round_trip() {
        for k in Kernel::ALL {
            assert_eq!(k.name().parse::<Kernel>().unwrap(), k);
        }
        let e = "spline".parse::<Kernel>().unwrap_err();
        assert!(e.to_string().contains("`kernel`"));
    }
}
