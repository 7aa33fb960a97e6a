//! `hil bus decode LOG`: a candump log decoded through a DBC.

use std::fmt::Write as _;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use bench_can::log::{FrameText, LogReader, Record};
use bench_can::{CanAnyFrame, EmbeddedFrame, frame};
use can_matrix::dbc::{Dbc, MessageDef, SignalValue, ValueKind};
use can_matrix::protocol::{BENCH_DBC, BENCH_DBC_NAME};

use super::super::{Classify, CliResult};

/// Arguments of `hil bus decode`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The candump log (as written by `hil bus dump`, candump -L or python-can).
    log: PathBuf,
    /// The DBC to decode with (default: the bench protocol, fixtures/bench.dbc, built in).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
}

/// Decimals that show a signal's resolution: 0.001 V gives 3, 1 gives 0.
fn decimals(factor: f64) -> usize {
    let f = factor.abs();
    if f == 0.0 || f >= 1.0 {
        return 0;
    }
    ((-f.log10()).ceil().max(0.0) as usize).min(9)
}

fn write_signal(line: &mut String, msg: &MessageDef, value: &SignalValue) {
    let Ok(def) = msg.signal(&value.name) else {
        return;
    };
    let _ = match def.value_kind() {
        ValueKind::Integer { .. } => write!(
            line,
            " {}={:.*}",
            value.name,
            decimals(def.factor()),
            value.value
        ),
        ValueKind::Float32 | ValueKind::Float64 => write!(line, " {}={}", value.name, value.value),
    };
    if !def.unit().is_empty() {
        let _ = write!(line, " {}", def.unit());
    }
    if let Some((_, label)) = def
        .value_table()
        .iter()
        .find(|(raw, _)| i128::from(*raw) == value.raw)
    {
        let _ = write!(line, " ({label})");
    }
    if !value.in_range {
        let _ = write!(line, " [out of range {}..{}]", def.min(), def.max());
    }
}

/// One output line for one record.
fn describe(dbc: &Dbc, rec: &Record) -> String {
    let mut line = format!("{}", rec.timestamp);
    let id = match &rec.frame {
        CanAnyFrame::Normal(f) => Some(f.id()),
        CanAnyFrame::Fd(f) => Some(f.id()),
        CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => None,
    };
    let Some(msg) = id
        .and_then(|id| dbc.index_of_id(id))
        .map(|i| &dbc.messages()[i])
    else {
        let what = match rec.frame {
            CanAnyFrame::Remote(_) => "remote frame",
            CanAnyFrame::Error(_) => "error frame",
            _ => "not in the DBC",
        };
        let _ = write!(line, " ? {} ({what})", FrameText(&rec.frame));
        return line;
    };
    let _ = write!(line, " {}", msg.name());
    match msg.decode(frame::payload(&rec.frame)) {
        Ok(decoded) => decoded
            .signals
            .iter()
            .for_each(|s| write_signal(&mut line, msg, s)),
        Err(e) => {
            let _ = write!(line, " ! {} ({e})", FrameText(&rec.frame));
        }
    }
    line
}

/// Prints one line per frame: time, message name, then `signal=value unit` for each
/// signal. Frames the DBC does not know are printed raw after a `?`; a payload the DBC
/// cannot decode after a `!`. A malformed log line stops with exit 2 and its file:line.
pub fn run(args: Args) -> CliResult {
    let dbc = match &args.dbc {
        Some(path) => Dbc::from_file(path).input()?,
        None => Dbc::parse(BENCH_DBC, BENCH_DBC_NAME)
            .context("the built-in bench DBC")
            .internal()?,
    };
    let reader = LogReader::open(&args.log).input()?;
    let mut out = BufWriter::new(io::stdout().lock());
    for rec in reader {
        let rec = match rec {
            Ok(rec) => rec,
            Err(e) => {
                let _ = out.flush();
                return Err(e).input();
            }
        };
        if let Err(e) = writeln!(out, "{}", describe(&dbc, &rec)) {
            if e.kind() == io::ErrorKind::BrokenPipe {
                return Ok(());
            }
            return Err(e).context("writing to stdout").runtime();
        }
    }
    match out.flush() {
        Err(e) if e.kind() != io::ErrorKind::BrokenPipe => {
            Err(e).context("writing to stdout").runtime()
        }
        _ => Ok(()),
    }
}
