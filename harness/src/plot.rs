//! SVG charts for run reports: line charts, scatter charts, histograms.
//!
//! Why SVG through [`plotters`] without its `ttf` feature: a report must render on a
//! CI runner or a fresh machine with no system fonts and no image libraries. The SVG
//! backend writes text as `<text>` elements that the viewer's browser lays out, so
//! nothing here needs a font file, and the output is a small, diffable text file that
//! Markdown and HTML reports embed as `![..](file.svg)`.
//!
//! The functions take their axis ranges from the data and never panic on awkward data:
//! an empty series, a constant signal or NaN/∞ samples (a controller that sent garbage)
//! still give a readable chart. Non-finite points are left out, and a line breaks at
//! them instead of jumping across. A series with no finite point still gets its legend
//! entry, so a reader sees that it exists and is empty.
//!
//! Every error names the file it was writing ([`PlotError`]).

use std::borrow::Cow;
use std::ops::Range;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// Width and height of every chart, pixels (SVG user units).
pub const CHART_SIZE: (u32, u32) = (960, 540);

/// One named curve or point cloud of a chart.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// The legend entry.
    pub label: &'a str,
    /// `(x, y)` samples in drawing order; non-finite ones are skipped.
    pub points: &'a [(f64, f64)],
}

/// A chart could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Drawing or writing the file failed (e.g. the directory does not exist).
    #[error("cannot write chart {}: {message}", path.display())]
    Draw {
        /// The chart's file.
        path: PathBuf,
        /// What plotters or the file system said.
        message: String,
    },
    /// The arguments cannot make a chart (e.g. zero histogram bins).
    #[error("cannot draw chart {}: {reason}", path.display())]
    Invalid {
        /// The chart's file.
        path: PathBuf,
        /// What is wrong with the arguments.
        reason: String,
    },
}

/// A line chart of one or more series, one colour each, with a legend.
///
/// A line is broken at non-finite samples.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), PlotError> {
    xy_chart(path, title, x_label, y_label, series, Style::Line)
}

/// A scatter chart of one or more point sets, one colour each, with a legend.
pub fn scatter_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), PlotError> {
    xy_chart(path, title, x_label, y_label, series, Style::Points)
}

/// A histogram of `values`, each `(value, how many samples had it)`, in `bins`
/// equal-width bins between the smallest and largest finite value; the y axis counts
/// samples. Non-finite values are left out and their number is shown in the legend.
/// `bins` must be at least 1.
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    values: &[(f64, u64)],
    bins: usize,
) -> Result<(), PlotError> {
    if bins == 0 {
        return Err(PlotError::Invalid {
            path: path.to_path_buf(),
            reason: "a histogram needs at least 1 bin".into(),
        });
    }
    let (finite, other): (Vec<(f64, u64)>, Vec<(f64, u64)>) =
        values.iter().partition(|(v, _)| v.is_finite());
    let samples: u64 = finite.iter().map(|(_, n)| n).sum();
    let dropped: u64 = other.iter().map(|(_, n)| n).sum();
    let x = padded_range(finite.iter().map(|(v, _)| *v), 0.0);
    let counts = bin_counts(&finite, x.start, x.end, bins);
    let max_count = counts.iter().copied().max().unwrap_or(0);
    let y = 0.0..(max_count.max(1) as f64 * 1.08);
    let width = (x.end - x.start) / bins as f64;
    let mut label = format!("{samples} samples");
    if dropped > 0 {
        label.push_str(&format!(", {dropped} non-finite left out"));
    }

    draw(path, |root| {
        let mut chart = frame(root, title, x.clone(), y.clone())?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("count")
            .draw()?;
        let colour = Palette99::pick(0).mix(0.75).filled();
        chart
            .draw_series(
                counts
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| **c > 0)
                    .map(|(i, &c)| {
                        let x0 = x.start + i as f64 * width;
                        Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], colour)
                    }),
            )?
            .label(label.as_str())
            .legend(move |(px, py)| Rectangle::new([(px, py - 5), (px + 14, py + 5)], colour));
        legend(&mut chart)
    })
}

/// At most `max_points` points of `points` that draw the same picture: when there are
/// more, the samples are cut into buckets of consecutive points and each bucket keeps
/// its lowest and highest `y` (in time order), so peaks, spikes and chattering survive.
/// A bucket that held a non-finite point ends with a `(NaN, NaN)` so the line still
/// breaks there. Long runs (a minute at 500 Hz is 30 000 samples per curve) make SVGs
/// of a few hundred kB instead of megabytes.
pub fn decimate(points: &[(f64, f64)], max_points: usize) -> Cow<'_, [(f64, f64)]> {
    let buckets = max_points / 2;
    if points.len() <= max_points || buckets == 0 {
        return Cow::Borrowed(points);
    }
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    for chunk in points.chunks(size) {
        let finite = chunk.iter().filter(|(x, y)| x.is_finite() && y.is_finite());
        let lo = finite.clone().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = finite.max_by(|a, b| a.1.total_cmp(&b.1));
        match (lo, hi) {
            (Some(&lo), Some(&hi)) if lo.0 <= hi.0 => out.extend([lo, hi]),
            (Some(&lo), Some(&hi)) => out.extend([hi, lo]),
            _ => {}
        }
        if chunk.len()
            != chunk
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .count()
        {
            out.push((f64::NAN, f64::NAN));
        }
    }
    Cow::Owned(out)
}

/// How [`xy_chart`] draws a series.
#[derive(Clone, Copy)]
enum Style {
    Line,
    Points,
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type DrawResult = Result<(), DrawingAreaErrorKind<std::io::Error>>;

fn xy_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    style: Style,
) -> Result<(), PlotError> {
    let finite = || {
        series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    };
    // A time axis fills the chart; scattered points at the ends would be cut in half.
    let x_pad = if matches!(style, Style::Line) {
        0.0
    } else {
        0.05
    };
    let x = padded_range(finite().map(|p| p.0), x_pad);
    let y = padded_range(finite().map(|p| p.1), 0.05);

    draw(path, |root| {
        let mut chart = frame(root, title, x.clone(), y.clone())?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()?;
        for (i, s) in series.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let legend_colour = colour;
            let annotation = match style {
                Style::Line => {
                    let mut runs = finite_runs(s.points);
                    // The first run carries the legend entry; a series without any
                    // finite point gets an empty one so its label still shows.
                    let first = runs.next().unwrap_or(&[]);
                    for run in runs {
                        chart.draw_series(LineSeries::new(
                            run.iter().copied(),
                            colour.stroke_width(2),
                        ))?;
                    }
                    chart.draw_series(LineSeries::new(
                        first.iter().copied(),
                        colour.stroke_width(2),
                    ))?
                }
                Style::Points => chart.draw_series(
                    s.points
                        .iter()
                        .filter(|(x, y)| x.is_finite() && y.is_finite())
                        .map(|&p| Circle::new(p, 3, colour.filled())),
                )?,
            };
            annotation.label(s.label).legend(move |(px, py)| {
                PathElement::new(vec![(px, py), (px + 18, py)], legend_colour.stroke_width(3))
            });
        }
        if !series.is_empty() {
            legend(&mut chart)?;
        }
        Ok(())
    })
}

/// Opens the SVG file, runs `body` on its root area and writes the file, mapping every
/// failure to [`PlotError::Draw`] naming `path`.
fn draw(
    path: &Path,
    body: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> DrawResult,
) -> Result<(), PlotError> {
    let fail = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let root = SVGBackend::new(path, CHART_SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    body(&root).map_err(|e| fail(&e))?;
    // present() writes the file; without it the backend writes on drop and loses errors.
    root.present().map_err(|e| fail(&e))
}

/// The caption, margins and the Cartesian coordinate system shared by all charts.
fn frame<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    title: &str,
    x: Range<f64>,
    y: Range<f64>,
) -> Result<Chart<'a, 'b>, DrawingAreaErrorKind<std::io::Error>> {
    ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)
}

fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> DrawResult {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
}

/// The range of the finite `values`, widened by `pad` of its span on each side.
///
/// Never empty and never degenerate: no values gives `0..1`; a constant `v` gives
/// `v ± max(|v|·5 %, 0.5)`, so a flat line sits in the middle of a readable axis.
/// Values are clamped to ±1e300 first ([`clamp_huge`]).
fn padded_range(values: impl Iterator<Item = f64>, pad: f64) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .map(clamp_huge)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return 0.0..1.0;
    }
    let span = hi - lo;
    // A span below a few ulps of the values is a constant to the axis code.
    if span <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        let half = (lo.abs() * 0.05).max(0.5);
        return (lo - half)..(hi + half);
    }
    (lo - pad * span)..(hi + pad * span)
}

/// Finite values beyond ±1e300 (garbage, but finite) clamped to it, so that spans and
/// bin widths stay finite.
fn clamp_huge(v: f64) -> f64 {
    v.clamp(-1e300, 1e300)
}

/// Counts of `values` in `bins` equal bins over `lo..hi`; the last bin is closed, so
/// the maximum value is counted.
fn bin_counts(values: &[(f64, u64)], lo: f64, hi: f64, bins: usize) -> Vec<u64> {
    let mut counts = vec![0u64; bins];
    let width = (hi - lo) / bins as f64;
    for &(v, n) in values {
        let i = ((clamp_huge(v) - lo) / width).floor();
        // Saturating float -> int cast, then clamp into the last bin.
        let i = (i.max(0.0) as usize).min(bins - 1);
        counts[i] += n;
    }
    counts
}

/// The maximal runs of consecutive finite points.
fn finite_runs(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|run| !run.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses the file as XML (fails the test if it is not well formed) and returns the
    /// concatenated text of its `<text>` elements.
    fn svg_texts(path: &Path) -> Vec<String> {
        let svg = std::fs::read_to_string(path).unwrap();
        let doc =
            roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        doc.descendants()
            .filter(|n| n.has_tag_name("text"))
            .map(|n| n.text().unwrap_or("").trim().to_string())
            .collect()
    }

    fn count_tags(path: &Path, tag: &str) -> usize {
        let svg = std::fs::read_to_string(path).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        doc.descendants().filter(|n| n.has_tag_name(tag)).count()
    }

    #[test]
    fn line_chart_is_well_formed_and_has_labels() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("line.svg");
        let a: Vec<(f64, f64)> = (0..100)
            .map(|i| (i as f64 * 0.01, (i as f64 * 0.1).sin()))
            .collect();
        let b: Vec<(f64, f64)> = a.iter().map(|&(t, y)| (t, 0.5 * y)).collect();
        line_chart(
            &path,
            "boom <ref> & pos",
            "t [s]",
            "position [mm]",
            &[
                Series {
                    label: "reference",
                    points: &a,
                },
                Series {
                    label: "position",
                    points: &b,
                },
            ],
        )
        .unwrap();
        let texts = svg_texts(&path);
        for want in [
            "boom <ref> & pos",
            "t [s]",
            "position [mm]",
            "reference",
            "position",
        ] {
            assert!(texts.iter().any(|t| t == want), "{want:?} not in {texts:?}");
        }
        // Two curves plus two legend swatches.
        assert!(count_tags(&path, "polyline") >= 4);
    }

    #[test]
    fn scatter_chart_draws_one_marker_per_finite_point() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scatter.svg");
        let pts = [
            (1.0, 2.0),
            (2.0, f64::NAN),
            (3.0, 1.0),
            (f64::INFINITY, 0.0),
        ];
        scatter_chart(
            &path,
            "swarm",
            "iteration",
            "cost",
            &[Series {
                label: "particles",
                points: &pts,
            }],
        )
        .unwrap();
        let texts = svg_texts(&path);
        assert!(texts.iter().any(|t| t == "particles"));
        assert_eq!(count_tags(&path, "circle"), 2);
    }

    #[test]
    fn histogram_counts_every_finite_value() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hist.svg");
        let values = [(1.0, 1), (1.1, 1), (1.2, 1), (5.0, 1), (f64::NAN, 1)];
        histogram(&path, "latency", "latency [us]", &values, 4).unwrap();
        let texts = svg_texts(&path);
        assert!(texts.iter().any(|t| t == "latency [us]"));
        assert!(
            texts
                .iter()
                .any(|t| t == "4 samples, 1 non-finite left out"),
            "{texts:?}"
        );
        // Bins 1..2, 2..3, 3..4, 4..5 over 1..5, 1.2 seen twice: counts 4, 0, 0, 1.
        assert_eq!(
            bin_counts(&[(1.0, 1), (1.1, 1), (1.2, 2), (5.0, 1)], 1.0, 5.0, 4),
            vec![4, 0, 0, 1]
        );
    }

    #[test]
    fn degenerate_data_does_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let flat = [(0.0, 3.0), (1.0, 3.0)];
        let nan = [(f64::NAN, f64::NAN)];
        let lone = [(2.0, 2.0)];
        let cases: [&[Series<'_>]; 4] = [
            &[],
            &[Series {
                label: "empty",
                points: &[],
            }],
            &[
                Series {
                    label: "flat",
                    points: &flat,
                },
                Series {
                    label: "all nan",
                    points: &nan,
                },
            ],
            &[Series {
                label: "one point",
                points: &lone,
            }],
        ];
        for (i, series) in cases.iter().enumerate() {
            let p = dir.path().join(format!("l{i}.svg"));
            line_chart(&p, "t", "x", "y", series).unwrap();
            let texts = svg_texts(&p);
            for s in series.iter() {
                assert!(
                    texts.iter().any(|t| t == s.label),
                    "{} missing in case {i}",
                    s.label
                );
            }
            scatter_chart(&dir.path().join(format!("s{i}.svg")), "t", "x", "y", series).unwrap();
        }
        for (i, v) in [
            &[][..],
            &[7.0, 7.0][..],
            &[f64::NAN][..],
            &[f64::MAX, -f64::MAX][..],
        ]
        .iter()
        .enumerate()
        {
            let p = dir.path().join(format!("h{i}.svg"));
            let v: Vec<(f64, u64)> = v.iter().map(|&v| (v, 1)).collect();
            histogram(&p, "t", "x", &v, 10).unwrap();
            svg_texts(&p);
        }
    }

    #[test]
    fn decimate_keeps_extremes_in_order() {
        let pts: Vec<(f64, f64)> = (0..10)
            .map(|i| (i as f64, if i == 7 { 100.0 } else { i as f64 }))
            .collect();
        // Under the limit: untouched.
        assert_eq!(decimate(&pts, 10).len(), 10);
        // 2 buckets of 5: [0..4] -> (0,0),(4,4); [5..9] -> (5,5),(7,100).
        let d = decimate(&pts, 4);
        assert_eq!(&d[..], &[(0.0, 0.0), (4.0, 4.0), (5.0, 5.0), (7.0, 100.0)]);
        // A NaN in a bucket breaks the line after that bucket.
        let mut with_nan = pts.clone();
        with_nan[2].1 = f64::NAN;
        let d = decimate(&with_nan, 4);
        assert_eq!(d.len(), 5);
        assert!(d[2].0.is_nan() && d[3] == (5.0, 5.0));
    }

    #[test]
    fn padded_range_is_never_degenerate() {
        assert_eq!(padded_range([].into_iter(), 0.05), 0.0..1.0);
        assert_eq!(padded_range([f64::NAN].into_iter(), 0.05), 0.0..1.0);
        assert_eq!(padded_range([0.0, 0.0].into_iter(), 0.05), -0.5..0.5);
        assert_eq!(padded_range([100.0].into_iter(), 0.0), 95.0..105.0);
        assert_eq!(
            padded_range([0.0, 10.0, f64::INFINITY].into_iter(), 0.1),
            -1.0..11.0
        );
    }

    #[test]
    fn errors_name_the_file() {
        let bad = Path::new("/nonexistent-dir-for-plot-test/x.svg");
        let e = line_chart(bad, "t", "x", "y", &[]).unwrap_err();
        assert!(
            e.to_string()
                .contains("/nonexistent-dir-for-plot-test/x.svg"),
            "{e}"
        );
        let e = histogram(Path::new("h.svg"), "t", "x", &[(1.0, 1)], 0).unwrap_err();
        assert!(
            matches!(e, PlotError::Invalid { .. }) && e.to_string().contains("h.svg"),
            "{e}"
        );
    }
}
