//! `drow eval`: scores a detections file against the labelled frames of DROW sequences —
//! per-class and class-agnostic precision-recall, AUC, peak-F1 and EER (the paper's protocol).

use anyhow::Context;
use drow_core::eval::{evaluate, hot_spots_table, Region};
use drow_core::sensor::SensorProfile;
use drow_plot::eval_plot::plot_pr;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Sequences to score against: prefixes (`DIR/NAME`), `.csv` files or dataset directories.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Detections as JSON lines (`{"sequence","seq","x","y","probs"}`), e.g. from `drow detect`.
    #[arg(long)]
    detections: PathBuf,
    /// Matching radius in metres; repeat (or separate with commas) for several.
    #[arg(long, default_values_t = [0.5], value_delimiter = ',')]
    radius: Vec<f64>,
    /// Write the precision-recall figure (PNG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write every curve point as CSV (`radius,class,rank,threshold,recall,precision`).
    #[arg(long)]
    curves: Option<PathBuf>,
    /// Write the metrics as JSON (fractions; `null` where undefined).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Sensor geometry for sequences without a `.sensor.json` (built-in name or TOML file).
    #[arg(long)]
    sensor: Option<String>,
    /// Score only inside this box of the sensor frame (`XMIN,XMAX,YMIN,YMAX`, metres, x right,
    /// y forward), for recordings labelled in one region only: labels and detections outside
    /// it are left out.
    #[arg(long, allow_hyphen_values = true)]
    region: Option<String>,
    /// Also list where the false positives at each class's peak-F1 threshold are, counted in
    /// squares of this size (metres): a few full cells are static clutter taken for people.
    /// The table shows the fullest 8 per class; `--json` gets them all.
    #[arg(long, value_name = "CELL_M", allow_hyphen_values = true)]
    hot_spots: Option<f64>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let sensor = a.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let mut sequences = drow_core::dataset::load_sequences(&a.data, sensor.as_ref())?;
    let mut detections = drow_core::detections::read_jsonl(&a.detections)?;
    if let Some(text) = &a.region {
        let region = Region::parse(text)?;
        let (labels, dets) = region.restrict(&mut sequences, &mut detections);
        println!("region x {:?} y {:?} m: left out {labels} labels and {dets} detections outside it", region.x, region.y);
    }
    let report = evaluate(&sequences, &detections, &a.radius).with_context(|| format!("scoring {}", a.detections.display()))?;
    print!("{}", report.table());
    let hot_spots = a.hot_spots.map(|cell| report.hot_spots(cell).map(|spots| (cell, spots))).transpose()?;
    if let Some((cell, spots)) = &hot_spots {
        print!("{}", hot_spots_table(spots, *cell, 8));
    }
    if let Some(path) = &a.curves {
        let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        report.write_csv(std::io::BufWriter::new(file)).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!("wrote {}", path.display());
    }
    if let Some(path) = &a.json {
        let mut json = report.to_json();
        if let Some((cell, spots)) = &hot_spots {
            json["hot_spots"] = serde_json::json!({"cell_m": cell, "scopes": spots});
        }
        let text = serde_json::to_string_pretty(&json)? + "\n";
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!("wrote {}", path.display());
    }
    if let Some(path) = &a.plot {
        plot_pr(&report, path)?;
        tracing::info!("wrote {}", path.display());
    }
    Ok(())
}
