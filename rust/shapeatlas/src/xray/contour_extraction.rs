//! Contour extraction from an X-ray image guided by a projected template (Dong et al. §V.B):
//! nodes sampled along the model's projected outer silhouette, candidate positions along each
//! node's normal, unary potentials from the image gradient (its magnitude across the contour
//! and the agreement of its direction with the template's normal), pairwise potentials
//! between neighbouring nodes (consistency of their distance and direction with the
//! template's), and max-product (min-sum) loopy belief propagation on each contour loop.

use super::Contour;
use crate::error::{checked_count, try_vec, Error, Result};

/// Which side of a bone's edge is brighter in the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarity {
    /// The bone is brighter than its surroundings (a DRR of line integrals, a radiograph as
    /// usually displayed).
    BrightInside,
    /// The bone is darker (raw transmitted intensity `I₀ e^{−∫μ}`).
    DarkInside,
    /// Either: only the gradient's magnitude across the contour counts.
    Any,
}

/// Options of [`extract_contour`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExtractOptions {
    /// Nodes sampled along the template contours (all loops together, by arc length).
    pub n_nodes: usize,
    /// Candidates lie within `± search` pixels of the template along its normal.
    pub search: f64,
    /// Spacing of the candidates along the normal (pixels).
    pub step: f64,
    /// Weight of the pairwise (shape-consistency) potentials next to the unary ones.
    pub smoothness: f64,
    /// Which side of the edge is brighter.
    pub polarity: Polarity,
    /// Belief-propagation sweeps (each a forward and a backward pass around every loop).
    pub sweeps: usize,
    /// The template is an outer contour: an edge counts in proportion to how much the image
    /// just outside it looks like background (so the edges of inner structures, with bone on
    /// both sides, do not attract the outer contour).
    pub outer: bool,
}

impl Default for ExtractOptions {
    fn default() -> Self {
        Self {
            n_nodes: 200,
            search: 15.0,
            step: 1.0,
            smoothness: 0.3,
            polarity: Polarity::BrightInside,
            sweeps: 4,
            outer: true,
        }
    }
}

impl ExtractOptions {
    /// The options' domains.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the first option out of its domain.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &'static str, expected: &str, got: String| {
            Err(Error::InvalidArgument {
                name,
                expected: expected.into(),
                got,
            })
        };
        if !(3..=1_000_000).contains(&self.n_nodes) {
            return bad(
                "n_nodes",
                "an integer in [3, 1000000]",
                self.n_nodes.to_string(),
            );
        }
        if !(self.step > 0.0 && self.step.is_finite()) {
            return bad(
                "step",
                "a positive finite spacing (pixels)",
                self.step.to_string(),
            );
        }
        if !(self.search >= 0.0 && self.search.is_finite()) {
            return bad(
                "search",
                "a finite search length ≥ 0 (pixels)",
                self.search.to_string(),
            );
        }
        if self.search / self.step > 500.0 {
            return bad(
                "search",
                "at most 500 candidates on each side (search / step ≤ 500)",
                format!("{} / {}", self.search, self.step),
            );
        }
        if !(self.smoothness >= 0.0 && self.smoothness.is_finite()) {
            return bad(
                "smoothness",
                "a finite weight ≥ 0",
                self.smoothness.to_string(),
            );
        }
        if self.sweeps == 0 {
            return bad("sweeps", "a positive integer", "0".into());
        }
        Ok(())
    }

    fn offsets(&self) -> Vec<f64> {
        let n = (self.search / self.step + 1e-9).floor() as i64;
        (-n..=n).map(|i| i as f64 * self.step).collect()
    }
}

/// The gradient of a smoothed image, sampled bilinearly.
#[derive(Debug, Clone)]
pub struct ImageGradient {
    width: usize,
    height: usize,
    /// `(∂I/∂u, ∂I/∂v)` per pixel, row-major
    g: Vec<[f64; 2]>,
    /// the smoothed image, row-major
    smooth: Vec<f64>,
    /// background and foreground levels of the smoothed image (its 5th and 99.5th
    /// percentiles)
    levels: [f64; 2],
    /// the smoothing width (pixels)
    sigma: f64,
}

impl ImageGradient {
    /// The gradient of `image` (`(height, width)` row-major) after Gaussian smoothing with
    /// standard deviation `sigma` pixels (0: none), by central differences.
    ///
    /// # Errors
    /// [`Error::Shape`] if `image` does not have `width · height` values;
    /// [`Error::NonFinite`] for NaN or infinite pixels (the row is the image row);
    /// [`Error::InvalidArgument`] for a negative or non-finite `sigma`.
    pub fn new(image: &[f64], width: usize, height: usize, sigma: f64) -> Result<Self> {
        let n = checked_count("image", width, height)?;
        if image.len() != n || width == 0 || height == 0 {
            return Err(Error::Shape {
                name: "image",
                expected: format!("({height}, {width})"),
                got: format!("{} values", image.len()),
            });
        }
        if let Some(i) = image.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                name: "image",
                row: i / width,
            });
        }
        if !(sigma >= 0.0 && sigma.is_finite()) {
            return Err(Error::InvalidArgument {
                name: "sigma",
                expected: "a finite smoothing width ≥ 0 (pixels)".into(),
                got: sigma.to_string(),
            });
        }
        let smooth = if sigma > 0.0 {
            gaussian_blur(image, width, height, sigma)?
        } else {
            image.to_vec()
        };
        let mut g = try_vec("image", n, [0.0; 2])?;
        let at = |i: usize, j: usize| smooth[i * width + j];
        for i in 0..height {
            for j in 0..width {
                let (j0, j1) = (j.saturating_sub(1), (j + 1).min(width - 1));
                let (i0, i1) = (i.saturating_sub(1), (i + 1).min(height - 1));
                let gu = if j1 > j0 {
                    (at(i, j1) - at(i, j0)) / (j1 - j0) as f64
                } else {
                    0.0
                };
                let gv = if i1 > i0 {
                    (at(i1, j) - at(i0, j)) / (i1 - i0) as f64
                } else {
                    0.0
                };
                g[i * width + j] = [gu, gv];
            }
        }
        let mut sorted = smooth.clone();
        sorted.sort_unstable_by(f64::total_cmp);
        let q = |f: f64| sorted[((n - 1) as f64 * f).round() as usize];
        let levels = [q(0.05), q(0.995)];
        Ok(Self {
            width,
            height,
            g,
            smooth,
            levels,
            sigma,
        })
    }

    /// Image width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height.
    pub fn height(&self) -> usize {
        self.height
    }

    /// How much the smoothed image at `(u, v)` looks like bone, in `[0, 1]`: its value between
    /// the background level (5th percentile, 0) and the foreground level (99.5th, 1);
    /// `None` outside the image.
    pub fn foreground(&self, uv: [f64; 2], polarity: Polarity) -> Option<f64> {
        let v = self.interpolate(uv, |i| self.smooth[i])?;
        let [bg, fg] = self.levels;
        if !(fg > bg) {
            return Some(0.0);
        }
        let f = ((v - bg) / (fg - bg)).clamp(0.0, 1.0);
        Some(match polarity {
            Polarity::DarkInside => 1.0 - f,
            _ => f,
        })
    }

    fn interpolate(&self, uv: [f64; 2], at: impl Fn(usize) -> f64) -> Option<f64> {
        let (u, v) = (uv[0], uv[1]);
        if !(u >= 0.0 && v >= 0.0 && u <= (self.width - 1) as f64 && v <= (self.height - 1) as f64)
        {
            return None;
        }
        let (j, i) = (
            (u.floor() as usize).min(self.width.saturating_sub(2)),
            (v.floor() as usize).min(self.height.saturating_sub(2)),
        );
        let (fu, fv) = (u - j as f64, v - i as f64);
        let w = self.width;
        let get = |ii: usize, jj: usize| at(ii.min(self.height - 1) * w + jj.min(w - 1));
        let (a, b, c, d) = (get(i, j), get(i, j + 1), get(i + 1, j), get(i + 1, j + 1));
        Some((1.0 - fv) * ((1.0 - fu) * a + fu * b) + fv * ((1.0 - fu) * c + fu * d))
    }

    /// The gradient at pixel `(u, v)` (bilinear), `None` outside the image.
    pub fn sample(&self, uv: [f64; 2]) -> Option<[f64; 2]> {
        Some([
            self.interpolate(uv, |i| self.g[i][0])?,
            self.interpolate(uv, |i| self.g[i][1])?,
        ])
    }
}

impl ImageGradient {
    /// The image's edge pixels for an outer contour: local maxima of the gradient magnitude
    /// along the gradient direction (non-maximum suppression), of the given polarity, weighted
    /// by how much the image just outside looks like background, and kept above `threshold`
    /// times the 99th percentile of those weights or above 4 times their median (the noise's
    /// maxima), whichever is lower: pixel centres `(u, v)` with the unit
    /// direction pointing out of the bone (for `Polarity::Any`, along the gradient).
    pub fn outer_edges(&self, polarity: Polarity, threshold: f64) -> Vec<([f64; 2], [f64; 2])> {
        let (w, h) = (self.width, self.height);
        let out_d = (2.0 * self.sigma).max(2.0);
        let mag = |uv: [f64; 2]| self.interpolate(uv, |i| self.g[i][0].hypot(self.g[i][1]));
        let mut cand: Vec<([f64; 2], [f64; 2], f64)> = Vec::new();
        for i in 1..h.saturating_sub(1) {
            for j in 1..w.saturating_sub(1) {
                let g = self.g[i * w + j];
                let m = g[0].hypot(g[1]);
                if !(m > 0.0) {
                    continue;
                }
                let d = [g[0] / m, g[1] / m];
                let uv = [j as f64, i as f64];
                let ahead = mag([uv[0] + d[0], uv[1] + d[1]]).unwrap_or(0.0);
                let behind = mag([uv[0] - d[0], uv[1] - d[1]]).unwrap_or(0.0);
                if m < ahead || m < behind {
                    continue;
                }
                // the outward direction: against the gradient for a bright bone
                let out = match polarity {
                    Polarity::DarkInside => d,
                    _ => [-d[0], -d[1]],
                };
                let fg = self
                    .foreground([uv[0] + out_d * out[0], uv[1] + out_d * out[1]], polarity)
                    .unwrap_or(0.0);
                let wgt = if polarity == Polarity::Any {
                    m
                } else {
                    m * (1.0 - fg)
                };
                if wgt > 0.0 {
                    cand.push((uv, out, wgt));
                }
            }
        }
        if cand.is_empty() {
            return Vec::new();
        }
        let mut ws: Vec<f64> = cand.iter().map(|c| c.2).collect();
        let k = ((ws.len() - 1) as f64 * 0.99).round() as usize;
        let q99 = *ws.select_nth_unstable_by(k, f64::total_cmp).1;
        let k = (ws.len() - 1) / 2;
        let median = *ws.select_nth_unstable_by(k, f64::total_cmp).1;
        // relative to the strongest edges, or well above the noise's local maxima (a much
        // stronger edge elsewhere, such as the border of the patient, must not hide the
        // bone's)
        let cut = (threshold * q99).min(NOISE_FACTOR * median);
        cand.into_iter()
            .filter(|c| c.2 >= cut)
            .map(|c| (c.0, c.1))
            .collect()
    }
}

/// An edge pixel is kept when its weight exceeds this many times the median weight of all the
/// local maxima (most of which are noise), whatever the strongest edges.
const NOISE_FACTOR: f64 = 4.0;

/// Separable Gaussian blur (kernel truncated at 3σ, edges clamped).
fn gaussian_blur(image: &[f64], w: usize, h: usize, sigma: f64) -> Result<Vec<f64>> {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let ks: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|v| v / ks).collect();
    let mut tmp = try_vec("image", w * h, 0.0)?;
    for i in 0..h {
        for j in 0..w {
            let mut s = 0.0;
            for (o, kv) in k.iter().enumerate() {
                let jj = (j as i64 + o as i64 - r).clamp(0, w as i64 - 1) as usize;
                s += kv * image[i * w + jj];
            }
            tmp[i * w + j] = s;
        }
    }
    let mut out = try_vec("image", w * h, 0.0)?;
    for i in 0..h {
        for j in 0..w {
            let mut s = 0.0;
            for (o, kv) in k.iter().enumerate() {
                let ii = (i as i64 + o as i64 - r).clamp(0, h as i64 - 1) as usize;
                s += kv * tmp[ii * w + j];
            }
            out[i * w + j] = s;
        }
    }
    Ok(out)
}

/// The contour extracted along a template.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExtractedContour {
    /// Extracted pixel `(u, v)` of each node, `(M, 2)`.
    pub points: Vec<[f64; 2]>,
    /// The template node it was searched from (a projected mesh vertex), `(M, 2)`.
    pub template: Vec<[f64; 2]>,
    /// The template's unit normal at the node, pointing away from the bone, `(M, 2)`.
    pub normals: Vec<[f64; 2]>,
    /// Signed offset of the extracted point along the normal (pixels), `(M,)`.
    pub offsets: Vec<f64>,
    /// Mesh vertex of the node's template point (the 2D–3D link), `(M,)`.
    pub vertices: Vec<u32>,
    /// Which template contour the node belongs to, `(M,)`.
    pub contour: Vec<u32>,
    /// Edge strength at the extracted point relative to the image's typical contour edge
    /// (the 75th percentile of the nodes' strongest candidates), saturating at 1; 0: no edge of
    /// the expected polarity there, `(M,)`.
    pub confidence: Vec<f64>,
}

impl ExtractedContour {
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no node was extracted.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// One template loop's nodes.
struct Nodes {
    centre: Vec<[f64; 2]>,
    normal: Vec<[f64; 2]>,
    vertex: Vec<u32>,
    /// the template point of each node
    index: Vec<usize>,
    closed: bool,
}

/// Twice the signed area of a closed polyline.
fn signed_area2(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

/// Whether `q` is inside the closed polygon `p` (even–odd rule).
fn inside(p: &[[f64; 2]], q: [f64; 2]) -> bool {
    let n = p.len();
    let mut c = false;
    for i in 0..n {
        let (a, b) = (p[i], p[(i + 1) % n]);
        if (a[1] > q[1]) != (b[1] > q[1]) {
            let x = a[0] + (q[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if q[0] < x {
                c = !c;
            }
        }
    }
    c
}

/// Samples `count` nodes along a template (at polyline vertices nearest to equal arc-length
/// steps), with unit normals; `outward` orients closed loops away from the bone.
fn sample_nodes(c: &Contour, count: usize, outward: f64) -> Nodes {
    let p = &c.points;
    let m = p.len();
    let seg = |i: usize| {
        let (a, b) = (p[i], p[(i + 1) % m]);
        ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
    };
    let nseg = if c.closed { m } else { m - 1 };
    let mut cum = vec![0.0; m + 1];
    for i in 0..nseg {
        cum[i + 1] = cum[i] + seg(i);
    }
    let total = cum[nseg];
    let mut idx: Vec<usize> = Vec::with_capacity(count);
    let mut j = 0;
    for s in 0..count {
        let a = if c.closed {
            total * s as f64 / count as f64
        } else {
            total * s as f64 / (count - 1).max(1) as f64
        };
        while j + 1 < nseg && cum[j + 1] < a {
            j += 1;
        }
        let k = if a - cum[j] <= cum[j + 1] - a {
            j
        } else {
            (j + 1) % m
        };
        if idx.last() != Some(&k) && (idx.is_empty() || !c.closed || idx[0] != k) {
            idx.push(k);
        }
    }
    // tangents from the neighbouring nodes (central differences along the loop)
    let n = idx.len();
    let mut normal = Vec::with_capacity(n);
    for t in 0..n {
        let (prev, next) = if c.closed {
            (idx[(t + n - 1) % n], idx[(t + 1) % n])
        } else {
            (idx[t.saturating_sub(1)], idx[(t + 1).min(n - 1)])
        };
        let (a, b) = (p[prev], p[next]);
        let d = [b[0] - a[0], b[1] - a[1]];
        let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
        normal.push(if l > 0.0 {
            [outward * d[1] / l, -outward * d[0] / l]
        } else {
            [0.0, 0.0]
        });
    }
    Nodes {
        centre: idx.iter().map(|&k| p[k]).collect(),
        normal,
        vertex: idx.iter().map(|&k| c.vertices[k]).collect(),
        index: idx,
        closed: c.closed,
    }
}

/// Extracts the image contour along the `templates` (the model's projected silhouette,
/// `outer_only`): one extracted point per node with its confidence and 2D–3D link.
///
/// Closed loops are oriented so that the normals point away from the bone (loops nested an
/// odd number of times in others are holes); open templates have no known inside, so their
/// edges count with either polarity. Templates shorter than 3 pixels are skipped.
///
/// # Errors
/// [`Error::InvalidArgument`] for options out of their domain; [`Error::TooLarge`] when the
/// potentials cannot be allocated.
pub fn extract_contour(
    gradient: &ImageGradient,
    templates: &[Contour],
    options: &ExtractOptions,
) -> Result<ExtractedContour> {
    extract(gradient, templates, None, options)
}

/// [`extract_contour`] with the outward direction known at every template point
/// (`outward[i][k]`, a 2D direction pointing away from the bone at point `k` of template `i`,
/// e.g. the projected surface normal of a silhouette vertex): each node's normal is oriented
/// by it, which holds where the template loop crosses itself (an outer contour bridging
/// crossing curves) and for open templates.
///
/// # Errors
/// As [`extract_contour`]; [`Error::Shape`] naming `outward` when it does not hold one
/// direction per template point.
pub fn extract_contour_oriented(
    gradient: &ImageGradient,
    templates: &[Contour],
    outward: &[Vec<[f64; 2]>],
    options: &ExtractOptions,
) -> Result<ExtractedContour> {
    if outward.len() != templates.len()
        || outward
            .iter()
            .zip(templates)
            .any(|(o, c)| o.len() != c.points.len())
    {
        return Err(Error::Shape {
            name: "outward",
            expected: "one direction per template point".into(),
            got: format!("{} lists for {} templates", outward.len(), templates.len()),
        });
    }
    extract(gradient, templates, Some(outward), options)
}

fn extract(
    gradient: &ImageGradient,
    templates: &[Contour],
    outward_hint: Option<&[Vec<[f64; 2]>]>,
    options: &ExtractOptions,
) -> Result<ExtractedContour> {
    options.check()?;
    let length = |c: &Contour| -> f64 {
        let m = c.points.len();
        let nseg = if c.closed { m } else { m.saturating_sub(1) };
        (0..nseg)
            .map(|i| {
                let (a, b) = (c.points[i], c.points[(i + 1) % m]);
                ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
            })
            .sum()
    };
    let lengths: Vec<f64> = templates.iter().map(length).collect();
    let total: f64 = lengths.iter().filter(|&&l| l >= 3.0).sum();
    let mut out = ExtractedContour::default();
    if total <= 0.0 {
        return Ok(out);
    }
    let offsets = options.offsets();
    let kc = offsets.len();
    // where "just outside" an edge is sampled: beyond the smoothing's reach
    let out_d = (2.0 * gradient.sigma).max(2.0);
    // the nodes and edge strengths of every loop first: the strengths are normalized over
    // the whole image
    let mut loops: Vec<(usize, Nodes, Vec<f64>)> = Vec::new();
    for (ci, c) in templates.iter().enumerate() {
        if lengths[ci] < 3.0 || c.points.len() < 2 {
            continue;
        }
        let count = ((options.n_nodes as f64 * lengths[ci] / total).round() as usize)
            .clamp(3, options.n_nodes)
            .min(if c.closed {
                c.points.len()
            } else {
                c.points.len().max(2)
            });
        let (outward, polarity) = if c.closed && c.points.len() >= 3 {
            let area = signed_area2(&c.points);
            let depth = templates
                .iter()
                .enumerate()
                .filter(|(k, o)| {
                    *k != ci && o.closed && o.points.len() >= 3 && inside(&o.points, c.points[0])
                })
                .count();
            let s = if area >= 0.0 { 1.0 } else { -1.0 };
            (if depth % 2 == 1 { -s } else { s }, options.polarity)
        } else {
            (1.0, Polarity::Any)
        };
        let mut nodes = sample_nodes(c, count, outward);
        let polarity = match outward_hint {
            Some(h) => {
                // each node oriented by the known outward direction at its template point
                for (n, &k) in nodes.normal.iter_mut().zip(&nodes.index) {
                    let d = h[ci][k];
                    if n[0] * d[0] + n[1] * d[1] < 0.0 {
                        *n = [-n[0], -n[1]];
                    }
                }
                options.polarity
            }
            None => polarity,
        };
        let m = nodes.centre.len();
        if m < 2 {
            continue;
        }
        let mut strength = try_vec("n_nodes", checked_count("n_nodes", m, kc)?, 0.0)?;
        for i in 0..m {
            let (c0, n) = (nodes.centre[i], nodes.normal[i]);
            for (a, &off) in offsets.iter().enumerate() {
                let q = [c0[0] + off * n[0], c0[1] + off * n[1]];
                let mut e = gradient.sample(q).map_or(0.0, |g| {
                    let along = g[0] * n[0] + g[1] * n[1];
                    match polarity {
                        Polarity::BrightInside => (-along).max(0.0),
                        Polarity::DarkInside => along.max(0.0),
                        Polarity::Any => along.abs(),
                    }
                });
                if options.outer && polarity != Polarity::Any && e > 0.0 {
                    let o = [q[0] + out_d * n[0], q[1] + out_d * n[1]];
                    e *= 1.0 - gradient.foreground(o, polarity).unwrap_or(0.0);
                }
                strength[i * kc + a] = e;
            }
        }
        loops.push((ci, nodes, strength));
    }
    // the edge scale: the 75th percentile of the nodes' strongest candidates, so that the
    // faint outline of a thin part counts next to a strong edge elsewhere (relative strengths
    // saturate at 1)
    let mut best: Vec<f64> = loops
        .iter()
        .flat_map(|(_, _, st)| st.chunks(kc).map(|c| c.iter().copied().fold(0.0, f64::max)))
        .collect();
    let scale = if best.is_empty() {
        0.0
    } else {
        let k = ((best.len() - 1) as f64 * EDGE_SCALE_QUANTILE).round() as usize;
        *best.select_nth_unstable_by(k, f64::total_cmp).1
    };
    for (ci, nodes, strength) in loops {
        let m = nodes.centre.len();
        let rel: Vec<f64> = if scale > 0.0 {
            strength.iter().map(|e| (e / scale).min(1.0)).collect()
        } else {
            vec![0.0; strength.len()]
        };
        // unary: 1 − relative edge strength
        let unary: Vec<f64> = rel.iter().map(|r| 1.0 - r).collect();
        let choice = min_sum(&nodes, &offsets, &unary, options)?;
        for i in 0..m {
            let (c0, n, a) = (nodes.centre[i], nodes.normal[i], choice[i]);
            // sub-candidate position: the vertex of the parabola through the edge strengths
            // at the chosen candidate and its two neighbours (when it is a local maximum)
            let mut off = offsets[a];
            if a > 0 && a + 1 < kc {
                let (l, c, r) = (
                    strength[i * kc + a - 1],
                    strength[i * kc + a],
                    strength[i * kc + a + 1],
                );
                let den = l - 2.0 * c + r;
                if c >= l && c >= r && den < 0.0 {
                    off += (0.5 * (l - r) / den).clamp(-0.5, 0.5) * options.step;
                }
            }
            out.points.push([c0[0] + off * n[0], c0[1] + off * n[1]]);
            out.template.push(c0);
            out.normals.push(n);
            out.offsets.push(off);
            out.vertices.push(nodes.vertex[i]);
            out.contour.push(ci as u32);
            out.confidence.push(rel[i * kc + a]);
        }
    }
    Ok(out)
}

/// Quantile of the nodes' strongest candidate edges that sets the scale of the unary
/// potentials.
const EDGE_SCALE_QUANTILE: f64 = 0.75;

/// Min-sum belief propagation on one loop (or chain) of nodes: the candidate index of each.
fn min_sum(
    nodes: &Nodes,
    offsets: &[f64],
    unary: &[f64],
    options: &ExtractOptions,
) -> Result<Vec<usize>> {
    let m = nodes.centre.len();
    let k = offsets.len();
    let edges = if nodes.closed { m } else { m - 1 };
    // pairwise potentials of edge i (node i → node i+1), (k, k) row-major
    let mut pair = try_vec("n_nodes", checked_count("n_nodes", edges, k * k)?, 0.0)?;
    for e in 0..edges {
        let (i, j) = (e, (e + 1) % m);
        let (ci, cj, ni, nj) = (
            nodes.centre[i],
            nodes.centre[j],
            nodes.normal[i],
            nodes.normal[j],
        );
        let d0 = [cj[0] - ci[0], cj[1] - ci[1]];
        let l0 = (d0[0] * d0[0] + d0[1] * d0[1]).sqrt().max(options.step);
        for a in 0..k {
            let pa = [ci[0] + offsets[a] * ni[0], ci[1] + offsets[a] * ni[1]];
            for b in 0..k {
                let pb = [cj[0] + offsets[b] * nj[0], cj[1] + offsets[b] * nj[1]];
                let d = [pb[0] - pa[0], pb[1] - pa[1]];
                let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
                let cos = if l > 0.0 {
                    (d[0] * d0[0] + d[1] * d0[1]) / (l * l0)
                } else {
                    0.0
                };
                let dist = (l - l0) / l0;
                pair[e * k * k + a * k + b] = options.smoothness * (dist * dist + (1.0 - cos));
            }
        }
    }
    // messages into node i from i − 1 (forward) and from i + 1 (backward)
    let mut fwd = vec![0.0; m * k];
    let mut bwd = vec![0.0; m * k];
    let sweeps = if nodes.closed { options.sweeps } else { 1 };
    let mut msg = vec![0.0; k];
    for _ in 0..sweeps {
        for e in 0..edges {
            let (i, j) = (e, (e + 1) % m);
            for (b, mb) in msg.iter_mut().enumerate() {
                *mb = (0..k)
                    .map(|a| unary[i * k + a] + fwd[i * k + a] + pair[e * k * k + a * k + b])
                    .fold(f64::INFINITY, f64::min);
            }
            let lo = msg.iter().copied().fold(f64::INFINITY, f64::min);
            for b in 0..k {
                fwd[j * k + b] = msg[b] - lo;
            }
        }
        for e in (0..edges).rev() {
            let (i, j) = (e, (e + 1) % m);
            for (a, ma) in msg.iter_mut().enumerate() {
                *ma = (0..k)
                    .map(|b| unary[j * k + b] + bwd[j * k + b] + pair[e * k * k + a * k + b])
                    .fold(f64::INFINITY, f64::min);
            }
            let lo = msg.iter().copied().fold(f64::INFINITY, f64::min);
            for a in 0..k {
                bwd[i * k + a] = msg[a] - lo;
            }
        }
    }
    Ok((0..m)
        .map(|i| {
            (0..k)
                .min_by(|&a, &b| {
                    let ba = unary[i * k + a] + fwd[i * k + a] + bwd[i * k + a];
                    let bb = unary[i * k + b] + fwd[i * k + b] + bwd[i * k + b];
                    ba.total_cmp(&bb)
                        .then((offsets[a].abs()).total_cmp(&offsets[b].abs()))
                })
                .unwrap_or(k / 2)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc of radius `r` centred at `c` (bright inside) on a dark background.
    fn disc(w: usize, h: usize, c: [f64; 2], r: f64) -> Vec<f64> {
        (0..h)
            .flat_map(|i| {
                (0..w).map(move |j| {
                    let d = ((j as f64 - c[0]).powi(2) + (i as f64 - c[1]).powi(2)).sqrt();
                    // a smooth step, so the edge is at d = r to sub-pixel accuracy
                    1.0 / (1.0 + ((d - r) / 0.7).exp())
                })
            })
            .collect()
    }

    fn circle(c: [f64; 2], r: f64, n: usize, ccw: bool) -> Contour {
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let t = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                let t = if ccw { t } else { -t };
                [c[0] + r * t.cos(), c[1] + r * t.sin()]
            })
            .collect();
        Contour {
            vertices: (0..n as u32).collect(),
            points3d: vec![[0.0; 3]; n],
            mesh_edges: (0..n as u32).map(|i| [i, (i + 1) % n as u32]).collect(),
            points: pts,
            closed: true,
            on_boundary: vec![false; n],
            gap: vec![false; n],
        }
    }

    #[test]
    fn finds_a_disc_from_a_shrunken_template_either_orientation() {
        let (w, h) = (128, 128);
        let img = disc(w, h, [64.0, 60.0], 30.0);
        let g = ImageGradient::new(&img, w, h, 1.0).unwrap();
        for ccw in [true, false] {
            let t = circle([66.0, 62.0], 22.0, 180, ccw);
            let e = extract_contour(&g, &[t], &ExtractOptions::default()).unwrap();
            assert!(e.len() > 150);
            for p in &e.points {
                let d = ((p[0] - 64.0).powi(2) + (p[1] - 60.0).powi(2)).sqrt();
                assert!((d - 30.0).abs() < 1.2, "{d}");
            }
            assert!(e.confidence.iter().all(|&c| c > 0.5));
        }
    }

    #[test]
    fn a_hole_is_oriented_into_the_hole() {
        // a ring: bright between radii 12 and 30
        let (w, h) = (128, 128);
        let outer = disc(w, h, [64.0, 64.0], 30.0);
        let inner = disc(w, h, [64.0, 64.0], 12.0);
        let img: Vec<f64> = outer.iter().zip(&inner).map(|(a, b)| a - b).collect();
        let g = ImageGradient::new(&img, w, h, 1.0).unwrap();
        let templates = [
            circle([64.0, 64.0], 27.0, 120, true),
            circle([64.0, 64.0], 15.0, 60, false),
        ];
        let opts = ExtractOptions {
            search: 8.0,
            ..Default::default()
        };
        let e = extract_contour(&g, &templates, &opts).unwrap();
        for (p, c) in e.points.iter().zip(&e.contour) {
            let d = ((p[0] - 64.0).powi(2) + (p[1] - 64.0).powi(2)).sqrt();
            let want = if *c == 0 { 30.0 } else { 12.0 };
            assert!((d - want).abs() < 1.2, "contour {c}: {d}");
        }
    }

    #[test]
    fn smoothness_rejects_a_clutter_edge_on_a_few_nodes() {
        // a disc, plus a small bright blob inside the search band on one side
        let (w, h) = (128, 128);
        let mut img = disc(w, h, [64.0, 64.0], 30.0);
        for i in 58..70 {
            for j in 100..104 {
                img[i * w + j] += 3.0;
            }
        }
        let g = ImageGradient::new(&img, w, h, 1.0).unwrap();
        let t = circle([64.0, 64.0], 28.0, 180, true);
        let opts = ExtractOptions {
            n_nodes: 60,
            ..Default::default()
        };
        let smooth = extract_contour(&g, std::slice::from_ref(&t), &opts).unwrap();
        let none = extract_contour(
            &g,
            &[t],
            &ExtractOptions {
                smoothness: 0.0,
                ..opts
            },
        )
        .unwrap();
        let err = |e: &ExtractedContour| {
            e.points
                .iter()
                .map(|p| (((p[0] - 64.0).powi(2) + (p[1] - 64.0).powi(2)).sqrt() - 30.0).abs())
                .sum::<f64>()
                / e.len() as f64
        };
        assert!(
            err(&smooth) < 0.5 * err(&none),
            "{} {}",
            err(&smooth),
            err(&none)
        );
        assert!(err(&smooth) < 0.6, "{}", err(&smooth));
    }

    #[test]
    fn bad_input_is_named() {
        let g = ImageGradient::new(&[0.0; 16], 4, 4, 0.0).unwrap();
        let bad = ExtractOptions {
            search: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(
            extract_contour(&g, &[], &bad),
            Err(Error::InvalidArgument { name: "search", .. })
        ));
        assert!(matches!(
            ImageGradient::new(&[0.0; 15], 4, 4, 0.0),
            Err(Error::Shape { name: "image", .. })
        ));
        let mut img = [0.0; 16];
        img[9] = f64::NAN;
        assert!(matches!(
            ImageGradient::new(&img, 4, 4, 1.0),
            Err(Error::NonFinite {
                name: "image",
                row: 2
            })
        ));
        assert!(extract_contour(&g, &[], &ExtractOptions::default())
            .unwrap()
            .is_empty());
    }
}
