//! `hil check FILE`: validate a scenario or a DBC without running anything.
//!
//! Chosen by extension: `.toml` is a scenario (both stages of checking, except that no
//! output directory is created), `.dbc` goes through the bench DBC parser and the typed
//! protocol binding. URDF files are not checked yet: the excavator plant that reads
//! them is still being written (issue 3).

use std::path::PathBuf;

use hil_engine::scenario::Scenario;
use plant_models::Registry;

use super::{Classify, CliResult, Failure};

/// `hil check` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A scenario (.toml) or a DBC (.dbc).
    pub file: PathBuf,
}

/// Runs `hil check`.
pub fn run(a: Args) -> CliResult {
    let ext = a.file.extension().and_then(|e| e.to_str()).unwrap_or("");
    match ext {
        "toml" => {
            let s = Scenario::load(&a.file).input()?;
            let name = s.file.name.clone();
            let ticks = s.ticks();
            let probe = std::env::temp_dir().join(format!("hil-check-{}", std::process::id()));
            let p = s.prepare(&Registry::with_builtins(), &probe, false);
            let _ = std::fs::remove_dir_all(&probe);
            let p = p.input()?;
            let cyl: Vec<&str> = p.cylinders.iter().map(|c| c.name.as_str()).collect();
            let f = &p.scenario.faults;
            println!(
                "{}: scenario `{name}` is valid: plant {}, cylinders {}, {ticks} ticks, controller {}, faults {} bus + {} plant",
                a.file.display(),
                p.scenario.file.plant.name,
                cyl.join(", "),
                p.controller_argv[0],
                f.bus.len(),
                f.plant.len()
            );
            Ok(())
        }
        "dbc" => {
            let proto = can_matrix::protocol::Protocol::from_file(&a.file).input()?;
            println!(
                "{}: DBC is valid: {} bench messages bound",
                a.file.display(),
                proto.kinds().count()
            );
            Ok(())
        }
        _ => Err(Failure::input(format!(
            "{}: cannot check files of this kind (known: .toml scenarios, .dbc; .urdf is not \
             supported yet)",
            a.file.display()
        ))),
    }
}
