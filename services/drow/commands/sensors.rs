//! `drow sensors`: the built-in sensor profiles and their geometry.

use drow_core::sensor::SensorProfile;

#[derive(clap::Args)]
pub struct Args {}

pub fn run(_: Args) -> anyhow::Result<()> {
    println!("{:<16} {:>6} {:>9} {:>8} {:>9} {:>8}", "profile", "beams", "fov_deg", "step_deg", "rate_hz", "range_m");
    for name in SensorProfile::builtin_names() {
        let p = SensorProfile::load(name)?;
        println!(
            "{:<16} {:>6} {:>9.3} {:>8.4} {:>9.2} {:>8.2}",
            p.name,
            p.n_beams,
            p.fov_deg,
            p.angle_increment().to_degrees(),
            p.rate_hz,
            p.max_range_m
        );
    }
    Ok(())
}
