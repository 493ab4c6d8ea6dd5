//! The README's Rust example: a 3D thin-plate-spline warp and a small PCA model.
//!
//! Run with `cargo run --release --example quickstart`.

use shapeatlas::faer::Mat;
use shapeatlas::rbf::{Kernel, Rbf, RbfOptions};
use shapeatlas::{PcaModel, PcaOptions};

fn main() -> shapeatlas::Result<()> {
    // 3D thin-plate spline (kernel |r|, affine part) through 5 landmarks
    let corners = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
    ];
    let src = Mat::from_fn(5, 3, |i, j| corners[i][j]);
    let dst = Mat::from_fn(5, 3, |i, j| src[(i, j)] + 0.1 * (i as f64));
    let options = RbfOptions {
        kernel: Kernel::Linear,
        ..Default::default()
    };
    let warp = Rbf::fit(src.as_ref(), dst.as_ref(), &options)?;
    let moved = warp.evaluate(src.as_ref())?;
    assert!((&moved - &dst).norm_max() < 1e-9);

    // PCA model of 6 shapes of 4 points in 2D (rows are point-interleaved shapes)
    let data = Mat::from_fn(6, 8, |i, j| (j as f64) + ((i * j) as f64 * 0.3).cos());
    let model = PcaModel::fit(data.as_ref(), &PcaOptions::default())?;
    println!(
        "{} modes, variances {:?}",
        model.n_modes(),
        model.variance()
    );
    Ok(())
}
