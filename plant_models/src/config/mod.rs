//! Parameter files, overrides and validation errors that name the file and the field.
//!
//! # Why this module exists
//!
//! Plants are configured from TOML ("a new machine is a new parameter file, not new code"),
//! and the people who edit those files are hydraulics and controls engineers, not Rust
//! programmers. A typo must not be silently ignored (every parameter struct uses
//! `deny_unknown_fields`), a NaN or a negative area must not reach the integrator, and the
//! message must say *where*: `bench_cylinder.toml:14: cylinder.piston_diameter: must be > 0,
//! got -0.063`.
//!
//! The flow is:
//!
//! 1. [`ParamDoc::from_file`] / [`ParamDoc::from_text`] parse the TOML (syntax errors carry
//!    the line number).
//! 2. [`ParamDoc::with_overrides`] applies `path.to.param = value` strings, each one a TOML
//!    assignment (strings need quotes), deep-merged into the document.
//! 3. [`ParamDoc::deserialize`] builds the plant's typed parameter struct. It deserialises
//!    the original text first, so that serde errors (unknown field, wrong type) get the
//!    file's line number, then re-applies the overrides one at a time, so that an error an
//!    override introduces is blamed on that override.
//! 4. The plant validates the struct with a [`Validator`] (finite, positive, in range) and
//!    [`ParamDoc::field_error`] turns the first failure into a [`ConfigError`] with the
//!    file, the line of that field in the file (or the override that set it) and the
//!    dotted field path.
//!
//! Missing fields take their documented defaults (`#[serde(default)]`), so a variant file
//! only needs the parameters it changes. A table that carries another struct's sections at
//! its own level (the bench rig's and an excavator cylinder's actuator sections) reads them
//! through [`EmbedsSections`] (`sections.rs`), with the same errors as a derived struct.

mod sections;

use std::fmt;
use std::path::Path;

use serde::de::DeserializeOwned;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

pub(crate) use sections::embeds_sections;
pub use sections::{EmbedsSections, Sections, deserialize_embedding};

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

/// Collects field checks with dotted paths.
///
/// ```
/// use plant_models::config::Validator;
/// let mut v = Validator::new();
/// v.section("cylinder", |v| {
///     v.positive("piston_diameter", -0.063);
/// });
/// let err = v.finish().unwrap_err();
/// assert_eq!(err.field, "cylinder.piston_diameter");
/// assert_eq!(err.message, "must be > 0, got -0.063");
/// ```
#[derive(Debug, Default)]
pub struct Validator {
    prefix: Vec<String>,
    errors: Vec<FieldError>,
}

impl Validator {
    /// An empty validator.
    pub fn new() -> Self {
        Self::default()
    }

    fn path(&self, field: &str) -> String {
        let mut p = self.prefix.join(".");
        if !field.is_empty() {
            if !p.is_empty() {
                p.push('.');
            }
            p.push_str(field);
        }
        p
    }

    /// Runs `f` with `name` prepended to every field path.
    pub fn section(&mut self, name: &str, f: impl FnOnce(&mut Self)) {
        self.prefix.push(name.to_owned());
        f(self);
        self.prefix.pop();
    }

    /// Records a failure of `field` with `message`.
    pub fn fail(&mut self, field: &str, message: impl Into<String>) {
        let field = self.path(field);
        self.errors.push(FieldError {
            field,
            message: message.into(),
        });
    }

    /// Checks that `value` is finite (rejects NaN and infinities). Returns whether it is.
    pub fn finite(&mut self, field: &str, value: f64) -> bool {
        if value.is_finite() {
            true
        } else {
            self.fail(field, format!("must be a finite number, got {value}"));
            false
        }
    }

    /// Checks that `value` is finite and > 0.
    pub fn positive(&mut self, field: &str, value: f64) {
        if self.finite(field, value) && value <= 0.0 {
            self.fail(field, format!("must be > 0, got {value}"));
        }
    }

    /// Checks that `value` is finite and >= 0.
    pub fn non_negative(&mut self, field: &str, value: f64) {
        if self.finite(field, value) && value < 0.0 {
            self.fail(field, format!("must be >= 0, got {value}"));
        }
    }

    /// Checks that `value` is finite and within `[lo, hi]`.
    pub fn in_range(&mut self, field: &str, value: f64, lo: f64, hi: f64) {
        if self.finite(field, value) && !(lo..=hi).contains(&value) {
            self.fail(field, format!("must be within [{lo}, {hi}], got {value}"));
        }
    }

    /// Checks that `value < limit`, where `limit` is described by `what` in the message.
    pub fn less_than(&mut self, field: &str, value: f64, limit: f64, what: &str) {
        if self.finite(field, value) && value >= limit {
            self.fail(field, format!("must be < {what} ({limit}), got {value}"));
        }
    }

    /// All failures so far, in the order they were found.
    pub fn errors(&self) -> &[FieldError] {
        &self.errors
    }

    /// `Ok` if every check passed, else the first failure.
    pub fn finish(self) -> Result<(), FieldError> {
        match self.errors.into_iter().next() {
            None => Ok(()),
            Some(e) => Err(e),
        }
    }
}

#[derive(Debug, Clone)]
struct Override {
    text: String,
    path: String,
    table: toml::Table,
}

/// A parameter document: TOML text from a file (or none: built-in defaults) plus overrides.
///
/// It keeps the original text so that errors can point at line numbers.
#[derive(Debug, Clone)]
pub struct ParamDoc {
    source: String,
    text: Option<String>,
    overrides: Vec<Override>,
}

impl ParamDoc {
    /// No file: every parameter takes its built-in default (overrides still apply).
    pub fn defaults() -> Self {
        Self {
            source: "<built-in defaults>".to_owned(),
            text: None,
            overrides: Vec::new(),
        }
    }

    /// Parses `text`; `source` names it in errors (usually the file name).
    pub fn from_text(
        source: impl Into<String>,
        text: impl Into<String>,
    ) -> Result<Self, ConfigError> {
        let source = source.into();
        let text = text.into();
        if let Err(e) = DeTable::parse(&text) {
            return Err(ConfigError {
                line: e.span().map(|s| line_of(&text, s.start)),
                file: source,
                field: String::new(),
                message: e.message().to_owned(),
            });
        }
        Ok(Self {
            source,
            text: Some(text),
            overrides: Vec::new(),
        })
    }

    /// Reads and parses a parameter file. The path, as given, names the file in errors.
    ///
    /// This is the only file I/O in the crate, and it happens in the registry before a plant
    /// exists; plants themselves never do I/O.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: source.clone(),
            line: None,
            field: String::new(),
            message: format!("cannot read parameter file: {e}"),
        })?;
        Self::from_text(source, text)
    }

    /// Adds overrides, each a TOML assignment such as `cylinder.stroke = 0.35` or
    /// `name = "bucket"`. Later overrides win.
    pub fn with_overrides<S: AsRef<str>>(mut self, overrides: &[S]) -> Result<Self, ConfigError> {
        for o in overrides {
            let text = o.as_ref().trim().to_owned();
            let file = format!("override `{text}`");
            let Some((lhs, _)) = text.split_once('=') else {
                return Err(ConfigError {
                    file,
                    line: None,
                    field: String::new(),
                    message: "expected `path.to.param = value`".to_owned(),
                });
            };
            let path: String = lhs
                .split('.')
                .map(|s| s.trim().trim_matches('"'))
                .collect::<Vec<_>>()
                .join(".");
            let table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError {
                file: file.clone(),
                line: None,
                field: path.clone(),
                message: format!(
                    "not a TOML assignment ({}); strings need quotes, e.g. name = \"bucket\"",
                    e.message()
                ),
            })?;
            self.overrides.push(Override { text, path, table });
        }
        Ok(self)
    }

    /// The name used for the document in errors.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Deserialises the typed parameters (see the module docs for how errors are placed).
    pub fn deserialize<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        let mut table: toml::Table = match &self.text {
            Some(text) => {
                if let Err(e) = toml::from_str::<T>(text) {
                    return Err(self.serde_error_in_text(text, &e));
                }
                // Cannot fail: the text parsed above.
                text.parse()
                    .map_err(|e: toml::de::Error| self.serde_error_in_text(text, &e))?
            }
            None => toml::Table::new(),
        };
        if self.overrides.is_empty() {
            return toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| ConfigError {
                    file: self.source.clone(),
                    line: None,
                    field: String::new(),
                    message: e.message().to_owned(),
                });
        }
        let mut result = None;
        for o in &self.overrides {
            merge(&mut table, o.table.clone());
            match toml::Value::Table(table.clone()).try_into::<T>() {
                Ok(t) => result = Some(t),
                Err(e) => {
                    return Err(ConfigError {
                        file: format!("override `{}`", o.text),
                        line: None,
                        field: o.path.clone(),
                        message: e.message().to_owned(),
                    });
                }
            }
        }
        Ok(result.expect("at least one override"))
    }

    /// Turns a failed validation into a [`ConfigError`] that names the file (or the override
    /// that set the field) and the field's line.
    pub fn field_error(&self, e: FieldError) -> ConfigError {
        if let Some(o) = self
            .overrides
            .iter()
            .rev()
            .find(|o| paths_overlap(&o.path, &e.field))
        {
            return ConfigError {
                file: format!("override `{}`", o.text),
                line: None,
                field: e.field,
                message: e.message,
            };
        }
        let line = self.text.as_deref().and_then(|text| {
            let doc = DeTable::parse(text).ok()?;
            let start = span_of_path(&doc, &e.field)?;
            Some(line_of(text, start))
        });
        ConfigError {
            file: self.source.clone(),
            line,
            field: e.field,
            message: e.message,
        }
    }

    fn serde_error_in_text(&self, text: &str, e: &toml::de::Error) -> ConfigError {
        let span = e.span();
        let field = span
            .as_ref()
            .and_then(|s| {
                let doc = DeTable::parse(text).ok()?;
                let mut path = Vec::new();
                path_at(doc.get_ref(), s.start, &mut path).then(|| path.join("."))
            })
            .unwrap_or_default();
        ConfigError {
            file: self.source.clone(),
            line: span.map(|s| line_of(text, s.start)),
            field,
            message: e.message().to_owned(),
        }
    }
}

fn paths_overlap(a: &str, b: &str) -> bool {
    a == b
        || a.strip_prefix(b).is_some_and(|r| r.starts_with('.'))
        || b.strip_prefix(a)
            .is_some_and(|r| r.starts_with('.') || r.starts_with('['))
}

/// Deep-merges `over` into `base`: tables merge key by key, anything else replaces.
pub(crate) fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())]
        .bytes()
        .filter(|&b| b == b'\n')
        .count()
        + 1
}

/// Byte offset of the value at a dotted path, if the document has it.
/// Where the value at dotted `path` starts, array indices as error fields write them
/// (`faults[0].probability`, `reference.bucket.steps[1].at`): the deepest part of the
/// path the document has, so that an error about something inside an inline value, or
/// about a field left to its default, still lands on the line of what holds it.
fn span_of_path(doc: &Spanned<DeTable<'_>>, path: &str) -> Option<usize> {
    let mut table = doc.get_ref();
    let mut found = None;
    for seg in path.split('.') {
        let mut parts = seg.split('[');
        let key = parts.next().unwrap_or_default();
        let Some((_, mut value)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == key) else {
            break;
        };
        found = Some(value.span().start);
        for index in parts {
            let Some(item) = index
                .trim_end_matches(']')
                .parse::<usize>()
                .ok()
                .and_then(|i| value.get_ref().get(i))
            else {
                return found;
            };
            value = item;
            found = Some(value.span().start);
        }
        match value.get_ref().as_table() {
            Some(t) => table = t,
            None => break,
        }
    }
    found
}

/// Finds the dotted path of the key or value whose span contains `offset`.
fn path_at(table: &DeTable<'_>, offset: usize, path: &mut Vec<String>) -> bool {
    for (k, v) in table.iter() {
        let in_key = k.span().contains(&offset);
        let in_value = v.span().contains(&offset);
        if in_key {
            path.push(k.get_ref().to_string());
            return true;
        }
        if let DeValue::Table(t) = v.get_ref() {
            path.push(k.get_ref().to_string());
            if path_at(t, offset, path) {
                return true;
            }
            path.pop();
        }
        if in_value {
            path.push(k.get_ref().to_string());
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, Default, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        a: f64,
        b: f64,
    }
    #[derive(Debug, Deserialize, Default, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Outer {
        name: String,
        inner: Inner,
    }

    #[test]
    fn unknown_field_names_line_and_path() {
        let doc =
            ParamDoc::from_text("x.toml", "name = \"q\"\n[inner]\na = 1.0\nbogus = 2.0\n").unwrap();
        let e = doc.deserialize::<Outer>().unwrap_err();
        assert_eq!(e.file, "x.toml");
        assert_eq!(e.line, Some(4));
        assert_eq!(e.field, "inner.bogus");
        assert!(e.message.contains("unknown field"), "{e}");
    }

    #[test]
    fn overrides_merge_and_are_blamed() {
        let doc = ParamDoc::from_text("x.toml", "[inner]\na = 1.0\n")
            .unwrap()
            .with_overrides(&["inner.b = 3", "name = \"n\""])
            .unwrap();
        let o: Outer = doc.deserialize().unwrap();
        assert_eq!(o.inner, Inner { a: 1.0, b: 3.0 });
        assert_eq!(o.name, "n");
        let bad = ParamDoc::from_text("x.toml", "")
            .unwrap()
            .with_overrides(&["inner.c = 1.0"])
            .unwrap()
            .deserialize::<Outer>()
            .unwrap_err();
        assert_eq!(bad.file, "override `inner.c = 1.0`");
        let fe = doc.field_error(FieldError {
            field: "inner.b".into(),
            message: "m".into(),
        });
        assert_eq!(fe.file, "override `inner.b = 3`");
        let fe = doc.field_error(FieldError {
            field: "inner.a".into(),
            message: "must be > 0".into(),
        });
        assert_eq!(fe.to_string(), "x.toml:2: inner.a: must be > 0");
    }

    #[test]
    fn unquoted_string_override_is_explained() {
        let e = ParamDoc::defaults()
            .with_overrides(&["name = bucket"])
            .unwrap_err();
        assert!(e.message.contains("strings need quotes"), "{e}");
    }

    #[test]
    fn syntax_error_has_line() {
        let e = ParamDoc::from_text("y.toml", "a = 1\nb = = 2\n").unwrap_err();
        assert_eq!(e.line, Some(2));
    }
}
