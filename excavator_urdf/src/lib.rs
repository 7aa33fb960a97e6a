//! The 2 t mini-excavator's URDF, embedded and located.
//!
//! The URDF (`excavator_urdf/excavator.urdf`) describes the links, their masses and
//! inertias, the joints and the cylinder attachment pins (fixed child links named
//! `*_cyl_base_pin` / `*_cyl_rod_pin`). The cylinders themselves (which pins, bores, strokes,
//! dead lengths, hydraulics) are in the plant's parameter file,
//! `fixtures/plants/excavator.toml`, keyed by those link names. `README.md` beside this
//! crate gives every number with its source.
//!
//! The crate has no dependencies: it only makes the file available to the plant
//! ([`URDF`], so the `excavator` plant works with no file at hand) and to tools ([`urdf_path`]).

#![warn(missing_docs)]

use std::path::PathBuf;

/// The URDF text, as shipped.
pub const URDF: &str = include_str!("../excavator.urdf");

/// File name of the URDF in this crate's directory.
pub const URDF_FILE: &str = "excavator.urdf";

/// Path of the URDF in the source tree (for tools such as `check_urdf` and the rerun viewer).
pub fn urdf_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(URDF_FILE)
}

#[cfg(test)]
mod tests {
    #[test]
    fn embedded_text_is_the_file() {
        assert_eq!(
            std::fs::read_to_string(super::urdf_path()).unwrap(),
            super::URDF
        );
    }
}
