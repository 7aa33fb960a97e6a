//! A `csv` reference: a recorded or planned trajectory read from a file, and the natural
//! cubic spline that gives it the derivatives a controller is sent.
//!
//! Why a spline: the file has positions at its rows' times and nothing between them; the
//! spline is the smoothest curve through them (continuous position, velocity and
//! acceleration), so its derivatives are defined everywhere and do not jump at a row.
//! Columns the file gives for the derivatives win over the spline's. The file is read
//! with the `csv` crate (quoting, surrounding blanks); a bad row is an error naming the
//! file and its line.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Deserialize;

use plant_models::config::Validator;

use super::waveform::{Sample, Waveform, hold};

/// `[reference.<cyl>]` with `kind = "csv"`: a trajectory from a CSV file (relative to the
/// scenario file) of rows `t, position[, velocity[, acceleration[, jerk]]]` (s, m, m/s,
/// ...), times strictly increasing, an optional header line, `#` comments. Shifted by
/// `at`; before its first row it holds the first position, after its last the last one.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsvReference {
    /// The file, relative to the scenario file.
    pub file: PathBuf,
    /// Time shift, s: the file's t = 0 happens at `at`.
    #[serde(default)]
    pub at: f64,
    /// The rows, read by [`CsvReference::load`].
    #[serde(skip)]
    pub table: Option<Arc<CsvTrajectory>>,
}

impl CsvReference {
    /// Reads the file (relative to `dir`, the scenario file's directory); `field` is the
    /// scenario field that names it, for errors (`reference.bucket.file`).
    pub fn load(&mut self, dir: &Path, field: &str) -> Result<(), CsvError> {
        self.table = Some(Arc::new(CsvTrajectory::read(&dir.join(&self.file), field)?));
        Ok(())
    }
}

impl Waveform for CsvReference {
    fn sample(&self, t: f64) -> Sample {
        match &self.table {
            Some(tab) => tab.sample(t - self.at),
            // Not loaded (a bug of the caller): a position no stroke check accepts.
            None => hold(f64::NAN),
        }
    }

    fn validate(&self, v: &mut Validator) {
        if self.file.as_os_str().is_empty() {
            v.fail("file", "must name a CSV file");
        }
        v.finite("at", self.at);
    }
}

/// The file of a `csv` reference is unreadable or has a bad row.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}: {message} (the file of {field})", path.display())]
pub struct CsvError {
    /// The CSV file.
    pub path: PathBuf,
    /// The line (1-based; 0: the file as a whole).
    pub line: u64,
    /// The scenario field that names the file, `reference.bucket.file`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// A trajectory read from a CSV file: a natural cubic spline through the positions
/// (continuous position, velocity and acceleration; piecewise-constant jerk), whose
/// derivatives are used unless the file has a column for them, in which case that
/// column is interpolated linearly between rows.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTrajectory {
    t: Vec<f64>,
    position: Vec<f64>,
    /// The spline's second derivatives at the knots (natural: zero at both ends).
    m: Vec<f64>,
    /// Given velocity, acceleration, jerk columns (those present).
    given: [Option<Vec<f64>>; 3],
}

/// Column names of a `csv` reference, for errors.
const COLUMNS: [&str; 5] = ["t", "position", "velocity", "acceleration", "jerk"];

impl CsvTrajectory {
    /// Reads the file; `field` names the scenario field for errors.
    pub fn read(path: &Path, field: &str) -> Result<CsvTrajectory, CsvError> {
        let err = |line: u64, message: String| CsvError {
            path: path.to_path_buf(),
            line,
            field: field.to_string(),
            message,
        };
        let text =
            std::fs::read_to_string(path).map_err(|e| err(0, format!("cannot read: {e}")))?;
        let rows = parse_rows(&text).map_err(|(line, message)| err(line, message))?;
        if rows.len() < 2 {
            return Err(err(0, format!("needs at least 2 rows, has {}", rows.len())));
        }
        let col = |c: usize| -> Vec<f64> { rows.iter().map(|r| r[c]).collect() };
        let n_cols = rows[0].len();
        let (t, position) = (col(0), col(1));
        let m = natural_spline(&t, &position);
        let given = [2, 3, 4].map(|c| (c < n_cols).then(|| col(c)));
        Ok(CsvTrajectory {
            t,
            position,
            m,
            given,
        })
    }

    /// The trajectory at the file's time `t`.
    pub fn sample(&self, t: f64) -> Sample {
        let n = self.t.len();
        if t <= self.t[0] {
            return hold(self.position[0]);
        }
        if t >= self.t[n - 1] {
            return hold(self.position[n - 1]);
        }
        // The interval [t_i, t_i+1) holding t.
        let i = self.t.partition_point(|&x| x <= t) - 1;
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        let h = t1 - t0;
        let (y0, y1, m0, m1) = (
            self.position[i],
            self.position[i + 1],
            self.m[i],
            self.m[i + 1],
        );
        let (a, b) = (t1 - t, t - t0);
        let (c0, c1) = (y0 / h - m0 * h / 6.0, y1 / h - m1 * h / 6.0);
        let spline = Sample {
            position: m0 * a.powi(3) / (6.0 * h) + m1 * b.powi(3) / (6.0 * h) + c0 * a + c1 * b,
            velocity: -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - c0 + c1,
            acceleration: (m0 * a + m1 * b) / h,
            jerk: (m1 - m0) / h,
        };
        let lerp = |v: &Option<Vec<f64>>, fallback: f64| {
            v.as_ref()
                .map_or(fallback, |v| v[i] + (v[i + 1] - v[i]) * b / h)
        };
        Sample {
            position: spline.position,
            velocity: lerp(&self.given[0], spline.velocity),
            acceleration: lerp(&self.given[1], spline.acceleration),
            jerk: lerp(&self.given[2], spline.jerk),
        }
    }

    /// First and last time of the file, s.
    pub fn span(&self) -> (f64, f64) {
        (self.t[0], self.t[self.t.len() - 1])
    }
}

/// The rows of a trajectory file, checked; an error is `(line, message)`. Records come
/// from the `csv` crate (rows of any length, blanks around cells trimmed); a `#` ends a
/// line's content (a whole-line comment, or one after the cells); the first line with
/// content that is not all numbers is the header.
fn parse_rows(text: &str) -> Result<Vec<Vec<f64>>, (u64, String)> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut header_seen = false;
    let mut lines = LineCounter::new(text);
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| lines.line_at(p.byte()));
            (line, format!("cannot read: {e}"))
        })?;
        let line = record.position().map_or(0, |p| lines.line_at(p.byte()));
        let cells = content(&record);
        if cells.iter().all(|c| c.is_empty()) && cells.len() <= 1 {
            continue;
        }
        let parsed: Result<Vec<f64>, usize> = cells
            .iter()
            .enumerate()
            .map(|(c, x)| x.parse::<f64>().map_err(|_| c))
            .collect();
        let values = match parsed {
            Ok(v) => v,
            // The first line with content may be a header.
            Err(_) if rows.is_empty() && !header_seen => {
                header_seen = true;
                continue;
            }
            Err(c) => {
                return Err((
                    line,
                    format!(
                        "column {} ({}): `{}` is not a number",
                        c + 1,
                        COLUMNS[c.min(4)],
                        cells[c]
                    ),
                ));
            }
        };
        check_row(&rows, &values).map_err(|message| (line, message))?;
        rows.push(values);
    }
    Ok(rows)
}

/// The 1-based line of a record from its byte offset. Not the `csv` crate's own line: a
/// record's offset is where the reader started looking for it, before the comment lines
/// it skipped, and with CRLF line ends before the `\n` of the line before.
struct LineCounter<'a> {
    text: &'a [u8],
    /// A byte offset and the line it is on, where the last count stopped.
    at: usize,
    line: u64,
}

impl<'a> LineCounter<'a> {
    fn new(text: &'a str) -> Self {
        LineCounter {
            text: text.as_bytes(),
            at: 0,
            line: 1,
        }
    }

    /// The line where the record the reader started looking for at `byte` has its
    /// content: past line ends and whole-line comments (a `#` first on its line, as the
    /// reader skips them). Offsets only increase.
    fn line_at(&mut self, byte: u64) -> u64 {
        let text = self.text;
        let mut end = (byte as usize).clamp(self.at, text.len());
        loop {
            while end < text.len() && matches!(text[end], b'\r' | b'\n') {
                end += 1;
            }
            if text.get(end) != Some(&b'#') {
                break;
            }
            end = text[end..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(text.len(), |i| end + i);
        }
        let newlines = text[self.at..end].iter().filter(|&&b| b == b'\n').count();
        self.line += newlines as u64;
        self.at = end;
        self.line
    }
}

/// The cells of a record up to a `#` (a comment after the cells), trimmed.
fn content(record: &csv::StringRecord) -> Vec<&str> {
    let mut cells = Vec::with_capacity(record.len());
    for cell in record {
        match cell.split_once('#') {
            Some((before, _)) => {
                cells.push(before.trim());
                break;
            }
            None => cells.push(cell),
        }
    }
    cells
}

/// Why `values` cannot follow `rows`: its column count, a value that is not finite, a
/// time that does not increase.
fn check_row(rows: &[Vec<f64>], values: &[f64]) -> Result<(), String> {
    if !(2..=5).contains(&values.len()) {
        return Err(format!(
            "{} columns; expected 2 to 5: t, position[, velocity[, acceleration[, jerk]]]",
            values.len()
        ));
    }
    if let Some(first) = rows.first().filter(|r| r.len() != values.len()) {
        return Err(format!(
            "{} columns, the first row has {}",
            values.len(),
            first.len()
        ));
    }
    if let Some(c) = values.iter().position(|v| !v.is_finite()) {
        return Err(format!("column {} ({}) is not finite", c + 1, COLUMNS[c]));
    }
    if let Some(prev) = rows.last().filter(|r| values[0] <= r[0]) {
        return Err(format!(
            "t = {} does not increase (the row before has {})",
            values[0], prev[0]
        ));
    }
    Ok(())
}

/// Second derivatives of the natural cubic spline through `(t, y)` (zero at both ends),
/// by the Thomas algorithm on the spline's tridiagonal system.
fn natural_spline(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    let mut m = vec![0.0; n];
    if n < 3 {
        return m;
    }
    // Row i (1..n-1): h_{i-1} m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_i m_{i+1} = r_i.
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let mut diag = vec![0.0; n];
    let mut rhs = vec![0.0; n];
    for i in 1..n - 1 {
        diag[i] = 2.0 * (h[i - 1] + h[i]);
        rhs[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
    }
    for i in 2..n - 1 {
        let w = h[i - 1] / diag[i - 1];
        diag[i] -= w * h[i - 1];
        rhs[i] -= w * rhs[i - 1];
    }
    for i in (1..n - 1).rev() {
        m[i] = (rhs[i] - h[i] * m[i + 1]) / diag[i];
    }
    m
}

#[cfg(test)]
mod tests {
    use super::super::waveform::tests::{check_derivatives, close};
    use super::*;

    fn write_csv(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("traj.csv");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn csv_natural_spline_by_hand() {
        // Through (0,0), (1,1), (2,0): M1 = 6 (0 - 2 + 0) / (2 (1 + 1)) = -3, so on [0, 1]
        // S = -t^3/2 + 3t/2: S(0.5) = 0.6875, S'(0) = 1.5, S''(1) = -3, S''' = -3.
        let (_d, path) = write_csv("t_s,pos_m\n# a comment\n0,0\n1,1\n\n2,0\n");
        let tab = CsvTrajectory::read(&path, "reference.bucket.file").unwrap();
        assert!(close(tab.sample(0.5).position, 0.6875));
        assert!(close(tab.sample(1e-12).velocity, 1.5));
        assert!(close(tab.sample(1.0).acceleration, -3.0));
        assert!(close(tab.sample(0.3).jerk, -3.0));
        // Symmetric on [1, 2]; outside the file it holds.
        assert!(close(tab.sample(1.5).position, 0.6875));
        assert_eq!(tab.sample(-1.0), hold(0.0));
        assert_eq!(tab.sample(3.0), hold(0.0));
        assert_eq!(tab.span(), (0.0, 2.0));
        let r = CsvReference {
            file: path.clone(),
            at: 0.0,
            table: Some(Arc::new(tab)),
        };
        check_derivatives(&r, &[0.2, 0.7, 1.4, 1.8]);
    }

    #[test]
    fn csv_given_columns_win_over_the_spline() {
        let (_d, path) = write_csv("0,0,0\n1,1,2\n2,0,0\n");
        let tab = CsvTrajectory::read(&path, "f").unwrap();
        // Velocity interpolated from the column (0 -> 2 on [0, 1]), not the spline's.
        assert!(close(tab.sample(0.25).velocity, 0.5));
        // Acceleration not given: the spline's (S'' = -3 t on [0, 1]).
        assert!(close(tab.sample(0.5).acceleration, -1.5));
    }

    #[test]
    fn csv_bad_rows_name_file_and_line() {
        for (text, line, needle) in [
            (
                "t,p\n0,0\n1,x\n",
                3,
                "column 2 (position): `x` is not a number",
            ),
            ("0,0\n1,1,1\n", 2, "3 columns, the first row has 2"),
            ("0,0\n0,1\n", 2, "does not increase"),
            ("0,0\n1,nan\n", 2, "not finite"),
            ("0\n", 1, "1 columns"),
            ("0,0\n", 0, "at least 2 rows"),
            // Comments, blank lines and a header before the bad row still count as lines.
            (
                "# planned\n\ntime,pos # units: s, m\n0,0\n   \n1,y\n",
                6,
                "column 2 (position): `y` is not a number",
            ),
            ("0,0\r\n1,1\r\n1,2\r\n", 3, "t = 1 does not increase"),
            ("0,0\n# c\n#\n1,x\n", 4, "`x` is not a number"),
            ("0,0\r\n# c\r\n\r\n1,x\r\n", 4, "`x` is not a number"),
            ("0,0\n1,,2\n", 2, "column 2 (position): `` is not a number"),
        ] {
            let (_d, path) = write_csv(text);
            let e = CsvTrajectory::read(&path, "reference.arm.file").unwrap_err();
            assert_eq!(e.line, line, "{text:?}: {e}");
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("{}:{line}: ", path.display())) && msg.contains(needle),
                "{msg}"
            );
            assert!(msg.contains("reference.arm.file"), "{msg}");
        }
        let e = CsvTrajectory::read(Path::new("/nonexistent/x.csv"), "f").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/nonexistent/x.csv:0: cannot read"),
            "{e}"
        );
    }

    /// What the `csv` crate adds over splitting lines at commas: quoted cells, CRLF line
    /// ends, a comment after the cells, blanks around cells.
    #[test]
    fn csv_quoting_crlf_and_trailing_comments_are_read() {
        let (_d, path) = write_csv("\"t\",\"position\"\r\n0, 0 # start\r\n\"1\",\"1\"\r\n2 ,0\r\n");
        let tab = CsvTrajectory::read(&path, "f").unwrap();
        assert_eq!(tab.span(), (0.0, 2.0));
        assert!(close(tab.sample(0.5).position, 0.6875));
    }
}
