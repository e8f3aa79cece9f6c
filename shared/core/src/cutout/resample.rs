//! Resampling a window of `K` range readings to a fixed number of samples, exactly as the
//! reference code does it: OpenCV's `cv2.resize` of a 1xK float32 row to 1xS, with
//! `INTER_AREA` when `K > S` and `INTER_LINEAR` when `K <= S`.
//!
//! OpenCV's arithmetic is reproduced operation by operation (same weights computed in the same
//! precision, same summation order), so the results are bit-identical to `cv2.resize`, not just
//! close. Three kernels arise:
//! - *linear* (`K <= S`): half-pixel centres, two taps, edge samples clamped;
//! - *box* (`K` an integer multiple of `S`): OpenCV's fast area path, plain means of `K/S`;
//! - *area* (any other `K > S`): fractional box filter, partial weights at the cell borders.
//!
//! Every kernel is a fixed list of taps per output sample; [`Resampler`] computes them once per
//! window length so that the hot path only multiplies and adds.

/// The taps of one output sample: source indices `start .. start + len`, contiguous.
///
/// The first and last tap may carry their own weight (the partial cells of the area filter, the
/// two weights of linear interpolation); the taps between share `mid_weight`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Tap {
    start: u32,
    /// Taps in the middle run, all weighted by `mid_weight`.
    mid_len: u32,
    first_weight: f32,
    mid_weight: f32,
    last_weight: f32,
    has_first: bool,
    has_last: bool,
}

impl Tap {
    /// `(index, weight)` of each tap, in OpenCV's accumulation order.
    fn terms(&self) -> impl Iterator<Item = (u32, f32)> + '_ {
        let mid_start = self.start + self.has_first as u32;
        let last = mid_start + self.mid_len;
        let first = self.has_first.then_some((self.start, self.first_weight));
        let mid = (mid_start..last).map(|i| (i, self.mid_weight));
        first.into_iter().chain(mid).chain(self.has_last.then_some((last, self.last_weight)))
    }
}

/// The taps of all output samples as fixed-length runs of `taps` contiguous source samples:
/// output `d` is `sum_j src[start[d] + j] * weight[d * taps + j]`, accumulated in order from 0.
///
/// Outputs with fewer taps are padded with weight-0 terms before or after their own (adding
/// `x * 0` to a finite sum leaves it unchanged, so the result stays bit-identical), which turns
/// every output into one branch-free, unrolled dot product — the speed of the cutouts rests
/// on this.
#[derive(Clone, Debug, PartialEq)]
struct TapRuns {
    taps: usize,
    /// Every run `start[d] .. start[d] + taps` lies inside the window of `len` samples.
    len: usize,
    start: Vec<u32>,
    weight: Vec<f32>,
}

impl TapRuns {
    fn new(len: usize, taps: &[Tap]) -> Self {
        let terms: Vec<Vec<(u32, f32)>> = taps.iter().map(|t| t.terms().collect()).collect();
        let width = terms.iter().map(Vec::len).max().unwrap_or(1);
        assert!(width <= len, "a run of {width} taps fits a window of {len}");
        let mut start = Vec::with_capacity(taps.len());
        let mut weight = vec![0.0; taps.len() * width];
        for (d, list) in terms.iter().enumerate() {
            let first = list.first().map_or(0, |t| t.0 as usize);
            // Shift runs that would overhang the window's end to the left (leading zeros).
            let run_start = first.min(len - width);
            start.push(run_start as u32);
            for &(i, w) in list {
                weight[d * width + i as usize - run_start] = w;
            }
        }
        TapRuns { taps: width, len, start, weight }
    }

    #[inline]
    fn apply(&self, src: &[f32], out: &mut [f32]) {
        assert!(src.len() >= self.len, "window of {} samples for taps of {}", src.len(), self.len);
        match self.taps {
            1 => self.apply_n::<1>(src, out),
            2 => self.apply_n::<2>(src, out),
            3 => self.apply_n::<3>(src, out),
            4 => self.apply_n::<4>(src, out),
            5 => self.apply_n::<5>(src, out),
            6 => self.apply_n::<6>(src, out),
            7 => self.apply_n::<7>(src, out),
            8 => self.apply_n::<8>(src, out),
            9 => self.apply_n::<9>(src, out),
            10 => self.apply_n::<10>(src, out),
            11 => self.apply_n::<11>(src, out),
            12 => self.apply_n::<12>(src, out),
            _ => {
                for ((o, &s), w) in out.iter_mut().zip(&self.start).zip(self.weight.chunks_exact(self.taps)) {
                    let run = &src[s as usize..s as usize + self.taps];
                    *o = run.iter().zip(w).fold(0.0, |acc, (x, w)| acc + x * w);
                }
            }
        }
    }

    #[inline(always)]
    fn apply_n<const N: usize>(&self, src: &[f32], out: &mut [f32]) {
        for ((o, &s), w) in out.iter_mut().zip(&self.start).zip(self.weight.chunks_exact(N)) {
            // SAFETY: `s + N <= self.len <= src.len()` (checked in `new` and `apply`).
            let run = unsafe { &*(src.as_ptr().add(s as usize) as *const [f32; N]) };
            let mut acc = 0.0f32;
            for j in 0..N {
                acc += run[j] * w[j];
            }
            *o = acc;
        }
    }
}

/// How the samples of one window length are computed.
#[derive(Clone, Debug, PartialEq)]
enum Kernel {
    /// Weighted taps per output sample (linear interpolation and the general area filter).
    Taps(TapRuns),
    /// OpenCV's fast area path for an integer factor: mean of `factor` consecutive samples,
    /// summed in groups of four as OpenCV's unrolled loop does.
    Box { factor: usize, scale: f32 },
}

impl Kernel {
    fn new(k: usize, samples: usize) -> Kernel {
        assert!(k >= 1 && samples >= 1, "resampling needs a non-empty window and output");
        if k > samples {
            area_kernel(k, samples)
        } else {
            Kernel::Taps(TapRuns::new(k, &linear_taps(k, samples)))
        }
    }

    fn apply(&self, src: &[f32], out: &mut [f32]) {
        match self {
            Kernel::Taps(lanes) => lanes.apply(src, out),
            Kernel::Box { factor, scale } => {
                for (o, cell) in out.iter_mut().zip(src.chunks_exact(*factor)) {
                    let mut quads = cell.chunks_exact(4);
                    let mut sum = 0.0f32;
                    for q in &mut quads {
                        sum += q[0] + q[1] + q[2] + q[3];
                    }
                    for &s in quads.remainder() {
                        sum += s;
                    }
                    *o = sum * scale;
                }
            }
        }
    }
}

/// `cv::resize` INTER_LINEAR coefficients (`resize()` in imgproc/src/resize.cpp), `K <= S`.
fn linear_taps(k: usize, samples: usize) -> Vec<Tap> {
    let inv_scale = samples as f64 / k as f64;
    let scale = 1.0 / inv_scale;
    // From the first output whose right neighbour falls off the row, OpenCV copies the last
    // sample (weight one) instead of interpolating.
    let mut two_tap_end = samples;
    let mut taps = Vec::with_capacity(samples);
    for dx in 0..samples {
        let mut fx = ((dx as f64 + 0.5) * scale - 0.5) as f32;
        let mut sx = fx.floor() as i64;
        fx -= sx as f32;
        if sx < 0 {
            fx = 0.0;
            sx = 0;
        }
        if sx + 1 >= k as i64 {
            two_tap_end = two_tap_end.min(dx);
            fx = 0.0;
            sx = k as i64 - 1;
        }
        let start = sx as u32;
        taps.push(if dx < two_tap_end {
            Tap { start, first_weight: 1.0 - fx, last_weight: fx, has_first: true, has_last: true, ..Tap::default() }
        } else {
            Tap { start, first_weight: 1.0, has_first: true, ..Tap::default() }
        });
    }
    taps
}

/// `cv::resize` INTER_AREA for `K > S`: the fast integer-factor path or `computeResizeAreaTab`.
fn area_kernel(k: usize, samples: usize) -> Kernel {
    let inv_scale = samples as f64 / k as f64;
    let scale = 1.0 / inv_scale;
    let factor = scale.round();
    if (scale - factor).abs() < f64::EPSILON {
        let factor = factor as usize;
        return Kernel::Box { factor, scale: 1.0 / factor as f32 };
    }
    let mut taps = Vec::with_capacity(samples);
    for dx in 0..samples {
        let fsx1 = dx as f64 * scale;
        let fsx2 = fsx1 + scale;
        let cell_width = scale.min(k as f64 - fsx1);
        let sx2 = (fsx2.floor() as i64).min(k as i64 - 1);
        let sx1 = (fsx1.ceil() as i64).min(sx2);
        let has_first = sx1 as f64 - fsx1 > 1e-3;
        let has_last = fsx2 - sx2 as f64 > 1e-3;
        taps.push(Tap {
            start: if has_first { sx1 - 1 } else { sx1 } as u32,
            mid_len: (sx2 - sx1) as u32,
            first_weight: ((sx1 as f64 - fsx1) / cell_width) as f32,
            mid_weight: (1.0 / cell_width) as f32,
            last_weight: ((fsx2 - sx2 as f64).min(1.0).min(cell_width) / cell_width) as f32,
            has_first,
            has_last,
        });
    }
    Kernel::Taps(TapRuns::new(k, &taps))
}

/// Resamples `src` (any length >= 1) to `out.len()` samples like `cv2.resize` (see the module
/// docs). Computes the kernel on the fly; use [`Resampler`] for repeated calls.
pub fn resample_like_opencv(src: &[f32], out: &mut [f32]) {
    Kernel::new(src.len(), out.len()).apply(src, out);
}

/// Precomputed kernels for every window length `1..=max_len`, resampling to `samples` values.
#[derive(Clone, Debug)]
pub struct Resampler {
    samples: usize,
    /// `kernels[k - 1]` resamples a window of length `k`.
    kernels: Vec<Kernel>,
}

impl Resampler {
    /// Kernels for window lengths `1..=max_len` (longer windows are still handled, by computing
    /// their kernel on the fly).
    pub fn new(samples: usize, max_len: usize) -> Self {
        Resampler { samples, kernels: (1..=max_len.max(1)).map(|k| Kernel::new(k, samples)).collect() }
    }

    /// Output length.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Longest window with a precomputed kernel.
    pub fn max_len(&self) -> usize {
        self.kernels.len()
    }

    /// Resamples `src` into `out` (`out.len()` must be [`Self::samples`]).
    #[inline]
    pub fn resample(&self, src: &[f32], out: &mut [f32]) {
        debug_assert_eq!(out.len(), self.samples);
        match self.kernels.get(src.len().wrapping_sub(1)) {
            Some(kernel) => kernel.apply(src, out),
            None => resample_like_opencv(src, out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resampled(src: &[f32], n: usize) -> Vec<f32> {
        let mut out = vec![0.0; n];
        resample_like_opencv(src, &mut out);
        out
    }

    #[test]
    fn same_length_is_a_copy() {
        let src: Vec<f32> = (0..48).map(|i| (i as f32 * 0.37).sin()).collect();
        assert_eq!(resampled(&src, 48), src);
    }

    #[test]
    fn linear_upsampling_uses_half_pixel_centres_and_clamps_edges() {
        // cv2.resize(np.float32([[0, 1, 2, 3]]), (8, 1)) == [0, .25, .75, 1.25, 1.75, 2.25, 2.75, 3]
        let out = resampled(&[0.0, 1.0, 2.0, 3.0], 8);
        assert_eq!(out, vec![0.0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.0]);
        // A single sample is replicated.
        assert_eq!(resampled(&[4.5], 5), vec![4.5; 5]);
        // Two samples to three: centres at -1/6, 1/2, 7/6 -> clamp, midpoint, clamp.
        assert_eq!(resampled(&[1.0, 3.0], 3), vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn area_downsampling_averages_cells() {
        // Integer factor: plain means (OpenCV's fast area path).
        let src: Vec<f32> = (0..12).map(|i| i as f32).collect();
        assert_eq!(resampled(&src, 4), vec![1.0, 4.0, 7.0, 10.0]);
        // Fractional factor 5/2: cells [0, 2.5) and [2.5, 5) with a half-weighted border sample.
        let out = resampled(&[1.0, 2.0, 3.0, 4.0, 5.0], 2);
        let expect = [(1.0 + 2.0 + 0.5 * 3.0) / 2.5, (0.5 * 3.0 + 4.0 + 5.0) / 2.5];
        for (o, e) in out.iter().zip(expect) {
            assert!((o - e).abs() < 1e-6, "{out:?} vs {expect:?}");
        }
        // A constant row stays constant (weights sum to one) in every kernel.
        for k in 1..200 {
            let out = resampled(&vec![2.5; k], 48);
            assert!(out.iter().all(|v| (v - 2.5).abs() < 1e-5), "k={k}: {out:?}");
        }
    }

    #[test]
    fn box_kernel_sums_in_groups_of_four() {
        // Factor 5 (240 -> 48): ((a+b+c+d) summed into 0) + e, times 1/5 in f32, as OpenCV.
        let src: Vec<f32> = (0..240).map(|i| 1.0 + (i as f32 * 0.731).sin() * 0.3).collect();
        let out = resampled(&src, 48);
        for (dx, o) in out.iter().enumerate() {
            let c = &src[dx * 5..dx * 5 + 5];
            let sum = (0.0f32 + (c[0] + c[1] + c[2] + c[3])) + c[4];
            assert_eq!(*o, sum * (1.0f32 / 5.0));
        }
    }

    #[test]
    fn resampler_matches_the_on_the_fly_kernels() {
        let r = Resampler::new(48, 100);
        let src: Vec<f32> = (0..150).map(|i| (i as f32 * 0.1).cos()).collect();
        for k in [1, 7, 47, 48, 49, 96, 100, 101, 150] {
            let mut a = vec![0.0; 48];
            r.resample(&src[..k], &mut a);
            assert_eq!(a, resampled(&src[..k], 48), "k={k}");
        }
    }
}
