//! `hil check FILE`: validate a scenario, a binding or a DBC without running anything.
//!
//! Chosen by extension and content: a `.toml` with a top-level `dbc` key is a binding
//! (loaded and resolved against its DBC: what needs a plant is checked when a scenario
//! uses it), any other `.toml` a scenario (both stages of checking, the binding wired to
//! its plant, except that no output directory is created), a `.dbc` a DBC.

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
        "toml" if is_binding(&a.file) => {
            let b = can_matrix::binding::load(&a.file).input()?;
            println!(
                "{}: binding is valid: {} sent and {} received messages of {}{}",
                a.file.display(),
                b.binding.tx.len(),
                b.binding.rx.len(),
                b.binding.dbc.source_name(),
                if b.binding.pacing.is_some() {
                    ", paced"
                } else {
                    ", free-running"
                }
            );
            Ok(())
        }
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
                "{}: scenario `{name}` is valid: plant {}, cylinders {}, {ticks} ticks, controller {}, faults {} bus + {} plant, binding {}{}",
                a.file.display(),
                p.scenario.file.plant.name,
                cyl.join(", "),
                p.controller_argv[0],
                f.bus.len(),
                f.plant.len(),
                p.bus.loaded.path.display(),
                p.bus
                    .profile
                    .as_deref()
                    .map_or(String::new(), |pr| format!(" (profile {pr})"))
            );
            Ok(())
        }
        "dbc" => {
            let dbc = can_matrix::dbc::Dbc::from_file(&a.file).input()?;
            let signals: usize = dbc.messages().iter().map(|m| m.signals().len()).sum();
            println!(
                "{}: DBC is valid: {} messages, {signals} signals",
                a.file.display(),
                dbc.messages().len()
            );
            Ok(())
        }
        _ => Err(Failure::input(format!(
            "{}: cannot check files of this kind (known: .toml scenarios and bindings, .dbc)",
            a.file.display()
        ))),
    }
}

/// Whether a TOML file is a binding (it names its DBC at the top) rather than a scenario.
fn is_binding(path: &std::path::Path) -> bool {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .is_some_and(|t| t.contains_key("dbc") && !t.contains_key("plant"))
}
