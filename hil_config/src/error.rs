//! The error every config file reports: file, line, field, message.

use std::fmt;

/// A bad parameter: which file (or override), which line, which field, what is wrong.
///
/// Displayed as `FILE:LINE: FIELD: MESSAGE`, leaving out what is unknown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConfigError {
    /// The parameter file as given by the caller, or ``override `path = value` `` when the
    /// bad value came from an override, or `<built-in defaults>`.
    pub file: String,
    /// 1-based line in `file`, when known.
    pub line: Option<usize>,
    /// Dotted path of the field, e.g. `cylinder.piston_diameter`; empty for document-level
    /// errors (syntax, unreadable file).
    pub field: String,
    /// What is wrong, e.g. `must be > 0, got -0.063`.
    pub message: String,
}

impl ConfigError {
    /// A bad field of parameters given as a struct rather than read from a file: file
    /// `<parameters>`, no line.
    pub fn in_parameters(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            file: "<parameters>".to_owned(),
            line: None,
            field: field.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if !self.field.is_empty() {
            write!(f, ": {}", self.field)?;
        }
        write!(f, ": {}", self.message)
    }
}

/// One failed check: a dotted field path and a message. See [`Validator`].
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Dotted path of the field.
    pub field: String,
    /// What is wrong.
    pub message: String,
}
