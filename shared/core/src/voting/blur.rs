//! The vote grid's Gaussian blur, as OpenCV's `GaussianBlur` on a float32 image computes it
//! (separable: along y first, then along x; reflect-101 borders), evaluated only on the
//! spans of cells that can be non-zero.
//!
//! A blurred cell is a sum of taps over cells at most `radius` away in each axis, so outside
//! the `radius`-neighbourhood of the voted cells the blurred grid is exactly zero. The blur
//! below evaluates the same per-cell arithmetic whichever spans it is given: on the spans
//! around the votes it produces bit for bit what the whole-grid blur produces there.

use crate::error::{Error, Result};

/// Normalised Gaussian taps as OpenCV's `getGaussianKernel(ksize, sigma, CV_32F)`:
/// computed in double precision in OpenCV's order, then rounded to float.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianKernel {
    taps: Vec<f32>,
}

impl GaussianKernel {
    /// `ksize` taps (odd) of standard deviation `sigma` (finite, > 0) cells.
    pub fn new(ksize: usize, sigma: f64) -> Result<Self> {
        if ksize.is_multiple_of(2) || !(sigma.is_finite() && sigma > 0.0) {
            return Err(Error::Invalid(format!("Gaussian kernel of {ksize} taps, sigma {sigma} (need odd taps, sigma > 0)")));
        }
        let half = ksize / 2;
        // OpenCV evaluates exp((2d)^2 * (-0.125 / sigma^2)) for the offsets d = -half..-1,
        // mirrors them, and adds the centre tap 1.
        let scale = -0.125 / (sigma * sigma);
        let side: Vec<f64> = (0..half)
            .map(|i| {
                let x = 2.0 * i as f64 - 2.0 * half as f64;
                (x * x * scale).exp()
            })
            .collect();
        let sum = 2.0 * side.iter().sum::<f64>() + 1.0;
        let norm = 1.0 / sum;
        let mut taps = vec![0f32; ksize];
        for (i, t) in side.iter().enumerate() {
            taps[i] = (t * norm) as f32;
            taps[ksize - 1 - i] = (t * norm) as f32;
        }
        taps[half] = norm as f32;
        Ok(GaussianKernel { taps })
    }

    /// The taps, left to right.
    pub fn taps(&self) -> &[f32] {
        &self.taps
    }

    /// Cells either side of the centre.
    pub fn radius(&self) -> usize {
        self.taps.len() / 2
    }
}

/// OpenCV's `BORDER_REFLECT_101` index (`gfedcb|abcdefgh|gfedcba`) for any offset.
#[inline]
pub fn reflect101(i: isize, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let n = n as isize;
    let period = 2 * (n - 1);
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - m }) as usize
}

/// Cells `start..end` of grid row `row` (a row is one x index; cells along it are y).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct Span {
    /// The x index.
    pub(crate) row: u32,
    /// First y index.
    pub(crate) start: u32,
    /// One past the last y index.
    pub(crate) end: u32,
}

/// A row-major `nx x ny` float grid (`cell = x * ny + y`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Rows (x cells).
    pub nx: usize,
    /// Cells per row (y cells).
    pub ny: usize,
}

/// First pass: blur along y. Writes `dst` on `spans` from `src` (any cells of the same rows).
/// `scratch` is reused between calls.
pub(crate) fn blur_rows(src: &[f32], dst: &mut [f32], shape: Shape, spans: &[Span], k: &GaussianKernel, scratch: &mut Vec<f32>) {
    let r = k.radius();
    let taps = k.taps();
    for s in spans {
        let (start, end) = (s.start as usize, s.end as usize);
        let row = &src[s.row as usize * shape.ny..][..shape.ny];
        // The span plus `r` cells either side, borders reflected, so the inner loop is plain.
        scratch.clear();
        scratch.extend((start as isize - r as isize..(end + r) as isize).map(|i| row[reflect101(i, shape.ny)]));
        let out = &mut dst[s.row as usize * shape.ny + start..][..end - start];
        out.fill(0.0);
        for (j, &t) in taps.iter().enumerate() {
            for (o, &v) in out.iter_mut().zip(&scratch[j..]) {
                *o += t * v;
            }
        }
    }
}

/// Second pass: blur along x, OpenCV's symmetric column form
/// `t0 * c + sum_k t_k * (above_k + below_k)`. Writes `dst` on `spans` from `src`.
pub(crate) fn blur_columns(src: &[f32], dst: &mut [f32], shape: Shape, spans: &[Span], k: &GaussianKernel) {
    let r = k.radius();
    let taps = k.taps();
    for s in spans {
        let (start, end) = (s.start as usize, s.end as usize);
        let x = s.row as isize;
        let line = |dx: isize| &src[reflect101(x + dx, shape.nx) * shape.ny + start..][..end - start];
        let out = &mut dst[s.row as usize * shape.ny + start..][..end - start];
        let centre = line(0);
        for (o, &c) in out.iter_mut().zip(centre) {
            *o = taps[r] * c;
        }
        for d in 1..=r {
            let (a, b) = (line(-(d as isize)), line(d as isize));
            let t = taps[r + d];
            for ((o, &u), &v) in out.iter_mut().zip(a).zip(b) {
                *o += t * (u + v);
            }
        }
    }
}

/// Spans covering the whole grid.
pub(crate) fn full_spans(shape: Shape) -> Vec<Span> {
    (0..shape.nx as u32).map(|row| Span { row, start: 0, end: shape.ny as u32 }).collect()
}

/// Blurs a whole grid (the dense reference the sparse evaluation must equal).
pub fn blur_full(src: &[f32], shape: Shape, k: &GaussianKernel) -> Result<Vec<f32>> {
    if src.len() != shape.nx * shape.ny || shape.nx == 0 || shape.ny == 0 {
        return Err(Error::Invalid(format!("blur: {} cells for a {} x {} grid", src.len(), shape.nx, shape.ny)));
    }
    let spans = full_spans(shape);
    let mut tmp = vec![0f32; src.len()];
    let mut out = vec![0f32; src.len()];
    blur_rows(src, &mut tmp, shape, &spans, k, &mut Vec::new());
    blur_columns(&tmp, &mut out, shape, &spans, k);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct 2-D convolution with the outer-product kernel, reflect-101, in f64.
    fn convolve_2d(src: &[f32], shape: Shape, k: &GaussianKernel) -> Vec<f64> {
        let r = k.radius() as isize;
        let t = k.taps();
        let mut out = vec![0f64; src.len()];
        for x in 0..shape.nx {
            for y in 0..shape.ny {
                let mut s = 0f64;
                for i in -r..=r {
                    for j in -r..=r {
                        let sx = reflect101(x as isize + i, shape.nx);
                        let sy = reflect101(y as isize + j, shape.ny);
                        s += t[(i + r) as usize] as f64 * t[(j + r) as usize] as f64 * src[sx * shape.ny + sy] as f64;
                    }
                }
                out[x * shape.ny + y] = s;
            }
        }
        out
    }

    #[test]
    fn kernel_is_normalised_symmetric_gaussian() {
        let k = GaussianKernel::new(11, 2.23409276092903).unwrap();
        let t = k.taps();
        assert_eq!(t.len(), 11);
        let sum: f64 = t.iter().map(|&v| v as f64).sum();
        assert!((sum - 1.0).abs() < 1e-6, "{sum}");
        for i in 0..5 {
            assert_eq!(t[i], t[10 - i]);
            assert!(t[i] < t[i + 1]);
        }
        // Ratio of neighbouring taps is the Gaussian's.
        let s2 = 2.23409276092903f64.powi(2);
        assert!(((t[4] as f64 / t[5] as f64) - (-1.0 / (2.0 * s2)).exp()).abs() < 1e-6);
        // OpenCV's getGaussianKernel(3, 1.0): [0.27406862, 0.45186276, 0.27406862].
        let k3 = GaussianKernel::new(3, 1.0).unwrap();
        assert!((k3.taps()[0] - 0.274_068_62).abs() < 1e-7 && (k3.taps()[1] - 0.451_862_76).abs() < 1e-7);
    }

    #[test]
    fn bad_kernels_are_errors() {
        assert!(GaussianKernel::new(4, 1.0).is_err());
        assert!(GaussianKernel::new(5, 0.0).is_err());
        assert!(GaussianKernel::new(5, f64::NAN).is_err());
    }

    #[test]
    fn reflect101_matches_opencv() {
        let n = 5;
        let got: Vec<usize> = (-6..11).map(|i| reflect101(i, n)).collect();
        assert_eq!(got, vec![2, 3, 4, 3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1, 0, 1, 2]);
        assert_eq!(reflect101(-3, 1), 0);
    }

    #[test]
    fn separable_blur_equals_direct_2d_convolution() {
        let shape = Shape { nx: 17, ny: 13 };
        let mut g = vec![0f32; shape.nx * shape.ny];
        // Votes at corners, borders and the middle exercise every reflection.
        for (x, y, v) in [(0, 0, 1.0), (16, 12, 0.5), (8, 6, 2.0), (1, 11, 0.25), (15, 2, 0.75)] {
            g[x * shape.ny + y] += v;
        }
        let k = GaussianKernel::new(11, 2.0).unwrap();
        let sep = blur_full(&g, shape, &k).unwrap();
        let direct = convolve_2d(&g, shape, &k);
        for (a, b) in sep.iter().zip(&direct) {
            assert!((*a as f64 - b).abs() < 1e-6, "{a} vs {b}");
        }
        // Mass is conserved by reflect-101 only approximately; symmetry is exact:
        // a centred impulse blurs into a grid symmetric in both axes.
        let shape = Shape { nx: 21, ny: 21 };
        let mut g = vec![0f32; 21 * 21];
        g[10 * 21 + 10] = 1.0;
        let b = blur_full(&g, shape, &k).unwrap();
        for x in 0..21 {
            for y in 0..21 {
                let v = b[x * 21 + y];
                assert_eq!(v, b[(20 - x) * 21 + y]);
                assert_eq!(v, b[x * 21 + (20 - y)]);
                assert!((v - b[y * 21 + x]).abs() <= 1e-9 * v.max(1e-30).max(1.0));
            }
        }
    }

    #[test]
    fn sparse_spans_equal_the_whole_grid() {
        let shape = Shape { nx: 30, ny: 25 };
        let mut g = vec![0f32; shape.nx * shape.ny];
        g[3 * 25 + 4] = 0.7;
        g[20 * 25 + 24] = 0.3;
        let k = GaussianKernel::new(7, 1.5).unwrap();
        let full = blur_full(&g, shape, &k).unwrap();
        assert!(blur_full(&g[1..], shape, &k).is_err());
        let r = k.radius() as u32;
        // Rows of votes blurred along y only where needed, then x only where needed.
        let rows = [Span { row: 3, start: 1, end: 4 + r + 1 }, Span { row: 20, start: 24 - r, end: 25 }];
        let mut cols = Vec::new();
        for s in rows {
            for x in s.row.saturating_sub(r)..(s.row + r + 1).min(30) {
                cols.push(Span { row: x, ..s });
            }
        }
        let (mut tmp, mut out) = (vec![0f32; g.len()], vec![0f32; g.len()]);
        blur_rows(&g, &mut tmp, shape, &rows, &k, &mut Vec::new());
        blur_columns(&tmp, &mut out, shape, &cols, &k);
        assert_eq!(out, full, "bit-identical, zero elsewhere");
    }
}
