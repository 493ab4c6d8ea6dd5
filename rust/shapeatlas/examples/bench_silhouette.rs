//! Timing of the projected silhouette of an 81,920-face icosphere, and of the same sphere
//! with 0.3 mm of vertex noise (thousands of contour fragments), Rust alone.
//!
//! `cargo run --release --example bench_silhouette`

use shapeatlas::mesh::TriMesh;
use shapeatlas::random::Rng;
use shapeatlas::xray::{silhouette, silhouette_packed, View};
use std::time::Instant;

fn best_of<T>(n: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::MAX;
    let mut out = f();
    for _ in 0..n {
        let t = Instant::now();
        out = f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, out)
}

fn main() {
    let mesh = TriMesh::icosphere(30.0, 6);
    let k = [[2000.0, 0.0, 255.5], [0.0, 2000.0, 255.5], [0.0, 0.0, 1.0]];
    let r = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    let view = View::from_intrinsics(k, r, [0.0, 0.0, 600.0], 512, 512).expect("a valid view");
    println!("{} faces", mesh.faces().len());
    for outer in [false, true] {
        let (t, c) = best_of(20, || silhouette(&mesh, &view, outer).expect("seen"));
        let n: usize = c.iter().map(|c| c.points.len()).sum();
        println!(
            "silhouette (outer_only={outer}): {:.3} ms, {n} points",
            t * 1e3
        );
    }
    let mut rng = Rng::new(0);
    let noisy: Vec<[f64; 3]> = mesh
        .vertices()
        .iter()
        .map(|v| std::array::from_fn(|i| v[i] + 0.3 * rng.normal()))
        .collect();
    let noisy = TriMesh::from_vec(noisy, mesh.faces().to_vec()).expect("a valid mesh");
    let (t, p) = best_of(20, || {
        silhouette_packed(&noisy, &view, false).expect("seen")
    });
    println!(
        "packed silhouette, noisy sphere: {:.3} ms, {} contours, {} points",
        t * 1e3,
        p.len(),
        p.points.len()
    );
}
