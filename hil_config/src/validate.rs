//! Range and finiteness checks that collect dotted field paths, for a document's
//! [`field_error`](crate::ParamDoc::field_error) to place on their lines.

use crate::FieldError;

/// Collects field checks with dotted paths.
///
/// ```
/// use hil_config::Validator;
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
