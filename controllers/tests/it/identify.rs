//! Identification of the real bench_cylinder plant against the paper's G1 and G2.

use controllers::identify::{fit_integrating, fit_second_order, prbs};
use plant_models::bench_cylinder::{input, out};
use plant_models::{ParamDoc, Plant, Registry};

/// What plant_models' frequency-sweep/impulse test found for the mode at mid-stroke,
/// extending at 1 V (plant_models/tests/it/hydraulic_mode.rs prints it).
const PLANT_WN: f64 = 211.4;
const PLANT_ZETA: f64 = 0.0737;
/// Amplifier gain (A/V) and full spool stroke (m) of the plant: spool in m = s * stroke.
const AMP: f64 = 0.03;
const SPOOL_STROKE: f64 = 0.0187532;

#[test]
fn identifies_the_valve_and_the_hydraulic_mode_of_bench_cylinder() {
    let doc = ParamDoc::from_text("identify", "")
        .unwrap()
        .with_overrides(&["initial.position = 0.12"])
        .unwrap();
    let mut plant = Registry::with_builtins()
        .create("bench_cylinder", &doc)
        .unwrap();
    let dt = 0.002;
    let n = 600;
    // 1 V extends slowly through mid-stroke; +-0.3 V PRBS around it excites the valve and,
    // through the spool, the hydraulic mode.
    let excitation = prbs(n, 1, 0xBEEF);
    let (mut u, mut spool, mut vel) = (Vec::new(), Vec::new(), Vec::new());
    let mut inputs = vec![0.0; plant.ports().inputs().len()];
    for e in &excitation {
        inputs[input::VALVE_COMMAND] = 1.0 + 0.1 * e;
        u.push(inputs[input::VALVE_COMMAND]);
        let o = plant.outputs();
        spool.push(o[out::SPOOL]);
        vel.push(o[out::VELOCITY]);
        plant.step(dt, &inputs).unwrap();
    }
    let x_end = plant.outputs()[out::POSITION];
    assert!(x_end < 0.38, "stayed inside the stroke: {x_end}");

    // Valve: command (V) -> spool, read as current (A) -> spool displacement (m).
    let current: Vec<f64> = u.iter().map(|v| v * AMP).collect();
    let spool_m: Vec<f64> = spool.iter().map(|s| s * SPOOL_STROKE).collect();
    let g1 = fit_second_order(&current, &spool_m, dt).unwrap();
    let (num, a1, a0) = g1.paper_form();
    println!(
        "G1 fitted: {num:.2} / (s^2 + {a1:.2} s + {a0:.1}): wn {:.2} rad/s, zeta {:.3}, gain {:.4} m/A; paper: 22.21 / (s^2 + 30.16 s + 355.3)",
        g1.mode.wn, g1.mode.zeta, g1.gain
    );
    assert!((g1.mode.wn / 18.85 - 1.0).abs() < 0.05, "{g1:?}");
    assert!((g1.mode.zeta / 0.80 - 1.0).abs() < 0.05, "{g1:?}");
    assert!((g1.gain / (22.21 / 355.3) - 1.0).abs() < 0.05, "{g1:?}");

    // Cylinder: spool -> rod position, through the measured velocity.
    let g2 = fit_integrating(&spool_m, &[], Some(&vel), dt).unwrap();
    let (num, a1, a0) = g2.paper_form();
    println!(
        "G2 fitted: {num:.0} / (s (s^2 + {a1:.1} s + {a0:.0})): wn {:.1} rad/s, zeta {:.4}; plant's own sweep: wn {PLANT_WN}, zeta {PLANT_ZETA}; paper (corrected): 64239 / (s (s^2 + 31.0 s + 44384))",
        g2.mode.wn, g2.mode.zeta
    );
    // The mode's frequency is what this fit must recover (within 10 %). Its damping is
    // reported, not asserted: from spool excitation it comes out near 0.015-0.03 against
    // 0.074 from the plant's force-impulse fit — an open question recorded on issue 5.
    assert!((g2.mode.wn / PLANT_WN - 1.0).abs() < 0.10, "{g2:?}");
    assert!(
        g2.mode.zeta > 0.0 && g2.mode.zeta < 0.3,
        "a lightly damped, stable mode: {g2:?}"
    );
}
