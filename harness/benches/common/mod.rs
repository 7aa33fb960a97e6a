//! Set-up shared by the bench binaries (`lockstep`, `realtime`): where the workspace and
//! this build's `bench-controller` are, and a scenario loaded and prepared exactly as
//! `hil run` does it, with the benchmark's duration and controller binary.
//!
//! Each bench is its own crate (`mod common;`), so this is plain functions returning
//! `String` errors for the bench's `main` to print.

use std::path::{Path, PathBuf};

use hil_engine::scenario::{Overrides, Prepared, Scenario};
use plant_models::Registry;

/// The workspace root (the parent of the harness crate).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("harness sits in the workspace")
        .to_path_buf()
}

/// `bench-controller` of the same build profile: beside the directory of this bench
/// binary (`target/<profile>/deps/<bench>-*` -> `target/<profile>/bench-controller`).
/// `build` is the command that builds it, for the error message.
pub fn controller(build: &str) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .ok_or("cannot place the bench binary in a target directory")?;
    let path = profile_dir.join("bench-controller");
    if path.is_file() {
        Ok(path)
    } else {
        Err(format!(
            "{} not found: build it first with `{build}`",
            path.display()
        ))
    }
}

/// The workspace's scenario `rel`, loaded and checked, run for `duration` simulated
/// seconds (`None`: the scenario's own), with `controller` as its command's program (the
/// scenario's own arguments kept).
pub fn scenario(rel: &str, duration: Option<f64>, controller: &Path) -> Result<Scenario, String> {
    let mut scenario = Scenario::load(&workspace().join(rel)).map_err(|e| e.to_string())?;
    scenario
        .apply(&Overrides {
            duration,
            ..Overrides::default()
        })
        .map_err(|e| e.to_string())?;
    scenario.file.controller.command[0] = controller.display().to_string();
    Ok(scenario)
}

/// `scenario` prepared with the built-in plants, its run directory `out`.
pub fn prepare(scenario: Scenario, out: &Path) -> Result<Prepared, String> {
    scenario
        .prepare(&Registry::with_builtins(), out, false)
        .map_err(|e| e.to_string())
}
