//! Where a field is in a TOML text: a dotted path with array indices
//! (`faults[2].probability`, `tx[0].signals.Boom_Pos`) to a line, and a byte offset (what
//! the TOML parser reports) back to the path of the key or value there.
//!
//! Every kind of file the harness reads (plant parameters, scenarios and their faults,
//! campaigns, gains, CAN bindings) places its errors through this one module, so that a
//! path means the same everywhere and an error lands on the same line whichever file it
//! is in. Texts are parsed again per question: errors are rare, and a parse of a config
//! file costs microseconds.

use toml::de::{DeTable, DeValue};

use crate::ConfigError;

/// A named TOML text: the file (as the user gave it) and its contents.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Locator {
    file: String,
    text: String,
}

impl Locator {
    /// `text`, named `file` in errors.
    pub fn new(file: impl Into<String>, text: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            text: text.into(),
        }
    }

    /// The name errors give the text.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The line of `path` ([`line_of_path`]).
    pub fn line(&self, path: &str) -> Option<usize> {
        line_of_path(&self.text, path)
    }

    /// The path at byte `offset` ([`path_at`]).
    pub fn path_at(&self, offset: usize) -> Option<String> {
        path_at(&self.text, offset)
    }

    /// An error about `field`, on its line.
    pub fn error(&self, field: impl Into<String>, message: impl Into<String>) -> ConfigError {
        let field = field.into();
        ConfigError {
            file: self.file.clone(),
            line: self.line(&field),
            field,
            message: message.into(),
        }
    }

    /// A parser's error (syntax, or serde's complaint about a field), on the line of its
    /// span and named by the path found there.
    pub fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        toml_error(&self.file, &self.text, e)
    }
}

/// A parser's error about `text` (named `file`), on the line of its span and named by the
/// path found there ([`Locator::toml_error`], for a text that is not a [`Locator`]'s).
pub fn toml_error(file: &str, text: &str, e: &toml::de::Error) -> ConfigError {
    let start = e.span().map(|s| s.start);
    ConfigError {
        file: file.to_owned(),
        line: start.map(|s| line_at(text, s)),
        field: start.and_then(|s| path_at(text, s)).unwrap_or_default(),
        message: e.message().to_owned(),
    }
}

/// One step of a path: a key or an array index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Segment<'p> {
    /// A table's key.
    Key(&'p str),
    /// An array's element.
    Index(usize),
}

/// The steps of a dotted path: `a.b[1][2].c` is `a`, `b`, `1`, `2`, `c`. An index that is
/// not a number ends the path there.
pub fn segments(path: &str) -> Vec<Segment<'_>> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
        let key = key.trim().trim_matches('"');
        if !key.is_empty() {
            out.push(Segment::Key(key));
        }
        while let Some(r) = rest.strip_prefix('[') {
            let Some(end) = r.find(']') else {
                return out;
            };
            let Ok(i) = r[..end].trim().parse() else {
                return out;
            };
            out.push(Segment::Index(i));
            rest = &r[end + 1..];
        }
    }
    out
}

/// The 1-based line of `path` in `text`: the line of the deepest part of the path the text
/// has, so that an error about a field left to its default, or about something inside an
/// inline value, still lands on the line of what holds it. `None` when the text does not
/// parse or has not even the first key.
///
/// A key's line is the key's own (for a table made by a `[a.b]` header, the header's);
/// an element's is where the element starts.
pub fn line_of_path(text: &str, path: &str) -> Option<usize> {
    let doc = DeTable::parse(text).ok()?;
    let mut table = Some(doc.get_ref());
    let mut value: Option<&DeValue<'_>> = None;
    let mut found = None;
    for seg in segments(path) {
        match seg {
            Segment::Key(k) => {
                let Some((key, v)) = table.and_then(|t| t.get_key_value(k)) else {
                    break;
                };
                found = Some(key.span().start);
                value = Some(v.get_ref());
            }
            Segment::Index(i) => {
                let Some(DeValue::Array(items)) = value else {
                    break;
                };
                let Some(item) = items.get(i) else {
                    break;
                };
                found = Some(item.span().start);
                value = Some(item.get_ref());
            }
        }
        table = match value {
            Some(DeValue::Table(t)) => Some(t),
            _ => None,
        };
    }
    found.map(|s| line_at(text, s))
}

/// The 1-based line of byte `offset` of `text` (the last line past its end).
pub fn line_at(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The dotted path of the key, or of the innermost table's value, whose span holds byte
/// `offset`: what a parser's error span is about. `None` when the text does not parse or
/// the offset is outside every key and value.
pub fn path_at(text: &str, offset: usize) -> Option<String> {
    let doc = DeTable::parse(text).ok()?;
    let mut path = Vec::new();
    path_in(doc.get_ref(), offset, &mut path).then(|| path.join("."))
}

fn path_in(table: &DeTable<'_>, offset: usize, path: &mut Vec<String>) -> bool {
    for (k, v) in table.iter() {
        if k.span().contains(&offset) {
            path.push(k.get_ref().to_string());
            return true;
        }
        if let DeValue::Table(t) = v.get_ref() {
            path.push(k.get_ref().to_string());
            if path_in(t, offset, path) {
                return true;
            }
            path.pop();
        }
        if v.span().contains(&offset) {
            path.push(k.get_ref().to_string());
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "\
name = \"dig\"
[plant]
params.boom = { stroke = 0.5 }

[[faults]]
kind = \"drop\"

[[faults]]
kind = \"delay\"
ids = [
  0x100,
  0x101,
]

[cylinder.boom]
area = 1.0
";

    #[test]
    fn paths_land_on_the_line_of_their_deepest_part() {
        for (path, line) in [
            ("name", Some(1)),
            ("plant", Some(2)),
            ("plant.params.boom.stroke", Some(3)),
            ("plant.params.boom.absent", Some(3)),
            ("faults[0]", Some(5)),
            ("faults[1].kind", Some(9)),
            ("faults[1].ids", Some(10)),
            ("faults[1].ids[1]", Some(12)),
            ("faults[1].absent", Some(8)),
            ("faults[7].kind", Some(5)),
            ("cylinder.boom.area", Some(16)),
            ("cylinder.boom", Some(15)),
            ("cylinder", Some(15)),
            ("absent.key", None),
        ] {
            assert_eq!(line_of_path(TEXT, path), line, "{path}");
        }
        assert_eq!(line_of_path("not = = toml", "not"), None);
    }

    #[test]
    fn segments_read_keys_and_nested_indices() {
        use Segment::*;
        assert_eq!(
            segments("a.b[1][2].\"c\""),
            [Key("a"), Key("b"), Index(1), Index(2), Key("c")]
        );
        assert_eq!(segments("a[x].b"), [Key("a")], "a bad index ends the path");
        assert_eq!(segments(""), []);
    }

    #[test]
    fn an_offset_names_the_path_of_what_is_there() {
        let at = |needle: &str| TEXT.find(needle).unwrap();
        assert_eq!(
            path_at(TEXT, at("stroke")).as_deref(),
            Some("plant.params.boom.stroke")
        );
        assert_eq!(
            path_at(TEXT, at("area")).as_deref(),
            Some("cylinder.boom.area")
        );
        assert_eq!(line_at(TEXT, at("area")), 16);
        assert_eq!(line_at(TEXT, usize::MAX), TEXT.lines().count() + 1);
    }

    #[test]
    fn a_serde_error_is_placed_on_its_field() {
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct Cyl {
            area: f64,
        }
        #[derive(Debug, serde::Deserialize)]
        #[allow(dead_code)]
        struct Doc {
            cylinder: std::collections::BTreeMap<String, Cyl>,
        }
        let text = "[cylinder.boom]\narea = 1.0\n\n[cylinder.arm]\narea = \"big\"\n";
        let e = toml::from_str::<Doc>(text).unwrap_err();
        let e = Locator::new("c.toml", text).toml_error(&e);
        assert_eq!(
            (e.line, e.field.as_str()),
            (Some(5), "cylinder.arm.area"),
            "{e}"
        );
        assert!(
            e.to_string().starts_with("c.toml:5: cylinder.arm.area: "),
            "{e}"
        );
    }
}
