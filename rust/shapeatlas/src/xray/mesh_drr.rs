//! The DRR of a solid bounded by a closed mesh, without a volume: every pixel's ray's path
//! length inside the surface, times an attenuation, by rasterizing the faces (each face a ray
//! crosses adds its exit distance, or subtracts its entry distance).

use super::View;
use crate::error::{try_vec, Error, Result};
use crate::mesh::parity::Projected;
use crate::mesh::patches::faces_point;
use crate::mesh::TriMesh;
use rayon::prelude::*;

/// Rows of the image per parallel task.
const BAND_ROWS: usize = 16;

/// `(height, width)` row-major line integrals `mu · L` of a uniform solid bounded by `mesh`,
/// where `L` is the length of the ray from the source through the pixel's centre inside the
/// surface (world units, e.g. mm; `mu` per world unit): the DRR of the solid, as
/// [`drr`](super::drr) gives for a volume of constant attenuation `mu` inside the mesh, exact
/// up to rounding for a polyhedron (no voxels).
///
/// Each face is rasterized at the pixel centres its projection covers (the top-left rule of
/// [`project_mask`](super::project_mask), so a ray through a shared edge or vertex crosses one
/// face of each sheet); a face turned away from the source adds the distance from the source
/// to its plane along the ray, a face turned towards it subtracts it ([`faces_point`], the
/// silhouettes' facing test). Outward-oriented components are solids and add; a component
/// oriented inwards inside a solid is a cavity and subtracts. A mesh oriented inwards as a
/// whole (negative volume) gives the same image as its outward copy. The sum per pixel runs
/// over the faces in their order (bands of rows in parallel), so the image does not depend on
/// the number of threads.
///
/// # Errors
/// [`Error::InvalidArgument`] naming `mu` when it is negative or not finite; naming `mesh`
/// when it is not closed and consistently oriented across its edges (the path length inside
/// an open surface is undefined), when a vertex lies at or behind the source's plane, or when
/// a ray's path length comes out negative (components oriented against each other: a
/// "cavity" outside any solid); [`Error::TooLarge`] when the image cannot be allocated.
pub fn mesh_drr(mesh: &TriMesh, view: &View, mu: f64) -> Result<Vec<f64>> {
    if !(mu.is_finite() && mu >= 0.0) {
        return Err(Error::InvalidArgument {
            name: "mu",
            expected: "a finite, non-negative attenuation per world unit".into(),
            got: format!("{mu}"),
        });
    }
    mesh.check_watertight("a DRR (the path length inside the surface)")?;
    let (w, h) = (view.width(), view.height());
    let mut image = try_vec("width", w.saturating_mul(h), 0.0)?;
    let proj: Vec<([f64; 2], f64)> = mesh
        .vertices()
        .par_iter()
        .map(|v| view.project_point(*v))
        .collect();
    if let Some(i) = proj.iter().position(|(_, d)| !(*d > 0.0)) {
        return Err(Error::InvalidArgument {
            name: "mesh",
            expected: "a mesh wholly in front of the view's source".into(),
            got: format!(
                "vertex {i} at depth {:.6} (at or behind the source's plane)",
                proj[i].1
            ),
        });
    }
    let faces = mesh.faces();
    let planes = mesh.face_planes();
    // the faces' projections and row ranges, and per band of rows the faces that reach it
    // per face: its projection, its rows and its columns
    type Raster = (Projected, [usize; 2], [usize; 2]);
    let tris: Vec<Option<Raster>> = faces
        .par_iter()
        .with_min_len(1024)
        .map(|f| {
            let t = Projected::new(f.map(|i| {
                let q = proj[i as usize].0;
                [q[0], q[1], 0.0]
            }))?;
            let i0 = t.lo[1].ceil().max(0.0);
            let i1 = t.hi[1].floor().min((h - 1) as f64);
            let (j0, j1) = (t.lo[0].ceil().max(0.0), t.hi[0].floor().min((w - 1) as f64));
            (i0 <= i1 && j0 <= j1).then_some((
                t,
                [i0 as usize, i1 as usize],
                [j0 as usize, j1 as usize],
            ))
        })
        .collect();
    let n_bands = h.div_ceil(BAND_ROWS);
    let mut band_faces: Vec<Vec<u32>> = vec![Vec::new(); n_bands];
    for (fi, t) in tris.iter().enumerate() {
        if let Some((_, [i0, i1], _)) = t {
            for list in &mut band_faces[i0 / BAND_ROWS..=i1 / BAND_ROWS] {
                list.push(fi as u32);
            }
        }
    }
    let s = view.source();
    image
        .par_chunks_mut(BAND_ROWS * w)
        .zip(band_faces.par_iter())
        .enumerate()
        .for_each(|(b, (rows, list))| {
            let first = b * BAND_ROWS;
            let last = first + rows.len() / w - 1;
            for &fi in list {
                let (t, [i0, i1], [j0, j1]) = tris[fi as usize].expect("listed faces project");
                let [nx, ny, nz, d] = planes[fi as usize];
                // the ray enters the solid through a face turned towards the source
                let sign = if faces_point(nx, ny, nz, d, s) {
                    -1.0
                } else {
                    1.0
                };
                // n · (x − s) on the face's plane
                let num = d - (nx * s[0] + ny * s[1] + nz * s[2]);
                for i in i0.max(first)..=i1.min(last) {
                    let row = &mut rows[(i - first) * w..(i - first + 1) * w];
                    for (j, px) in row.iter_mut().enumerate().take(j1 + 1).skip(j0) {
                        if t.crossing([j as f64, i as f64]).is_some() {
                            let r = view.ray_direction([j as f64, i as f64]);
                            let den = nx * r[0] + ny * r[1] + nz * r[2];
                            if den != 0.0 {
                                *px += sign * (num / den);
                            }
                        }
                    }
                }
            }
        });
    // an inward-oriented mesh sums to −L; rounding can leave a grazing ray slightly below 0,
    // but not by a fraction of the largest path length
    let orient = if mesh.volume() < 0.0 { -1.0 } else { 1.0 };
    let top = image.iter().fold(0.0f64, |m, x| m.max(orient * x));
    if let Some(p) = image
        .iter()
        .position(|x| orient * x < -1e-6 * top.max(1e-12))
    {
        return Err(Error::InvalidArgument {
            name: "mesh",
            expected: "components oriented alike (outwards; inwards only for cavities inside a solid)".into(),
            got: format!(
                "a negative path length {:.4} at pixel ({}, {}): a component oriented against the others",
                orient * image[p],
                p % w,
                p / w
            ),
        });
    }
    image
        .par_iter_mut()
        .with_min_len(4096)
        .for_each(|x| *x = mu * (orient * *x).max(0.0));
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(radius: f64, centre: [f64; 3], level: usize) -> TriMesh {
        let m = TriMesh::icosphere(radius, level);
        let v = m
            .vertices()
            .iter()
            .map(|p| std::array::from_fn(|d| centre[d] + p[d]))
            .collect();
        TriMesh::from_vec(v, m.faces().to_vec()).unwrap()
    }

    fn c_arm(w: usize, h: usize) -> View {
        // source at z = −700 looking along +z, 800 px focal length (0.875 mm pixels at z = 0)
        let f = 800.0;
        let k = [
            [f, 0.0, (w as f64 - 1.0) / 2.0],
            [0.0, f, (h as f64 - 1.0) / 2.0],
            [0.0, 0.0, 1.0],
        ];
        let r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        View::from_intrinsics(k, r, [0.0, 0.0, 700.0], w, h).unwrap()
    }

    /// The chord of a sphere along each ray, `2 √(r² − d²)` for a ray passing `d` from the
    /// centre: within the icosphere's tessellation error, inside the projected disc and zero
    /// far outside it.
    #[test]
    fn a_ball_gives_its_chords() {
        let (r, c) = (20.0, [3.0, -2.0, 10.0]);
        let mesh = ball(r, c, 5);
        let view = c_arm(96, 80);
        let img = mesh_drr(&mesh, &view, 1.0).unwrap();
        let s = view.source();
        let mut worst: f64 = 0.0;
        let mut inside = 0;
        for i in 0..80 {
            for j in 0..96 {
                let d = view.ray_direction([j as f64, i as f64]);
                let sc: [f64; 3] = std::array::from_fn(|k| c[k] - s[k]);
                let along = sc[0] * d[0] + sc[1] * d[1] + sc[2] * d[2];
                let miss2 = sc.iter().map(|x| x * x).sum::<f64>() - along * along;
                let chord = 2.0 * (r * r - miss2).max(0.0).sqrt();
                let got = img[i * 96 + j];
                if miss2.sqrt() < r - 1.0 {
                    inside += 1;
                    worst = worst.max((got - chord).abs() / chord.max(1.0));
                } else if miss2.sqrt() > r + 0.1 {
                    assert_eq!(got, 0.0, "pixel ({j}, {i}) outside the ball");
                }
            }
        }
        assert!(inside > 1000, "{inside} pixels inside the disc");
        // the level-5 icosphere's faces sit within r (1 − cos 1.2°) ≈ 0.005 r of the sphere
        assert!(worst < 0.02, "worst relative chord error {worst}");
        // mu scales, an inward-oriented copy gives the same image
        let twice = mesh_drr(&mesh, &view, 2.0).unwrap();
        assert!(img
            .iter()
            .zip(&twice)
            .all(|(a, b)| (2.0 * a - b).abs() < 1e-12));
        let flipped: Vec<[u32; 3]> = mesh.faces().iter().map(|f| [f[0], f[2], f[1]]).collect();
        let inward = TriMesh::from_vec(mesh.vertices().to_vec(), flipped).unwrap();
        let back = mesh_drr(&inward, &view, 1.0).unwrap();
        assert!(img.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-9));
    }

    /// Two disjoint balls add; a ball inside a ball's cavity (a shell, the inner surface
    /// inward) gives the outer chord minus the inner one.
    #[test]
    fn solids_add_and_cavities_subtract() {
        let view = c_arm(64, 64);
        let a = ball(10.0, [-12.0, 0.0, 0.0], 3);
        let b = ball(8.0, [12.0, 3.0, 5.0], 3);
        let join = |x: &TriMesh, y: &TriMesh, flip_y: bool| {
            let mut v = x.vertices().to_vec();
            let n = v.len() as u32;
            v.extend_from_slice(y.vertices());
            let mut f = x.faces().to_vec();
            f.extend(y.faces().iter().map(|t| {
                if flip_y {
                    [t[0] + n, t[2] + n, t[1] + n]
                } else {
                    t.map(|i| i + n)
                }
            }));
            TriMesh::from_vec(v, f).unwrap()
        };
        let (ia, ib) = (
            mesh_drr(&a, &view, 1.0).unwrap(),
            mesh_drr(&b, &view, 1.0).unwrap(),
        );
        let both = mesh_drr(&join(&a, &b, false), &view, 1.0).unwrap();
        assert!((0..64 * 64).all(|p| (both[p] - ia[p] - ib[p]).abs() < 1e-9));
        let outer = ball(10.0, [0.0, 0.0, 0.0], 3);
        let inner = ball(6.0, [1.0, 0.5, 0.0], 3);
        let shell = mesh_drr(&join(&outer, &inner, true), &view, 1.0).unwrap();
        let (io, ii) = (
            mesh_drr(&outer, &view, 1.0).unwrap(),
            mesh_drr(&inner, &view, 1.0).unwrap(),
        );
        assert!((0..64 * 64).all(|p| (shell[p] - (io[p] - ii[p]).max(0.0)).abs() < 1e-9));
        assert!(ii.iter().filter(|&&x| x > 0.0).count() > 100);
    }

    /// Images whose height is not a whole number of bands: the rows of a taller image with
    /// the same intrinsics, bit for bit.
    #[test]
    fn every_height_gives_the_rows_of_a_taller_image() {
        let mesh = ball(12.0, [0.0, 0.0, 0.0], 3);
        let view = |h: usize| {
            let k = [[800.0, 0.0, 31.5], [0.0, 800.0, 31.5], [0.0, 0.0, 1.0]];
            let r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            View::from_intrinsics(k, r, [0.0, 0.0, 700.0], 64, h).unwrap()
        };
        let full = mesh_drr(&mesh, &view(100), 1.0).unwrap();
        for h in [1, 15, 16, 17, 33, 47, 63] {
            let part = mesh_drr(&mesh, &view(h), 1.0).unwrap();
            assert_eq!(part, full[..64 * h], "height {h}");
        }
        assert!(full[..64 * 47].iter().any(|&x| x > 0.0));
    }

    #[test]
    fn components_oriented_against_each_other_are_refused() {
        let view = c_arm(64, 64);
        let a = ball(10.0, [-12.0, 0.0, 0.0], 3);
        let b = ball(6.0, [12.0, 0.0, 0.0], 3);
        let mut v = a.vertices().to_vec();
        let n = v.len() as u32;
        v.extend_from_slice(b.vertices());
        let mut f = a.faces().to_vec();
        f.extend(b.faces().iter().map(|t| [t[0] + n, t[2] + n, t[1] + n]));
        let mixed = TriMesh::from_vec(v, f).unwrap();
        let e = mesh_drr(&mixed, &view, 1.0).unwrap_err().to_string();
        assert!(
            e.contains("mesh") && e.contains("negative path length"),
            "{e}"
        );
    }

    #[test]
    fn open_meshes_bad_mu_and_vertices_behind_the_source_are_refused() {
        let view = c_arm(32, 32);
        let mesh = ball(10.0, [0.0, 0.0, 0.0], 2);
        let mut f = mesh.faces().to_vec();
        f.pop();
        let open = TriMesh::from_vec(mesh.vertices().to_vec(), f).unwrap();
        let e = mesh_drr(&open, &view, 1.0).unwrap_err().to_string();
        assert!(e.contains("mesh") && e.contains("boundary"), "{e}");
        for mu in [f64::NAN, f64::INFINITY, -1.0] {
            let e = mesh_drr(&mesh, &view, mu).unwrap_err().to_string();
            assert!(e.contains("mu"), "{e}");
        }
        let behind = ball(10.0, [0.0, 0.0, -700.0], 2);
        let e = mesh_drr(&behind, &view, 1.0).unwrap_err().to_string();
        assert!(e.contains("behind the source"), "{e}");
    }
}
