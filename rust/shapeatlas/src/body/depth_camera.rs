//! A pinhole depth camera: the depth image of a mesh by z-buffer rasterization.
//!
//! For a pinhole camera the first hit of the ray through a pixel centre is the nearest
//! triangle covering that centre in the image, and its depth along the optical axis is
//! `1 / Σ λᵢ / zᵢ` (the screen-space barycentrics `λ` interpolate `1/z` exactly). So the depth
//! image of a ray caster comes out of a rasterizer, at a fraction of the cost: each triangle
//! visits only the pixels of its bounding box. Rows are split into bands rendered in parallel,
//! each band owning its part of the image.

use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use rayon::prelude::*;

type P3 = [f64; 3];

/// Intrinsics and pose of a pinhole depth camera (OpenCV convention: the camera looks along
/// its `+z`, image `x` to the right, `y` down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthCamera {
    /// Focal lengths in pixels.
    pub fx: f64,
    /// Focal length along image rows, pixels.
    pub fy: f64,
    /// Principal point, pixels (the centre of pixel `(0, 0)` is `(0, 0)`).
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Camera-to-world rotation: its columns are the camera's axes in the world.
    pub rotation: [[f64; 3]; 3],
    /// The camera centre in the world.
    pub centre: P3,
}

/// A rendered depth image: `depth` along the optical axis (`NaN`: nothing hit) and the face
/// seen at each pixel (`u32::MAX`: none), both `(height, width)` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Depth along the camera's `z` axis, in the mesh's units.
    pub depth: Vec<f32>,
    /// Index of the face seen at each pixel.
    pub face: Vec<u32>,
}

impl DepthCamera {
    /// Checks the camera.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for non-positive or non-finite focal lengths, a non-finite
    /// principal point or centre, an empty image, or a rotation that is not orthonormal.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &'static str, expected: &str, got: String| Error::InvalidArgument {
            name,
            expected: expected.into(),
            got,
        };
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f > 0.0 && f.is_finite()) {
                return Err(bad(
                    name,
                    "a positive focal length in pixels",
                    format!("{f}"),
                ));
            }
        }
        for (name, c) in [("cx", self.cx), ("cy", self.cy)] {
            if !c.is_finite() {
                return Err(bad(name, "a finite principal point", format!("{c}")));
            }
        }
        if self.width == 0 || self.height == 0 {
            return Err(bad(
                "width",
                "a non-empty image",
                format!("{} x {}", self.width, self.height),
            ));
        }
        if !self.centre.iter().all(|c| c.is_finite()) {
            return Err(bad(
                "pose",
                "a finite camera centre",
                format!("{:?}", self.centre),
            ));
        }
        let r = &self.rotation;
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                if !((d - want).abs() < 1e-6) {
                    return Err(bad(
                        "pose",
                        "a rotation (orthonormal columns)",
                        format!("RᵀR[{i}][{j}] = {d}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// A world point in camera coordinates.
    #[inline]
    pub fn to_camera(&self, x: P3) -> P3 {
        let d = [
            x[0] - self.centre[0],
            x[1] - self.centre[1],
            x[2] - self.centre[2],
        ];
        let r = &self.rotation;
        std::array::from_fn(|i| r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2])
    }
}

/// The depth image of `mesh` seen by `camera`.
///
/// # Errors
/// As [`DepthCamera::check`]; [`Error::TooLarge`] when the image cannot be allocated.
pub fn render_depth(mesh: &TriMesh, camera: &DepthCamera) -> Result<DepthImage> {
    camera.check()?;
    let (w, h) = (camera.width, camera.height);
    let n = crate::error::checked_count("width", w, h)?;
    let mut depth = crate::error::try_vec("width", n, f32::NAN)?;
    let mut face = crate::error::try_vec("width", n, u32::MAX)?;
    let cam: Vec<P3> = mesh
        .vertices()
        .par_iter()
        .map(|v| camera.to_camera(*v))
        .collect();
    let scale = cam
        .iter()
        .map(|p| p[2].abs())
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    let near = 1e-9 * scale;
    // screen triangles (u, v, 1/z) with their face, clipped to z >= near
    let tris: Vec<([[f64; 3]; 3], u32)> = mesh
        .faces()
        .par_iter()
        .enumerate()
        .flat_map_iter(|(fi, f)| {
            let p = f.map(|i| cam[i as usize]);
            let mut out = Vec::new();
            let screen = |q: P3| {
                [
                    camera.fx * q[0] / q[2] + camera.cx,
                    camera.fy * q[1] / q[2] + camera.cy,
                    1.0 / q[2],
                ]
            };
            if p.iter().all(|q| q[2] >= near) {
                out.push((p.map(screen), fi as u32));
            } else if p.iter().any(|q| q[2] >= near) {
                let mut poly: Vec<P3> = Vec::with_capacity(4);
                for k in 0..3 {
                    let (a, b) = (p[k], p[(k + 1) % 3]);
                    let (da, db) = (a[2] - near, b[2] - near);
                    if da >= 0.0 {
                        poly.push(a);
                    }
                    if (da >= 0.0) != (db >= 0.0) {
                        let t = da / (da - db);
                        poly.push(std::array::from_fn(|c| a[c] + t * (b[c] - a[c])));
                    }
                }
                for k in 1..poly.len().saturating_sub(1) {
                    out.push(([poly[0], poly[k], poly[k + 1]].map(screen), fi as u32));
                }
            }
            out
        })
        .collect();
    let band = h.div_ceil(rayon::current_num_threads().max(1) * 8).max(1);
    depth
        .par_chunks_mut(band * w)
        .zip(face.par_chunks_mut(band * w))
        .enumerate()
        .for_each(|(b, (dz, df))| {
            let (r0, r1) = (b * band, (b * band + dz.len() / w) as f64 - 1.0);
            for (t, fi) in &tris {
                raster(t, *fi, r0, r1, w, dz, df);
            }
        });
    Ok(DepthImage { depth, face })
}

/// Rasterizes one screen triangle `(u, v, 1/z)` into the rows `r0..=r1` of a band.
#[inline]
fn raster(
    t: &[[f64; 3]; 3],
    fi: u32,
    r0: usize,
    r1: f64,
    w: usize,
    dz: &mut [f32],
    df: &mut [u32],
) {
    let [a, b, c] = *t;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if !(area.abs() > 0.0) || !area.is_finite() {
        return;
    }
    let lo_v = a[1].min(b[1]).min(c[1]).ceil().max(r0 as f64);
    let hi_v = a[1].max(b[1]).max(c[1]).floor().min(r1);
    let lo_u = a[0].min(b[0]).min(c[0]).ceil().max(0.0);
    let hi_u = a[0].max(b[0]).max(c[0]).floor().min((w - 1) as f64);
    if !(lo_v <= hi_v && lo_u <= hi_u) {
        return;
    }
    let inv = 1.0 / area;
    let edge = |p: [f64; 3], q: [f64; 3], x: f64, y: f64| {
        (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
    };
    for y in lo_v as usize..=hi_v as usize {
        let yf = y as f64;
        let row = (y - r0) * w;
        for x in lo_u as usize..=hi_u as usize {
            let xf = x as f64;
            let l0 = edge(b, c, xf, yf) * inv;
            let l1 = edge(c, a, xf, yf) * inv;
            let l2 = edge(a, b, xf, yf) * inv;
            if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                continue;
            }
            let z = (1.0 / (l0 * a[2] + l1 * b[2] + l2 * c[2])) as f32;
            let k = row + x;
            if !(dz[k] <= z) {
                dz[k] = z;
                df[k] = fi;
            }
        }
    }
}

/// A test camera: focal length 100 px, principal point at the image centre, axis-aligned,
/// at `(0, 0, z)` looking along `+z`.
#[cfg(test)]
pub(crate) fn test_camera(w: usize, h: usize, z: f64) -> DepthCamera {
    DepthCamera {
        fx: 100.0,
        fy: 100.0,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        width: w,
        height: h,
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        centre: [0.0, 0.0, z],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::sphere;

    fn camera(w: usize, h: usize) -> DepthCamera {
        test_camera(w, h, -5.0)
    }

    #[test]
    fn sphere_depth_equals_the_analytic_first_hit() {
        let mesh = sphere(1.0, 5);
        let cam = camera(64, 48);
        let img = render_depth(&mesh, &cam).unwrap();
        let mut hits = 0;
        for i in 0..48 {
            for j in 0..64 {
                let d = [
                    (j as f64 - cam.cx) / 100.0,
                    (i as f64 - cam.cy) / 100.0,
                    1.0,
                ];
                // ray o + t d (z-depth t) against the unit sphere at the origin, o = (0,0,-5)
                let (dd, od) = (d[0] * d[0] + d[1] * d[1] + 1.0, -5.0);
                let disc = od * od - dd * (25.0 - 1.0);
                let z = img.depth[i * 64 + j];
                if disc > 1e-3 {
                    let t = (-od - disc.sqrt()) / dd;
                    hits += 1;
                    // the polyhedral sphere lies inside the true one by up to ~1e-3
                    assert!(
                        (f64::from(z) - t).abs() < 5e-3,
                        "pixel ({i},{j}): {z} vs {t}"
                    );
                } else if disc < -1e-2 {
                    assert!(z.is_nan(), "pixel ({i},{j}) should miss");
                }
            }
        }
        assert!(hits > 500);
    }

    #[test]
    fn bad_cameras_are_named() {
        let mesh = sphere(1.0, 1);
        let mut c = camera(8, 8);
        c.fx = 0.0;
        assert!(matches!(
            render_depth(&mesh, &c),
            Err(Error::InvalidArgument { name: "fx", .. })
        ));
        let mut c = camera(8, 8);
        c.rotation[0][0] = 2.0;
        assert!(matches!(
            render_depth(&mesh, &c),
            Err(Error::InvalidArgument { name: "pose", .. })
        ));
        let c = camera(0, 8);
        assert!(render_depth(&mesh, &c).is_err());
        // everything behind the camera: an empty image, not an error
        let mut c = camera(8, 8);
        c.centre = [0.0, 0.0, 5.0];
        assert!(render_depth(&mesh, &c)
            .unwrap()
            .depth
            .iter()
            .all(|z| z.is_nan()));
    }
}
