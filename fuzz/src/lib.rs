//! What the file-loading targets share: a scratch copy of the project's fixtures
//! (symbolic links to them), so that a fuzzed file's relative references — a scenario's
//! `params = "../plants/excavator.toml"`, a binding's `dbc = "../machines/x.dbc"` —
//! resolve as they do in the repository, while the input itself is written beside them.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Writes `bytes` as `<fixtures>/<dir>/fuzz-input.toml` in this process's scratch copy of
/// the fixtures and returns its path.
pub fn input_file(dir: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(dir).join("fuzz-input.toml");
    std::fs::write(&path, bytes).expect("write the fuzz input");
    path
}

/// The scratch directory: every entry of `fixtures/` linked, except that its first-level
/// directories are real directories of links (so the input file can sit inside them).
fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
        let fixtures = fixtures.canonicalize().expect("the project's fixtures/");
        let root = std::env::temp_dir().join(format!("hil-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("create the scratch directory");
        for entry in std::fs::read_dir(&fixtures).expect("read fixtures/") {
            let entry = entry.expect("a fixtures/ entry");
            let target = root.join(entry.file_name());
            if entry.path().is_dir() {
                std::fs::create_dir(&target).expect("a scratch directory");
                for inner in std::fs::read_dir(entry.path()).expect("read a fixtures directory") {
                    let inner = inner.expect("an entry");
                    std::os::unix::fs::symlink(inner.path(), target.join(inner.file_name()))
                        .expect("link a fixture");
                }
            } else {
                std::os::unix::fs::symlink(entry.path(), &target).expect("link a fixture");
            }
        }
        root
    })
}

/// Writes `bytes` as `name` in this process's scratch directory (beside the fixtures'
/// links) and returns its path: for the targets whose parser reads a file of its own
/// (a CSV), with no references to resolve.
pub fn scratch_file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(name);
    std::fs::write(&path, bytes).expect("write the fuzz input");
    path
}
