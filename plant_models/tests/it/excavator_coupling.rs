//! The hydraulic actuator driven with rod motion prescribed from outside, as the rigid-body
//! excavator will drive it, reproduces the coupled bench model.

use plant_models::hydraulics::{Actuator, RodMotion};
use plant_models::{BenchCylinderParams, Plant};

use crate::common::{DT, bench};

#[test]
fn prescribed_motion_replay_reproduces_the_coupled_pressures() {
    let params = BenchCylinderParams::default();
    let mut bench = bench(&[]);
    let profile = |k: usize| {
        let t = k as f64 * DT;
        [
            4.0 * (std::f64::consts::TAU * 0.4 * t).sin(),
            2000.0 * (std::f64::consts::TAU * 1.3 * t).sin(),
        ]
    };
    // the coupled run
    let mut states = vec![bench.state()];
    for k in 0..1500 {
        bench.step(DT, &profile(k)).unwrap();
        states.push(bench.state());
    }
    // replay: the same actuator, the rod motion imposed step by step
    let mut act = Actuator::new(&params.actuator());
    act.set_chamber_volumes(states[0].chamber_volumes);
    let supply = bench.supply();
    let (mut worst_p, mut worst_f) = (0.0_f64, 0.0_f64);
    for k in 0..1500 {
        let (a, b) = (states[k], states[k + 1]);
        let motion = RodMotion {
            x0: a.position,
            v0: a.velocity,
            x1: b.position,
            v1: b.velocity,
        };
        let f = act
            .step_with_motion(
                DT,
                profile(k)[0],
                &supply,
                motion,
                params.solver.max_substep,
            )
            .unwrap();
        let p = act.pressures(b.position);
        worst_p = worst_p
            .max((p[0] - b.pressures[0]).abs())
            .max((p[1] - b.pressures[1]).abs());
        let cyl = act.cylinder();
        let f_coupled = cyl.cap_area() * b.pressures[0] - cyl.rod_area() * b.pressures[1];
        worst_f = worst_f.max((f.pressure_force - f_coupled).abs());
    }
    println!(
        "replayed 3 s of coupled motion through Actuator::step_with_motion: worst pressure difference \
         {:.3} MPa, worst pressure-force difference {:.1} N",
        worst_p / 1e6,
        worst_f
    );
    // linear interpolation of the motion within each 2 ms step is the only difference
    assert!(worst_p < 0.2e6);
}
