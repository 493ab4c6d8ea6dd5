//! Timing of the RBF kernels in Rust alone (no Python): fit and evaluation of a 3D warp.
//!
//! `cargo run --release --example bench_rbf [n_centres] [n_points] [kernel]`, the kernel a
//! scipy-style name (default `linear`), e.g. `thin_plate_spline`.

use shapeatlas::faer::Mat;
use shapeatlas::random::Rng;
use shapeatlas::rbf::{Kernel, Rbf, RbfOptions};
use std::time::Instant;

fn main() -> shapeatlas::Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let count = |i: usize, default: usize| {
        argv.get(i)
            .and_then(|a| a.parse::<usize>().ok())
            .unwrap_or(default)
    };
    let n = count(0, 2000);
    let m = count(1, 200_000);
    let kernel: Kernel = match argv.get(2) {
        Some(name) => name.parse()?,
        None => Kernel::Linear,
    };
    let mut rng = Rng::new(1);
    let src = Mat::from_fn(n, 3, |_, _| rng.uniform() * 100.0 - 50.0);
    let dst = Mat::from_fn(n, 3, |i, j| {
        src[(i, j)] + 3.0 * (src[(i, (j + 1) % 3)] / 15.0).sin()
    });
    let x = Mat::from_fn(m, 3, |_, _| rng.uniform() * 110.0 - 55.0);
    let opts = RbfOptions {
        kernel,
        ..Default::default()
    };
    let t = Instant::now();
    let f = Rbf::fit(src.as_ref(), dst.as_ref(), &opts)?;
    println!(
        "{kernel}: fit {n} centres: {:.3} s",
        t.elapsed().as_secs_f64()
    );
    for _ in 0..3 {
        let t = Instant::now();
        let y = f.evaluate(x.as_ref())?;
        println!(
            "evaluate {m} points: {:.3} s ({:.2} ns per point-centre pair, checksum {:.6})",
            t.elapsed().as_secs_f64(),
            t.elapsed().as_secs_f64() * 1e9 / (n as f64 * m as f64),
            y[(0, 0)]
        );
    }
    Ok(())
}
