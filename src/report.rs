//! Reports of a run for people and spreadsheets: `labflow report RUN.mcap --out DIR` and
//! `labflow dry-run ... --report DIR`. From a recording (read by `labflow_runtime::record`):
//! `steps.csv` (every step attempt), `placements.csv` (every transfer: a pick and the place after
//! it, with the commanded coordinates, the simulator's errors and the durations), `gantt.svg`
//! (one row per device, a bar per step) and `path-<arm>.svg` (each arm's picks and drops in the
//! table plane); from a Monte Carlo, `handover-<station>.svg` (a histogram of the placement
//! error at each station). Tables through the `csv` crate, plots through `plotters` (SVG). The
//! dry-run's own tables (`--format csv`, its timeline; `--placements-csv`) are written here by the
//! same writer, the placements from the run's recording as `labflow report` reads them, so their
//! columns are the report's.

use crate::output::{errln, outln};
use labflow_runtime::dryrun::MonteCarlo;
use labflow_runtime::exec::TimelineEntry;
use labflow_runtime::record::{self, RecordedPlacement, Recording, Transfer};
use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The plots' size, pixels.
const WIDE: (u32, u32) = (960, 540);
const SQUARE: (u32, u32) = (720, 720);

const DONE: RGBColor = RGBColor(66, 122, 186);
const FAILED: RGBColor = RGBColor(208, 58, 50);
const OTHER: RGBColor = RGBColor(150, 150, 150);
const PICK: RGBColor = RGBColor(46, 140, 70);
const DROP: RGBColor = RGBColor(208, 58, 50);

/// `labflow report RUN.mcap --out DIR`.
pub fn report(path: &Path, out: &Path) -> i32 {
    let recording = match crate::recording::open_labflow(path) {
        Ok(r) => r,
        Err(code) => return code,
    };
    if !recording.complete {
        let why = recording.cut.as_deref().map(|c| format!(" ({c})")).unwrap_or_default();
        errln!("note: {} is cut off{why}: the report covers it up to its last complete chunk", path.display());
    }
    match write(&recording, out) {
        Ok(files) => {
            for file in files {
                outln!("{}", file.display());
            }
            crate::cli::EXIT_OK
        }
        Err(e) => {
            errln!("error: {e}");
            crate::cli::EXIT_USAGE
        }
    }
}

/// Writes a recording's report into `dir` (made when missing); returns the files written.
pub fn write(recording: &Recording, dir: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut files = Vec::new();
    let steps = dir.join("steps.csv");
    write_csv(&steps, recording.steps.iter().map(StepRow::of))?;
    files.push(steps);
    let transfers = recording.transfers();
    let placements = dir.join("placements.csv");
    write_csv(&placements, transfers.iter().map(PlacementRow::of))?;
    files.push(placements);
    let gantt = dir.join("gantt.svg");
    write_svg(&gantt, &gantt_svg(recording)?)?;
    files.push(gantt);
    let mut arms: Vec<&str> = Vec::new();
    for t in &transfers {
        if !arms.contains(&t.arm.as_str()) {
            arms.push(&t.arm);
        }
    }
    for arm in arms {
        let path = dir.join(format!("path-{}.svg", file_part(arm)));
        write_svg(&path, &path_svg(arm, &transfers)?)?;
        files.push(path);
    }
    Ok(files)
}

/// Writes a Monte Carlo's report into `dir`: a histogram of the placement error per station.
pub fn write_monte_carlo(result: &MonteCarlo, dir: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut files = Vec::new();
    for (station, stats) in &result.stations {
        let path = dir.join(format!("handover-{}.svg", file_part(station)));
        write_svg(&path, &histogram_svg(station, &stats.errors_mm, stats.p95_mm, result.runs)?)?;
        files.push(path);
    }
    Ok(files)
}

/// A name as a part of a file name: anything but letters, digits, `-` and `_` becomes `_`.
fn file_part(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// The one CSV writer of every table: a header from the row type's fields, then a row each.
fn csv_rows<W: std::io::Write, T: Serialize>(writer: W, rows: impl Iterator<Item = T>) -> Result<W, String> {
    let mut writer = csv::Writer::from_writer(writer);
    for row in rows {
        writer.serialize(row).map_err(|e| e.to_string())?;
    }
    writer.into_inner().map_err(|e| e.error().to_string())
}

fn write_csv<T: Serialize>(path: &Path, rows: impl Iterator<Item = T>) -> Result<(), String> {
    use std::io::Write as _;
    let fail = |e: String| format!("{}: {e}", path.display());
    let file = std::fs::File::create(path).map_err(|e| fail(e.to_string()))?;
    csv_rows(std::io::BufWriter::new(file), rows).map_err(fail)?.flush().map_err(|e| fail(e.to_string()))
}

/// `dry-run --placements-csv FILE`: a recorded run's transfers, the rows of `placements.csv`.
pub fn write_placements(recording: &Recording, path: &Path) -> Result<(), String> {
    write_csv(path, recording.transfers().iter().map(PlacementRow::of))
}

/// `dry-run --format csv`: a run's timeline as CSV, a row per entry in the timeline's order.
pub fn timeline_csv(timeline: &[TimelineEntry]) -> Result<String, String> {
    let bytes = csv_rows(Vec::new(), timeline.iter().map(TimelineRow::of))?;
    String::from_utf8(bytes).map_err(|e| e.to_string())
}

/// One row of a dry-run's timeline CSV: a step as it ran. The columns it shares with
/// `steps.csv` have the same names, units (seconds of the run's clock) and forms.
#[derive(Serialize)]
struct TimelineRow<'a> {
    step: u32,
    kind: &'a str,
    /// What it did (`sealer.run`, `pick plate from rack with r2`).
    action: &'a str,
    /// The loops around it (`repeat 2/5, s = sealer`).
    iteration: &'a str,
    line: usize,
    /// Space-separated.
    devices: String,
    start: f64,
    end: f64,
    duration: f64,
}

impl TimelineRow<'_> {
    fn of(e: &TimelineEntry) -> TimelineRow<'_> {
        TimelineRow {
            step: e.step,
            kind: e.kind,
            action: &e.action,
            iteration: &e.iteration,
            line: e.line,
            devices: e.devices.split(", ").filter(|d| !d.is_empty()).collect::<Vec<_>>().join(" "),
            start: e.start,
            end: e.start + e.duration,
            duration: e.duration,
        }
    }
}

fn write_svg(path: &Path, svg: &str) -> Result<(), String> {
    std::fs::write(path, svg).map_err(|e| format!("{}: {e}", path.display()))
}

/// One row of `steps.csv`: a step attempt. Times in seconds of the run's clock.
#[derive(Serialize)]
struct StepRow<'a> {
    step: u32,
    attempt: u64,
    kind: &'a str,
    line: usize,
    /// Space-separated.
    devices: String,
    start: f64,
    end: Option<f64>,
    duration: Option<f64>,
    /// `done`, `failed`, `body-failed`, or empty when the recording stops first.
    outcome: Option<&'a str>,
    failure: Option<&'a str>,
    reason: Option<&'a str>,
}

impl StepRow<'_> {
    fn of(s: &record::RecordedStep) -> StepRow<'_> {
        StepRow {
            step: s.step,
            attempt: s.attempt,
            kind: &s.kind,
            line: s.line,
            devices: s.devices.join(" "),
            start: s.start,
            end: s.end,
            duration: s.end.map(|e| e - s.start),
            outcome: s.outcome.as_deref(),
            failure: s.failure.as_deref(),
            reason: s.reason.as_deref(),
        }
    }
}

/// One row of `placements.csv`: a transfer. Coordinates in `world`, mm; yaw in degrees; the
/// errors are the simulator's (a dry-run): tool minus the true seat or object; times in seconds.
#[derive(Serialize)]
struct PlacementRow<'a> {
    arm: &'a str,
    item: Option<&'a str>,
    pick_step: Option<u32>,
    pick_station: Option<&'a str>,
    pick_x: Option<f64>,
    pick_y: Option<f64>,
    pick_z: Option<f64>,
    pick_start: Option<f64>,
    pick_duration: Option<f64>,
    pick_error_x: Option<f64>,
    pick_error_y: Option<f64>,
    pick_error: Option<f64>,
    /// `held` or `missed` (a pick the simulator judged), else empty.
    pick_outcome: Option<&'a str>,
    place_step: Option<u32>,
    /// The station the place was commanded at.
    station: Option<&'a str>,
    drop_x: Option<f64>,
    drop_y: Option<f64>,
    drop_z: Option<f64>,
    drop_yaw: Option<f64>,
    place_start: Option<f64>,
    place_duration: Option<f64>,
    /// Where the simulator judged the plate let go: `placement`, `stored` or `loose`, and at
    /// which station or storage.
    judged: Option<&'a str>,
    judged_at: Option<&'a str>,
    error_x: Option<f64>,
    error_y: Option<f64>,
    error_z: Option<f64>,
    position_error: Option<f64>,
    angle_error: Option<f64>,
    outcome: Option<&'a str>,
    within_tolerance: Option<bool>,
    /// From the pick's start to the place's end.
    duration: f64,
    /// The failure of the pick or the place, if one failed.
    failure: Option<String>,
}

impl PlacementRow<'_> {
    fn of(t: &Transfer) -> PlacementRow<'_> {
        let pick = t.pick.as_ref();
        let place = t.place.as_ref();
        let coordinate = |p: Option<&RecordedPlacement>, i: usize| p.map(|p| p.target[i]);
        let pick_truth = pick.and_then(|p| p.truth.as_ref());
        let truth = place.and_then(|p| p.truth.as_ref());
        let failure = [pick, place]
            .into_iter()
            .flatten()
            .find_map(|p| p.failure.as_ref().map(|f| format!("{} {}: {f}: {}", p.kind, p.step, p.reason.as_deref().unwrap_or(""))));
        PlacementRow {
            arm: &t.arm,
            item: t.item.as_deref(),
            pick_step: pick.map(|p| p.step),
            pick_station: pick.and_then(|p| p.station.as_deref()),
            pick_x: coordinate(pick, 0),
            pick_y: coordinate(pick, 1),
            pick_z: coordinate(pick, 2),
            pick_start: pick.map(|p| p.start),
            pick_duration: pick.map(|p| p.duration),
            pick_error_x: pick_truth.and_then(|t| t.error_x),
            pick_error_y: pick_truth.and_then(|t| t.error_y),
            pick_error: pick_truth.and_then(|t| t.position_error),
            pick_outcome: pick_truth.and_then(|t| t.outcome.as_deref()),
            place_step: place.map(|p| p.step),
            station: place.and_then(|p| p.station.as_deref()),
            drop_x: coordinate(place, 0),
            drop_y: coordinate(place, 1),
            drop_z: coordinate(place, 2),
            drop_yaw: coordinate(place, 3),
            place_start: place.map(|p| p.start),
            place_duration: place.map(|p| p.duration),
            judged: truth.map(|t| t.judged.as_str()),
            judged_at: truth.and_then(|t| t.at.as_deref()),
            error_x: truth.and_then(|t| t.error_x),
            error_y: truth.and_then(|t| t.error_y),
            error_z: truth.and_then(|t| t.error_z),
            position_error: truth.and_then(|t| t.position_error),
            angle_error: truth.and_then(|t| t.angle_error),
            outcome: truth.and_then(|t| t.outcome.as_deref()),
            within_tolerance: truth.and_then(|t| t.within_tolerance),
            duration: t.duration(),
            failure,
        }
    }
}

fn plot_error<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    format!("drawing a plot: {e}")
}

/// The Gantt chart: one row per device (in the order each first appears), a bar per step
/// attempt that used it, coloured by how the attempt ended.
fn gantt_svg(recording: &Recording) -> Result<String, String> {
    let devices = recording.devices();
    let rows = devices.len().max(1);
    let end = recording.steps.iter().filter_map(|s| s.end).fold(recording.duration, f64::max).max(1e-3);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, WIDE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let protocol = recording.metadata.get("protocol").map(String::as_str).unwrap_or("?");
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{protocol}: steps per device"), ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(110)
            .build_cartesian_2d(0.0..end * 1.02, (0..rows).into_segmented())
            .map_err(plot_error)?;
        // The first device at the top.
        let name = |v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(i) if *i < devices.len() => devices[devices.len() - 1 - i].clone(),
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_y_mesh()
            .x_desc("time from the start of the run (s)")
            .y_desc("device")
            .axis_desc_style(("sans-serif", 18))
            .label_style(("sans-serif", 15))
            .y_labels(rows)
            .y_label_formatter(&name)
            .draw()
            .map_err(plot_error)?;
        // How an attempt ended, as the legend says it.
        let class = |outcome: Option<&str>| match outcome {
            Some("done") => "done",
            Some("failed") => "failed",
            _ => "not ended",
        };
        for (label, colour) in [("done", DONE), ("failed", FAILED), ("not ended", OTHER)] {
            let mut bars = Vec::new();
            for step in recording.steps.iter().filter(|s| class(s.outcome.as_deref()) == label) {
                let stop = step.end.unwrap_or(recording.duration);
                for device in &step.devices {
                    let Some(i) = devices.iter().position(|d| d == device) else { continue };
                    let row = devices.len() - 1 - i;
                    let mut bar = Rectangle::new(
                        [(step.start, SegmentValue::Exact(row)), (stop.max(step.start), SegmentValue::Exact(row + 1))],
                        colour.filled(),
                    );
                    bar.set_margin(6, 6, 0, 0);
                    bars.push(bar);
                }
            }
            if bars.is_empty() {
                continue;
            }
            chart
                .draw_series(bars)
                .map_err(plot_error)?
                .label(label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// An arm's path in the table plane: its picks and drops in `world` x–y, in the order it made
/// them, the picks and the drops marked, each drop named by its station.
fn path_svg(arm: &str, transfers: &[Transfer]) -> Result<String, String> {
    let mut ordered: Vec<&RecordedPlacement> =
        transfers.iter().filter(|t| t.arm == arm).flat_map(|t| [t.pick.as_ref(), t.place.as_ref()]).flatten().collect();
    ordered.sort_by(|a, b| a.start.total_cmp(&b.start));
    let points: Vec<(f64, f64)> = ordered.iter().map(|p| (p.target[0], p.target[1])).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in &points {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    // One scale on both axes, the points framed with a margin.
    let half = ((x1 - x0).max(y1 - y0) / 2.0).max(10.0) * 1.15;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SQUARE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let picks = ordered.iter().filter(|p| p.kind == "pick").count();
        let drops = ordered.len() - picks;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{arm}: picks and drops in the table plane ({picks} picks, {drops} drops)"), ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("x in world (mm)")
            .y_desc("y in world (mm)")
            .axis_desc_style(("sans-serif", 18))
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(plot_error)?;
        chart
            .draw_series(LineSeries::new(points.clone(), OTHER.stroke_width(1)))
            .map_err(plot_error)?
            .label("path, in order")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], OTHER.stroke_width(1)));
        let at = |kind: &str| ordered.iter().filter(|p| p.kind == kind).map(|p| (p.target[0], p.target[1])).collect::<Vec<_>>();
        chart
            .draw_series(at("pick").into_iter().map(|p| Circle::new(p, 5, PICK.filled())))
            .map_err(plot_error)?
            .label("pick")
            .legend(|(x, y)| Circle::new((x + 8, y), 5, PICK.filled()));
        chart
            .draw_series(at("place").into_iter().map(|p| Cross::new(p, 6, DROP.stroke_width(2))))
            .map_err(plot_error)?
            .label("drop")
            .legend(|(x, y)| Cross::new((x + 8, y), 6, DROP.stroke_width(2)));
        let mut named: Vec<&str> = Vec::new();
        let mut names = Vec::new();
        for p in ordered.iter().filter(|p| p.kind == "place") {
            let Some(station) = p.station.as_deref() else { continue };
            if named.contains(&station) {
                continue;
            }
            named.push(station);
            names.push(Text::new(station.to_string(), (p.target[0], p.target[1]), ("sans-serif", 14).into_font()));
        }
        chart.draw_series(names).map_err(plot_error)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// A histogram of one station's placement errors over a Monte Carlo's runs.
fn histogram_svg(station: &str, errors: &[f64], p95: f64, runs: usize) -> Result<String, String> {
    let largest = errors.iter().copied().filter(|e| e.is_finite()).fold(0.0, f64::max);
    let bins = 24usize;
    let width = (largest * 1.05).max(1e-3) / bins as f64;
    let mut counts = vec![0usize; bins];
    for e in errors.iter().filter(|e| e.is_finite()) {
        let bin = ((e / width).floor().max(0.0) as usize).min(bins - 1);
        counts[bin] += 1;
    }
    let tallest = counts.iter().copied().max().unwrap_or(0).max(1);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, WIDE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{station}: handover error ({} placements over {runs} runs)", errors.len()), ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..width * bins as f64, 0.0..tallest as f64 * 1.1)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc("position error in the nest's plane (mm)")
            .y_desc("placements")
            .axis_desc_style(("sans-serif", 18))
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(plot_error)?;
        let bars = counts.iter().enumerate().filter(|(_, n)| **n > 0).map(|(i, n)| {
            let mut bar = Rectangle::new([(i as f64 * width, 0.0), ((i + 1) as f64 * width, *n as f64)], DONE.filled());
            bar.set_margin(0, 0, 1, 1);
            bar
        });
        chart
            .draw_series(bars)
            .map_err(plot_error)?
            .label("placements per bin")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], DONE.filled()));
        chart
            .draw_series(LineSeries::new([(p95, 0.0), (p95, tallest as f64 * 1.1)], FAILED.stroke_width(2)))
            .map_err(plot_error)?
            .label(format!("95th percentile, {p95:.2} mm"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], FAILED.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}
