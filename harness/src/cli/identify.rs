//! `hil identify`: fit the paper's G1 and G2 to the scenario's plant (excited open loop)
//! or to a recorded signals file, and print them beside the paper's.

use std::path::PathBuf;

use clap::ValueEnum;
use harness::identify::{self, Columns, Excitation, Shape, Units};
use hil_engine::scenario::Scenario;
use plant_models::Registry;

use super::{Classify, CliResult, Failure};

/// `hil identify` arguments.
#[derive(Debug, clap::Args)]
#[command(group = clap::ArgGroup::new("source").required(true).args(["scenario", "signals"]))]
pub struct Args {
    /// A scenario: its plant (name, parameters, overrides, seed) and period are used; the
    /// valve is driven by the test signal below instead of the controller.
    pub scenario: Option<PathBuf>,
    /// A recorded signals file (CSV with a header) instead of a scenario: the harness's
    /// `signals.csv` or a bench's own data (see the --*-column flags).
    #[arg(long, value_name = "FILE", conflicts_with = "scenario")]
    pub signals: Option<PathBuf>,
    /// Cylinder to identify.
    #[arg(long, default_value = "bucket")]
    pub cylinder: String,
    /// Test signal shape.
    #[arg(long, value_enum, default_value_t = Shape::Prbs)]
    pub excitation: Shape,
    /// Operating point of the valve command, V (+ extends).
    #[arg(long, value_name = "V", default_value_t = Excitation::default().offset_v)]
    pub offset: f64,
    /// Amplitude of the test signal, V.
    #[arg(long, value_name = "V", default_value_t = Excitation::default().amplitude_v)]
    pub amplitude: f64,
    /// PRBS level hold (steps: half period), s.
    #[arg(long, value_name = "S", default_value_t = Excitation::default().hold_s)]
    pub hold: f64,
    /// Chirp start and end frequency, Hz.
    #[arg(long, value_name = "F0,F1", value_delimiter = ',', num_args = 2, default_values_t = [0.5, 60.0])]
    pub chirp: Vec<f64>,
    /// Excitation time, s (ends earlier, with a note, if the rod nears a stroke end).
    #[arg(long, value_name = "S", default_value_t = 4.0)]
    pub duration: f64,
    /// Amplifier gain, mA/V, to turn the command into the paper's current.
    #[arg(long, value_name = "MA_PER_V", default_value_t = Units::default().amplifier_ma_per_v)]
    pub amplifier_gain: f64,
    /// Spool travel at full opening, mm, to turn the normalised spool into millimetres.
    #[arg(long, value_name = "MM", default_value_t = Units::default().spool_stroke_mm)]
    pub spool_stroke: f64,
    /// Signals file columns (default: the harness's `<cyl>_cmd_v`, `<cyl>_spool`,
    /// `<cyl>_pos_m`, `<cyl>_vel_m_s`, `t_s`).
    #[arg(long, value_name = "NAME")]
    pub time_column: Option<String>,
    /// Valve command column, V.
    #[arg(long, value_name = "NAME")]
    pub command_column: Option<String>,
    /// Normalised spool position column.
    #[arg(long, value_name = "NAME")]
    pub spool_column: Option<String>,
    /// Rod position column, m.
    #[arg(long, value_name = "NAME")]
    pub position_column: Option<String>,
    /// Rod velocity column, m/s (differenced from the position if absent from the file).
    #[arg(long, value_name = "NAME")]
    pub velocity_column: Option<String>,
    /// Also write `identify.json` (and, from a scenario, `excitation.csv`) into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

fn positive(flag: &str, v: f64) -> Result<(), Failure> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Failure::input(format!(
            "{flag}: must be a positive number, got {v}"
        )))
    }
}

/// Runs `hil identify`.
pub fn run(a: Args) -> CliResult {
    positive("--amplifier-gain", a.amplifier_gain)?;
    positive("--spool-stroke", a.spool_stroke)?;
    let units = Units {
        amplifier_ma_per_v: a.amplifier_gain,
        spool_stroke_mm: a.spool_stroke,
        ..Units::default()
    };
    if let Some(dir) = &a.out {
        hil_engine::scenario::check_out_dir(dir).input()?;
    }
    let (source, record) = if let Some(path) = &a.signals {
        let d = Columns::harness(&a.cylinder);
        let columns = Columns {
            time: a.time_column.clone().unwrap_or(d.time),
            command: a.command_column.clone().unwrap_or(d.command),
            spool: a.spool_column.clone().unwrap_or(d.spool),
            position: a.position_column.clone().unwrap_or(d.position),
            velocity: a.velocity_column.clone().unwrap_or(d.velocity),
        };
        let rec = identify::read_signals(path, &columns).input()?;
        (format!("{} ({})", path.display(), a.cylinder), rec)
    } else {
        let path = a.scenario.as_ref().expect("clap requires a source");
        positive("--duration", a.duration)?;
        positive("--hold", a.hold)?;
        if !a.offset.is_finite() || !a.amplitude.is_finite() || a.amplitude <= 0.0 {
            return Err(Failure::input(
                "--offset and --amplitude: finite numbers, amplitude > 0",
            ));
        }
        if a.chirp.iter().any(|f| !f.is_finite() || *f <= 0.0) {
            return Err(Failure::input("--chirp: two positive frequencies"));
        }
        let scenario = Scenario::load(path).input()?;
        let mut plant = scenario.build_plant(&Registry::with_builtins()).input()?;
        let excitation = Excitation {
            shape: a.excitation,
            offset_v: a.offset,
            amplitude_v: a.amplitude,
            hold_s: a.hold,
            chirp_hz: (a.chirp[0], a.chirp[1]),
            ..Excitation::default()
        };
        let dt = scenario.file.period;
        let rec =
            identify::excite(plant.as_mut(), &a.cylinder, &excitation, dt, a.duration).input()?;
        if let Some(dir) = &a.out {
            write_excitation(&dir.join("excitation.csv"), &a.cylinder, &rec).runtime()?;
        }
        (
            format!(
                "{} on {} ({}), {} {} V +- {} V",
                scenario.file.plant.name,
                path.display(),
                a.cylinder,
                a.excitation
                    .to_possible_value()
                    .map_or("?".into(), |v| v.get_name().to_string()),
                a.offset,
                a.amplitude
            ),
            rec,
        )
    };
    if let Some(note) = &record.note {
        eprintln!("hil identify: {note}");
    }
    let id = identify::identify(&record, &units).input()?;
    println!(
        "hil identify: {source}: {} samples at {} s\n",
        id.samples, id.dt_s
    );
    print!("{}", identify::comparison_table(&id));
    if let Some(dir) = &a.out {
        let json = serde_json::json!({
            "schema_version": "1.0",
            "source": source,
            "note": record.note,
            "identified": id,
            "paper": { "g1": identify::paper_g1(), "g2_corrected": identify::paper_g2_corrected() },
        });
        let text = serde_json::to_string_pretty(&json).internal()?;
        std::fs::write(dir.join("identify.json"), text + "\n").runtime()?;
    }
    Ok(())
}

/// The excitation record in the harness's signals column names, so it reads back with
/// `hil identify --signals` and the same fit.
fn write_excitation(
    path: &std::path::Path,
    cylinder: &str,
    rec: &identify::Record,
) -> std::io::Result<()> {
    let c = Columns::harness(cylinder);
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec![c.time, c.command, c.spool, c.position];
    if rec.velocity_m_s.is_some() {
        header.push(c.velocity);
    }
    w.write_record(&header)?;
    for k in 0..rec.command_v.len() {
        let mut row = vec![
            (k as f64 * rec.dt).to_string(),
            rec.command_v[k].to_string(),
            rec.spool[k].to_string(),
            rec.position_m[k].to_string(),
        ];
        if let Some(v) = &rec.velocity_m_s {
            row.push(v[k].to_string());
        }
        w.write_record(&row)?;
    }
    w.flush()
}
