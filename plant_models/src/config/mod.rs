//! Parameter files of the plants: the harness's one config layer ([`hil_config`]: the
//! document with overrides, the validator, the errors that name file, line and field),
//! re-exported here for plant authors, and the plants' own serde helper for a table that
//! carries another struct's sections at its own level ([`EmbedsSections`], `sections.rs`).
//!
//! Plants are configured from TOML ("a new machine is a new parameter file, not new
//! code"): every parameter struct uses `deny_unknown_fields`, missing fields take their
//! documented defaults (`#[serde(default)]`) so that a variant file only needs the
//! parameters it changes, and a plant validates its struct with a [`Validator`] whose
//! failure [`ParamDoc::field_error`] places on the file's line.

mod sections;

pub use hil_config::{ConfigError, FieldError, ParamDoc, Validator, merge};
pub(crate) use sections::embeds_sections;
pub use sections::{EmbedsSections, Sections, deserialize_embedding};
