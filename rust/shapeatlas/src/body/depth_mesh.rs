//! The triangulated surface of a depth image: one vertex per valid pixel, two triangles per
//! 2 × 2 block of valid pixels that do not straddle a depth discontinuity.
//!
//! This is how a depth sensor's organized point cloud becomes a surface that closest-point
//! queries, face normals and boundary tests work on (the edges of the scan, its holes and the
//! occlusion edges become the mesh's boundary, which non-rigid ICP then ignores).

use super::DepthCamera;
use crate::error::{Error, Result};
use crate::mesh::TriMesh;

type P3 = [f64; 3];

impl DepthCamera {
    /// The world point at depth `z` (along the optical axis) of the pixel centre `(u, v)`.
    #[inline]
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> P3 {
        let c = [(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z];
        let r = &self.rotation;
        std::array::from_fn(|i| self.centre[i] + r[i][0] * c[0] + r[i][1] * c[1] + r[i][2] * c[2])
    }
}

/// The surface of `depth` (`(height, width)` row-major, `NaN` or `≤ 0`: no measurement) seen
/// by `camera`: a vertex per valid pixel that lies on a triangle, in row-major pixel order,
/// and the triangles of each 2 × 2 block whose three depths differ by at most `max_jump`
/// relative to the nearest (`max(z) / min(z) − 1 ≤ max_jump`). The triangles face the camera.
///
/// Returns the mesh and, for each of its vertices, the pixel index `row · width + col`.
///
/// # Errors
/// [`Error::Shape`] when `depth` does not hold `height · width` values;
/// [`Error::InvalidArgument`] for a `max_jump` that is not positive, a camera as in
/// [`DepthCamera::check`], or an image with no triangle (nothing measured, or no two
/// neighbouring pixels within `max_jump`).
pub fn depth_mesh(
    depth: &[f32],
    camera: &DepthCamera,
    max_jump: f64,
) -> Result<(TriMesh, Vec<u32>)> {
    camera.check()?;
    let (w, h) = (camera.width, camera.height);
    if depth.len() != w * h {
        return Err(Error::Shape {
            name: "depth",
            expected: format!("({h}, {w})"),
            got: format!("{} values", depth.len()),
        });
    }
    if !(max_jump > 0.0) {
        return Err(Error::InvalidArgument {
            name: "max_jump",
            expected: "a positive relative depth difference".into(),
            got: format!("{max_jump}"),
        });
    }
    let valid = |i: usize| {
        let z = depth[i];
        z.is_finite() && z > 0.0
    };
    let close = |ids: [usize; 3]| {
        if !ids.iter().all(|&i| valid(i)) {
            return false;
        }
        let z = ids.map(|i| f64::from(depth[i]));
        let (lo, hi) = (z[0].min(z[1]).min(z[2]), z[0].max(z[1]).max(z[2]));
        hi / lo - 1.0 <= max_jump
    };
    let mut tris: Vec<[usize; 3]> = Vec::new();
    for r in 0..h.saturating_sub(1) {
        for c in 0..w.saturating_sub(1) {
            let (a, b) = (r * w + c, r * w + c + 1);
            let (cc, d) = (a + w, b + w);
            // (a, c, b) and (b, c, d) have normals towards the camera (image y is down)
            for t in [[a, cc, b], [b, cc, d]] {
                if close(t) {
                    tris.push(t);
                }
            }
        }
    }
    if tris.is_empty() {
        return Err(Error::InvalidArgument {
            name: "depth",
            expected: "neighbouring valid pixels to triangulate".into(),
            got: format!(
                "{} valid pixels and no triangle within max_jump = {max_jump}",
                (0..w * h).filter(|&i| valid(i)).count()
            ),
        });
    }
    let mut index = vec![u32::MAX; w * h];
    let mut pixels: Vec<u32> = Vec::new();
    let mut vertices: Vec<P3> = Vec::new();
    let faces: Vec<[u32; 3]> = tris
        .iter()
        .map(|t| {
            t.map(|p| {
                if index[p] == u32::MAX {
                    index[p] = vertices.len() as u32;
                    pixels.push(p as u32);
                    let (r, c) = (p / w, p % w);
                    vertices.push(camera.unproject(c as f64, r as f64, f64::from(depth[p])));
                }
                index[p]
            })
        })
        .collect();
    // keep the pixel order row-major (the vertex order of the first use is not)
    let mut order: Vec<usize> = (0..vertices.len()).collect();
    order.sort_unstable_by_key(|&i| pixels[i]);
    let mut new_index = vec![0u32; vertices.len()];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new as u32;
    }
    let vertices: Vec<P3> = order.iter().map(|&i| vertices[i]).collect();
    let pixels: Vec<u32> = order.iter().map(|&i| pixels[i]).collect();
    let faces: Vec<[u32; 3]> = faces
        .iter()
        .map(|f| f.map(|i| new_index[i as usize]))
        .collect();
    Ok((TriMesh::from_vec(vertices, faces)?, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(w: usize, h: usize) -> DepthCamera {
        crate::body::depth_camera::test_camera(w, h, 0.0)
    }

    #[test]
    fn a_plane_gives_two_triangles_per_block_facing_the_camera() {
        let cam = camera(5, 4);
        let depth = vec![2.0f32; 20];
        let (m, px) = depth_mesh(&depth, &cam, 0.01).unwrap();
        assert_eq!(m.vertices().len(), 20);
        assert_eq!(m.faces().len(), 2 * 4 * 3);
        assert_eq!(px, (0..20).collect::<Vec<u32>>());
        for n in m.face_normals() {
            assert!((n[2] + 1.0).abs() < 1e-12, "{n:?}");
        }
        for v in m.vertices() {
            assert!((v[2] - 2.0).abs() < 1e-12);
        }
    }

    #[test]
    fn discontinuities_and_holes_cut_the_surface() {
        let cam = camera(4, 2);
        // a step between columns 1 and 2, and nothing measured at the last pixel
        let depth = vec![1.0f32, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, f32::NAN];
        let (m, px) = depth_mesh(&depth, &cam, 0.05).unwrap();
        assert_eq!(m.faces().len(), 2 + 1);
        assert_eq!(px, vec![0, 1, 2, 3, 4, 5, 6]);
        assert!(depth_mesh(&[f32::NAN; 8], &cam, 0.05).is_err());
        assert!(depth_mesh(&depth, &cam, 0.0).is_err());
        assert!(depth_mesh(&depth[..7], &cam, 0.05).is_err());
    }
}
