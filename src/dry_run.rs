//! `labflow dry-run`: a plan against the simulated lab, printed for people or as JSON.

use labflow_drivers::model::Seating;
use labflow_runtime::dryrun::{DryRun, MonteCarlo, PickStats, StationStats};
use labflow_runtime::exec::TimelineEntry;
use std::collections::BTreeMap;
use std::fmt::Write;

/// Every time and duration a person reads, in one format: minutes and seconds to the tenth under
/// an hour (`0:00.4`, `1:15.0`), hours too from one (`1:15:03.0`). Rounded to the tenth once,
/// so 59.96 s is `1:00.0`, never `0:60.0`. JSON keeps seconds as numbers.
pub fn clock(seconds: f64) -> String {
    if !seconds.is_finite() {
        return "?".to_string();
    }
    // Saturates far beyond any run (a year is 315,360,000 tenths).
    let tenths = (seconds.abs() * 10.0).round() as u64;
    let sign = if seconds < 0.0 && tenths > 0 { "-" } else { "" };
    let (h, m, s, t) = (tenths / 36_000, (tenths / 600) % 60, (tenths / 10) % 60, tenths % 10);
    if h > 0 {
        format!("{sign}{h}:{m:02}:{s:02}.{t}")
    } else {
        format!("{sign}{m}:{s:02}.{t}")
    }
}

/// A timeline for people (a dry-run's and a real run's): each step in the order it started,
/// when, for how long, its line, its devices, what it did, and the loop iterations around it.
pub fn timeline_table(timeline: &[TimelineEntry]) -> String {
    let mut out = String::new();
    let devices = timeline.iter().map(|e| e.devices.chars().count()).max().unwrap_or(0).max("devices".len());
    let _ = writeln!(out, "{:>5}  {:>9}  {:>9}  {:>5}  {:<devices$}  action", "step", "start", "takes", "line", "devices");
    for entry in timeline {
        let iteration = if entry.iteration.is_empty() { String::new() } else { format!("  ({})", entry.iteration) };
        let _ = writeln!(
            out,
            "{:>5}  {:>9}  {:>9}  {:>5}  {:<devices$}  {}{iteration}",
            entry.step,
            clock(entry.start),
            clock(entry.duration),
            entry.line,
            entry.devices,
            entry.action
        );
    }
    out
}

pub fn render_run(result: &DryRun, timeline: bool) -> String {
    let mut out = String::new();
    if timeline && !result.run.timeline.is_empty() {
        out.push_str(&timeline_table(&result.run.timeline));
        let _ = writeln!(out);
    }
    for log in &result.run.logs {
        let _ = writeln!(out, "[{}] step {}: {}", clock(log.time), log.step, log.text);
    }
    if !result.run.logs.is_empty() {
        let _ = writeln!(out);
    }
    let _ = writeln!(out, "predicted duration: {} ({} steps, seed {})", clock(result.run.duration), result.run.steps, result.seed);
    if !result.world.placements.is_empty() {
        let placements = &result.world.placements;
        let seated = placements.iter().filter(|p| p.outcome == Seating::Seated).count();
        let within = placements.iter().filter(|p| p.within_tolerance).count();
        let _ = writeln!(out, "placements: {seated} of {} seated, {within} within tolerance", placements.len());
        for p in placements {
            let _ = writeln!(
                out,
                "  {:<14} {:>6.2} mm {:>6.2} deg {:>+7.1} mm high  {:<12} {}",
                p.station,
                p.position_error.get(),
                p.angle_error.get(),
                p.height.get(),
                p.outcome.name(),
                if p.within_tolerance { "within tolerance" } else { "outside tolerance" }
            );
        }
        station_table(&mut out, &result.stations, false);
    }
    if !result.world.stored.is_empty() {
        let mut by_storage: BTreeMap<&str, usize> = BTreeMap::new();
        for s in &result.world.stored {
            *by_storage.entry(s.storage.as_str()).or_default() += 1;
        }
        let counts: Vec<String> = by_storage.iter().map(|(s, n)| format!("{n} into `{s}`")).collect();
        let worst = result.world.stored.iter().map(|s| s.position_error.get()).fold(0.0, f64::max);
        let _ = writeln!(out, "stored: {}; position error at most {worst:.2} mm", counts.join(", "));
    }
    for loose in &result.world.loose {
        let [x, y, z] = loose.at;
        let near = match &loose.nearest {
            Some(name) => format!(", {:.0} mm from `{name}`", loose.distance.get()),
            None => String::new(),
        };
        let _ = writeln!(out, "let go over no nest or storage: a plate from `{}` at ({x:.0}, {y:.0}, {z:.0}) mm in world{near}", loose.arm);
    }
    if let Some(stats) = result.pick_stats() {
        out.push_str(&render_picks(&stats));
    }
    if !result.world.sorted.is_empty() {
        let correct = result.world.sorted.iter().filter(|s| s.correct).count();
        let _ = writeln!(out, "sorted: {correct} of {} into the right bin", result.world.sorted.len());
    }
    for (zone, left) in &result.world.left_on_zones {
        if *left > 0 {
            let unseen = if result.run.seen_empty.contains(zone) {
                ", though its last scan saw none (outside the camera's view, or not detected)"
            } else {
                ""
            };
            let _ = writeln!(out, "left on `{zone}`: {left}{unseen}");
        }
    }
    if result.run.retries > 0 || result.run.recovered > 0 {
        let _ = writeln!(out, "retries: {}, recovered failures: {}", result.run.retries, result.run.recovered);
    }
    for (kind, step) in &result.world.faults {
        let _ = writeln!(out, "injected fault: {kind} (during step {step})");
    }
    for unfired in &result.world.unfired {
        let _ = writeln!(out, "warning: {unfired}; this run tested nothing of it");
    }
    for warning in &result.warnings {
        let _ = writeln!(out, "warning: {warning}");
    }
    match &result.run.failure {
        // Stopped on purpose: not a failure of anything.
        Some(f) if f.failure == labflow_runtime::exec::FailureKind::Aborted => {
            let _ = writeln!(out, "{} ({}:{}, step {}); every device was stopped", f.reason, f.location.file, f.location.line, f.step);
        }
        Some(f) => {
            let _ = writeln!(
                out,
                "FAILED at step {} (`{}`, {}:{}): {}; every device was stopped",
                f.step, f.kind, f.location.file, f.location.line, f.reason
            );
        }
        None if result.success => {
            let _ = writeln!(out, "success");
        }
        None => {
            let what: Vec<&str> = result.problems.iter().map(|p| p.describe()).collect();
            let _ = writeln!(out, "finished, with {}", what.join(", "));
        }
    }
    out
}

pub fn render_monte_carlo(mc: &MonteCarlo) -> String {
    let mut out = String::new();
    let pct = |x: f64| format!("{:.1}%", x * 100.0);
    let _ = writeln!(
        out,
        "{} runs: {} successful ({}, 95% interval {} to {})",
        mc.runs,
        mc.successful_runs,
        pct(mc.run_rate),
        pct(mc.run_interval.0),
        pct(mc.run_interval.1)
    );
    if mc.placements + mc.loose > 0 {
        let loose = if mc.loose > 0 { format!(", {} of them over no nest", mc.loose) } else { String::new() };
        let _ = writeln!(
            out,
            "placements: {} seated of {} plates let go{loose} ({}, 95% interval {} to {}); {} within tolerance ({})",
            mc.seated,
            mc.placements + mc.loose,
            pct(mc.placement_rate),
            pct(mc.placement_interval.0),
            pct(mc.placement_interval.1),
            mc.within_tolerance,
            pct(mc.tolerance_rate)
        );
        if mc.placements > 0 {
            station_table(&mut out, &mc.stations, true);
        }
    }
    if mc.stored > 0 {
        let _ = writeln!(out, "plates put into storage: {}", mc.stored);
    }
    if let Some(stats) = &mc.picks {
        out.push_str(&render_picks(stats));
    }
    for (kind, n) in &mc.failures {
        let _ = writeln!(out, "runs stopped by {kind}: {n}");
    }
    for (kind, n) in &mc.recovered {
        let _ = writeln!(out, "failures handled by `recover`: {kind}: {n}");
    }
    for (fault, n) in &mc.unfired {
        let _ = writeln!(out, "warning: `{fault}` never fired in {n} of {} runs", mc.runs);
    }
    let _ = writeln!(
        out,
        "predicted duration: mean {}, from {} to {}",
        clock(mc.duration_mean),
        clock(mc.duration_min),
        clock(mc.duration_max)
    );
    out
}

/// Per station: the placements, how they came to rest, within tolerance, the errors; with the
/// success rate's interval over many runs.
fn station_table(out: &mut String, stations: &BTreeMap<String, StationStats>, many: bool) {
    let pct = |x: f64| format!("{:.1}%", x * 100.0);
    let interval = if many { format!(" {:>17}", "95% interval") } else { String::new() };
    let _ = writeln!(
        out,
        "  {:<14} {:>6} {:>6} {:>7} {:>6} {:>6} {:>7}  {:>7}{interval}  {:>7}  {:>7} {:>7} {:>7}  {:>8} {:>7}",
        "station",
        "placed",
        "seated",
        "partial",
        "missed",
        "high",
        "crashed",
        "success",
        "in tol.",
        "mean mm",
        "p95 mm",
        "max mm",
        "mean deg",
        "p95 deg"
    );
    for (station, s) in stations {
        let interval = if many { format!(" {:>8}-{:<8}", pct(s.interval.0), pct(s.interval.1)) } else { String::new() };
        let _ = writeln!(
            out,
            "  {:<14} {:>6} {:>6} {:>7} {:>6} {:>6} {:>7}  {:>7}{interval}  {:>7}  {:>7.2} {:>7.2} {:>7.2}  {:>8.2} {:>7.2}",
            station,
            s.placements,
            s.seated,
            s.partial,
            s.missed,
            s.dropped_high,
            s.crashed,
            pct(s.rate),
            pct(s.tolerance_rate),
            s.mean_mm,
            s.p95_mm,
            s.max_mm,
            s.mean_deg,
            s.p95_deg
        );
    }
}

/// Pick errors by their names: per axis, Euclidean, repeatability.
fn render_picks(stats: &PickStats) -> String {
    let mut out = format!(
        "picks: {} of {} held; error per axis (mean |x|, |y|) {:.2}, {:.2} mm; Euclidean {:.2} ± {:.2} mm\n",
        stats.held, stats.picks, stats.mean_abs_x_mm, stats.mean_abs_y_mm, stats.mean_mm, stats.sd_mm
    );
    if let (Some(x), Some(y)) = (stats.repeatability_x_mm, stats.repeatability_y_mm) {
        out.push_str(&format!("  repeatability (σ about each object's mean) x {x:.2} mm, y {y:.2} mm\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::clock;

    #[test]
    fn one_time_format_from_tenths_of_a_second_to_hours() {
        assert_eq!(clock(0.0), "0:00.0");
        assert_eq!(clock(0.4), "0:00.4");
        assert_eq!(clock(4.25), "0:04.3");
        assert_eq!(clock(59.96), "1:00.0");
        assert_eq!(clock(75.0), "1:15.0");
        assert_eq!(clock(3599.94), "59:59.9");
        assert_eq!(clock(3599.96), "1:00:00.0");
        assert_eq!(clock(4503.0), "1:15:03.0");
        assert_eq!(clock(36.0 * 3600.0 + 0.1), "36:00:00.1");
        assert_eq!(clock(-0.01), "0:00.0");
        assert_eq!(clock(-2.5), "-0:02.5");
        assert_eq!(clock(f64::NAN), "?");
    }
}
