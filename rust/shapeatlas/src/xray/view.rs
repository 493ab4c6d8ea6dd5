//! Calibrated views: a `3 × 4` projection matrix `P = K [R | t]` mapping homogeneous world
//! points to homogeneous pixels, with the image size. Pixels: `u` is the column, `v` the row,
//! and pixel `(0, 0)` is the centre of the top-left pixel.

use crate::error::{Error, Result};
use crate::mesh::P3;
use crate::vec3::{det3, inv3, mat_vec};

/// A calibrated view (an X-ray shot or a camera).
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    p: [[f64; 4]; 3],
    width: usize,
    height: usize,
    /// `P[:, :3]⁻¹`
    m_inv: [[f64; 3]; 3],
    source: P3,
    mirrored: bool,
}

/// Which way a projection matrix's sign is chosen (points in front of the source must have a
/// positive homogeneous depth `w`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Orientation {
    /// The usual camera: `det P[:, :3] > 0` once normalized (`P = K [R | t]` with `K`'s
    /// diagonal positive and `R` a rotation).
    Standard,
    /// A mirrored image: `det P[:, :3] < 0` once normalized — pixels in `(row, column)`
    /// order, or an image seen from the detector's other side (a `P` fitted by DLT to a
    /// phantom, or exported by another tool).
    Mirrored,
    /// The sign that puts this world point in front of the source (`w > 0`), which also tells
    /// whether the view is mirrored.
    InFront(P3),
}

impl View {
    /// A view from its projection matrix (row-major) and image size.
    ///
    /// The matrix is normalized so that points in front of the source have a positive
    /// homogeneous coordinate `w` (the sign of `P` is otherwise arbitrary).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for non-finite entries, a rank-deficient `P[:, :3]` (no
    /// finite source), or a zero image size.
    pub fn new(p: [[f64; 4]; 3], width: usize, height: usize) -> Result<Self> {
        Self::with_orientation(p, width, height, Orientation::Standard)
    }

    /// A view from its projection matrix, image size and [`Orientation`].
    ///
    /// # Errors
    /// As [`new`](Self::new); [`Error::InvalidArgument`] naming `front` when the point of
    /// [`Orientation::InFront`] is not finite or lies on the source's focal plane (`w = 0`).
    pub fn with_orientation(
        p: [[f64; 4]; 3],
        width: usize,
        height: usize,
        orientation: Orientation,
    ) -> Result<Self> {
        if !p.iter().flatten().all(|v| v.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "matrix",
                expected: "a finite 3 × 4 projection matrix".into(),
                got: "non-finite entries".into(),
            });
        }
        if width == 0 || height == 0 {
            return Err(Error::InvalidArgument {
                name: "width",
                expected: "a positive image width and height".into(),
                got: format!("{width} × {height}"),
            });
        }
        if width
            .checked_mul(height)
            .is_none_or(|n| n > isize::MAX as usize / 8)
        {
            return Err(Error::TooLarge {
                name: "width",
                count: format!("{width} × {height} pixels"),
                bytes_each: 4,
            });
        }
        let mut p = p;
        let m = [
            [p[0][0], p[0][1], p[0][2]],
            [p[1][0], p[1][1], p[1][2]],
            [p[2][0], p[2][1], p[2][2]],
        ];
        let scale = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        let d = det3(&m);
        if !(d.abs() > 1e-12 * scale.powi(3)) {
            return Err(Error::InvalidArgument {
                name: "matrix",
                expected: "a projection matrix whose left 3 × 3 block is invertible (rank 3)"
                    .into(),
                got: format!("determinant {d:e}"),
            });
        }
        // positive depth in front: for a standard camera det(M) > 0 makes w the depth along
        // the viewing direction; a mirrored one has det(M) < 0 with w > 0 in front
        let flip = match orientation {
            Orientation::Standard => d < 0.0,
            Orientation::Mirrored => d > 0.0,
            Orientation::InFront(x) => {
                let w = p[2][0] * x[0] + p[2][1] * x[1] + p[2][2] * x[2] + p[2][3];
                let scale_w = p[2].iter().map(|v| v.abs()).fold(0.0, f64::max)
                    * (1.0 + x.iter().map(|v| v.abs()).fold(0.0, f64::max));
                if !(x.iter().all(|v| v.is_finite()) && w.abs() > 1e-12 * scale_w) {
                    return Err(Error::InvalidArgument {
                        name: "front",
                        expected:
                            "a finite point in front of (or behind) the source, off its focal plane"
                                .into(),
                        got: format!("{x:?} (w = {w:e})"),
                    });
                }
                w < 0.0
            }
        };
        if flip {
            for row in p.iter_mut() {
                for v in row.iter_mut() {
                    *v = -*v;
                }
            }
        }
        let mirrored = (d < 0.0) != flip;
        let m = [
            [p[0][0], p[0][1], p[0][2]],
            [p[1][0], p[1][1], p[1][2]],
            [p[2][0], p[2][1], p[2][2]],
        ];
        let m_inv = inv3(&m).expect("checked invertible");
        let s = mat_vec(&m_inv, [p[0][3], p[1][3], p[2][3]]);
        Ok(Self {
            p,
            width,
            height,
            m_inv,
            source: [-s[0], -s[1], -s[2]],
            mirrored,
        })
    }

    /// `P = K [R | t]` from intrinsics `K` (upper triangular), rotation `R` and translation `t`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming `R` when `r` is not a rotation (orthonormal to 1e-8,
    /// determinant +1); otherwise as [`new`](Self::new).
    pub fn from_intrinsics(
        k: [[f64; 3]; 3],
        r: [[f64; 3]; 3],
        t: P3,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        let mut off = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|l| r[i][l] * r[j][l]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                off = off.max((dot - want).abs());
            }
        }
        if !(off <= 1e-8) || !(det3(&r) > 0.0) {
            return Err(Error::InvalidArgument {
                name: "R",
                expected: "a rotation matrix (orthonormal, determinant +1)".into(),
                got: format!("|R Rᵀ − I| = {off:.3e}, determinant {:.6}", det3(&r)),
            });
        }
        let mut p = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..4 {
                let mut s = 0.0;
                for l in 0..3 {
                    let rt = if j < 3 { r[l][j] } else { t[l] };
                    s += k[i][l] * rt;
                }
                p[i][j] = s;
            }
        }
        Self::new(p, width, height)
    }

    /// The projection matrix (normalized sign), row-major.
    pub fn matrix(&self) -> [[f64; 4]; 3] {
        self.p
    }
    /// Image width (columns).
    pub fn width(&self) -> usize {
        self.width
    }
    /// Image height (rows).
    pub fn height(&self) -> usize {
        self.height
    }
    /// The X-ray source (camera centre) in world coordinates.
    pub fn source(&self) -> P3 {
        self.source
    }

    /// Whether the image is mirrored (`det P[:, :3] < 0` with positive depth in front).
    pub fn mirrored(&self) -> bool {
        self.mirrored
    }

    /// `Ok` when some of `points` lie in front of the source.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming `what` when every point (there is at least one) lies
    /// at or behind the source: the view cannot see it (often a mirrored projection matrix
    /// read as a standard one).
    pub fn check_sees(
        &self,
        what: &'static str,
        points: impl IntoIterator<Item = P3>,
    ) -> Result<()> {
        let mut n = 0usize;
        for x in points {
            if self.project_point(x).1 > 0.0 {
                return Ok(());
            }
            n += 1;
        }
        if n == 0 {
            return Ok(());
        }
        Err(Error::InvalidArgument {
            name: what,
            expected: "something in front of the view's source".into(),
            got: format!(
                "all {n} points behind the source (is the projection matrix mirrored? a (row, column) pixel order or an image seen from the detector side has det P[:, :3] < 0: build the view with mirrored=True, or give a point known to be in front)"
            ),
        })
    }

    /// Pixel `(u, v)` and depth `w` of a world point; `w ≤ 0` behind the source.
    #[inline]
    pub fn project_point(&self, x: P3) -> ([f64; 2], f64) {
        let [h0, h1, w] = self.project_homogeneous(x);
        ([h0 / w, h1 / w], w)
    }

    /// `P · (x, 1)`: a world point in homogeneous pixel coordinates `(u·w, v·w, w)`.
    #[inline]
    pub fn project_homogeneous(&self, x: P3) -> [f64; 3] {
        let p = &self.p;
        std::array::from_fn(|r| p[r][0] * x[0] + p[r][1] * x[1] + p[r][2] * x[2] + p[r][3])
    }

    /// The unit direction from the source through pixel `(u, v)`.
    #[inline]
    pub fn ray_direction(&self, uv: [f64; 2]) -> P3 {
        let d = mat_vec(&self.m_inv, [uv[0], uv[1], 1.0]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        [d[0] / n, d[1] / n, d[2] / n]
    }

    /// `(K, R, t)` with `P ∝ K [R | t]`, `K` upper triangular with positive diagonal and
    /// `K[2][2] = 1`, `R` a rotation (RQ decomposition of `P[:, :3]`); for a
    /// [`mirrored`](Self::mirrored) view `R` is a reflection (determinant −1).
    pub fn decompose(&self) -> ([[f64; 3]; 3], [[f64; 3]; 3], P3) {
        use nalgebra::Matrix3;
        let p = &self.p;
        let m = Matrix3::new(
            p[0][0], p[0][1], p[0][2], p[1][0], p[1][1], p[1][2], p[2][0], p[2][1], p[2][2],
        );
        // RQ via QR of the row-reversed transpose
        let flip = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
        let qr = (flip * m).transpose().qr();
        let (q, r) = (qr.q(), qr.r());
        let mut k = flip * r.transpose() * flip;
        let mut rot = flip * q.transpose();
        // positive diagonal of K
        for i in 0..3 {
            if k[(i, i)] < 0.0 {
                for row in 0..3 {
                    k[(row, i)] = -k[(row, i)];
                }
                for col in 0..3 {
                    rot[(i, col)] = -rot[(i, col)];
                }
            }
        }
        let s = k[(2, 2)];
        let k = k / s;
        // t = K⁻¹ P[:, 3] / s
        let kinv = k.try_inverse().unwrap_or_else(Matrix3::identity);
        let t = kinv * nalgebra::Vector3::new(p[0][3], p[1][3], p[2][3]) / s;
        let to = |m: Matrix3<f64>| {
            [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ]
        };
        (to(k), to(rot), [t[0], t[1], t[2]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot(a: f64, b: f64, c: f64) -> [[f64; 3]; 3] {
        let r = nalgebra::Rotation3::from_euler_angles(a, b, c);
        let m = r.matrix();
        [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ]
    }

    #[test]
    fn projection_rays_and_decomposition() {
        let k = [[1200.0, 0.5, 255.5], [0.0, 1180.0, 250.0], [0.0, 0.0, 1.0]];
        let r = rot(0.2, -0.3, 0.9);
        let t = [10.0, -20.0, 1000.0];
        let v = View::from_intrinsics(k, r, t, 512, 500).unwrap();
        // the source is -Rᵀ t
        let c: Vec<f64> = (0..3)
            .map(|i| -(0..3).map(|j| r[j][i] * t[j]).sum::<f64>())
            .collect();
        for i in 0..3 {
            assert!((v.source()[i] - c[i]).abs() < 1e-9);
        }
        // a point on the ray through a pixel projects back to that pixel
        let uv = [100.25, 300.75];
        let d = v.ray_direction(uv);
        let s = v.source();
        let x = [
            s[0] + 800.0 * d[0],
            s[1] + 800.0 * d[1],
            s[2] + 800.0 * d[2],
        ];
        let (back, w) = v.project_point(x);
        assert!(w > 0.0);
        assert!((back[0] - uv[0]).abs() < 1e-9 && (back[1] - uv[1]).abs() < 1e-9);
        // behind the source
        let xb = [s[0] - 10.0 * d[0], s[1] - 10.0 * d[1], s[2] - 10.0 * d[2]];
        assert!(v.project_point(xb).1 < 0.0);
        let (k2, r2, t2) = v.decompose();
        for i in 0..3 {
            for j in 0..3 {
                assert!((k2[i][j] - k[i][j]).abs() < 1e-6, "K {i}{j}");
                assert!((r2[i][j] - r[i][j]).abs() < 1e-9, "R {i}{j}");
            }
            assert!((t2[i] - t[i]).abs() < 1e-6);
        }
        // a negated matrix is the same view
        let mut pn = v.matrix();
        for row in pn.iter_mut() {
            for x in row.iter_mut() {
                *x = -*x;
            }
        }
        let vn = View::new(pn, 512, 500).unwrap();
        assert_eq!(vn.matrix(), v.matrix());
        // a mirrored copy: (row, column) pixel order
        let mut pm = v.matrix();
        pm.swap(0, 1);
        let std = View::new(pm, 500, 512).unwrap();
        let x = [1.0, 2.0, 3.0];
        assert!(!std.mirrored() && std.project_point(x).1 < 0.0);
        assert!(std.check_sees("mesh", [x]).is_err());
        let mir = View::with_orientation(pm, 500, 512, Orientation::Mirrored).unwrap();
        let det = View::with_orientation(pm, 500, 512, Orientation::InFront(x)).unwrap();
        assert!(mir.mirrored() && det.mirrored());
        assert_eq!(mir.matrix(), det.matrix());
        let (a, _) = v.project_point(x);
        let (b, w) = mir.project_point(x);
        assert!(w > 0.0 && (a[0] - b[1]).abs() < 1e-9 && (a[1] - b[0]).abs() < 1e-9);
        assert_eq!(mir.source(), v.source());
        assert!(mir.check_sees("mesh", [x]).is_ok());
        let d = mir.ray_direction(b);
        let dv = v.ray_direction(a);
        assert!((0..3).all(|i| (d[i] - dv[i]).abs() < 1e-12));
        assert!(View::new(
            [
                [1.0, 0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 1.0]
            ],
            10,
            10
        )
        .is_err());
    }
}
