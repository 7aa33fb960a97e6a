//! Bindings: a DBC connected to a plant's ports and the harness's own signals.
//!
//! A controller under test speaks its bench's CAN matrix — its DBC, its ids, scaling,
//! cycle times and checksums. The plant speaks ports (`bucket.position` in m). A
//! binding file says, per message of the DBC, which port each signal carries and how
//! the message is sent, received and protected; the plant never learns the matrix, and
//! a new matrix is a new binding file, not new code. The project's own bench protocol
//! is one such file (`fixtures/bindings/bench.toml`).
//!
//! * [`spec`] — the file as written (serde types);
//! * [`resolve`] — the file resolved against its DBC ([`Binding`]);
//! * [`units`] — the conversions between SI ports and a DBC's units.

pub mod resolve;
pub mod spec;
pub mod units;

pub use resolve::{
    Binding, BoundSignal, FieldError, Pacing, Profile, RxMessage, STATE_PORTS, Timing, TxMessage,
};
pub use spec::{BindingFile, OnTimeout, RxRole, SendType};

use std::path::{Path, PathBuf};

/// A binding that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("{path}: cannot read the binding: {source}")]
    Io {
        /// The binding file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a valid binding (TOML syntax, an unknown or missing field).
    #[error("{path}:{line}: {message}")]
    Syntax {
        /// The binding file.
        path: PathBuf,
        /// The line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The DBC it names could not be loaded.
    #[error("{path}:{line}: dbc: {source}")]
    Dbc {
        /// The binding file.
        path: PathBuf,
        /// The line of its `dbc` key.
        line: usize,
        /// Why.
        source: crate::dbc::DbcError,
    },
    /// What it binds does not fit the DBC.
    #[error("{}", .errors.iter().map(|(line, e)| format!("{}:{line}: {e}", .path.display())).collect::<Vec<_>>().join("\n"))]
    Fields {
        /// The binding file.
        path: PathBuf,
        /// Each error with the line of its field.
        errors: Vec<(usize, FieldError)>,
    },
}

/// A loaded binding: the file and its DBC, resolved.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The binding file.
    pub path: PathBuf,
    /// Its text (to place errors found later on their lines).
    pub text: String,
    /// The resolved binding.
    pub binding: Binding,
}

impl Loaded {
    /// The line of a field of the binding file (`tx[2].signals.Bucket_Pos`): the line of
    /// the deepest part of the path the file has.
    pub fn line_of(&self, field: &str) -> usize {
        line_of(&self.text, field)
    }
}

/// Loads a binding file and the DBC it names (relative to the file).
pub fn load(path: &Path) -> Result<Loaded, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let file: BindingFile = toml::from_str(&text).map_err(|e| LoadError::Syntax {
        path: path.to_path_buf(),
        line: e
            .span()
            .map_or(1, |s| hil_config::locate::line_at(&text, s.start)),
        message: e.message().trim().to_string(),
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let dbc_path = dir.join(&file.dbc);
    let dbc = crate::dbc::Dbc::from_file(&dbc_path).map_err(|source| LoadError::Dbc {
        path: path.to_path_buf(),
        line: line_of(&text, "dbc"),
        source,
    })?;
    match Binding::resolve(&file, dbc) {
        Ok(binding) => Ok(Loaded {
            path: path.to_path_buf(),
            text,
            binding,
        }),
        Err(errors) => Err(LoadError::Fields {
            path: path.to_path_buf(),
            errors: errors
                .into_iter()
                .map(|e| (line_of(&text, &e.field), e))
                .collect(),
        }),
    }
}

/// The line of the deepest part of dotted/array `field` found in a binding file's
/// text: `tx[2].signals.X` is the line of `X =` inside the third `[[tx]]` table (or of
/// that table, if it has no such key); line 1 when not even the first part is there.
fn line_of(text: &str, field: &str) -> usize {
    hil_config::locate::line_of_path(text, field).unwrap_or(1)
}
