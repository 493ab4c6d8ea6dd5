//! Timing of the PCA shape model in Rust alone: 200 shapes × 30,000 vertices.
//!
//! `cargo run --release --example bench_pca [n_shapes] [n_vertices]`

use shapeatlas::faer::Mat;
use shapeatlas::random::Rng;
use shapeatlas::{PcaModel, PcaOptions};
use std::time::Instant;

fn main() -> shapeatlas::Result<()> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(200);
    let v = args.get(1).copied().unwrap_or(30_000);
    let mut rng = Rng::new(3);
    let modes: Vec<Vec<f64>> = (0..12)
        .map(|_| (0..3 * v).map(|_| rng.normal()).collect())
        .collect();
    // row-major (n, 3v), as numpy hands it over
    let mut buf = vec![0.0; n * 3 * v];
    for i in 0..n {
        let c: Vec<f64> = (0..12)
            .map(|k| rng.normal() * 10.0 / (1.0 + k as f64))
            .collect();
        for j in 0..3 * v {
            let mut s = (j as f64 * 0.01).sin() * 40.0 + 0.05 * rng.normal();
            for k in 0..12 {
                s += c[k] * modes[k][j];
            }
            buf[i * 3 * v + j] = s;
        }
    }
    let data = shapeatlas::faer::MatRef::from_row_major_slice(&buf, n, 3 * v);
    for _ in 0..3 {
        let t = Instant::now();
        let m = PcaModel::fit(data, &PcaOptions::default())?;
        println!(
            "fit {n} x {}: {:.3} s, {} modes",
            3 * v,
            t.elapsed().as_secs_f64(),
            m.n_modes()
        );
    }
    let _ = Mat::<f64>::zeros(1, 1);
    Ok(())
}
