//! Helpers shared by the engine's integration tests.

use std::path::{Path, PathBuf};

use bench_can::log::format_frame;
use can_matrix::protocol::{BenchMessage, EStopMsg, EStopReason, EStopSource, Encoder, Protocol};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The `p_controller` example's argv (`{bus}` left for the runner to fill in): built by
/// `cargo test` into `target/<profile>/examples/`, beside this test binary's `deps/`.
pub fn p_controller_argv() -> Vec<String> {
    let me = std::env::current_exe().expect("test binary path");
    let p = me
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .join("examples")
        .join("p_controller");
    assert!(
        p.is_file(),
        "{} is missing: `cargo test --workspace` builds it (or `cargo build -p hil_engine --examples`)",
        p.display()
    );
    vec![p.display().to_string(), "--bus".into(), "{bus}".into()]
}

/// Writes a bench_cylinder scenario into `dir`: `head` at the top level, the plant's
/// parameter file by absolute path, `body` appended (reference, criteria, ...). The
/// controller command is a placeholder the tests replace.
pub fn write_bucket_scenario(dir: &Path, name: &str, head: &str, body: &str) -> PathBuf {
    let params = workspace().join("fixtures/plants/bench_cylinder.toml");
    let text = format!(
        "name = \"{name}\"\nseed = 7\n{head}\n\n[plant]\nname = \"bench_cylinder\"\nparams = \"{}\"\n\
         overrides = [\"initial.position = 0.05\"]\n\n[controller]\ncommand = [\"p_controller\"]\n\n{body}\n",
        params.display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write scenario");
    path
}

/// `EStop_Req` from an operator's button, in cansend syntax.
pub fn estop_frame() -> String {
    let mut enc = Encoder::new(Protocol::bench());
    let f = enc
        .encode(&BenchMessage::EStop(EStopMsg {
            source: EStopSource::Operator,
            reason: EStopReason::Button,
        }))
        .unwrap();
    format_frame(&f.frame)
}
