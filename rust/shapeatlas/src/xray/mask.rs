//! Rasterization of every projected triangle of a mesh into a view's pixel grid.

use super::View;
use crate::mesh::parity::Projected;
use crate::mesh::TriMesh;
use rayon::prelude::*;

/// `(height, width)` row-major mask of the pixels whose centres fall inside the projection of
/// some triangle (top-left rule on shared edges). Triangles that cross the source's plane are
/// clipped to the part in front of it (an open scan that reaches behind the source keeps its
/// visible part); wholly hidden ones are skipped.
///
/// # Errors
/// [`crate::Error::TooLarge`] when the image cannot be allocated (checked before any work);
/// [`crate::Error::InvalidArgument`] naming `view` when the whole mesh lies behind the source.
pub fn project_mask(mesh: &TriMesh, view: &View) -> crate::Result<Vec<bool>> {
    let (w, h) = (view.width(), view.height());
    let mut mask = crate::error::try_vec("width", w.saturating_mul(h), false)?;
    view.check_sees("view", mesh.vertices().iter().copied())?;
    let proj: Vec<([f64; 2], f64)> = mesh
        .vertices()
        .par_iter()
        .map(|v| view.project_point(*v))
        .collect();
    let raster = |uv: [[f64; 2]; 3], out: &mut Vec<usize>| {
        let Some(t) = Projected::new(uv.map(|q| [q[0], q[1], 0.0])) else {
            return;
        };
        let j0 = t.lo[0].ceil().max(0.0);
        let j1 = t.hi[0].floor().min((w - 1) as f64);
        let i0 = t.lo[1].ceil().max(0.0);
        let i1 = t.hi[1].floor().min((h - 1) as f64);
        if !(j0 <= j1 && i0 <= i1) {
            return;
        }
        for i in i0 as usize..=i1 as usize {
            for j in j0 as usize..=j1 as usize {
                if t.crossing([j as f64, i as f64]).is_some() {
                    out.push(i * w + j);
                }
            }
        }
    };
    let verts = mesh.vertices();
    let pixels: Vec<usize> = mesh
        .faces()
        .par_iter()
        .with_min_len(256)
        .flat_map_iter(|f| {
            let mut out = Vec::new();
            let p = f.map(|i| proj[i as usize]);
            if p.iter().all(|(_, d)| *d > 0.0) {
                raster(p.map(|(uv, _)| uv), &mut out);
            } else if p.iter().any(|(_, d)| *d > 0.0) {
                // clip against the plane `depth = eps` (depth is linear in world space)
                let x = f.map(|i| verts[i as usize]);
                let eps = 1e-9 * p.iter().map(|(_, d)| *d).fold(0.0, f64::max);
                let mut poly: Vec<[f64; 3]> = Vec::with_capacity(4);
                for k in 0..3 {
                    let (a, b) = (k, (k + 1) % 3);
                    let (da, db) = (p[a].1 - eps, p[b].1 - eps);
                    if da >= 0.0 {
                        poly.push(x[a]);
                    }
                    if (da >= 0.0) != (db >= 0.0) {
                        let t = da / (da - db);
                        poly.push(std::array::from_fn(|c| x[a][c] + t * (x[b][c] - x[a][c])));
                    }
                }
                let uv: Vec<[f64; 2]> = poly.iter().map(|q| view.project_point(*q).0).collect();
                for k in 1..uv.len().saturating_sub(1) {
                    raster([uv[0], uv[k], uv[k + 1]], &mut out);
                }
            }
            out
        })
        .collect();
    for p in pixels {
        mask[p] = true;
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ray_cast::ray_triangle;

    /// A floor that runs from in front of the source to behind it (an open scan around the
    /// camera): its visible part is rasterized, matching the pixels whose rays hit it.
    #[test]
    fn triangles_crossing_the_source_plane_are_clipped() {
        let k = [[60.0, 0.0, 32.0], [0.0, 60.0, 32.0], [0.0, 0.0, 1.0]];
        let r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let view = View::from_intrinsics(k, r, [0.0, 0.0, 0.0], 64, 64).unwrap();
        // the plane y = 20 (below the camera, image rows grow with y), from z = -100 to 300
        let v = vec![
            [-200.0, 20.0, -100.0],
            [200.0, 20.0, -100.0],
            [200.0, 20.0, 300.0],
            [-200.0, 20.0, 300.0],
        ];
        let mesh = TriMesh::from_vec(v.clone(), vec![[0, 1, 2], [0, 2, 3]]).unwrap();
        let mask = project_mask(&mesh, &view).unwrap();
        let s = view.source();
        let mut mismatch = 0;
        let mut hits = 0;
        for i in 0..64 {
            for j in 0..64 {
                let d = view.ray_direction([j as f64, i as f64]);
                let hit = ray_triangle(s, d, v[0], v[1], v[2], f64::INFINITY).is_some()
                    || ray_triangle(s, d, v[0], v[2], v[3], f64::INFINITY).is_some();
                hits += usize::from(hit);
                mismatch += usize::from(hit != mask[i * 64 + j]);
            }
        }
        assert!(hits > 500, "{hits} pixels see the floor");
        assert!(
            mismatch <= 64,
            "{mismatch} pixels differ from the ray casts"
        );
    }
}
