//! A parameter document: TOML text plus `path = value` overrides, deserialised into a
//! typed struct with every error placed on the file's line of its field (or blamed on
//! the override that set it).
//!
//! The flow is:
//!
//! 1. [`ParamDoc::from_file`] / [`ParamDoc::from_text`] parse the TOML (syntax errors carry
//!    the line number).
//! 2. [`ParamDoc::with_overrides`] applies `path.to.param = value` strings, each one a TOML
//!    assignment (strings need quotes), deep-merged into the document ([`merge`]).
//! 3. [`ParamDoc::deserialize`] builds the typed struct. It deserialises the original text
//!    first, so that serde errors (unknown field, wrong type) get the file's line number,
//!    then re-applies the overrides one at a time, so that an error an override introduces
//!    is blamed on that override.
//! 4. The caller validates the struct with a [`Validator`](crate::Validator) and
//!    [`ParamDoc::field_error`] turns a failure into a [`ConfigError`] with the file, the
//!    line of that field (or the override that set it) and the dotted field path.

use std::path::Path;

use serde::de::DeserializeOwned;
use toml::de::DeTable;

use crate::locate::{line_at, line_of_path, toml_error};
use crate::{ConfigError, FieldError, Locator};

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
                line: e.span().map(|s| line_at(&text, s.start)),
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
    /// The only file I/O of the layer: a plant's registry reads its file before the plant
    /// exists, and plants themselves never do I/O.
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

    /// The document's text, named as in its errors, to place errors found after
    /// deserialisation (no text: built-in defaults, where nothing has a line).
    pub fn locator(&self) -> Locator {
        Locator::new(self.source.clone(), self.text.clone().unwrap_or_default())
    }

    /// Deserialises the typed parameters (see the module docs for how errors are placed).
    pub fn deserialize<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        let mut table: toml::Table = match &self.text {
            Some(text) => {
                if let Err(e) = toml::from_str::<T>(text) {
                    return Err(toml_error(&self.source, text, &e));
                }
                // Cannot fail: the text parsed above.
                text.parse()
                    .map_err(|e: toml::de::Error| toml_error(&self.source, text, &e))?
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
        let line = self
            .text
            .as_deref()
            .and_then(|text| line_of_path(text, &e.field));
        ConfigError {
            file: self.source.clone(),
            line,
            field: e.field,
            message: e.message,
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
pub fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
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
