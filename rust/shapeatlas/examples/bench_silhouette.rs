//! Timing of the projected silhouette of an 81,920-face icosphere (Rust alone).
//!
//! `cargo run --release --example bench_silhouette`

use shapeatlas::mesh::TriMesh;
use shapeatlas::xray::{silhouette, View};
use std::collections::HashMap;
use std::time::Instant;

fn icosphere(level: usize, r: f64) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut nf = Vec::new();
        for &[a, b, c] in &f {
            let mut m = |x: u32, y: u32| {
                *mid.entry((x.min(y), x.max(y))).or_insert_with(|| {
                    let (p, q) = (v[x as usize], v[y as usize]);
                    v.push([
                        (p[0] + q[0]) / 2.0,
                        (p[1] + q[1]) / 2.0,
                        (p[2] + q[2]) / 2.0,
                    ]);
                    (v.len() - 1) as u32
                })
            };
            let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
            nf.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = nf;
    }
    for p in v.iter_mut() {
        let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        *p = [p[0] * r / n, p[1] * r / n, p[2] * r / n];
    }
    TriMesh::from_vec(v, f).expect("a valid icosphere")
}

fn main() {
    let mesh = icosphere(6, 30.0);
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
