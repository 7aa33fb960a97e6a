//! The human report: `report.md` with SVG charts in `plots/`, next to `report.json`.
//!
//! Why Markdown: CI servers (GitLab, GitHub, Gitea) and editors render it with its
//! images, it diffs in review, and it needs no template engine. It is written from the
//! same [`Report`] as `report.json` — figures, criteria, events — plus the time series
//! the runner kept in memory ([`super::Evidence`]), so a chart never disagrees with the
//! numbers next to it and nothing is read back from `signals.csv`.
//!
//! Charts per cylinder (reference vs position, error, valve command, both chamber
//! pressures, all over time) and one of the controller latency; see
//! [`crate::plot`] for how they cope with empty or garbage data.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{ReportError, write_file};
use crate::plot::{self, Series};
use hil_engine::metrics::TrackingRecorder;
use hil_engine::metrics::series::Channel;
use hil_engine::record::{LOG_FILE, SIGNALS_FILE};
use hil_engine::report::Outcome;

/// The human report's file name.
pub const REPORT_MD_FILE: &str = "report.md";
/// The charts' directory inside the run directory.
pub const PLOTS_DIR: &str = "plots";
/// Points per curve at most (see [`plot::decimate`]).
const MAX_POINTS: usize = 4000;
/// Events listed in `report.md` at most (all are in `report.json`).
const MAX_EVENTS_LISTED: usize = 200;
/// File name of the latency histogram in [`PLOTS_DIR`].
const LATENCY_CHART: &str = "latency.svg";

/// The charts of one cylinder: file name suffix, title, y-axis label.
const CYLINDER_CHARTS: [(&str, &str, &str); 4] = [
    ("position", "reference vs position", "position [mm]"),
    (
        "error",
        "tracking error (reference - position)",
        "error [mm]",
    ),
    ("command", "valve command", "command [V]"),
    ("pressure", "chamber pressures", "pressure [bar]"),
];

fn chart_file(cylinder: &str, kind: &str) -> String {
    format!("{cylinder}_{kind}.svg")
}

/// Draws the charts into `dir/plots/` and writes `dir/report.md`.
pub(super) fn write(outcome: &Outcome, dir: &Path) -> Result<(), ReportError> {
    let plots = dir.join(PLOTS_DIR);
    std::fs::create_dir_all(&plots).map_err(|source| hil_engine::record::RecordError::Io {
        path: plots.clone(),
        source,
    })?;
    for (name, rec) in &outcome.evidence.cylinders {
        draw_cylinder(&plots, name, rec)?;
    }
    let lat = &outcome.evidence.latency_us;
    let values: Vec<(f64, u64)> = lat.values().collect();
    plot::histogram(
        &plots.join(LATENCY_CHART),
        "controller latency (Sync sent to Valve_Cmd received)",
        "latency [us]",
        &values,
        (lat.len() as f64).sqrt().clamp(10.0, 60.0) as usize,
    )?;
    write_file(&dir.join(REPORT_MD_FILE), &markdown(outcome))?;
    Ok(())
}

/// A labelled curve of a chart, already scaled to the chart's unit and decimated.
type Curve = (&'static str, Vec<(f64, f64)>);

fn draw_cylinder(plots: &Path, name: &str, rec: &TrackingRecorder) -> Result<(), ReportError> {
    let series = |channel: Channel, scale: f64| -> Vec<(f64, f64)> {
        let pts: Vec<(f64, f64)> = rec
            .series()
            .curve(channel)
            .into_iter()
            .map(|(t, y)| (t, y * scale))
            .collect();
        plot::decimate(&pts, MAX_POINTS).into_owned()
    };
    let curves: [Vec<Curve>; 4] = [
        vec![
            ("reference", series(Channel::Reference, 1e3)),
            ("position", series(Channel::Position, 1e3)),
        ],
        vec![("error", series(Channel::Error, 1e3))],
        vec![("command", series(Channel::Command, 1.0))],
        vec![
            ("cap side", series(Channel::PressureCap, 1e-5)),
            ("rod side", series(Channel::PressureRod, 1e-5)),
        ],
    ];
    for ((kind, title, y_label), curves) in CYLINDER_CHARTS.iter().zip(&curves) {
        let series: Vec<Series<'_>> = curves
            .iter()
            .map(|(label, points)| Series { label, points })
            .collect();
        plot::line_chart(
            &plots.join(chart_file(name, kind)),
            &format!("{name}: {title}"),
            "t [s]",
            y_label,
            &series,
        )?;
    }
    Ok(())
}

/// Escapes a table cell: `|` would end it, a newline would end the row.
fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace(['\n', '\r'], " ")
}

/// A value with `digits` decimals (a whole number, such as a count, without), `—` for
/// none.
fn opt(v: Option<f64>, digits: usize) -> String {
    match v {
        None => "—".to_string(),
        Some(v) if v.fract() == 0.0 && v.abs() < 1e15 => format!("{v:.0}"),
        Some(v) => format!("{v:.digits$}"),
    }
}

/// The text of `report.md` (images linked relative to the run directory).
pub fn markdown(outcome: &Outcome) -> String {
    let r = &outcome.report;
    let mut s = String::new();
    // Writing to a String cannot fail: the results are ignored throughout.
    let _ = writeln!(s, "# Run report: {}\n", r.scenario);
    let _ = writeln!(
        s,
        "**Verdict: {}** — {}\n",
        r.verdict.as_str().to_uppercase(),
        cell(&r.reason)
    );
    let _ = writeln!(s, "| | |\n|---|---|");
    let rows = [
        ("scenario file", format!("`{}`", r.scenario_file)),
        ("schema", r.schema_version.to_string()),
        ("mode", r.mode.as_str().to_string()),
        ("seed", r.seed.to_string()),
        ("control period", format!("{} ms", r.period_s * 1e3)),
        (
            "simulated",
            format!(
                "{:.3} s in {:.3} s wall ({:.1}x real time)",
                r.sim_time_s, r.wall_time_s, r.realtime_factor
            ),
        ),
        ("bus", format!("`{}`", r.bus)),
        ("controller", format!("`{}`", r.controller.join(" "))),
        (
            "controller end",
            r.controller_end.clone().unwrap_or_else(|| "—".into()),
        ),
    ];
    for (k, v) in rows {
        let _ = writeln!(s, "| {k} | {} |", cell(&v));
    }

    s.push_str("\n## Criteria\n\n");
    if r.criteria.is_empty() {
        s.push_str("No criteria set: the verdict rests on how the run ended.\n");
    } else {
        s.push_str("| criterion | value | limit | result |\n|---|---:|---:|---|\n");
        for c in &r.criteria {
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} |",
                c.name,
                opt(c.value, 3),
                c.limit,
                if c.passed { "pass" } else { "**FAIL**" }
            );
        }
    }

    s.push_str("\n## Tracking\n\n");
    s.push_str(
        "| cylinder | samples | max \\|e\\| mm | mean \\|e\\| mm | std mm | RMSE mm | command TV V | TV V/s |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (name, c) in &r.cylinders {
        let m = &c.metrics;
        let _ = writeln!(
            s,
            "| {name} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            m.samples,
            m.max_abs_error_mm,
            m.mean_abs_error_mm,
            m.std_error_mm,
            m.rmse_mm,
            m.command_total_variation_v,
            m.command_total_variation_v_per_s
        );
    }
    if r.cylinders.values().any(|c| !c.metrics.steps.is_empty()) {
        s.push_str(
            "\n### Steps\n\n| cylinder | at s | step mm | rise s | overshoot % | overshoot mm | settling s | steady-state mm |\n\
             |---|---:|---:|---:|---:|---:|---:|---:|\n",
        );
        for (name, c) in &r.cylinders {
            for st in &c.metrics.steps {
                let _ = writeln!(
                    s,
                    "| {name} | {:.3} | {:.1} | {} | {:.2} | {:.3} | {} | {:.3} |",
                    st.at_s,
                    st.size_mm,
                    opt(st.rise_time_s, 3),
                    st.overshoot_percent,
                    st.overshoot_mm,
                    opt(st.settling_time_s, 3),
                    st.steady_state_error_mm
                );
            }
        }
    }

    s.push_str("\n## Charts\n\n");
    for (name, _) in &outcome.evidence.cylinders {
        let _ = writeln!(s, "### {name}\n");
        for (kind, title, _) in CYLINDER_CHARTS {
            let _ = writeln!(
                s,
                "![{name}: {title}]({PLOTS_DIR}/{})\n",
                chart_file(name, kind)
            );
        }
    }
    let _ = writeln!(
        s,
        "### Controller latency\n\n![controller latency]({PLOTS_DIR}/{LATENCY_CHART})\n"
    );

    let c = &r.can;
    let b = &c.bad_frames;
    s.push_str("## CAN\n\n| figure | value |\n|---|---:|\n");
    let figures = [
        ("frames (both directions)", c.frames_total.to_string()),
        (
            "frames from the controller",
            c.frames_from_controller.to_string(),
        ),
        ("frames from other nodes", c.frames_from_others.to_string()),
        ("bus load", format!("{:.2} %", c.bus_load_percent)),
        ("deadline misses", c.deadline_misses.to_string()),
        ("frames lost", c.frames_lost.to_string()),
        ("CRC errors", c.crc_errors.to_string()),
        ("alive-counter gaps", c.alive_gaps.to_string()),
        (
            "bad frames (unknown id / wrong DLC / CRC / out of range / unexpected)",
            format!(
                "{} ({} / {} / {} / {} / {})",
                b.total(),
                b.unknown_id,
                b.wrong_dlc,
                b.crc_errors,
                b.out_of_range,
                b.unexpected
            ),
        ),
        ("send errors", c.send_errors.to_string()),
        (
            "sensor frames withheld",
            c.sensor_frames_withheld.to_string(),
        ),
        ("safe-state trips", c.safe_state_trips.to_string()),
        (
            "latency p50 / p99 / p99.9 / max",
            format!(
                "{:.0} / {:.0} / {:.0} / {:.0} µs ({} samples)",
                c.latency_us.p50,
                c.latency_us.p99,
                c.latency_us.p999,
                c.latency_us.max,
                c.latency_us.samples
            ),
        ),
    ];
    for (k, v) in figures {
        let _ = writeln!(s, "| {} | {} |", cell(k), v);
    }
    if !c.periods.is_empty() {
        s.push_str(
            "\n### Period and jitter per id\n\n| from | id | message | frames | cycle ms | mean period µs | std µs | min µs | max µs | jitter µs | gaps | timeouts | CRC errors | counter errors |\n\
             |---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        );
        for p in &c.periods {
            let _ = writeln!(
                s,
                "| {} | `{}` | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {} |",
                p.source.as_str(),
                p.id,
                p.name.as_deref().unwrap_or("(not in the matrix)"),
                p.frames,
                p.cycle_us
                    .map_or("".to_string(), |c| format!("{}", c / 1e3)),
                p.period_mean_us,
                p.period_std_us,
                p.period_min_us,
                p.period_max_us,
                p.jitter_us,
                p.gaps,
                p.timeouts,
                p.crc_errors,
                p.counter_errors
            );
        }
        if c.periods_untracked_frames > 0 {
            let _ = writeln!(
                s,
                "\n{} frames of further ids are not tracked.",
                c.periods_untracked_frames
            );
        }
    }

    if let Some(rt) = &r.realtime {
        let _ = writeln!(
            s,
            "\n## Real time\n\n```text\n{}```",
            rt.summary(c.deadline_misses, &c.latency_us)
        );
    }

    s.push_str("\n## Events\n\n");
    if r.fault_counts.is_empty() {
        s.push_str("None: no fault was injected and nothing unusual was observed.\n");
    } else {
        s.push_str("| kind | count |\n|---|---:|\n");
        for (kind, n) in &r.fault_counts {
            let _ = writeln!(s, "| {} | {n} |", cell(kind));
        }
        s.push_str("\n| t s | kind | layer | detail |\n|---:|---|---|---|\n");
        for e in r.faults.iter().take(MAX_EVENTS_LISTED) {
            let _ = writeln!(
                s,
                "| {:.3} | {} | {} | {} |",
                e.t_s,
                cell(&e.kind),
                e.layer.map_or("observed", |l| l.as_str()),
                cell(&e.detail)
            );
        }
        if r.faults.len() > MAX_EVENTS_LISTED {
            let _ = writeln!(
                s,
                "\n{} more events in `report.json`.",
                r.faults.len() - MAX_EVENTS_LISTED
            );
        }
    }

    let _ = writeln!(
        s,
        "\n## Files\n\n- `{LOG_FILE}`: every frame on the bus, both directions (candump)\n\
         - `{SIGNALS_FILE}`: per tick and cylinder: reference, position, velocity, pressures, command, error\n\
         - `report.json`, `junit.xml`: the machine-readable verdict\n\
         - `controller.stdout`, `controller.stderr`: the controller's output"
    );
    s
}

/// The chart files `report.md` links, relative to the run directory (for tests and
/// tools that collect the report).
pub fn chart_files(outcome: &Outcome) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = outcome
        .evidence
        .cylinders
        .iter()
        .flat_map(|(name, _)| {
            CYLINDER_CHARTS
                .iter()
                .map(move |(kind, _, _)| Path::new(PLOTS_DIR).join(chart_file(name, kind)))
        })
        .collect();
    v.push(Path::new(PLOTS_DIR).join(LATENCY_CHART));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_cannot_break_the_table() {
        assert_eq!(cell("a|b\nc\r"), "a\\|b c ");
    }

    #[test]
    fn values_print_counts_whole_and_none_as_a_dash() {
        assert_eq!(opt(None, 3), "—");
        assert_eq!(opt(Some(12.0), 3), "12");
        assert_eq!(opt(Some(0.5), 3), "0.500");
        assert_eq!(opt(Some(f64::NAN), 3), "NaN");
    }

    #[test]
    fn chart_files_match_the_links() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(
            &path,
            "name = \"s\"\nduration = 1.0\n[plant]\nname = \"bench_cylinder\"\n\
             [controller]\ncommand = [\"c\"]\n[reference.arm]\nkind = \"step\"\nfrom = 0.1\nto = 0.2\n",
        )
        .unwrap();
        let sc = hil_engine::scenario::Scenario::load(&path).unwrap();
        let report = hil_engine::report::Report::new(
            &sc,
            None,
            0.0,
            0.0,
            0.0,
            Default::default(),
            Default::default(),
            Vec::new(),
            Default::default(),
        );
        let mut o = Outcome {
            report,
            evidence: Default::default(),
            out_dir: dir.path().to_path_buf(),
        };
        o.evidence
            .cylinders
            .push(("arm".into(), TrackingRecorder::default()));
        let md = markdown(&o);
        let files = chart_files(&o);
        assert_eq!(files.len(), 5);
        for f in &files {
            assert!(
                md.contains(&format!("]({})", f.display())),
                "{} not linked",
                f.display()
            );
        }
        assert!(md.contains("No criteria set"));
    }
}
