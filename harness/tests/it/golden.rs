//! The shipped bench protocol through the binding layer writes, byte for byte, the logs
//! the compiled-in protocol wrote: `bus.log` and `signals.csv` of the bucket step and the
//! excavator dig in lockstep with seed 1, against digests committed before the change
//! (`fixtures/golden/lockstep_seed1.sha256`).

use std::path::Path;

use sha2::{Digest, Sha256};

use crate::common::{self, workspace};

fn sha256(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn the_bench_binding_writes_the_logs_of_the_compiled_in_protocol() {
    common::ensure_bench_controller();
    let root = workspace();
    let golden =
        std::fs::read_to_string(root.join("fixtures/golden/lockstep_seed1.sha256")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut checked = 0;
    for scenario in ["bucket_step", "excavator_dig"] {
        let out = tmp.path().join(scenario);
        let sc = root.join(format!("fixtures/scenarios/{scenario}.toml"));
        let d = common::run_for(
            &[
                "run",
                sc.to_str().unwrap(),
                "--seed",
                "1",
                "--out",
                out.to_str().unwrap(),
            ],
            std::time::Duration::from_secs(120),
        );
        d.assert_code(0);
        for line in golden
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        {
            let (digest, file) = line.split_once("  ").expect("DIGEST  FILE");
            let Some(name) = file.strip_prefix(&format!("{scenario}/")) else {
                continue;
            };
            assert_eq!(
                sha256(&out.join(name)),
                digest,
                "{file} differs from the compiled-in protocol's"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 4);
}
