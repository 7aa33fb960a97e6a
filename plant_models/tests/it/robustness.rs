//! Random valve commands and loads for 60 s: the state stays physical.

use plant_models::bench_cylinder::out;
use plant_models::{BenchCylinderParams, Plant};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{DT, bench};

#[test]
fn random_valve_inputs_for_60s_stay_finite_bounded_and_inside_the_stroke() {
    let params = BenchCylinderParams::default();
    let p_max = params.relief.cracking_pressure + params.relief.override_pressure + 1e6;
    let stroke = params.cylinder.stroke;
    let mut plant = bench(&[]);
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let (mut u, mut load, mut hold) = (0.0, 0.0, 0usize);
    let (mut at_stop, mut relief, mut void, mut switches) = (0usize, 0usize, 0usize, 0usize);
    let (mut p_hi, mut x_lo, mut x_hi, mut v_hi) = (0.0_f64, f64::MAX, f64::MIN, 0.0_f64);
    let steps = (60.0 / DT) as usize;
    for k in 0..steps {
        if hold == 0 {
            // new random command in [-10, 10] V held 10 ms .. 0.5 s; every 4th switch
            // is a step change every control period for a while (chatter)
            u = rng.random_range(-10.0..=10.0);
            // loads up to 45 kN either way: the cylinder's own stall force at supply is
            // 47 kN extending, so this overruns it, drives the reliefs and cavitates
            load = if rng.random_bool(0.3) {
                rng.random_range(-45e3..=45e3)
            } else {
                0.0
            };
            hold = rng.random_range(5..=250);
            switches += 1;
        }
        hold -= 1;
        let cmd = if switches % 4 == 0 {
            rng.random_range(-10.0..=10.0)
        } else {
            u
        };
        plant
            .step(DT, &[cmd, load])
            .unwrap_or_else(|e| panic!("step {k}: {e}"));
        let o = plant.outputs();
        assert!(o.iter().all(|v| v.is_finite()), "step {k}: {o:?}");
        let (x, p1, p2) = (o[out::POSITION], o[out::PRESSURE_CAP], o[out::PRESSURE_ROD]);
        assert!(
            p1 >= 0.0 && p2 >= 0.0,
            "step {k}: negative pressure {p1} {p2}"
        );
        assert!(
            p1 <= p_max && p2 <= p_max,
            "step {k}: pressure {p1} {p2} above {p_max}"
        );
        assert!((-1e-3..=stroke + 1e-3).contains(&x), "step {k}: rod at {x}");
        p_hi = p_hi.max(p1).max(p2);
        v_hi = v_hi.max(o[out::VELOCITY].abs());
        x_lo = x_lo.min(x);
        x_hi = x_hi.max(x);
        if !(0.0..=stroke).contains(&x) {
            at_stop += 1;
        }
        if p1.max(p2) > params.relief.cracking_pressure {
            relief += 1;
        }
        if p1.min(p2) < 1e3 {
            void += 1;
        }
    }
    println!(
        "60 s random: x in [{:.3}, {:.3}] mm of [0, {:.0}] mm, max |v| {v_hi:.3} m/s, max pressure {:.2} MPa (limit {:.1}); \
         steps in stop contact {at_stop}, above relief cracking {relief}, with a chamber at the \
         cavitation floor {void}",
        x_lo * 1e3,
        x_hi * 1e3,
        stroke * 1e3,
        p_hi / 1e6,
        p_max / 1e6
    );
    // the run exercised the stops, the reliefs and the cavitation floor
    assert!(at_stop > 0 && relief > 0 && void > 0);
}
