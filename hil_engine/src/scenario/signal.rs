//! Reference trajectories and load disturbances as functions of time.
//!
//! Why analytic: a controller under test gets the reference *and* its first three
//! derivatives (`<Cyl>_Ref`, `<Cyl>_RefDyn`), as a trajectory generator on the bench
//! supplies them. Differentiating a sampled signal numerically would hand the
//! controller noise and a half-period lag; every shape here has closed-form
//! derivatives, evaluated at the tick's virtual time, so the values are exact and the
//! same on every run.
//!
//! Two shapes are not closed-form: a `csv` reference (a recorded or planned trajectory
//! in a file) is a natural cubic spline through the file's positions, and its
//! derivatives are the spline's (columns the file gives are used instead; see
//! [`CsvTrajectory`]); a `random` load disturbance is a random-phase multisine drawn from
//! the scenario's seed, a fixed function of time once drawn (see [`Disturbance::Random`]).
//! Both are filled in after parsing ([`Reference::load_files`], [`Disturbance::seeded`]):
//! the file's rows and the seed are not in the scenario's TOML value.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use can_matrix::protocol::ReferenceMsg;
use plant_models::config::Validator;

use crate::types::StepSpan;

/// Position and its first three derivatives at one instant (m, m/s, m/s², m/s³).
pub type Sample = ReferenceMsg;

fn hold(position: f64) -> Sample {
    Sample {
        position,
        velocity: 0.0,
        acceleration: 0.0,
        jerk: 0.0,
    }
}

/// One step of a [`Reference::MultiStep`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepPoint {
    /// When the reference jumps, s.
    pub at: f64,
    /// Where to, m.
    pub to: f64,
}

/// A cylinder's position reference (`[reference.<cylinder>]`, chosen by `kind`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Reference {
    /// `from` until `at`, then `to` (derivatives zero: an ideal step).
    Step {
        /// m.
        from: f64,
        /// m.
        to: f64,
        /// s.
        #[serde(default)]
        at: f64,
    },
    /// `from`, then a jump to each `steps[i].to` at `steps[i].at` (times increasing).
    MultiStep {
        /// m.
        from: f64,
        /// The jumps.
        steps: Vec<StepPoint>,
    },
    /// `offset + amplitude * sin(2 pi freq_hz t + phase)`.
    Sine {
        /// m.
        offset: f64,
        /// m.
        amplitude: f64,
        /// Hz.
        freq_hz: f64,
        /// rad.
        #[serde(default)]
        phase: f64,
    },
    /// `from` until `at`, then rising at `slope`.
    Ramp {
        /// m.
        from: f64,
        /// m/s.
        slope: f64,
        /// s.
        #[serde(default)]
        at: f64,
    },
    /// Smooth point-to-point move (quintic: zero velocity and acceleration at both ends)
    /// from `from` to `to`, starting at `at`, lasting `duration`.
    Smooth {
        /// m.
        from: f64,
        /// m.
        to: f64,
        /// s.
        #[serde(default)]
        at: f64,
        /// s.
        duration: f64,
    },
    /// Linear chirp `offset + amplitude * sin(phi(t))`, the frequency sweeping from
    /// `f0_hz` to `f1_hz` over `sweep_s`, then staying at `f1_hz`.
    Chirp {
        /// m.
        offset: f64,
        /// m.
        amplitude: f64,
        /// Hz at t = 0.
        f0_hz: f64,
        /// Hz at t = sweep_s.
        f1_hz: f64,
        /// s.
        sweep_s: f64,
    },
    /// `from` until `at`, then straight up to `to` in `period_s / 2` and straight back
    /// in `period_s / 2`, repeating. Ideal corners: the velocity is the segment's slope,
    /// acceleration and jerk are zero (as a `step`'s derivatives are).
    Triangle {
        /// m.
        from: f64,
        /// m.
        to: f64,
        /// One up and down, s.
        period_s: f64,
        /// s.
        #[serde(default)]
        at: f64,
    },
    /// `from` until `at`, then straight to `to` in `rise_s`, held for `hold_s`, straight
    /// back in `fall_s`, then `from` again; with `period_s`, repeating every `period_s`
    /// (at least `rise_s + hold_s + fall_s`). Ideal corners, as for `triangle`.
    Trapezoid {
        /// m.
        from: f64,
        /// m.
        to: f64,
        /// s.
        #[serde(default)]
        at: f64,
        /// s.
        rise_s: f64,
        /// s.
        hold_s: f64,
        /// s.
        fall_s: f64,
        /// Repeat period, s (absent: once).
        #[serde(default)]
        period_s: Option<f64>,
    },
    /// A trajectory from a CSV file (relative to the scenario file): rows of
    /// `t, position[, velocity[, acceleration[, jerk]]]` (s, m, m/s, ...), times strictly
    /// increasing, an optional header line, `#` comments. Shifted by `at`; before its
    /// first row it holds the first position, after its last the last one.
    Csv {
        /// The file, relative to the scenario file.
        file: PathBuf,
        /// Time shift, s: the file's t = 0 happens at `at`.
        #[serde(default)]
        at: f64,
        /// The rows, read by [`Reference::load_files`].
        #[serde(skip)]
        table: Option<Arc<CsvTrajectory>>,
    },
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
        let mut rows: Vec<Vec<f64>> = Vec::new();
        let mut header_seen = false;
        for (i, raw) in text.lines().enumerate() {
            let line = i as u64 + 1;
            let l = raw.split('#').next().unwrap_or("").trim();
            if l.is_empty() {
                continue;
            }
            let cells: Vec<&str> = l.split(',').map(str::trim).collect();
            let parsed: Result<Vec<f64>, usize> = cells
                .iter()
                .enumerate()
                .map(|(c, x)| x.parse::<f64>().map_err(|_| c))
                .collect();
            let values = match parsed {
                Ok(v) => v,
                // The first non-comment line may be a header.
                Err(_) if rows.is_empty() && !header_seen => {
                    header_seen = true;
                    continue;
                }
                Err(c) => {
                    return Err(err(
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
            if !(2..=5).contains(&values.len()) {
                return Err(err(
                    line,
                    format!(
                        "{} columns; expected 2 to 5: t, position[, velocity[, acceleration[, jerk]]]",
                        values.len()
                    ),
                ));
            }
            if let Some(first) = rows.first().filter(|r| r.len() != values.len()) {
                return Err(err(
                    line,
                    format!(
                        "{} columns, the first row has {}",
                        values.len(),
                        first.len()
                    ),
                ));
            }
            if let Some(c) = values.iter().position(|v| !v.is_finite()) {
                return Err(err(
                    line,
                    format!("column {} ({}) is not finite", c + 1, COLUMNS[c]),
                ));
            }
            if let Some(prev) = rows.last().filter(|r| values[0] <= r[0]) {
                return Err(err(
                    line,
                    format!(
                        "t = {} does not increase (the row before has {})",
                        values[0], prev[0]
                    ),
                ));
            }
            rows.push(values);
        }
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

/// Column names of a `csv` reference, for errors.
const COLUMNS: [&str; 5] = ["t", "position", "velocity", "acceleration", "jerk"];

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

/// A piecewise-linear shape through `knots` (`(time from its start, position)`, times
/// non-decreasing, starting at 0), evaluated at `t` from its start: before the first
/// knot the first position, after the last the last one.
fn piecewise_linear(knots: &[(f64, f64)], t: f64) -> Sample {
    let last = knots[knots.len() - 1];
    if t < knots[0].0 {
        return hold(knots[0].1);
    }
    if t >= last.0 {
        return hold(last.1);
    }
    // The segment [k_i, k_i+1) holding t (zero-length segments are never chosen).
    let i = knots.partition_point(|k| k.0 <= t) - 1;
    let ((t0, y0), (t1, y1)) = (knots[i], knots[i + 1]);
    let slope = (y1 - y0) / (t1 - t0);
    Sample {
        position: y0 + slope * (t - t0),
        velocity: slope,
        acceleration: 0.0,
        jerk: 0.0,
    }
}

impl Reference {
    /// The reference at time `t` (s).
    pub fn sample(&self, t: f64) -> Sample {
        use std::f64::consts::TAU;
        match *self {
            Reference::Step { from, to, at } => hold(if t < at { from } else { to }),
            Reference::MultiStep { from, ref steps } => hold(
                steps
                    .iter()
                    .take_while(|s| t >= s.at)
                    .last()
                    .map_or(from, |s| s.to),
            ),
            Reference::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => {
                let w = TAU * freq_hz;
                let (s, c) = (w * t + phase).sin_cos();
                Sample {
                    position: offset + amplitude * s,
                    velocity: amplitude * w * c,
                    acceleration: -amplitude * w * w * s,
                    jerk: -amplitude * w * w * w * c,
                }
            }
            Reference::Ramp { from, slope, at } => {
                if t < at {
                    hold(from)
                } else {
                    Sample {
                        position: from + slope * (t - at),
                        velocity: slope,
                        acceleration: 0.0,
                        jerk: 0.0,
                    }
                }
            }
            Reference::Smooth {
                from,
                to,
                at,
                duration,
            } => {
                if t <= at {
                    return hold(from);
                }
                if t >= at + duration {
                    return hold(to);
                }
                let d = to - from;
                let s = (t - at) / duration;
                let (s2, s3) = (s * s, s * s * s);
                Sample {
                    position: from + d * (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2),
                    velocity: d / duration * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2),
                    acceleration: d / duration.powi(2) * (60.0 * s - 180.0 * s2 + 120.0 * s3),
                    jerk: d / duration.powi(3) * (60.0 - 360.0 * s + 360.0 * s2),
                }
            }
            Reference::Chirp {
                offset,
                amplitude,
                f0_hz,
                f1_hz,
                sweep_s,
            } => {
                // phi' = w(t) = 2 pi (f0 + k t), phi'' = c = 2 pi k during the sweep.
                let k = (f1_hz - f0_hz) / sweep_s;
                let (phi, w, c) = if t <= sweep_s {
                    (
                        TAU * (f0_hz * t + 0.5 * k * t * t),
                        TAU * (f0_hz + k * t),
                        TAU * k,
                    )
                } else {
                    let end = TAU * (f0_hz * sweep_s + 0.5 * k * sweep_s * sweep_s);
                    (end + TAU * f1_hz * (t - sweep_s), TAU * f1_hz, 0.0)
                };
                let (s, co) = phi.sin_cos();
                Sample {
                    position: offset + amplitude * s,
                    velocity: amplitude * co * w,
                    acceleration: amplitude * (-s * w * w + co * c),
                    jerk: amplitude * (-co * w * w * w - 3.0 * s * w * c),
                }
            }
            Reference::Triangle {
                from,
                to,
                period_s,
                at,
            } => {
                if t < at {
                    return hold(from);
                }
                let knots = [(0.0, from), (0.5 * period_s, to), (period_s, from)];
                piecewise_linear(&knots, (t - at).rem_euclid(period_s))
            }
            Reference::Trapezoid {
                from,
                to,
                at,
                rise_s,
                hold_s,
                fall_s,
                period_s,
            } => {
                if t < at {
                    return hold(from);
                }
                let knots = [
                    (0.0, from),
                    (rise_s, to),
                    (rise_s + hold_s, to),
                    (rise_s + hold_s + fall_s, from),
                ];
                let local = match period_s {
                    Some(p) => (t - at).rem_euclid(p),
                    None => t - at,
                };
                piecewise_linear(&knots, local)
            }
            Reference::Csv { at, ref table, .. } => match table {
                Some(tab) => tab.sample(t - at),
                // Not loaded (a bug of the caller): a position no stroke check accepts.
                None => hold(f64::NAN),
            },
        }
    }

    /// Reads the file of a `csv` reference (relative to `dir`, the scenario file's
    /// directory); `field` is the reference's field, `reference.bucket`. Other kinds
    /// have nothing to read.
    pub fn load_files(&mut self, dir: &Path, field: &str) -> Result<(), CsvError> {
        if let Reference::Csv { file, table, .. } = self {
            let path = dir.join(&*file);
            *table = Some(Arc::new(CsvTrajectory::read(
                &path,
                &format!("{field}.file"),
            )?));
        }
        Ok(())
    }

    /// The step this reference makes, if it is a single step: `(from, to, at)`. Step
    /// metrics (overshoot, settling time) are computed for these.
    pub fn single_step(&self) -> Option<(f64, f64, f64)> {
        match *self {
            Reference::Step { from, to, at } if from != to => Some((from, to, at)),
            _ => None,
        }
    }

    /// The steps this reference makes, in time order, each held until the next (step
    /// metrics are computed per step): a step's one, a multi-step's every jump that
    /// changes the position; none for the other shapes.
    pub fn steps(&self) -> Vec<StepSpan> {
        match self {
            Reference::Step { from, to, at } if from != to => vec![StepSpan {
                from: *from,
                to: *to,
                at: *at,
                until: None,
            }],
            Reference::MultiStep { from, steps } => {
                let mut out: Vec<StepSpan> = Vec::new();
                let mut level = *from;
                for s in steps {
                    if s.to == level {
                        continue;
                    }
                    if let Some(prev) = out.last_mut() {
                        prev.until = Some(s.at);
                    }
                    out.push(StepSpan {
                        from: level,
                        to: s.to,
                        at: s.at,
                        until: None,
                    });
                    level = s.to;
                }
                out
            }
            _ => Vec::new(),
        }
    }

    /// Checks the parameters (finite, positive where they must be).
    pub fn validate(&self, v: &mut Validator) {
        match self {
            Reference::Step { from, to, at } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
            }
            Reference::MultiStep { from, steps } => {
                v.finite("from", *from);
                let mut last = 0.0;
                for (i, s) in steps.iter().enumerate() {
                    v.finite(&format!("steps[{i}].to"), s.to);
                    v.non_negative(&format!("steps[{i}].at"), s.at);
                    if s.at < last {
                        v.fail(
                            &format!("steps[{i}].at"),
                            format!("steps must be in time order, {} < {last}", s.at),
                        );
                    }
                    last = s.at;
                }
            }
            Reference::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => {
                v.finite("offset", *offset);
                v.finite("amplitude", *amplitude);
                v.positive("freq_hz", *freq_hz);
                v.finite("phase", *phase);
            }
            Reference::Ramp { from, slope, at } => {
                v.finite("from", *from);
                v.finite("slope", *slope);
                v.non_negative("at", *at);
            }
            Reference::Smooth {
                from,
                to,
                at,
                duration,
            } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
                v.positive("duration", *duration);
            }
            Reference::Chirp {
                offset,
                amplitude,
                f0_hz,
                f1_hz,
                sweep_s,
            } => {
                v.finite("offset", *offset);
                v.finite("amplitude", *amplitude);
                v.non_negative("f0_hz", *f0_hz);
                v.non_negative("f1_hz", *f1_hz);
                v.positive("sweep_s", *sweep_s);
            }
            Reference::Triangle {
                from,
                to,
                period_s,
                at,
            } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.positive("period_s", *period_s);
                v.non_negative("at", *at);
            }
            Reference::Trapezoid {
                from,
                to,
                at,
                rise_s,
                hold_s,
                fall_s,
                period_s,
            } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
                v.positive("rise_s", *rise_s);
                v.non_negative("hold_s", *hold_s);
                v.positive("fall_s", *fall_s);
                if let Some(p) = period_s {
                    let busy = rise_s + hold_s + fall_s;
                    if !(p.is_finite() && *p >= busy) {
                        v.fail(
                            "period_s",
                            format!("must be at least rise_s + hold_s + fall_s = {busy}, got {p}"),
                        );
                    }
                }
            }
            Reference::Csv { file, at, .. } => {
                if file.as_os_str().is_empty() {
                    v.fail("file", "must name a CSV file");
                }
                v.finite("at", *at);
            }
        }
    }
}

/// A load force on a cylinder's rod (`[disturbance.<cylinder>]`), N, + pushes the rod
/// in (the plant's `<cyl>.external_force` convention).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Disturbance {
    /// `force` all the time.
    Constant {
        /// N.
        force: f64,
    },
    /// `from` until `at`, then `to`.
    Step {
        /// N.
        #[serde(default)]
        from: f64,
        /// N.
        to: f64,
        /// s.
        at: f64,
    },
    /// `offset + amplitude * sin(2 pi freq_hz t + phase)`.
    Sine {
        /// N.
        #[serde(default)]
        offset: f64,
        /// N.
        amplitude: f64,
        /// Hz.
        freq_hz: f64,
        /// rad.
        #[serde(default)]
        phase: f64,
    },
    /// Band-limited noise: `offset + sum_k a sin(2 pi f_k t + phi_k)`, a random-phase
    /// multisine of [`RANDOM_COMPONENTS`] lines, one drawn uniformly in each of as many
    /// equal slices of `[low_hz, high_hz]`, with uniform random phases and
    /// `a = std * sqrt(2 / N)`: its spectrum is flat over the band (one-sided power
    /// density `std^2 / (high_hz - low_hz)`), nothing outside it, and its standard
    /// deviation over a long window is `std`. Drawn from the scenario's seed (and the
    /// cylinder: each gets its own stream) by [`Disturbance::seeded`], so a run is
    /// reproducible and `--seed` changes it. Until seeded it is `offset`.
    Random {
        /// Mean force, N.
        #[serde(default)]
        offset: f64,
        /// Standard deviation, N.
        std: f64,
        /// Upper band edge, Hz (below the Nyquist frequency `1 / (2 period)`).
        high_hz: f64,
        /// Lower band edge, Hz.
        #[serde(default)]
        low_hz: f64,
        /// The drawn lines, `(2 pi f_k, phi_k)`, and the amplitude.
        #[serde(skip)]
        lines: Option<Arc<RandomLines>>,
    },
}

/// Lines of a [`Disturbance::Random`] multisine.
pub const RANDOM_COMPONENTS: usize = 64;

/// The drawn lines of a [`Disturbance::Random`].
#[derive(Debug, Clone, PartialEq)]
pub struct RandomLines {
    /// Amplitude of each line, N.
    pub amplitude: f64,
    /// `(angular frequency rad/s, phase rad)` of each line.
    pub lines: Vec<(f64, f64)>,
}

impl Disturbance {
    /// The force at time `t`, N.
    pub fn force(&self, t: f64) -> f64 {
        match *self {
            Disturbance::Constant { force } => force,
            Disturbance::Step { from, to, at } => {
                if t < at {
                    from
                } else {
                    to
                }
            }
            Disturbance::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => offset + amplitude * (std::f64::consts::TAU * freq_hz * t + phase).sin(),
            Disturbance::Random {
                offset, ref lines, ..
            } => {
                offset
                    + lines.as_ref().map_or(0.0, |l| {
                        l.amplitude
                            * l.lines
                                .iter()
                                .map(|(w, phi)| (w * t + phi).sin())
                                .sum::<f64>()
                    })
            }
        }
    }

    /// The disturbance with its random parts drawn from `seed` on stream `stream` (the
    /// runner uses the cylinder's bus index): the lines of a `random` disturbance. The
    /// other kinds are returned as they are.
    pub fn seeded(mut self, seed: u64, stream: u64) -> Disturbance {
        if let Disturbance::Random {
            std,
            high_hz,
            low_hz,
            lines,
            ..
        } = &mut self
        {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // Streams apart from the plant's and the bus faults' (which use stream 0).
            rng.set_stream(0x6469_7374_0000_0000 | stream);
            let n = RANDOM_COMPONENTS;
            let slice = (*high_hz - *low_hz) / n as f64;
            let drawn = (0..n)
                .map(|k| {
                    let f = *low_hz + (k as f64 + rng.random::<f64>()) * slice;
                    let phi = std::f64::consts::TAU * rng.random::<f64>();
                    (std::f64::consts::TAU * f, phi)
                })
                .collect();
            *lines = Some(Arc::new(RandomLines {
                amplitude: *std * (2.0 / n as f64).sqrt(),
                lines: drawn,
            }));
        }
        self
    }

    /// The highest frequency in the disturbance, Hz (checked against the control
    /// period's Nyquist frequency).
    pub fn max_frequency_hz(&self) -> f64 {
        match *self {
            Disturbance::Constant { .. } | Disturbance::Step { .. } => 0.0,
            Disturbance::Sine { freq_hz, .. } => freq_hz,
            Disturbance::Random { high_hz, .. } => high_hz,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self, v: &mut Validator) {
        match self {
            Disturbance::Constant { force } => {
                v.finite("force", *force);
            }
            Disturbance::Step { from, to, at } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
            }
            Disturbance::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => {
                v.finite("offset", *offset);
                v.finite("amplitude", *amplitude);
                v.positive("freq_hz", *freq_hz);
                v.finite("phase", *phase);
            }
            Disturbance::Random {
                offset,
                std,
                high_hz,
                low_hz,
                ..
            } => {
                v.finite("offset", *offset);
                v.non_negative("std", *std);
                v.non_negative("low_hz", *low_hz);
                v.positive("high_hz", *high_hz);
                if high_hz <= low_hz {
                    v.fail(
                        "high_hz",
                        format!("must be above low_hz = {low_hz}, got {high_hz}"),
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each derivative is the central difference of the one above it.
    fn check_derivatives(r: &Reference, times: &[f64]) {
        let h = 1e-6;
        for &t in times {
            let (a, b, m) = (r.sample(t - h), r.sample(t + h), r.sample(t));
            let d = |x: f64, y: f64| (y - x) / (2.0 * h);
            let tol = |x: f64| 1e-4 * (1.0 + x.abs());
            assert!(
                (d(a.position, b.position) - m.velocity).abs() < tol(m.velocity),
                "{r:?} v at {t}"
            );
            assert!(
                (d(a.velocity, b.velocity) - m.acceleration).abs() < tol(m.acceleration),
                "{r:?} a at {t}"
            );
            assert!(
                (d(a.acceleration, b.acceleration) - m.jerk).abs() < tol(m.jerk),
                "{r:?} j at {t}"
            );
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let times = [0.13, 0.41, 0.77, 1.3, 2.9];
        check_derivatives(
            &Reference::Sine {
                offset: 0.2,
                amplitude: 0.125,
                freq_hz: 0.325,
                phase: 0.3,
            },
            &times,
        );
        check_derivatives(
            &Reference::Smooth {
                from: 0.05,
                to: 0.3,
                at: 0.1,
                duration: 1.5,
            },
            &times,
        );
        check_derivatives(
            &Reference::Chirp {
                offset: 0.2,
                amplitude: 0.01,
                f0_hz: 0.5,
                f1_hz: 3.0,
                sweep_s: 2.0,
            },
            &times,
        );
        check_derivatives(
            &Reference::Ramp {
                from: 0.0,
                slope: 0.01,
                at: 0.1,
            },
            &times,
        );
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12 * (1.0 + b.abs())
    }

    #[test]
    fn triangle_by_hand() {
        let r = Reference::Triangle {
            from: 0.0,
            to: 0.1,
            period_s: 2.0,
            at: 1.0,
        };
        assert_eq!(r.sample(0.5), hold(0.0));
        let s = r.sample(1.5);
        assert!(close(s.position, 0.05) && close(s.velocity, 0.1), "{s:?}");
        let s = r.sample(2.5);
        assert!(close(s.position, 0.05) && close(s.velocity, -0.1), "{s:?}");
        // Second period: t - at = 2.25 -> 0.25 into the period.
        assert!(close(r.sample(3.25).position, 0.025));
        assert_eq!((s.acceleration, s.jerk), (0.0, 0.0));
        check_derivatives(&r, &[1.3, 1.7, 2.4, 3.9]);
    }

    #[test]
    fn trapezoid_by_hand() {
        let once = Reference::Trapezoid {
            from: 0.0,
            to: 0.1,
            at: 1.0,
            rise_s: 1.0,
            hold_s: 2.0,
            fall_s: 0.5,
            period_s: None,
        };
        for (t, p, v) in [
            (0.5, 0.0, 0.0),
            (1.5, 0.05, 0.1),
            (3.0, 0.1, 0.0),
            (4.25, 0.05, -0.2),
            (10.0, 0.0, 0.0),
        ] {
            let s = once.sample(t);
            assert!(close(s.position, p) && close(s.velocity, v), "t {t}: {s:?}");
        }
        let mut periodic = once.clone();
        if let Reference::Trapezoid { period_s, .. } = &mut periodic {
            *period_s = Some(5.0);
        }
        // 6.5 s is 0.5 s into the second period, as 1.5 s is into the first.
        assert!(close(periodic.sample(6.5).position, 0.05));
        assert!(close(periodic.sample(5.75).position, 0.0));
        check_derivatives(&periodic, &[1.2, 2.5, 4.2, 6.6]);
    }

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
        let r = Reference::Csv {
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

    #[test]
    fn steps_of_step_and_multi_step() {
        let m = Reference::MultiStep {
            from: 0.1,
            steps: vec![
                StepPoint { at: 1.0, to: 0.2 },
                StepPoint { at: 1.5, to: 0.2 },
                StepPoint { at: 2.0, to: 0.15 },
            ],
        };
        let spans = m.steps();
        assert_eq!(spans.len(), 2, "a jump to the same level is no step");
        assert_eq!(
            (spans[0].from, spans[0].to, spans[0].at, spans[0].until),
            (0.1, 0.2, 1.0, Some(2.0))
        );
        assert_eq!(
            (spans[1].from, spans[1].to, spans[1].until),
            (0.2, 0.15, None)
        );
        let s = Reference::Step {
            from: 0.0,
            to: 0.1,
            at: 0.5,
        };
        assert_eq!(s.steps().len(), 1);
        assert!(
            Reference::Step {
                from: 0.1,
                to: 0.1,
                at: 0.5
            }
            .steps()
            .is_empty()
        );
    }

    fn random(seed: u64, stream: u64) -> Disturbance {
        Disturbance::Random {
            offset: 100.0,
            std: 500.0,
            high_hz: 20.0,
            low_hz: 2.0,
            lines: None,
        }
        .seeded(seed, stream)
    }

    #[test]
    fn random_disturbance_is_reproducible_band_limited_and_has_its_std() {
        let unseeded = Disturbance::Random {
            offset: 100.0,
            std: 500.0,
            high_hz: 20.0,
            low_hz: 2.0,
            lines: None,
        };
        assert_eq!(unseeded.force(1.0), 100.0);
        let (a, b, c, d) = (random(7, 0), random(7, 0), random(8, 0), random(7, 1));
        let times: Vec<f64> = (0..200_000).map(|k| k as f64 * 0.002).collect();
        let fa: Vec<f64> = times.iter().map(|&t| a.force(t)).collect();
        assert!(
            times
                .iter()
                .zip(&fa)
                .all(|(&t, &f)| b.force(t).to_bits() == f.to_bits())
        );
        assert!(
            times.iter().take(100).any(|&t| c.force(t) != a.force(t)),
            "seed changes it"
        );
        assert!(
            times.iter().take(100).any(|&t| d.force(t) != a.force(t)),
            "stream changes it"
        );
        // Over 400 s (800 periods of the lowest line) mean and std are the set ones.
        let n = fa.len() as f64;
        let mean = fa.iter().sum::<f64>() / n;
        let std = (fa.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 100.0).abs() < 5.0, "mean {mean}");
        assert!((std - 500.0).abs() < 10.0, "std {std}");
        // Every line inside the band, one per slice.
        let Disturbance::Random { lines: Some(l), .. } = &a else {
            panic!("not seeded")
        };
        assert_eq!(l.lines.len(), RANDOM_COMPONENTS);
        let slice = 18.0 / RANDOM_COMPONENTS as f64;
        for (k, (w, _)) in l.lines.iter().enumerate() {
            let f = w / std::f64::consts::TAU;
            assert!(
                f >= 2.0 + k as f64 * slice && f < 2.0 + (k + 1) as f64 * slice,
                "line {k}: {f} Hz"
            );
        }
        assert_eq!(a.max_frequency_hz(), 20.0);
    }

    #[test]
    fn smooth_and_steps_reach_their_targets() {
        let s = Reference::Smooth {
            from: 0.0,
            to: 0.1,
            at: 0.5,
            duration: 1.0,
        };
        assert_eq!(s.sample(0.0).position, 0.0);
        assert!((s.sample(1.0).position - 0.05).abs() < 1e-12);
        assert_eq!(s.sample(2.0).position, 0.1);
        let m = Reference::MultiStep {
            from: 0.1,
            steps: vec![
                StepPoint { at: 1.0, to: 0.2 },
                StepPoint { at: 2.0, to: 0.15 },
            ],
        };
        assert_eq!(m.sample(0.5).position, 0.1);
        assert_eq!(m.sample(1.0).position, 0.2);
        assert_eq!(m.sample(2.5).position, 0.15);
    }
}
