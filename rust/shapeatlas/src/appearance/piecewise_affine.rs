//! Piecewise-affine warps between triangulated 2D point sets.
//!
//! A [`PiecewiseAffine`] is built once for a destination shape — the pixel centres of a
//! `width × height` frame covered by its triangles, each with its triangle and barycentric
//! coordinates — and then samples any image at the positions those pixels take when the
//! triangles are moved onto a source shape (one affine map per triangle). Sampling is
//! bilinear, with the image's border values repeated outside it.
//!
//! Coordinates are `(x, y) = (column, row)`, pixel centres at integers.

use crate::error::{Error, Result};

/// The pixels of a triangulated reference shape and where they lie in their triangles.
#[derive(Debug, Clone)]
pub struct PiecewiseAffine {
    width: usize,
    height: usize,
    n_points: usize,
    triangles: Vec<[u32; 3]>,
    pixels: Vec<u32>,
    triangle_of: Vec<u32>,
    barycentric: Vec<[f64; 3]>,
}

fn check_points(points: &[[f64; 2]], name: &'static str) -> Result<()> {
    if let Some(row) = points
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(Error::NonFinite { name, row });
    }
    Ok(())
}

impl PiecewiseAffine {
    /// The pixel centres of a `width × height` frame inside the triangles of `points`.
    ///
    /// - `points`: `(L, 2)` the reference shape, in the frame's pixel coordinates;
    /// - `triangles`: `(T, 3)` indices into `points`, each of non-zero area;
    /// - a pixel centre on an edge shared by two triangles belongs to the first of them.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for non-finite `points`; [`Error::InvalidArgument`] for an index
    /// out of range, a triangle of zero area, a zero-sized frame or triangles that cover no
    /// pixel centre; [`Error::TooFew`] for fewer than 3 points or no triangle.
    pub fn new(
        points: &[[f64; 2]],
        triangles: &[[u32; 3]],
        width: usize,
        height: usize,
    ) -> Result<Self> {
        check_points(points, "points")?;
        if points.len() < 3 {
            return Err(Error::TooFew {
                name: "points",
                min: 3,
                what: "points",
                got: points.len(),
            });
        }
        if triangles.is_empty() {
            return Err(Error::TooFew {
                name: "triangles",
                min: 1,
                what: "triangles",
                got: 0,
            });
        }
        if width == 0
            || height == 0
            || width
                .checked_mul(height)
                .is_none_or(|n| n > u32::MAX as usize)
        {
            return Err(Error::InvalidArgument {
                name: "shape",
                expected: "a frame of at least one pixel and fewer than 2**32".into(),
                got: format!("({height}, {width})"),
            });
        }
        let n = points.len();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            for d in 0..2 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(f64::MIN_POSITIVE);
        crate::mesh::check_indices(triangles, n, "triangles", "triangle", "point")?;
        for (t, tri) in triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| points[i as usize]);
            let area2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            if !(area2.abs() > 1e-12 * extent * extent) {
                return Err(Error::InvalidArgument {
                    name: "triangles",
                    expected: "triangles of non-zero area".into(),
                    got: format!(
                        "triangle {t} (points {}, {}, {}) of zero area",
                        tri[0], tri[1], tri[2]
                    ),
                });
            }
        }
        let mut taken = vec![false; width * height];
        let (mut pixels, mut triangle_of, mut barycentric) = (Vec::new(), Vec::new(), Vec::new());
        for (t, tri) in triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| points[i as usize]);
            let det = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            let eps = 1e-9;
            let x0 = a[0].min(b[0]).min(c[0]).ceil().max(0.0);
            let x1 = a[0].max(b[0]).max(c[0]).floor().min(width as f64 - 1.0);
            let y0 = a[1].min(b[1]).min(c[1]).ceil().max(0.0);
            let y1 = a[1].max(b[1]).max(c[1]).floor().min(height as f64 - 1.0);
            if x0 > x1 || y0 > y1 {
                continue;
            }
            for y in (y0 as usize)..=(y1 as usize) {
                for x in (x0 as usize)..=(x1 as usize) {
                    let (px, py) = (x as f64, y as f64);
                    let l1 = ((px - a[0]) * (c[1] - a[1]) - (py - a[1]) * (c[0] - a[0])) / det;
                    let l2 = ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])) / det;
                    let l0 = 1.0 - l1 - l2;
                    if l0 < -eps || l1 < -eps || l2 < -eps {
                        continue;
                    }
                    let k = y * width + x;
                    if taken[k] {
                        continue;
                    }
                    taken[k] = true;
                    pixels.push(k as u32);
                    triangle_of.push(t as u32);
                    barycentric.push([l0, l1, l2]);
                }
            }
        }
        if pixels.is_empty() {
            return Err(Error::InvalidArgument {
                name: "points",
                expected: format!(
                    "triangles covering at least one pixel centre of the {height} × {width} frame"
                ),
                got: "none".into(),
            });
        }
        // Row-major order: samples read the destination frame as an image would be read.
        let mut order: Vec<usize> = (0..pixels.len()).collect();
        order.sort_unstable_by_key(|&i| pixels[i]);
        Ok(Self {
            width,
            height,
            n_points: n,
            triangles: triangles.to_vec(),
            pixels: order.iter().map(|&i| pixels[i]).collect(),
            triangle_of: order.iter().map(|&i| triangle_of[i]).collect(),
            barycentric: order.iter().map(|&i| barycentric[i]).collect(),
        })
    }

    /// Number of pixels sampled (the length of a texture vector).
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Always false: a warp covers at least one pixel.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// The frame's `(width, height)`.
    pub fn frame(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Number of points of the shapes (`L`).
    pub fn n_points(&self) -> usize {
        self.n_points
    }

    /// The triangles `(T, 3)`.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The sampled pixels, `row * width + column`, in increasing order.
    pub fn pixels(&self) -> &[u32] {
        &self.pixels
    }

    /// Where each sampled pixel lies in `source` (`(L, 2)`, the triangles moved): `(P, 2)`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `source` does not have `L` points; [`Error::NonFinite`].
    pub fn positions(&self, source: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        self.check_source(source)?;
        let mut out = Vec::with_capacity(self.len());
        self.for_each_position(source, |_, p| out.push(p));
        Ok(out)
    }

    fn check_source(&self, source: &[[f64; 2]]) -> Result<()> {
        if source.len() != self.n_points {
            return Err(Error::Shape {
                name: "points",
                expected: format!("({}, 2)", self.n_points),
                got: format!("({}, 2)", source.len()),
            });
        }
        check_points(source, "points")
    }

    fn for_each_position(&self, source: &[[f64; 2]], mut f: impl FnMut(usize, [f64; 2])) {
        for (i, (&t, w)) in self.triangle_of.iter().zip(&self.barycentric).enumerate() {
            let [a, b, c] = self.triangles[t as usize].map(|k| source[k as usize]);
            f(
                i,
                [
                    w[0] * a[0] + w[1] * b[0] + w[2] * c[0],
                    w[0] * a[1] + w[1] * b[1] + w[2] * c[1],
                ],
            );
        }
    }

    /// The image `(image_height, image_width)`, row-major, sampled at every pixel of the
    /// frame moved onto `source` (`(L, 2)` in the image's pixel coordinates): the
    /// shape-free patch, `(P,)` in the order of [`pixels`](Self::pixels).
    ///
    /// # Errors
    /// [`Error::Shape`] for an image buffer or `source` of the wrong size;
    /// [`Error::NonFinite`] for non-finite `source`.
    pub fn warp<T: Copy + Into<f64>>(
        &self,
        image: &[T],
        image_width: usize,
        image_height: usize,
        source: &[[f64; 2]],
    ) -> Result<Vec<f64>> {
        if image_width == 0 || image_height == 0 || image.len() != image_width * image_height {
            return Err(Error::Shape {
                name: "image",
                expected: format!("({image_height}, {image_width}) with both sizes positive"),
                got: format!("{} values", image.len()),
            });
        }
        self.check_source(source)?;
        let mut out = vec![0.0; self.len()];
        let (w, h) = (image_width, image_height);
        let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
        self.for_each_position(source, |i, [x, y]| {
            let x = x.clamp(0.0, xmax);
            let y = y.clamp(0.0, ymax);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let v = |r: usize, c: usize| -> f64 { image[r * w + c].into() };
            let top = v(y0, x0) + fx * (v(y0, x1) - v(y0, x0));
            let bottom = v(y1, x0) + fx * (v(y1, x1) - v(y1, x0));
            out[i] = top + fy * (bottom - top);
        });
        Ok(out)
    }

    /// The frame `(height, width)`, row-major, with `values` (`(P,)`, one per sampled pixel)
    /// at the sampled pixels and `fill` elsewhere.
    ///
    /// # Errors
    /// [`Error::Shape`] if `values` does not have one value per sampled pixel.
    pub fn paint(&self, values: &[f64], fill: f64) -> Result<Vec<f64>> {
        if values.len() != self.len() {
            return Err(Error::Shape {
                name: "values",
                expected: format!("({},)", self.len()),
                got: format!("({},)", values.len()),
            });
        }
        let mut out = vec![fill; self.width * self.height];
        for (&k, &v) in self.pixels.iter().zip(values) {
            out[k as usize] = v;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> (Vec<[f64; 2]>, Vec<[u32; 3]>) {
        (
            vec![[1.0, 1.0], [9.0, 1.0], [9.0, 7.0], [1.0, 7.0]],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn covers_each_pixel_once() {
        let (p, t) = square();
        let w = PiecewiseAffine::new(&p, &t, 12, 10).unwrap();
        // pixel centres x in 1..=9, y in 1..=7
        assert_eq!(w.len(), 9 * 7);
        let mut px = w.pixels().to_vec();
        px.dedup();
        assert_eq!(px.len(), w.len());
    }

    #[test]
    fn affine_image_is_reproduced() {
        // an image linear in (x, y) warped by an affine map is sampled exactly
        let (p, t) = square();
        let warp = PiecewiseAffine::new(&p, &t, 12, 10).unwrap();
        let (iw, ih) = (40, 30);
        let img: Vec<f64> = (0..ih)
            .flat_map(|r| (0..iw).map(move |c| 2.0 * c as f64 - 0.5 * r as f64 + 3.0))
            .collect();
        let a = |q: [f64; 2]| {
            [
                1.3 * q[0] + 0.2 * q[1] + 5.0,
                -0.1 * q[0] + 1.1 * q[1] + 4.0,
            ]
        };
        let src: Vec<[f64; 2]> = p.iter().map(|&q| a(q)).collect();
        let v = warp.warp(&img, iw, ih, &src).unwrap();
        for (i, &k) in warp.pixels().iter().enumerate() {
            let q = a([(k as usize % 12) as f64, (k as usize / 12) as f64]);
            let want = 2.0 * q[0] - 0.5 * q[1] + 3.0;
            assert!((v[i] - want).abs() < 1e-9, "{} vs {want}", v[i]);
        }
    }

    #[test]
    fn bad_input_is_named() {
        let (p, _) = square();
        let e = PiecewiseAffine::new(&p, &[[0, 1, 1]], 12, 10).unwrap_err();
        assert!(e.to_string().contains("zero area"), "{e}");
        let e = PiecewiseAffine::new(&p, &[[0, 1, 7]], 12, 10).unwrap_err();
        assert!(e.to_string().contains("triangles"), "{e}");
        let (p, t) = square();
        let w = PiecewiseAffine::new(&p, &t, 12, 10).unwrap();
        let e = w.warp(&[0.0f64; 5], 2, 2, &p).unwrap_err();
        assert!(e.to_string().contains("image"), "{e}");
        let e = w.warp(&[0.0f64; 4], 2, 2, &p[..3]).unwrap_err();
        assert!(e.to_string().contains("(4, 2)"), "{e}");
    }
}
