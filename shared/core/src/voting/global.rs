//! From the network's per-beam window-frame offsets to global vote positions.

use crate::error::{Error, Result};
use crate::geometry::{rphi_to_xy, win_to_global};
use crate::sensor::SensorProfile;

/// Turns per-beam window-frame offsets `(dx, dy)` into DROW x/y vote positions: beam `i`
/// (range `ranges[i]`, angle `sensor.beam_angle(i)`) votes for the point its offset points
/// at. `out` is cleared and refilled (no allocation once it has grown to the beam count).
pub fn window_votes_to_xy(ranges: &[f32], sensor: &SensorProfile, offsets: &[[f32; 2]], out: &mut Vec<[f64; 2]>) -> Result<()> {
    if ranges.len() != sensor.n_beams || offsets.len() != sensor.n_beams {
        return Err(Error::Invalid(format!(
            "votes to x/y: {} ranges and {} offsets, but sensor {} has {} beams",
            ranges.len(),
            offsets.len(),
            sensor.name,
            sensor.n_beams
        )));
    }
    out.clear();
    for (i, (&r, o)) in ranges.iter().zip(offsets).enumerate() {
        if !(r.is_finite() && o[0].is_finite() && o[1].is_finite()) {
            return Err(Error::Invalid(format!("votes to x/y: beam {i} has a non-finite range or offset")));
        }
        let (r_obj, phi_obj) = win_to_global(r as f64, sensor.beam_angle(i), o[0] as f64, o[1] as f64);
        let (x, y) = rphi_to_xy(r_obj, phi_obj);
        out.push([x, y]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::geometry::global_to_win;
    use super::*;

    #[test]
    fn offsets_point_at_their_object() {
        let sensor = SensorProfile::drow_s300();
        let ranges: Vec<f32> = (0..sensor.n_beams).map(|i| 2.0 + (i % 7) as f32 * 0.3).collect();
        // Every beam votes for the same object at (r, phi) = (3, 0.2).
        let offsets: Vec<[f32; 2]> = (0..sensor.n_beams)
            .map(|i| {
                let (dx, dy) = global_to_win(ranges[i] as f64, sensor.beam_angle(i), 3.0, 0.2);
                [dx as f32, dy as f32]
            })
            .collect();
        let mut xy = Vec::new();
        window_votes_to_xy(&ranges, &sensor, &offsets, &mut xy).unwrap();
        let (ox, oy) = rphi_to_xy(3.0, 0.2);
        for v in &xy {
            assert!((v[0] - ox).abs() < 1e-5 && (v[1] - oy).abs() < 1e-5, "{v:?}");
        }
    }

    #[test]
    fn wrong_lengths_and_nan_are_errors() {
        let sensor = SensorProfile::drow_s300();
        let mut xy = Vec::new();
        let e = window_votes_to_xy(&[1.0; 3], &sensor, &[[0.0; 2]; 3], &mut xy).unwrap_err().to_string();
        assert!(e.contains("450 beams"), "{e}");
        let mut off = vec![[0.0f32; 2]; 450];
        off[7][1] = f32::NAN;
        let e = window_votes_to_xy(&[1.0; 450], &sensor, &off, &mut xy).unwrap_err().to_string();
        assert!(e.contains("beam 7"), "{e}");
    }
}
