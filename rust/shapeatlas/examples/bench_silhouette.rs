//! Timing of the projected silhouette of an 81,920-face icosphere (Rust alone).
//!
//! `cargo run --release --example bench_silhouette`

use shapeatlas::mesh::TriMesh;
use shapeatlas::xray::{silhouette, View};
use std::time::Instant;

fn main() {
    let mesh = TriMesh::icosphere(30.0, 6);
    let k = [[2000.0, 0.0, 255.5], [0.0, 2000.0, 255.5], [0.0, 0.0, 1.0]];
    let r = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    let view = View::from_intrinsics(k, r, [0.0, 0.0, 600.0], 512, 512).expect("a valid view");
    println!("{} faces", mesh.faces().len());
    for outer in [false, true] {
        let mut best = f64::MAX;
        let mut n = 0;
        for _ in 0..20 {
            let t = Instant::now();
            let c = silhouette(&mesh, &view, outer).expect("the view sees the mesh");
            best = best.min(t.elapsed().as_secs_f64());
            n = c.iter().map(|c| c.points.len()).sum();
        }
        println!(
            "silhouette (outer_only={outer}): {:.3} ms, {n} points",
            best * 1e3
        );
    }
}
