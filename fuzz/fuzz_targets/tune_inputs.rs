//! What `hil tune` reads besides scenarios: the gains template (a registered algorithm's
//! gains, with and without `--algo`, or any TOML table of a controller that is not ours)
//! and the `--range NAME=LO..HI` syntax. Each loads or is refused with an error, never a
//! panic; a template's tunable gains, written back as `hil tune` writes its best gains,
//! load again to the same values; a range that parses is finite and ordered.
#![no_main]

use harness::tune::{GainsTemplate, parse_range};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = hil_fuzz::input_file("gains", data);
    for algo in [None, Some("pid"), Some("smbc"), Some("nndo-smbc")] {
        match GainsTemplate::load(&path, algo) {
            Ok(template) => round_trip(&template, algo),
            Err(e) => {
                let _ = e.to_string();
            }
        }
    }
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for line in text.lines().take(64) {
        if let Ok((lo, hi, _)) = parse_range(line) {
            assert!(
                lo.is_finite() && hi.is_finite() && lo < hi,
                "{line:?}: {lo}..{hi}"
            );
        }
    }
});

/// The template's default tunables written back with their own values, as `hil tune`
/// writes the best gains: the file loads again, to the same values.
fn round_trip(template: &GainsTemplate, algo: Option<&str>) {
    let names = template.default_params().unwrap_or_default();
    let Ok(values) = names
        .iter()
        .map(|n| template.get(n))
        .collect::<Result<Vec<f64>, _>>()
    else {
        return;
    };
    let Ok(written) = template.with(&names, &values) else {
        return;
    };
    let text = written.to_toml_string();
    let path = hil_fuzz::scratch_file("gains/fuzz-written.toml", text.as_bytes());
    let again = GainsTemplate::load(&path, algo)
        .unwrap_or_else(|e| panic!("the written gains {text:?} do not load: {e}"));
    for (name, value) in names.iter().zip(&values) {
        let read = again.get(name).expect("a written gain reads back");
        assert_eq!(read.to_bits(), value.to_bits(), "{name} in {text:?}");
    }
}
