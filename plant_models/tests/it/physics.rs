//! Physical behaviour at the limits: reset equilibrium, relief, cavitation, end stops.

use plant_models::bench_cylinder::out;

use crate::common::{DT, bench, run};

#[test]
fn reset_pressures_balance_the_load_and_the_rod_holds() {
    let mut p = bench(&["initial.external_force = 5000.0", "initial.position = 0.12"]);
    let s = p.state();
    let cyl = p.actuator().cylinder();
    let net = cyl.cap_area() * s.pressures[0] - cyl.rod_area() * s.pressures[1];
    let load = 5000.0 + p.params().load.weight;
    let o = run(&mut p, 100, |_| [0.0, 5000.0]);
    let drift = (o[99][out::POSITION] - 0.12).abs();
    println!(
        "reset: p_cap {:.3} MPa, p_rod {:.3} MPa, A1 p1 - A2 p2 = {net:.3} N for a load of {load} N; \
         rod moved {:.4} mm in 0.2 s with the valve centred",
        s.pressures[0] / 1e6,
        s.pressures[1] / 1e6,
        drift * 1e3
    );
    assert!((net - load).abs() < 1e-3 * load);
    assert!(drift < 1e-4);
}

#[test]
fn relief_valve_limits_the_pressure_under_an_overload() {
    // centred valve, a load ramped to 70 kN in 0.1 s pushing the rod in: the cap side would
    // have to hold 70e3/A1 = 22.5 MPa; the relief opens and lets the rod yield
    let mut p = bench(&["initial.position = 0.35"]);
    let ramp = |k: usize| [0.0, 70e3 * (k as f64 / 50.0).min(1.0)];
    let o = run(&mut p, 150, ramp);
    let peak = o.iter().map(|o| o[out::PRESSURE_CAP]).fold(0.0, f64::max);
    let last = o.last().unwrap();
    let relief = p.params().relief.clone();
    let a1 = p.actuator().cylinder().cap_area();
    let hold = 70e3 / a1;
    // hand: relief characteristic at the flow the yielding rod displaces
    let q = a1 * -last[out::VELOCITY];
    let p_char = relief.cracking_pressure
        + (relief.override_pressure - 0.5 * relief.smoothing) * q / relief.rated_flow
        + 0.5 * relief.smoothing;
    println!(
        "overload 70 kN: cap pressure peak {:.2} MPa (holding would need {:.2}), at 0.3 s {:.3} MPa \
         with the rod yielding at {:.1} mm/s = {:.1} L/min through the relief; relief characteristic \
         at that flow {:.3} MPa",
        peak / 1e6,
        hold / 1e6,
        last[out::PRESSURE_CAP] / 1e6,
        last[out::VELOCITY] * 1e3,
        q * 6e4,
        p_char / 1e6
    );
    assert!(peak < hold);
    assert!(
        last[out::VELOCITY] < -1e-3,
        "the load drives the rod in through the relief"
    );
    assert!((last[out::PRESSURE_CAP] / p_char - 1.0).abs() < 0.02);
}

#[test]
fn pulled_rod_cavitates_without_negative_pressure_and_is_refilled() {
    // centred valve, 45 kN pulling the rod out: the rod side (18.7 MPa) relieves, the cap
    // side expands with no supply: a void, refilled by the make-up check valve
    let mut p = bench(&["initial.position = 0.1"]);
    let o = run(&mut p, 100, |_| [0.0, -45e3]);
    let min_p = o
        .iter()
        .map(|o| o[out::PRESSURE_CAP].min(o[out::PRESSURE_ROD]))
        .fold(f64::MAX, f64::min);
    let s = p.state();
    let ev = p.actuator().hydraulics(
        s.position,
        s.velocity,
        s.chamber_volumes,
        s.spool,
        &p.supply(),
    );
    let a1v = p.actuator().cylinder().cap_area() * s.velocity;
    println!(
        "pulled out at {:.1} mm/s: cap pressure {:.4} MPa (min over run {:.4}), void {:.2} cm^3, \
         make-up flow {:.2} L/min vs A1*v {:.2} L/min",
        s.velocity * 1e3,
        s.pressures[0] / 1e6,
        min_p / 1e6,
        -s.chamber_volumes[0].min(0.0) * 1e6,
        ev.makeup_flow[0] * 6e4,
        a1v * 6e4
    );
    assert!(min_p >= 0.0);
    assert!(s.velocity > 0.01);
    assert!(s.pressures[0] < 0.05e6);
    assert!(
        (ev.makeup_flow[0] / a1v - 1.0).abs() < 0.1,
        "the make-up valve supplies the displaced volume"
    );
}

#[test]
fn end_stops_hold_the_rod_at_its_limits() {
    let mut p = bench(&[]);
    let o = run(&mut p, 1500, |_| [10.0, 0.0]);
    let x_max = o.iter().map(|o| o[out::POSITION]).fold(f64::MIN, f64::max);
    let mut q = bench(&[]);
    let o2 = run(&mut q, 1500, |_| [-10.0, 0.0]);
    let x_min = o2.iter().map(|o| o[out::POSITION]).fold(f64::MAX, f64::min);
    println!(
        "end stops at full speed: max {:.3} mm (stroke 400), min {:.3} mm; at rest {:.4} / {:.4} m/s",
        x_max * 1e3,
        x_min * 1e3,
        o.last().unwrap()[out::VELOCITY],
        o2.last().unwrap()[out::VELOCITY]
    );
    assert!(x_max < 0.401 && x_min > -0.001);
    assert!(o.last().unwrap()[out::VELOCITY].abs() < 1e-3);
    assert!(o2.last().unwrap()[out::VELOCITY].abs() < 1e-3);
}

#[test]
fn the_load_cell_reads_what_its_placement_sees() {
    // The same rod, valve and load with the cell at the rod eye and at the load: the
    // motion is identical bit for bit (a sensor changes nothing), the cell at the load
    // reads the applied F_L exactly, the one at the rod eye F_L + G + (m - m_rod) a.
    let inputs = |k: usize| {
        let t = k as f64 * DT;
        [
            2.0,
            1500.0 + 1000.0 * (2.0 * std::f64::consts::PI * t).sin(),
        ]
    };
    let mut eye = bench(&["initial.position = 0.1"]);
    let mut at_load = bench(&["initial.position = 0.1", "load.cell = \"load\""]);
    let (o_eye, o_load) = (run(&mut eye, 400, inputs), run(&mut at_load, 400, inputs));
    let load = eye.params().load.clone();
    let mut worst_inertia = 0.0_f64;
    let mut peak_inertia = 0.0_f64;
    for k in 1..399 {
        assert_eq!(
            o_eye[k][out::POSITION].to_bits(),
            o_load[k][out::POSITION].to_bits()
        );
        assert_eq!(o_load[k][out::LOAD_FORCE], inputs(k)[1], "step {k}");
        // Central difference of the sampled velocity: the acceleration at step k.
        let a = (o_eye[k + 1][out::VELOCITY] - o_eye[k - 1][out::VELOCITY]) / (2.0 * DT);
        let inertia = (load.moving_mass - load.rod_mass) * a;
        let read = o_eye[k][out::LOAD_FORCE] - inputs(k)[1] - load.weight;
        if k > 50 {
            worst_inertia = worst_inertia.max((read - inertia).abs());
            peak_inertia = peak_inertia.max(inertia.abs());
        }
    }
    println!(
        "load cell: at the load = F_L exactly; at the rod eye - F_L - G vs (m - m_rod) a: worst \
         {worst_inertia:.1} N for an inertia force up to {peak_inertia:.1} N"
    );
    assert!(peak_inertia > 100.0, "the run must accelerate the load");
    assert!(worst_inertia < 0.05 * peak_inertia);
}
