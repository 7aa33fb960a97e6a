//! Plant parameter files: any text builds a plant or is refused with an error; a plant
//! that builds steps (with any valve command) or reports a step error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use plant_models::config::ParamDoc;
use plant_models::registry::Registry;

fuzz_target!(|data: &[u8]| {
    let registry = Registry::with_builtins();
    // The first byte picks the plant and the command; the rest is the file.
    let Some((&pick, text)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(text) else {
        return;
    };
    let names = registry.names();
    let name = names[usize::from(pick) % names.len()];
    let Ok(doc) = ParamDoc::from_text("fuzz.toml", text) else {
        return;
    };
    let Ok(mut plant) = registry.create(name, &doc) else {
        return;
    };
    let command = f64::from(pick as i8) / 127.0;
    let inputs = vec![command; plant.ports().inputs().len()];
    for _ in 0..20 {
        if plant.step(0.001, &inputs).is_err() {
            break;
        }
    }
});
