//! `hil bus dump BUS`: candump -L.

use std::fs::File;
use std::io::{self, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use bench_can::log::{FilterText, LogError, LogWriter, interface_name, parse_filter};
use bench_can::{CanBus, CanFilter};

use super::super::signals::Stop;
use super::super::{Classify, CliResult};

/// How often the loop looks at the stop flag while the bus is quiet.
const POLL: Duration = Duration::from_millis(100);

fn filter_arg(text: &str) -> Result<FilterText, String> {
    parse_filter(text).map_err(|e| e.to_string())
}

fn seconds_arg(text: &str) -> Result<Duration, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s < 1e9 => Ok(Duration::from_secs_f64(s)),
        _ => Err(format!("\"{text}\": expected a number of seconds above 0")),
    }
}

/// Arguments of `hil bus dump`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The bus: virtual:NAME or socketcan:IFACE. Lines name it by its channel (NAME, IFACE).
    bus: String,
    /// Receive filter in candump syntax, repeatable: ID:MASK (match), ID~MASK (inverted),
    /// #ERRMASK (error frames), hex; an 8-digit id is extended. Default: every frame.
    #[arg(short = 'f', long = "filter", value_name = "FILTER", value_parser = filter_arg)]
    filters: Vec<FilterText>,
    /// Write the log to FILE instead of stdout.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Stop after N frames.
    #[arg(short = 'n', long, value_name = "N")]
    count: Option<u64>,
    /// Stop when no frame has come for S seconds (like candump -T).
    #[arg(long, value_name = "S", value_parser = seconds_arg)]
    timeout: Option<Duration>,
}

/// Whether a write failed because the reader went away (`hil bus dump | head`).
fn is_broken_pipe(e: &LogError) -> bool {
    matches!(e, LogError::Write { error, .. } if error.kind() == io::ErrorKind::BrokenPipe)
}

/// Dumps until `--count`, `--timeout`, SIGINT/SIGTERM or a bus error, flushing the log
/// in every case.
pub fn run(args: Args) -> CliResult {
    let stop = Stop::install()
        .context("installing signal handlers")
        .internal()?;
    let mut bus = super::open(&args.bus)?;
    let ids: Vec<CanFilter> = args
        .filters
        .iter()
        .filter_map(|f| match f {
            FilterText::Id(f) => Some(*f),
            FilterText::ErrorMask(_) => None,
        })
        .collect();
    let error_mask = args.filters.iter().fold(0, |m, f| match f {
        FilterText::ErrorMask(e) => m | e,
        FilterText::Id(_) => m,
    });
    if !ids.is_empty() {
        bus.set_filters(&ids).runtime()?;
    }
    if error_mask != 0 {
        bus.set_error_mask(error_mask).runtime()?;
    }
    // Waits until the bus has taken us in, so that "listening" is true when printed.
    bus.set_recv_own(false).runtime()?;
    let (out, name): (Box<dyn Write>, String) = match &args.log {
        Some(path) => {
            let file = File::create(path)
                .with_context(|| format!("{}: cannot create", path.display()))
                .runtime()?;
            (Box::new(file), path.display().to_string())
        }
        None => (Box::new(io::stdout().lock()), "stdout".into()),
    };
    let mut log = LogWriter::new(out, name);
    let iface = interface_name(&args.bus).to_string();
    eprintln!("hil bus dump: listening on {} (Ctrl-C to stop)", args.bus);
    let mut last = Instant::now();
    let result = (|| -> CliResult {
        while !stop.requested() && args.count.is_none_or(|n| log.frames_written() < n) {
            let rx = match bus.try_recv().runtime()? {
                Some(rx) => Some(rx),
                None => {
                    // Nothing waiting: the lines so far go out before we block.
                    log.flush().runtime()?;
                    let mut wait = POLL;
                    if let Some(t) = args.timeout {
                        wait = wait.min(t.saturating_sub(last.elapsed()));
                    }
                    bus.recv_timeout(wait).runtime()?
                }
            };
            match rx {
                Some(rx) => {
                    log.write_received(&iface, &rx).runtime()?;
                    last = Instant::now();
                }
                None if args.timeout.is_some_and(|t| last.elapsed() >= t) => break,
                None => {}
            }
        }
        Ok(())
    })();
    let flushed = log.flush();
    let frames = log.frames_written();
    match (result, flushed) {
        (Err(f), _)
            if f.error
                .downcast_ref::<LogError>()
                .is_some_and(is_broken_pipe) =>
        {
            Ok(())
        }
        (Err(f), _) => Err(f),
        (Ok(()), Err(e)) if is_broken_pipe(&e) => Ok(()),
        (Ok(()), Err(e)) => Err(e).runtime(),
        (Ok(()), Ok(())) => {
            eprintln!("hil bus dump: {frames} frames");
            Ok(())
        }
    }
}
