//! Rasterization of every projected triangle of a mesh into a view's pixel grid.

use super::View;
use crate::mesh::parity::Projected;
use crate::mesh::TriMesh;
use rayon::prelude::*;

/// `(height, width)` row-major mask of the pixels whose centres fall inside the projection of
/// some triangle (top-left rule on shared edges). Triangles with a vertex behind the source
/// are skipped.
///
/// # Errors
/// [`crate::Error::TooLarge`] when the image cannot be allocated;
/// [`crate::Error::InvalidArgument`] naming `view` when the whole mesh lies behind the source.
pub fn project_mask(mesh: &TriMesh, view: &View) -> crate::Result<Vec<bool>> {
    view.check_sees("view", mesh.vertices().iter().copied())?;
    let (w, h) = (view.width(), view.height());
    let proj: Vec<([f64; 2], f64)> = mesh
        .vertices()
        .par_iter()
        .map(|v| view.project_point(*v))
        .collect();
    let pixels: Vec<usize> = mesh
        .faces()
        .par_iter()
        .with_min_len(256)
        .flat_map_iter(|f| {
            let mut out = Vec::new();
            let p = f.map(|i| proj[i as usize]);
            if p.iter().any(|(_, d)| *d <= 0.0) {
                return out;
            }
            let Some(t) = Projected::new(p.map(|(uv, _)| [uv[0], uv[1], 0.0])) else {
                return out;
            };
            let j0 = t.lo[0].ceil().max(0.0);
            let j1 = t.hi[0].floor().min((w - 1) as f64);
            let i0 = t.lo[1].ceil().max(0.0);
            let i1 = t.hi[1].floor().min((h - 1) as f64);
            if j0 > j1 || i0 > i1 {
                return out;
            }
            for i in i0 as usize..=i1 as usize {
                for j in j0 as usize..=j1 as usize {
                    if t.crossing([j as f64, i as f64]).is_some() {
                        out.push(i * w + j);
                    }
                }
            }
            out
        })
        .collect();
    let mut mask = crate::error::try_vec("width", w * h, false)?;
    for p in pixels {
        mask[p] = true;
    }
    Ok(mask)
}
