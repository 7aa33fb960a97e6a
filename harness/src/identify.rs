//! Plant identification the way a bench engineer checks an emulation: excite, record, fit,
//! and compare with the paper's identified transfer functions (`docs/paper.md`, "The
//! paper, digested" 8).
//!
//! # Why open loop, at the plant's valve input
//!
//! The paper identified its bench from amplifier current to spool (`G1`, 2nd order) and
//! from spool to rod (`G2`, an integrator behind the hydraulic mode). Both are properties
//! of the plant, not of a control loop, so [`excite`] drives the scenario's plant directly
//! with a test signal on the valve command — as on a bench with the controller
//! disconnected and a signal generator on the amplifier — instead of running the
//! scenario's controller. The signal is an offset (the operating point: the hydraulic
//! damping depends on the flow through the metering edges, so a slow extension rather
//! than a centred valve) plus a zero-mean PRBS, chirp or square wave. The rod integrates
//! the flow, so the record ends early, with a note, when the rod comes within 5 % of
//! either end of its stroke (a cushion or the end stop would otherwise enter the fit).
//!
//! The same fit runs on a recorded signals file ([`read_signals`]): the harness's own
//! `signals.csv`, or a team's bench data with their column names.
//!
//! # Units
//!
//! `G1` is read in mA -> mm and `G2` in mm -> mm, as the paper does (see
//! `plant_models::hydraulics::valve`): the command (V) becomes the amplifier current
//! through the amplifier gain (30 mA/V, Table 1) after the +-10 V saturation, and the
//! normalised spool position becomes millimetres through the spool stroke (18.75 mm).
//! Both factors are [`Units`], defaulting to the bench's values.
//!
//! # The fits
//!
//! [`controllers::identify`]: ARX by least squares, poles mapped to continuous time
//! exactly. `G2` is fitted through the rod velocity (measured, or differenced from the
//! position) with a 2nd-order model and the integrator added back.

use std::path::{Path, PathBuf};

use controllers::identify::{IdentifyError, SecondOrder, fit_integrating, fit_second_order, prbs};
use plant_models::{Plant, StepError};
use serde::Serialize;

/// Why an excitation run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum ExciteError {
    /// The plant has no such port.
    #[error(
        "the plant has no port `{0}` (identification needs `<cyl>.valve_command`, `.position`, `.spool_position`)"
    )]
    NoPort(String),
    /// The plant refused a step.
    #[error("plant step failed: {0}")]
    Step(#[from] StepError),
    /// Too little data before the rod reached the end of its stroke.
    #[error(
        "the rod reached the end of its stroke after {0} samples: too few to identify (start the rod away from its stroke ends with the scenario's `plant.overrides`, e.g. `initial.position`, lower --offset or shorten --duration)"
    )]
    StrokeEnd(usize),
}

/// Why a signals file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SignalsError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A row is not valid CSV, or has a field that is not a number.
    #[error("{path}:{line}: {message}")]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong, with the column.
        message: String,
    },
    /// A needed column is missing from the header.
    #[error("{path}:1: no column `{column}` (columns: {available})")]
    NoColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
        /// The header's columns.
        available: String,
    },
    /// The time column is not evenly spaced (ARX needs a fixed sample period).
    #[error("{path}:{line}: time step {dt} s differs from the first one, {dt0} s: resample first")]
    Uneven {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// This step.
        dt: f64,
        /// The first step.
        dt0: f64,
    },
    /// Fewer than two samples: no sample period, nothing to fit.
    #[error("{path}: {rows} data rows; at least 2 are needed (evenly sampled)")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// The data rows it has.
        rows: usize,
    },
}

/// The shape of the test signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// Pseudo-random binary sequence: broadband, the default.
    Prbs,
    /// Linear frequency sweep.
    Chirp,
    /// Square wave.
    Steps,
}

/// The test signal on the valve command: `offset + amplitude * shape(t)`, V.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Excitation {
    /// Shape.
    pub shape: Shape,
    /// Operating point, V (+ extends).
    pub offset_v: f64,
    /// Amplitude, V.
    pub amplitude_v: f64,
    /// PRBS: hold of each level; steps: half period, s.
    pub hold_s: f64,
    /// Chirp start and end frequency, Hz.
    pub chirp_hz: (f64, f64),
    /// PRBS seed (not 0).
    pub seed: u16,
}

impl Default for Excitation {
    /// 1 V (10 % spool: the plant's design point, a slow extension) +- 0.5 V PRBS held
    /// 10 ms, i.e. flat up to about 40 Hz: past the 3 Hz spool and the 33 Hz hydraulic
    /// mode.
    fn default() -> Self {
        Excitation {
            shape: Shape::Prbs,
            offset_v: 1.0,
            amplitude_v: 0.5,
            hold_s: 0.01,
            chirp_hz: (0.5, 60.0),
            seed: 0xACE1,
        }
    }
}

impl Excitation {
    /// The command at each of `n` samples `dt` apart, V.
    pub fn signal(&self, n: usize, dt: f64) -> Vec<f64> {
        let shape: Vec<f64> = match self.shape {
            Shape::Prbs => prbs(n, (self.hold_s / dt).round().max(1.0) as usize, self.seed),
            Shape::Steps => {
                let half = (self.hold_s / dt).round().max(1.0) as usize;
                (0..n)
                    .map(|k| {
                        if (k / half).is_multiple_of(2) {
                            1.0
                        } else {
                            -1.0
                        }
                    })
                    .collect()
            }
            Shape::Chirp => {
                let (f0, f1) = self.chirp_hz;
                let t_end = n as f64 * dt;
                (0..n)
                    .map(|k| {
                        let t = k as f64 * dt;
                        let phase =
                            2.0 * std::f64::consts::PI * (f0 * t + 0.5 * (f1 - f0) / t_end * t * t);
                        phase.sin()
                    })
                    .collect()
            }
        };
        shape
            .into_iter()
            .map(|s| self.offset_v + self.amplitude_v * s)
            .collect()
    }
}

/// The sampled signals one cylinder's fit needs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Record {
    /// Sample period, s.
    pub dt: f64,
    /// Valve command, V.
    pub command_v: Vec<f64>,
    /// Normalised spool position (1 = fully open P->A).
    pub spool: Vec<f64>,
    /// Rod position, m.
    pub position_m: Vec<f64>,
    /// Rod velocity, m/s, when recorded.
    pub velocity_m_s: Option<Vec<f64>>,
    /// Why the record is shorter than asked, if it is.
    pub note: Option<String>,
}

/// Fraction of the stroke kept clear at each end.
const STROKE_MARGIN: f64 = 0.05;
/// Fewest samples worth fitting (a few hundred periods of the spool's 3 Hz at 2 ms).
const MIN_SAMPLES: usize = 200;

/// Drives `cylinder`'s valve of `plant` with `excitation` for `duration` s in steps of
/// `dt` and records what the fit needs (the sensor view, as a bench would measure it).
/// Every other input stays 0. The plant is used as it is (reset and seeded by the caller).
pub fn excite(
    plant: &mut dyn Plant,
    cylinder: &str,
    excitation: &Excitation,
    dt: f64,
    duration: f64,
) -> Result<Record, ExciteError> {
    let ports = plant.ports().clone();
    let input = |name: String| ports.input_port(&name).ok_or(ExciteError::NoPort(name));
    let output = |name: String| ports.output_port(&name).ok_or(ExciteError::NoPort(name));
    let u_i = input(format!("{cylinder}.valve_command"))?;
    let x_i = output(format!("{cylinder}.position"))?;
    let s_i = output(format!("{cylinder}.spool_position"))?;
    let v_i = ports.output_port(&format!("{cylinder}.velocity"));
    let (lo, hi) = ports[x_i]
        .range
        .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let margin = if (hi - lo).is_finite() {
        STROKE_MARGIN * (hi - lo)
    } else {
        0.0
    };

    let n = (duration / dt).round() as usize;
    let commands = excitation.signal(n, dt);
    let mut inputs = vec![0.0; ports.inputs().len()];
    let mut rec = Record {
        dt,
        velocity_m_s: v_i.map(|_| Vec::with_capacity(n)),
        ..Record::default()
    };
    for (k, &u) in commands.iter().enumerate() {
        let out = plant.outputs();
        let x = out[x_i];
        if x < lo + margin || x > hi - margin {
            rec.note = Some(format!(
                "stopped at t = {:.3} s of {duration} s: the rod is within {:.0} % of its stroke end",
                k as f64 * dt,
                STROKE_MARGIN * 100.0
            ));
            break;
        }
        // Sample, then apply the command for the next period: input u[k] acts on the
        // outputs from sample k + 1, the delay the ARX fits expect.
        rec.command_v.push(u);
        rec.spool.push(out[s_i]);
        rec.position_m.push(x);
        if let (Some(v), Some(i)) = (rec.velocity_m_s.as_mut(), v_i) {
            v.push(out[i]);
        }
        inputs[u_i] = u;
        plant.step(dt, &inputs)?;
    }
    if rec.command_v.len() < MIN_SAMPLES {
        return Err(ExciteError::StrokeEnd(rec.command_v.len()));
    }
    Ok(rec)
}

/// Column names of a signals file. The defaults are the harness's `signals.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Columns {
    /// Time, s.
    pub time: String,
    /// Valve command, V.
    pub command: String,
    /// Normalised spool position.
    pub spool: String,
    /// Rod position, m.
    pub position: String,
    /// Rod velocity, m/s (optional: differenced from the position when absent).
    pub velocity: String,
}

impl Columns {
    /// The columns `hil run` writes for `cylinder`.
    pub fn harness(cylinder: &str) -> Columns {
        Columns {
            time: "t_s".into(),
            command: format!("{cylinder}_cmd_v"),
            spool: format!("{cylinder}_spool"),
            position: format!("{cylinder}_pos_m"),
            velocity: format!("{cylinder}_vel_m_s"),
        }
    }
}

/// Reads a recorded signals file (CSV with a header; evenly sampled).
pub fn read_signals(path: &Path, columns: &Columns) -> Result<Record, SignalsError> {
    let io = |source| SignalsError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(file);
    let header = reader
        .headers()
        .map_err(|e| SignalsError::Row {
            path: path.to_path_buf(),
            line: 1,
            message: e.to_string(),
        })?
        .clone();
    let find = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str| {
        find(name).ok_or_else(|| SignalsError::NoColumn {
            path: path.to_path_buf(),
            column: name.to_string(),
            available: header.iter().collect::<Vec<_>>().join(", "),
        })
    };
    let (t_i, u_i, s_i, x_i) = (
        need(&columns.time)?,
        need(&columns.command)?,
        need(&columns.spool)?,
        need(&columns.position)?,
    );
    let v_i = find(&columns.velocity);

    let mut rec = Record {
        velocity_m_s: v_i.map(|_| Vec::new()),
        ..Record::default()
    };
    let mut times = Vec::new();
    for row in reader.records() {
        let row = row.map_err(|e| SignalsError::Row {
            path: path.to_path_buf(),
            line: e.position().map_or(0, |p| p.line()),
            message: e.to_string(),
        })?;
        let line = row.position().map_or(0, |p| p.line());
        let num = |i: usize| -> Result<f64, SignalsError> {
            let text = row.get(i).unwrap_or("");
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| SignalsError::Row {
                    path: path.to_path_buf(),
                    line,
                    message: format!("{}: `{text}` is not a finite number", &header[i]),
                })
        };
        times.push((line, num(t_i)?));
        rec.command_v.push(num(u_i)?);
        rec.spool.push(num(s_i)?);
        rec.position_m.push(num(x_i)?);
        if let (Some(v), Some(i)) = (rec.velocity_m_s.as_mut(), v_i) {
            v.push(num(i)?);
        }
    }
    if times.len() < 2 {
        return Err(SignalsError::TooShort {
            path: path.to_path_buf(),
            rows: times.len(),
        });
    }
    {
        let dt0 = times[1].1 - times[0].1;
        for w in times.windows(2) {
            let dt = w[1].1 - w[0].1;
            // Written so that a NaN step also fails.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(dt0 > 0.0) || (dt - dt0).abs() > 1e-6 * dt0.abs().max(1e-9) + 1e-9 {
                return Err(SignalsError::Uneven {
                    path: path.to_path_buf(),
                    line: w[1].0,
                    dt,
                    dt0,
                });
            }
        }
        rec.dt = dt0;
    }
    Ok(rec)
}

/// Factors from the recorded units to the paper's (mA, mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Units {
    /// Amplifier gain, mA/V (Table 1: 30).
    pub amplifier_ma_per_v: f64,
    /// Amplifier input saturation, V (Table 1: 10).
    pub input_limit_v: f64,
    /// Spool travel at full opening, mm (the plant's `valve.spool_stroke`: 18.75).
    pub spool_stroke_mm: f64,
}

impl Default for Units {
    fn default() -> Self {
        Units {
            amplifier_ma_per_v: 30.0,
            input_limit_v: 10.0,
            spool_stroke_mm: 18.7532,
        }
    }
}

/// One identified transfer function, in the paper's form.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransferFunction {
    /// Numerator `b0` of `b0 / ([s] (s^2 + a1 s + a0))`.
    pub numerator: f64,
    /// `a1`.
    pub a1: f64,
    /// `a0`.
    pub a0: f64,
    /// Whether the denominator has the factor `s`.
    pub integrating: bool,
    /// Natural frequency, rad/s.
    pub wn_rad_s: f64,
    /// Natural frequency, Hz.
    pub wn_hz: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Gain of the non-integrating part (`b0 / a0`).
    pub gain: f64,
    /// Poles, `[re, im]` rad/s (the integrator's 0 first when integrating).
    pub poles: Vec<[f64; 2]>,
}

impl From<SecondOrder> for TransferFunction {
    fn from(g: SecondOrder) -> Self {
        let (numerator, a1, a0) = g.paper_form();
        let (wn, zeta) = (g.mode.wn, g.mode.zeta);
        let re = -zeta * wn;
        let disc = 1.0 - zeta * zeta;
        let mut poles = Vec::new();
        if g.integrating {
            poles.push([0.0, 0.0]);
        }
        if disc >= 0.0 {
            let im = wn * disc.sqrt();
            poles.extend([[re, im], [re, -im]]);
        } else {
            let d = wn * (-disc).sqrt();
            poles.extend([[re + d, 0.0], [re - d, 0.0]]);
        }
        TransferFunction {
            numerator,
            a1,
            a0,
            integrating: g.integrating,
            wn_rad_s: wn,
            wn_hz: g.mode.hz(),
            zeta,
            gain: g.gain,
            poles,
        }
    }
}

impl TransferFunction {
    /// The paper's `b0 / ([s] (s^2 + a1 s + a0))` from its coefficients.
    pub fn from_coefficients(numerator: f64, a1: f64, a0: f64, integrating: bool) -> Self {
        let wn = a0.sqrt();
        SecondOrder {
            mode: controllers::identify::Mode {
                wn,
                zeta: a1 / (2.0 * wn),
            },
            gain: numerator / a0,
            integrating,
        }
        .into()
    }

    /// `b0/(s^2 + a1 s + a0)`, with a leading `s` when integrating.
    pub fn formula(&self) -> String {
        let quad = format!("s^2 + {:.4} s + {:.5}", self.a1, self.a0);
        let den = if self.integrating {
            format!("s ({quad})")
        } else {
            quad
        };
        format!("{:.5} / ({den})", self.numerator)
    }
}

/// The paper's `G1` (section 5.1).
pub fn paper_g1() -> TransferFunction {
    TransferFunction::from_coefficients(22.21, 30.16, 355.3, false)
}

/// The paper's extending `G2` with its `3.1e7 s^2` read as `31.0 s^2` (`docs/paper.md`,
/// "The paper, digested" 8: almost surely a typesetting error; as printed it would be an
/// overdamped system).
pub fn paper_g2_corrected() -> TransferFunction {
    TransferFunction::from_coefficients(64238.96, 31.0, 44383.68, true)
}

/// The two fits, with what went into them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identified {
    /// Samples fitted.
    pub samples: usize,
    /// Sample period, s.
    pub dt_s: f64,
    /// The unit factors used.
    pub units: Units,
    /// Amplifier current (mA) -> spool (mm).
    pub g1: TransferFunction,
    /// Spool (mm) -> rod position (mm).
    pub g2: TransferFunction,
    /// Whether the rod velocity was measured (`false`: differenced from the position).
    pub measured_velocity: bool,
}

/// Fits `G1` and `G2` to a record.
pub fn identify(rec: &Record, units: &Units) -> Result<Identified, IdentifyError> {
    let current_ma: Vec<f64> = rec
        .command_v
        .iter()
        .map(|u| units.amplifier_ma_per_v * u.clamp(-units.input_limit_v, units.input_limit_v))
        .collect();
    let spool_mm: Vec<f64> = rec
        .spool
        .iter()
        .map(|s| s * units.spool_stroke_mm)
        .collect();
    let g1 = fit_second_order(&current_ma, &spool_mm, rec.dt)?;
    let position_mm: Vec<f64> = rec.position_m.iter().map(|x| x * 1e3).collect();
    let velocity_mm: Option<Vec<f64>> = rec
        .velocity_m_s
        .as_ref()
        .map(|v| v.iter().map(|v| v * 1e3).collect());
    let g2 = fit_integrating(&spool_mm, &position_mm, velocity_mm.as_deref(), rec.dt)?;
    Ok(Identified {
        samples: rec.command_v.len(),
        dt_s: rec.dt,
        units: *units,
        g1: g1.into(),
        g2: g2.into(),
        measured_velocity: velocity_mm.is_some(),
    })
}

/// The identified models beside the paper's, as a text table.
pub fn comparison_table(id: &Identified) -> String {
    let mut out = String::new();
    let rows = [
        (
            "G1  amplifier current (mA) -> spool (mm)",
            &id.g1,
            paper_g1(),
        ),
        (
            "G2  spool (mm) -> rod (mm), extending; paper's 3.1e7 read as 31.0",
            &id.g2,
            paper_g2_corrected(),
        ),
    ];
    for (title, got, paper) in rows {
        out.push_str(&format!("{title}\n"));
        out.push_str(&format!("  {:<16}{:<52}{}\n", "", "identified", "paper"));
        let line = |name: &str, a: String, b: String| format!("  {name:<16}{a:<52}{b}\n");
        out.push_str(&line("G(s)", got.formula(), paper.formula()));
        out.push_str(&line(
            "wn",
            format!("{:.2} rad/s ({:.2} Hz)", got.wn_rad_s, got.wn_hz),
            format!("{:.2} rad/s ({:.2} Hz)", paper.wn_rad_s, paper.wn_hz),
        ));
        out.push_str(&line(
            "zeta",
            format!("{:.4}", got.zeta),
            format!("{:.4}", paper.zeta),
        ));
        let unit = if got.integrating {
            "mm/s per mm"
        } else {
            "mm/mA"
        };
        out.push_str(&line(
            "gain",
            format!("{:.5} {unit}", got.gain),
            format!("{:.5} {unit}", paper.gain),
        ));
        out.push_str(&line("poles", poles(&got.poles), poles(&paper.poles)));
    }
    out
}

fn poles(p: &[[f64; 2]]) -> String {
    p.iter()
        .filter(|p| p[1] >= 0.0)
        .map(|[re, im]| {
            if *im == 0.0 {
                format!("{re:.2}")
            } else {
                format!("{re:.2}±{im:.2}j")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_models_read_as_section_8_says() {
        let g1 = paper_g1();
        assert!((g1.wn_rad_s - 18.85).abs() < 0.01 && (g1.zeta - 0.80).abs() < 0.001);
        let g2 = paper_g2_corrected();
        assert!((g2.wn_rad_s - 210.67).abs() < 0.01, "{g2:?}");
        assert!((g2.zeta - 0.0736).abs() < 1e-4 && (g2.gain - 1.4474).abs() < 1e-3);
        assert_eq!(g2.poles.len(), 3);
        assert_eq!(g2.poles[0], [0.0, 0.0]);
    }

    #[test]
    fn excitation_shapes_stay_in_their_band() {
        let e = Excitation::default();
        for shape in [Shape::Prbs, Shape::Chirp, Shape::Steps] {
            let s = Excitation { shape, ..e }.signal(1000, 0.002);
            assert_eq!(s.len(), 1000);
            assert!(
                s.iter().all(|u| (0.5 - 1e-12..=1.5 + 1e-12).contains(u)),
                "{shape:?}"
            );
            let mean = s.iter().sum::<f64>() / s.len() as f64;
            assert!((mean - 1.0).abs() < 0.1, "{shape:?}: mean {mean}");
        }
        // Steps: half period 10 ms = 5 samples.
        let s = Excitation {
            shape: Shape::Steps,
            ..e
        }
        .signal(20, 0.002);
        assert_eq!(&s[..6], &[1.5, 1.5, 1.5, 1.5, 1.5, 0.5]);
    }
}
