//! The one config layer every file of the harness goes through: plant parameter files,
//! scenarios and their faults, campaigns, gains files and CAN bindings.
//!
//! # Why a crate of its own
//!
//! The people who edit these files are hydraulics and controls engineers. A typo must not
//! be silently ignored, a NaN must not reach the integrator, and the message must say
//! *where*: `bench_cylinder.toml:14: cylinder.piston_diameter: must be > 0, got -0.063`.
//! That takes three things every file kind shares, which live here once, below both the
//! plants and the engine (neither may depend on the other for them):
//!
//! * [`locate`]: a dotted path with array indices to a line, and a parser's byte offset
//!   back to a path; [`Locator`] is a named text that places errors with it.
//! * [`ParamDoc`] ([`doc`]): a TOML document with `path = value` overrides deep-merged in
//!   ([`merge`]), deserialised with serde's errors placed on their lines.
//! * [`Validator`] ([`validate`]): range checks that collect dotted field paths, turned
//!   into placed errors by [`ParamDoc::field_error`] or [`Locator::error`].
//!
//! Every error is a [`ConfigError`], displayed as `FILE:LINE: FIELD: MESSAGE`.

pub mod doc;
mod error;
pub mod locate;
pub mod validate;

pub use doc::{ParamDoc, merge};
pub use error::{ConfigError, FieldError};
pub use locate::Locator;
pub use validate::Validator;
