//! Drawing frames of a sequence: scan returns in the DROW x/y frame (x right, y forward),
//! the frame's labels as circles of their class radius (the association radii of
//! Sec. III-B: wheelchair 0.6 m, walker 0.4 m, person 0.35 m), detections as crosses with
//! their class colour and score, and `drow track`'s tracks: a ring in a colour per identity with
//! its id and score, a velocity arrow to where the track will be in `arrow_s` seconds, and a trail of its
//! last positions. One frame as PNG ([`render_frame`]), a run of frames as an animated GIF at
//! the recording's pace ([`render_gif`]).
//!
//! Tracks carry their position in the frame's sensor frame (DROW convention) and their velocity
//! and past positions in the odometry frame; both are brought into the current sensor frame with
//! the frame's odometry pose ([`Sequence::pose_at`], identity without odometry), as
//! `drow_core::track::Track::in_sensor_frame` does.

use crate::plot::{class_colour, register_fonts};
use drow_core::dataset::{Class, Sequence};
use drow_core::detections::Detection;
use drow_core::error::{Error, Result};
use drow_core::geometry::{rphi_to_xy, ros_to_drow};
use drow_core::pose::Pose;
use drow_core::sensor::is_no_return;
use drow_core::targets::ClassRadii;
use drow_core::track::{TrackRecord, TrackState};
use nalgebra::{Point2, Vector2};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::ops::Range;
use std::path::Path;

/// How a frame is drawn.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Image size in pixels.
    pub size: (u32, u32),
    /// Half-width of the view in metres; `None` fits the returns (up to the sensor's range).
    pub extent_m: Option<f64>,
    /// Also draw tentative tracks (dashed, thin); confirmed ones are always drawn.
    pub tentative: bool,
    /// Seconds of past positions drawn behind each track (0: none).
    pub trail_s: f64,
    /// The velocity arrow ends where the track will be after this many seconds.
    pub arrow_s: f64,
    /// Only detections whose foreground probability (1 - background) is at least this.
    pub min_confidence: f64,
    /// Only tracks of at least this score (`drow_core::track`: support times motion).
    pub min_score: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { size: (1000, 800), extent_m: None, tentative: false, trail_s: 2.0, arrow_s: 1.0, min_confidence: 0.0, min_score: 0.0 }
    }
}

/// What is drawn over the scans of one sequence: its detections and tracks, indexed by frame.
pub struct Scene<'a> {
    seq: &'a Sequence,
    detections: BTreeMap<u64, Vec<&'a Detection>>,
    tracks: BTreeMap<u64, Vec<&'a TrackRecord>>,
    /// Per track id: (scan time, odometry-frame position), in time order.
    history: HashMap<u64, Vec<(f64, f64, f64)>>,
}

impl<'a> Scene<'a> {
    /// The scene of `seq`: of `detections` and `tracks` only those of this sequence (by name) and
    /// of one of its scans (by `seq`) are kept.
    pub fn new(seq: &'a Sequence, detections: &'a [Detection], tracks: &'a [TrackRecord]) -> Self {
        let mut scene = Scene { seq, detections: BTreeMap::new(), tracks: BTreeMap::new(), history: HashMap::new() };
        for d in detections.iter().filter(|d| d.sequence == seq.name) {
            scene.detections.entry(d.seq).or_default().push(d);
        }
        for t in tracks.iter().filter(|t| t.sequence == seq.name) {
            let Some(row) = seq.row_of_seq(t.seq) else { continue };
            scene.tracks.entry(t.seq).or_default().push(t);
            scene.history.entry(t.id).or_default().push((seq.scans[row].time, t.x_odom, t.y_odom));
        }
        for h in scene.history.values_mut() {
            h.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        scene
    }

    pub fn sequence(&self) -> &Sequence {
        self.seq
    }

    fn check_row(&self, row: usize) -> Result<()> {
        if row < self.seq.scans.len() {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "frame {row} is out of range: {} has {} scans",
                self.seq.prefix.display(),
                self.seq.scans.len()
            )))
        }
    }

    /// The returns of scan `row`, DROW x/y.
    fn returns(&self, row: usize) -> Vec<(f64, f64)> {
        self.seq.scans[row]
            .ranges
            .iter()
            .enumerate()
            .filter(|(_, r)| !is_no_return(**r))
            .map(|(i, &r)| rphi_to_xy(r as f64, self.seq.sensor.beam_angle(i)))
            .collect()
    }

    fn labels(&self, row: usize) -> Vec<(Class, (f64, f64))> {
        self.seq
            .labels_at(row)
            .map(|l| l.iter().map(|(c, (r, phi))| (c, rphi_to_xy(r, phi))).collect())
            .unwrap_or_default()
    }

    /// What the view of frame `row` fits: its returns, labels and drawn tracks.
    fn extent_points(&self, row: usize, opts: &RenderOptions) -> Vec<(f64, f64)> {
        let mut points = self.returns(row);
        points.extend(self.labels(row).into_iter().map(|(_, p)| p));
        points.extend(self.tracks_at(row, opts).into_iter().map(|t| t.p));
        points
    }

    /// The tracks drawn on frame `row`, in its sensor frame.
    fn tracks_at(&self, row: usize, opts: &RenderOptions) -> Vec<DrawnTrack> {
        let scan = &self.seq.scans[row];
        let pose = self.seq.pose_at(row).unwrap_or_else(Pose::identity);
        let Some(records) = self.tracks.get(&scan.seq) else { return Vec::new() };
        records
            .iter()
            .filter(|t| (opts.tentative || t.state == TrackState::Confirmed) && t.score >= opts.min_score)
            .map(|t| {
                let v = velocity_in_sensor_frame(&pose, t.vx, t.vy);
                let trail = if opts.trail_s > 0.0 {
                    self.history[&t.id]
                        .iter()
                        .filter(|(time, _, _)| *time <= scan.time && *time >= scan.time - opts.trail_s)
                        .map(|&(_, x, y)| odom_to_sensor(&pose, x, y))
                        .collect()
                } else {
                    Vec::new()
                };
                DrawnTrack { id: t.id, confirmed: t.state == TrackState::Confirmed, score: t.score, p: (t.x, t.y), v, trail }
            })
            .collect()
    }
}

struct DrawnTrack {
    id: u64,
    confirmed: bool,
    score: f64,
    p: (f64, f64),
    v: (f64, f64),
    trail: Vec<(f64, f64)>,
}

/// A point of the odometry frame in the DROW sensor frame of `pose`.
fn odom_to_sensor(pose: &Pose, x: f64, y: f64) -> (f64, f64) {
    let p = pose.inverse_transform_point(&Point2::new(x, y));
    ros_to_drow(p.x, p.y)
}

/// A velocity of the odometry frame in the DROW sensor frame of `pose` (rotation only).
fn velocity_in_sensor_frame(pose: &Pose, vx: f64, vy: f64) -> (f64, f64) {
    let v = pose.rotation.inverse_transform_vector(&Vector2::new(vx, vy));
    ros_to_drow(v.x, v.y)
}

/// Colour of track `id`: distinct from the class colours of labels and detections.
pub fn track_colour(id: u64) -> RGBColor {
    const COLOURS: [RGBColor; 8] = [
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(23, 190, 207),
        RGBColor(227, 119, 194),
        RGBColor(140, 86, 75),
        RGBColor(188, 189, 34),
        RGBColor(0, 128, 128),
        RGBColor(90, 60, 160),
    ];
    COLOURS[(id % COLOURS.len() as u64) as usize]
}

const POINT_GREY: RGBColor = RGBColor(40, 40, 40);
const MESH_GREY: RGBColor = RGBColor(235, 235, 235);

fn draw_error(out: &Path, e: impl std::fmt::Display) -> Error {
    Error::format(out, format!("drawing failed: {e}"))
}

/// Renders scan `row` of the scene's sequence into the PNG `out`.
pub fn render_frame(scene: &Scene, row: usize, out: &Path, opts: &RenderOptions) -> Result<()> {
    scene.check_row(row)?;
    let view = view(scene.extent_points(row, opts).into_iter(), scene.seq.sensor.max_range_m, opts);
    register_fonts();
    let root = BitMapBackend::new(out, opts.size).into_drawing_area();
    draw(&root, scene, row, view, opts).map_err(|e| draw_error(out, e))?;
    root.present().map_err(|e| draw_error(out, e))?;
    Ok(())
}

/// What [`render_gif`] wrote.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GifReport {
    pub frames: usize,
    /// Sum of the frame delays, seconds.
    pub duration_s: f64,
    pub bytes: u64,
}

/// Renders scans `rows` of the scene's sequence into the animated GIF `out` (looping), each
/// frame shown until the next scan's time stamp (the sensor's `rate_hz` where the stamps do not
/// increase); one view for all frames, so the room stands still. One fixed palette; the
/// pixels a frame does not change are transparent, which keeps the file small.
pub fn render_gif(scene: &Scene, rows: Range<usize>, out: &Path, opts: &RenderOptions) -> Result<GifReport> {
    let n = scene.seq.scans.len();
    if rows.is_empty() {
        return Err(Error::Invalid(format!("frames {}..{}: empty range", rows.start, rows.end)));
    }
    if rows.end > n {
        return Err(Error::Invalid(format!(
            "frames {}..{} are out of range: {} has {n} scans (rows 0..{n})",
            rows.start,
            rows.end,
            scene.seq.prefix.display()
        )));
    }
    let (w, h) = opts.size;
    let (gw, gh) = (u16::try_from(w), u16::try_from(h));
    let (Ok(gw), Ok(gh)) = (gw, gh) else {
        return Err(Error::Invalid(format!("GIF size {w}x{h}: at most 65535 pixels a side")));
    };
    let view = gif_view(scene, rows.clone(), opts);
    let delays = frame_delays_cs(scene.seq, rows.clone());

    let mut quantizer = Quantizer::new();
    let file = std::fs::File::create(out).map_err(|e| Error::io(out, e))?;
    let gif_error = |e: gif::EncodingError| match e {
        gif::EncodingError::Io(io) => Error::io(out, io),
        other => Error::format(out, format!("writing GIF: {other}")),
    };
    let mut encoder = gif::Encoder::new(std::io::BufWriter::new(file), gw, gh, &quantizer.flat_palette()).map_err(gif_error)?;
    encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_error)?;

    register_fonts();
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    let mut previous: Option<Vec<u8>> = None;
    for (k, row) in rows.enumerate() {
        {
            let root = BitMapBackend::with_buffer(&mut rgb, opts.size).into_drawing_area();
            draw(&root, scene, row, view, opts).map_err(|e| draw_error(out, e))?;
            root.present().map_err(|e| draw_error(out, e))?;
        }
        let indices: Vec<u8> = rgb.chunks_exact(3).map(|c| quantizer.index([c[0], c[1], c[2]])).collect();
        let mut frame = match &previous {
            None => gif::Frame { width: gw, height: gh, buffer: std::borrow::Cow::Borrowed(&indices[..]), ..Default::default() },
            Some(prev) => changed_part(prev, &indices, gw, gh),
        };
        frame.delay = delays[k];
        frame.dispose = gif::DisposalMethod::Keep;
        encoder.write_frame(&frame).map_err(gif_error)?;
        drop(frame);
        previous = Some(indices);
    }
    let mut writer = encoder.into_inner().map_err(gif_error)?;
    std::io::Write::flush(&mut writer).map_err(|e| Error::io(out, e))?;
    drop(writer);
    let bytes = std::fs::metadata(out).map_err(|e| Error::io(out, e))?.len();
    Ok(GifReport { frames: delays.len(), duration_s: delays.iter().map(|&d| f64::from(d) / 100.0).sum(), bytes })
}

/// The GIF frame that turns `prev` into `next`: the bounding box of the changed pixels, the
/// unchanged ones inside it transparent (a 1x1 transparent frame when nothing changed).
fn changed_part(prev: &[u8], next: &[u8], w: u16, h: u16) -> gif::Frame<'static> {
    let (w, h) = (usize::from(w), usize::from(h));
    let (mut x0, mut x1, mut y0, mut y1) = (w, 0, h, 0);
    for y in 0..h {
        for x in 0..w {
            if prev[y * w + x] != next[y * w + x] {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
        }
    }
    let (x0, x1, y0, y1) = if x0 > x1 { (0, 0, 0, 0) } else { (x0, x1, y0, y1) };
    let mut buffer = Vec::with_capacity((x1 - x0 + 1) * (y1 - y0 + 1));
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (p, q) = (prev[y * w + x], next[y * w + x]);
            buffer.push(if p == q { TRANSPARENT } else { q });
        }
    }
    gif::Frame {
        left: x0 as u16,
        top: y0 as u16,
        width: (x1 - x0 + 1) as u16,
        height: (y1 - y0 + 1) as u16,
        transparent: Some(TRANSPARENT),
        buffer: std::borrow::Cow::Owned(buffer),
        ..Default::default()
    }
}

/// Each frame's delay in centiseconds: until the next scan's stamp, rounded so that the
/// rounding errors do not add up; the last frame (and every frame where the stamps do not
/// increase) lasts one sensor period. At least 2 cs, which viewers show as given.
fn frame_delays_cs(seq: &Sequence, rows: Range<usize>) -> Vec<u16> {
    let period = 1.0 / seq.sensor.rate_hz;
    let times: Vec<f64> = rows.clone().map(|r| seq.scans[r].time).collect();
    let steps: Vec<f64> = (0..times.len())
        .map(|k| {
            let dt = times.get(k + 1).map_or(f64::NAN, |t| t - times[k]);
            // A gap of more than 10 periods (a dropout) is shown as one period.
            if dt.is_finite() && dt > 0.0 && dt < 10.0 * period { dt } else { period }
        })
        .collect();
    let (mut elapsed, mut shown_cs) = (0.0, 0i64);
    steps
        .iter()
        .map(|dt| {
            elapsed += dt;
            let d = ((elapsed * 100.0).round() as i64 - shown_cs).clamp(2, i64::from(u16::MAX));
            shown_cs += d;
            d as u16
        })
        .collect()
}

/// The palette index of "unchanged since the last frame".
const TRANSPARENT: u8 = 255;

/// One fixed palette for every frame: white, greys, and each class and track colour blended
/// with white (the anti-aliased edges of its lines and text); a pixel takes the nearest entry.
struct Quantizer {
    palette: Vec<[u8; 3]>,
    cache: HashMap<[u8; 3], u8>,
}

impl Quantizer {
    fn new() -> Self {
        let mut palette: Vec<[u8; 3]> = Vec::new();
        for g in (0..=255u32).step_by(15).chain([POINT_GREY.0.into(), MESH_GREY.0.into(), 102, 245]) {
            palette.push([g as u8; 3]);
        }
        let colours: Vec<RGBColor> = (0..4).map(class_colour).chain((0..8).map(track_colour)).collect();
        for c in colours {
            for k in 1..=8u32 {
                let blend = |v: u8| (255 - (255 - u32::from(v)) * k / 8) as u8;
                palette.push([blend(c.0), blend(c.1), blend(c.2)]);
            }
        }
        palette.dedup();
        assert!(palette.len() < usize::from(TRANSPARENT));
        palette.resize(usize::from(TRANSPARENT) + 1, [255, 255, 255]);
        Quantizer { palette, cache: HashMap::new() }
    }

    fn flat_palette(&self) -> Vec<u8> {
        self.palette.iter().flatten().copied().collect()
    }

    fn index(&mut self, c: [u8; 3]) -> u8 {
        if let Some(&i) = self.cache.get(&c) {
            return i;
        }
        let d = |p: &[u8; 3]| (0..3).map(|k| (i32::from(p[k]) - i32::from(c[k])).pow(2)).sum::<i32>();
        let i = (0..TRANSPARENT).min_by_key(|&i| d(&self.palette[usize::from(i)])).unwrap_or(0);
        self.cache.insert(c, i);
        i
    }
}

/// What a GIF holds, read back with the `gif` crate: for tests and checks.
#[derive(Clone, Debug, PartialEq)]
pub struct GifSummary {
    pub width: u16,
    pub height: u16,
    /// Each frame's delay, centiseconds.
    pub delays_cs: Vec<u16>,
}

/// Decodes the GIF `path` (every frame) and summarises it.
pub fn read_gif(path: &Path) -> Result<GifSummary> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::Indexed);
    let bad = |e: gif::DecodingError| Error::format(path, format!("not a readable GIF: {e}"));
    let mut decoder = options.read_info(std::io::BufReader::new(file)).map_err(bad)?;
    let (width, height) = (decoder.width(), decoder.height());
    let mut delays_cs = Vec::new();
    while let Some(frame) = decoder.read_next_frame().map_err(bad)? {
        delays_cs.push(frame.delay);
    }
    Ok(GifSummary { width, height, delays_cs })
}

/// Draws frame `row` of `scene` onto `root` with the view `view`.
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    scene: &Scene,
    row: usize,
    view: View,
    opts: &RenderOptions,
) -> std::result::Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let seq = scene.seq;
    let scan = &seq.scans[row];
    let points = scene.returns(row);
    let labels = scene.labels(row);
    let frame_dets: Vec<&Detection> = scene
        .detections
        .get(&scan.seq)
        .map_or(&[][..], |v| v)
        .iter()
        .copied()
        .filter(|d| 1.0 - d.probs[0] >= opts.min_confidence)
        .collect();
    let tracks = scene.tracks_at(row, opts);
    let ((x0, x1), (y0, y1)) = view;

    root.fill(&WHITE).map_err(err)?;
    let labelled = if seq.labels_at(row).is_some() { "labelled" } else { "unlabelled" };
    let caption = format!(
        "{}  row {row}  seq {}  t={:.2}s  {} ({} beams)  {labelled}",
        seq.name, scan.seq, scan.time, seq.sensor.name, seq.sensor.n_beams
    );
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("x [m] (right)")
        .y_desc("y [m] (forward)")
        .light_line_style(MESH_GREY)
        .draw()
        .map_err(err)?;

    // Trails under everything else.
    for t in tracks.iter().filter(|t| t.trail.len() > 1) {
        chart.draw_series(std::iter::once(PathElement::new(t.trail.clone(), track_colour(t.id).mix(0.5).stroke_width(2)))).map_err(err)?;
    }
    chart.draw_series(points.iter().map(|&p| Circle::new(p, 2, POINT_GREY.filled()))).map_err(err)?;
    // The sensor: a small triangle pointing forward.
    chart
        .draw_series(std::iter::once(Polygon::new(vec![(0.0, 0.25), (-0.15, -0.1), (0.15, -0.1)], BLACK.mix(0.6).filled())))
        .map_err(err)?;

    for &(class, (x, y)) in &labels {
        let colour = class_colour(class.index());
        let r = ClassRadii::default().of(class);
        chart.draw_series(std::iter::once(PathElement::new(ring((x, y), r, 48), colour.stroke_width(2)))).map_err(err)?;
    }

    for d in &frame_dets {
        let class = Class::likeliest_foreground(&d.probs).index();
        let score = d.probs[class];
        let colour = class_colour(class);
        let s = 0.15;
        for seg in [[(d.x - s, d.y - s), (d.x + s, d.y + s)], [(d.x - s, d.y + s), (d.x + s, d.y - s)]] {
            chart.draw_series(std::iter::once(PathElement::new(seg.to_vec(), colour.stroke_width(3)))).map_err(err)?;
        }
        chart
            .draw_series(std::iter::once(Text::new(format!("{score:.2}"), (d.x + s, d.y + s), ("sans-serif", 13).into_font().color(&colour))))
            .map_err(err)?;
    }

    for t in &tracks {
        let colour = track_colour(t.id);
        let r = 0.3;
        let circle = ring(t.p, r, 36);
        if t.confirmed {
            chart.draw_series(std::iter::once(PathElement::new(circle, colour.stroke_width(3)))).map_err(err)?;
        } else {
            // Dashed: every other segment.
            chart
                .draw_series(circle.windows(2).step_by(2).map(|s| PathElement::new(s.to_vec(), colour.stroke_width(1))))
                .map_err(err)?;
        }
        let tip = (t.p.0 + t.v.0 * opts.arrow_s, t.p.1 + t.v.1 * opts.arrow_s);
        let length = ((tip.0 - t.p.0).powi(2) + (tip.1 - t.p.1).powi(2)).sqrt();
        if length > 0.05 {
            let head = 0.12f64.min(length / 2.0);
            let (ux, uy) = ((tip.0 - t.p.0) / length, (tip.1 - t.p.1) / length);
            let barb = |a: f64| (tip.0 - head * (ux * a.cos() - uy * a.sin()), tip.1 - head * (ux * a.sin() + uy * a.cos()));
            let style = colour.stroke_width(2);
            chart.draw_series(std::iter::once(PathElement::new(vec![t.p, tip], style))).map_err(err)?;
            chart.draw_series(std::iter::once(PathElement::new(vec![barb(0.5), tip, barb(-0.5)], style))).map_err(err)?;
        }
        let font = ("sans-serif", 15).into_font().color(&colour);
        chart.draw_series(std::iter::once(Text::new(format!("#{} {:.2}", t.id, t.score), (t.p.0 + r * 0.8, t.p.1 - r * 0.8), font))).map_err(err)?;
    }

    // Legend: the class colours and what the marks mean, on a white box over the plot.
    let lines = if scene.tracks.is_empty() { 4 } else { 5 };
    root.draw(&Rectangle::new([(64, 50), (620, 52 + 18 * lines)], WHITE.mix(0.85).filled())).map_err(err)?;
    let legend = [
        (Class::Person, "person (label: circle r=0.35 m)"),
        (Class::Walker, "walker (r=0.4 m)"),
        (Class::Wheelchair, "wheelchair (r=0.6 m)"),
    ];
    for (k, (class, text)) in legend.iter().enumerate() {
        let y = 60 + 18 * k as i32;
        root.draw(&Text::new(*text, (70, y), ("sans-serif", 14).into_font().color(&class_colour(class.index())))).map_err(err)?;
    }
    let mut note = format!("{} returns, {} labels, {} detections (x = detection", points.len(), labels.len(), frame_dets.len());
    if opts.min_confidence > 0.0 {
        note += &format!(", 1 - background >= {}", opts.min_confidence);
    }
    note += ")";
    root.draw(&Text::new(note, (70, 60 + 18 * 3), ("sans-serif", 14).into_font().color(&POINT_GREY))).map_err(err)?;
    if !scene.tracks.is_empty() {
        let confirmed = tracks.iter().filter(|t| t.confirmed).count();
        let mut note = format!("{confirmed} confirmed tracks (ring, #id score; arrow: position in {} s", opts.arrow_s);
        if opts.trail_s > 0.0 {
            note += &format!("; line: last {} s", opts.trail_s);
        }
        note += ")";
        if opts.tentative {
            note += &format!(", {} tentative (dashed)", tracks.len() - confirmed);
        }
        if opts.min_score > 0.0 {
            note += &format!(", score >= {}", opts.min_score);
        }
        root.draw(&Text::new(note, (70, 60 + 18 * 4), ("sans-serif", 14).into_font().color(&POINT_GREY))).map_err(err)?;
    }
    Ok(())
}

/// A closed polygon of `n` segments around `c` with radius `r`.
fn ring(c: (f64, f64), r: f64, n: usize) -> Vec<(f64, f64)> {
    (0..=n)
        .map(|k| {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect()
}

/// Pixels at the top of the plot that the legend covers.
const LEGEND_PX: f64 = 115.0;

/// The x and y ranges of a view: ((x0, x1), (y0, y1)), metres.
type View = ((f64, f64), (f64, f64));

/// x0, x1, y0, y1 of the points within `limit` of the sensor on both axes, and at least of
/// the sensor's surroundings.
fn bounds(points: impl Iterator<Item = (f64, f64)>, limit: f64) -> [f64; 4] {
    let (mut x0, mut x1, mut y0, mut y1) = (-1.0f64, 1.0f64, -0.5f64, 1.0f64);
    for (x, y) in points {
        if x.abs() <= limit && y.abs() <= limit {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    [x0, x1, y0, y1]
}

/// How far from the sensor the view reaches at most.
fn limit(max_range: f64, opts: &RenderOptions) -> f64 {
    opts.extent_m.unwrap_or(max_range.min(15.0))
}

/// The view of `points`, with equal scale on both axes.
fn view(points: impl Iterator<Item = (f64, f64)>, max_range: f64, opts: &RenderOptions) -> View {
    fit(bounds(points, limit(max_range, opts)), opts)
}

/// The view of an animation: the median of the frames' bounds of their returns (a stray far
/// return in one frame does not zoom every frame out), widened to every label and drawn track.
fn gif_view(scene: &Scene, rows: Range<usize>, opts: &RenderOptions) -> View {
    let limit = limit(scene.seq.sensor.max_range_m, opts);
    let per_frame: Vec<[f64; 4]> = rows.clone().map(|row| bounds(scene.returns(row).into_iter(), limit)).collect();
    let median = |k: usize| {
        let mut v: Vec<f64> = per_frame.iter().map(|b| b[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let marks = bounds(
        rows.flat_map(|row| {
            let mut marks: Vec<(f64, f64)> = scene.labels(row).into_iter().map(|(_, p)| p).collect();
            marks.extend(scene.tracks_at(row, opts).into_iter().map(|t| t.p));
            marks
        }),
        limit,
    );
    fit([median(0).min(marks[0]), median(1).max(marks[1]), median(2).min(marks[2]), median(3).max(marks[3])], opts)
}

/// The view of bounds `[x0, x1, y0, y1]`: padded, with equal scale on both axes.
fn fit([x0, x1, y0, y1]: [f64; 4], opts: &RenderOptions) -> View {
    let (x0, x1, y0, y1) = match opts.extent_m {
        Some(e) => (-e, e, y0.max(-e), e),
        None => (x0, x1, y0, y1),
    };
    let pad = 0.5;
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    // Equal metres per pixel: widen the narrower axis around its centre. The top rows of the
    // plot are the legend's (where the image is tall enough to spare them).
    let (w, h) = ((opts.size.0 as f64 - 80.0).max(1.0), (opts.size.1 as f64 - 90.0).max(1.0));
    let legend = if h >= 3.0 * LEGEND_PX { LEGEND_PX } else { 0.0 };
    let scale = ((x1 - x0) / w).max((y1 - y0) / (h - legend));
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    (x0, x1) = (cx - scale * w / 2.0, cx + scale * w / 2.0);
    (y0, y1) = (cy - scale * (h - legend) / 2.0, cy + scale * (h - legend) / 2.0 + scale * legend);
    ((x0, x1), (y0, y1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use drow_core::dataset::{FrameLabels, Odom, Scan};
    use drow_core::sensor::SensorProfile;

    fn sequence(frames: usize) -> Sequence {
        let mut sensor = SensorProfile::drow_s300();
        sensor.n_beams = 5;
        sensor.rate_hz = 10.0;
        let scans = (0..frames)
            .map(|k| Scan { seq: 7 + k as u64, time: 0.5 + 0.1 * k as f64, ranges: vec![1.0, 2.0 + 0.1 * k as f32, 29.96, 2.5, 3.0] })
            .collect();
        let mut labels = std::collections::BTreeMap::new();
        labels.insert(7, FrameLabels { persons: vec![(2.0, 0.1)], ..Default::default() });
        Sequence { name: "s".into(), prefix: "s".into(), sensor, scans, labels, odom: None }
    }

    fn track(seq: u64, id: u64, state: TrackState, x: f64, y: f64) -> TrackRecord {
        let (x_odom, y_odom) = drow_core::geometry::drow_to_ros(x, y);
        TrackRecord {
            sequence: "s".into(),
            seq,
            id,
            state,
            x,
            y,
            x_odom,
            y_odom,
            vx: 0.5,
            vy: 0.0,
            probs: [0.1, 0.0, 0.0, 0.9],
            score: 0.8,
            hits: 5,
            age_s: 1.0,
        }
    }

    #[test]
    fn renders_a_png_and_rejects_a_bad_row() {
        let seq = sequence(1);
        let det = Detection { sequence: "s".into(), seq: 7, x: 0.0, y: 2.0, probs: [0.1, 0.0, 0.0, 0.9], votes: None };
        let tracks = [track(7, 3, TrackState::Confirmed, 0.0, 2.0), track(7, 4, TrackState::Tentative, 1.0, 2.0)];
        let dets = [det];
        let scene = Scene::new(&seq, &dets, &tracks);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("f.png");
        render_frame(&scene, 0, &out, &RenderOptions::default()).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        render_frame(&scene, 0, &out, &RenderOptions { tentative: true, ..Default::default() }).unwrap();
        let e = render_frame(&scene, 3, &out, &RenderOptions::default()).unwrap_err().to_string();
        assert!(e.contains("frame 3") && e.contains("1 scans"), "{e}");
    }

    #[test]
    fn tracks_are_drawn_in_the_current_sensor_frame() {
        let mut seq = sequence(3);
        // The robot turned 90 degrees left and moved 1 m forward by the last frame.
        let pose = drow_core::pose::pose(1.0, 0.0, std::f64::consts::FRAC_PI_2);
        seq.odom = Some(vec![
            Odom { seq: 0, time: 0.0, pose: Pose::identity() },
            Odom { seq: 1, time: 0.6, pose: Pose::identity() },
            Odom { seq: 2, time: 0.7, pose },
            Odom { seq: 3, time: 5.0, pose },
        ]);
        // A track at odometry (3, 0) moving +x (forward of the start) at 0.5 m/s.
        let mut tracks = Vec::new();
        for (k, state) in [TrackState::Tentative, TrackState::Confirmed, TrackState::Confirmed].into_iter().enumerate() {
            let mut t = track(7 + k as u64, 1, state, 0.0, 0.0);
            (t.x_odom, t.y_odom) = (3.0, 0.0);
            tracks.push(t);
        }
        let scene = Scene::new(&seq, &[], &tracks);
        let opts = RenderOptions::default();
        let drawn = scene.tracks_at(2, &opts);
        assert_eq!(drawn.len(), 1);
        // Odometry +x is the sensor's right now: DROW x > 0; (3, 0) lies 2 m to the right.
        let (vx, vy) = drawn[0].v;
        assert!((vx - 0.5).abs() < 1e-9 && vy.abs() < 1e-9, "{:?}", drawn[0].v);
        assert_eq!(drawn[0].trail.len(), 3, "the trail starts in the tentative frames");
        let (tx, ty) = drawn[0].trail[0];
        assert!((tx - 2.0).abs() < 1e-9 && ty.abs() < 1e-9, "{:?}", drawn[0].trail);
        assert!(scene.tracks_at(0, &opts).is_empty(), "tentative tracks only on request");
        assert_eq!(scene.tracks_at(0, &RenderOptions { tentative: true, ..opts.clone() }).len(), 1);
        assert!(scene.tracks_at(2, &RenderOptions { min_score: 0.9, ..opts }).is_empty(), "score 0.8 < 0.9");
    }

    #[test]
    fn writes_a_gif_at_the_recordings_pace_that_decodes_to_the_frames() {
        let seq = sequence(6);
        let tracks: Vec<TrackRecord> = (0..6).map(|k| track(7 + k, 2, TrackState::Confirmed, 0.2 * k as f64, 2.0)).collect();
        let scene = Scene::new(&seq, &[], &tracks);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a.gif");
        let opts = RenderOptions { size: (320, 240), ..Default::default() };
        let report = render_gif(&scene, 1..6, &out, &opts).unwrap();
        assert_eq!(report.frames, 5);
        let summary = read_gif(&out).unwrap();
        assert_eq!((summary.width, summary.height), (320, 240));
        assert_eq!(summary.delays_cs, vec![10; 5], "scans 0.1 s apart");
        assert_eq!(report.bytes, std::fs::metadata(&out).unwrap().len());

        // The composited frames are the quantised renderings of each frame alone.
        let view = gif_view(&scene, 1..6, &opts);
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::Indexed);
        let mut decoder = options.read_info(std::fs::File::open(&out).unwrap()).unwrap();
        let mut canvas = vec![0u8; 320 * 240];
        let mut quantizer = Quantizer::new();
        for row in 1..6 {
            let f = decoder.read_next_frame().unwrap().unwrap();
            for y in 0..usize::from(f.height) {
                for x in 0..usize::from(f.width) {
                    let i = f.buffer[y * usize::from(f.width) + x];
                    if Some(i) != f.transparent {
                        canvas[(y + usize::from(f.top)) * 320 + x + usize::from(f.left)] = i;
                    }
                }
            }
            let mut rgb = vec![0u8; 320 * 240 * 3];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, (320, 240)).into_drawing_area();
                register_fonts();
                draw(&root, &scene, row, view, &opts).unwrap();
                root.present().unwrap();
            }
            let want: Vec<u8> = rgb.chunks_exact(3).map(|c| quantizer.index([c[0], c[1], c[2]])).collect();
            assert!(canvas == want, "frame of row {row} differs");
        }

        let e = render_gif(&scene, 4..9, &out, &opts).unwrap_err().to_string();
        assert!(e.contains("4..9") && e.contains("6 scans"), "{e}");
        let e = render_gif(&scene, 3..3, &out, &opts).unwrap_err().to_string();
        assert!(e.contains("empty"), "{e}");
        let e = render_gif(&scene, 0..2, &dir.path().join("no/such/dir/a.gif"), &opts).unwrap_err().to_string();
        assert!(e.contains("no/such/dir/a.gif"), "{e}");
    }

    #[test]
    fn delays_keep_the_pace_without_drift() {
        let mut seq = sequence(10);
        for (k, s) in seq.scans.iter_mut().enumerate() {
            s.time = k as f64 / 7.5;
        }
        seq.sensor.rate_hz = 7.5;
        let d = frame_delays_cs(&seq, 0..10);
        assert!(d.iter().all(|&c| c == 13 || c == 14), "{d:?}");
        let total: u32 = d.iter().map(|&c| u32::from(c)).sum();
        assert_eq!(total, 133, "10 frames at 7.5 Hz: {d:?}");
        seq.scans[5].time = seq.scans[4].time; // a repeated stamp lasts one period
        assert_eq!(frame_delays_cs(&seq, 4..6)[0], 13);
    }

    #[test]
    fn view_keeps_equal_scale() {
        let ((x0, x1), (y0, y1)) = view([(5.0, 1.0), (-2.0, 8.0)].into_iter(), 30.0, &RenderOptions::default());
        let opts = RenderOptions::default();
        let sx = (x1 - x0) / (opts.size.0 as f64 - 80.0);
        let sy = (y1 - y0) / (opts.size.1 as f64 - 90.0);
        assert!((sx - sy).abs() < 1e-9 && x0 < -2.0 && x1 > 5.0 && y1 > 8.0);
    }
}
