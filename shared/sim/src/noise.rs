//! The scanner's measurement model: from ideal beam hits to the ranges a real 2D lidar
//! reports — range noise that grows with range, quantisation, mixed pixels at depth
//! discontinuities, random and grazing-angle dropouts, and the no-return marker.

use drow_core::sensor::{SensorProfile, NO_RETURN};
use rand::Rng;
use rand_distr::StandardNormal;
use super::raycast::{BeamHit, BLOCKED};

/// Owner of a return that belongs to no single object (mixed pixels, no return).
pub const NO_OWNER: u32 = u32::MAX;

/// Noise parameters of one scanner.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseModel {
    /// Range noise sigma at zero range (m).
    pub sigma_m: f64,
    /// Additional sigma per metre of range.
    pub sigma_per_m: f64,
    /// Range quantum (m); 0 for none.
    pub resolution_m: f64,
    /// Probability that a beam drops out at random.
    pub dropout: f64,
    /// Farthest measurable range (m).
    pub max_range_m: f64,
    /// Probability that a depth edge produces a mixed pixel.
    pub mixed_pixel_prob: f64,
    /// Range jump (m) between neighbouring beams that counts as an edge.
    pub edge_jump_m: f64,
}

impl NoiseModel {
    /// The noise model of a sensor profile.
    pub fn from_profile(p: &SensorProfile) -> Self {
        NoiseModel {
            sigma_m: p.range_noise_m,
            sigma_per_m: p.range_noise_per_m,
            resolution_m: p.range_resolution_m,
            dropout: p.dropout,
            max_range_m: p.max_range_m.min(NO_RETURN as f64 - 0.01),
            mixed_pixel_prob: p.mixed_pixel_prob,
            edge_jump_m: 0.15,
        }
    }

    /// Turns ideal hits into measured ranges (`NO_RETURN` for none) and the owner of each
    /// measured return ([`NO_OWNER`] where none or mixed).
    pub fn measure(&self, hits: &[BeamHit], rng: &mut impl Rng, ranges: &mut Vec<f32>, owners: &mut Vec<u32>) {
        ranges.clear();
        owners.clear();
        let mut ideal: Vec<f64> = Vec::with_capacity(hits.len());
        for h in hits {
            let absorbed = h.cos_incidence == BLOCKED;
            ideal.push(if h.is_return() && !absorbed { h.range } else { f64::INFINITY });
            owners.push(if h.is_return() && !absorbed { h.owner } else { NO_OWNER });
        }
        // Mixed pixels: the beam footprint straddles an edge and the scanner averages both.
        for i in 0..ideal.len().saturating_sub(1) {
            let (a, b) = (ideal[i], ideal[i + 1]);
            if a.is_finite() && b.is_finite() && (a - b).abs() > self.edge_jump_m && rng.random::<f64>() < self.mixed_pixel_prob {
                let k = if rng.random::<bool>() { i } else { i + 1 };
                let w: f64 = rng.random_range(0.1..0.9);
                ideal[k] = a.min(b) + w * (a - b).abs();
                owners[k] = NO_OWNER;
            }
        }
        for (k, (&r, h)) in ideal.iter().zip(hits).enumerate() {
            let grazing_drop = r > 2.0 && h.cos_incidence < 0.17 && rng.random::<f64>() < 0.7 * (1.0 - h.cos_incidence / 0.17);
            let measured = if !r.is_finite() || grazing_drop || rng.random::<f64>() < self.dropout {
                None
            } else {
                let noise: f64 = rng.sample(StandardNormal);
                let mut m = r + noise * (self.sigma_m + self.sigma_per_m * r);
                if self.resolution_m > 0.0 {
                    m = (m / self.resolution_m).round() * self.resolution_m;
                }
                (m > 0.02 && m <= self.max_range_m).then_some(m)
            };
            match measured {
                Some(m) => ranges.push(m as f32),
                None => {
                    ranges.push(NO_RETURN);
                    owners[k] = NO_OWNER;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use super::*;

    fn hit(range: f64, owner: u32) -> BeamHit {
        BeamHit { range, cos_incidence: 1.0, owner }
    }

    #[test]
    fn noise_grows_with_range_and_is_quantised() {
        let mut m = NoiseModel::from_profile(&SensorProfile::drow_s300());
        m.dropout = 0.0;
        m.mixed_pixel_prob = 0.0;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut r, mut o) = (Vec::new(), Vec::new());
        let spread = |range: f64, rng: &mut ChaCha8Rng, r: &mut Vec<f32>, o: &mut Vec<u32>| {
            m.measure(&vec![hit(range, 1); 4000], rng, r, o);
            let mean = r.iter().map(|&x| x as f64).sum::<f64>() / r.len() as f64;
            (r.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / r.len() as f64).sqrt()
        };
        let near = spread(1.0, &mut rng, &mut r, &mut o);
        let far = spread(20.0, &mut rng, &mut r, &mut o);
        assert!((near - 0.006).abs() < 0.001 && (far - 0.025).abs() < 0.003, "{near} {far}");
        assert!(r.iter().all(|&x| ((x as f64 * 1000.0) - (x as f64 * 1000.0).round()).abs() < 1e-2));
        assert!(o.iter().all(|&x| x == 1));
    }

    #[test]
    fn edges_make_mixed_pixels_and_far_is_no_return() {
        let mut m = NoiseModel::from_profile(&SensorProfile::drow_s300());
        m.dropout = 0.0;
        m.mixed_pixel_prob = 1.0;
        m.sigma_m = 0.0;
        m.sigma_per_m = 0.0;
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (mut r, mut o) = (Vec::new(), Vec::new());
        m.measure(&[hit(2.0, 1), hit(2.0, 1), hit(5.0, 0), hit(5.0, 0), hit(40.0, 0), BeamHit::NONE], &mut rng, &mut r, &mut o);
        let mixed: Vec<usize> = (0..4).filter(|&k| r[k] > 2.05 && r[k] < 4.95).collect();
        assert_eq!(mixed.len(), 1, "{r:?}");
        assert_eq!(o[mixed[0]], NO_OWNER);
        assert_eq!(&r[4..], &[NO_RETURN, NO_RETURN]);
        assert_eq!(&o[4..], &[NO_OWNER, NO_OWNER]);
    }
}
