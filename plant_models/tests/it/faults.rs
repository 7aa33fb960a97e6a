//! Every plant fault kind shows its effect; the fault API refuses what it cannot apply.

use plant_models::bench_cylinder::out;
use plant_models::{DropoutMode, FaultClass, FaultError, FaultKind, ParamDoc, Plant, Registry};

use crate::common::{DT, bench_file, run};

fn plant() -> Box<dyn Plant> {
    let doc = ParamDoc::from_file(&bench_file()).unwrap();
    Registry::with_builtins()
        .create("bench_cylinder", &doc)
        .unwrap()
}

/// A slow sine so that every signal moves.
fn moving(k: usize) -> [f64; 2] {
    [
        3.0 * (k as f64 * DT * std::f64::consts::TAU * 0.5).sin(),
        0.0,
    ]
}

fn step(p: &mut Box<dyn Plant>, k: usize) -> (Vec<f64>, Vec<f64>) {
    p.step(DT, &moving(k)).unwrap();
    (p.outputs().to_vec(), p.true_outputs().to_vec())
}

#[test]
fn sensor_bias_adds_a_constant_offset() {
    let mut p = plant();
    p.set_fault("bucket.position", FaultKind::Bias { bias: 0.005 })
        .unwrap();
    for k in 0..200 {
        let (m, t) = step(&mut p, k);
        assert!((m[out::POSITION] - t[out::POSITION] - 0.005).abs() < 1e-12);
        assert_eq!(m[out::VELOCITY], t[out::VELOCITY]);
    }
    println!("bias: position reads truth + 5.000 mm");
}

#[test]
fn sensor_drift_grows_at_its_rate_from_activation() {
    let mut p = plant();
    run(&mut *p, 250, moving); // 0.5 s healthy
    p.set_fault("bucket.pressure_rod", FaultKind::Drift { rate: 1e5 })
        .unwrap();
    let mut last = (vec![], vec![]);
    for k in 250..750 {
        last = step(&mut p, k);
    }
    let err = last.0[out::PRESSURE_ROD] - last.1[out::PRESSURE_ROD];
    println!(
        "drift: after 1.0 s at 0.1 MPa/s the rod pressure reads {:.4} MPa high",
        err / 1e6
    );
    assert!((err - 1e5).abs() < 1.0);
}

#[test]
fn sensor_noise_has_the_requested_spread_and_leaves_the_truth_alone() {
    let mut p = plant();
    p.set_fault("bucket.pressure_cap", FaultKind::Noise { std_dev: 5e4 })
        .unwrap();
    let n = 4000;
    let errs: Vec<f64> = (0..n)
        .map(|k| {
            let (m, t) = step(&mut p, k);
            m[out::PRESSURE_CAP] - t[out::PRESSURE_CAP]
        })
        .collect();
    let mean = errs.iter().sum::<f64>() / n as f64;
    let sd = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    println!(
        "noise: requested sd 50 kPa, measured mean {:.2} kPa, sd {:.2} kPa over {n} samples",
        mean / 1e3,
        sd / 1e3
    );
    assert!((sd / 5e4 - 1.0).abs() < 0.05);
    assert!(mean.abs() < 4.0 * 5e4 / (n as f64).sqrt());
}

#[test]
fn sensor_stuck_freezes_the_reading() {
    let mut p = plant();
    run(&mut *p, 100, moving);
    let frozen = p.outputs()[out::VELOCITY];
    p.set_fault("bucket.velocity", FaultKind::Stuck { value: None })
        .unwrap();
    let mut moved = 0.0_f64;
    for k in 100..600 {
        let (m, t) = step(&mut p, k);
        assert_eq!(m[out::VELOCITY], frozen);
        moved = moved.max((t[out::VELOCITY] - frozen).abs());
    }
    p.set_fault("bucket.velocity", FaultKind::Stuck { value: Some(0.25) })
        .unwrap();
    assert_eq!(step(&mut p, 600).0[out::VELOCITY], 0.25);
    println!("stuck: velocity reads {frozen:.4} m/s while the truth moves by up to {moved:.4} m/s");
    assert!(moved > 0.01);
}

#[test]
fn sensor_dropout_reads_nan_or_holds_and_recovers() {
    let mut p = plant();
    run(&mut *p, 100, moving);
    let before = p.outputs()[out::POSITION];
    p.set_fault(
        "bucket.position",
        FaultKind::Dropout {
            mode: DropoutMode::Nan,
        },
    )
    .unwrap();
    let (m, t) = step(&mut p, 100);
    assert!(m[out::POSITION].is_nan() && t[out::POSITION].is_finite());
    p.set_fault(
        "bucket.position",
        FaultKind::Dropout {
            mode: DropoutMode::HoldLast,
        },
    )
    .unwrap();
    for k in 101..300 {
        assert_eq!(step(&mut p, k).0[out::POSITION], before);
    }
    assert!(
        p.clear_fault("bucket.position", FaultClass::Dropout)
            .unwrap()
    );
    let (m, t) = step(&mut p, 300);
    assert_eq!(m[out::POSITION], t[out::POSITION]);
    println!(
        "dropout: NaN, then held at {before:.4} m, then live again at {:.4} m",
        m[out::POSITION]
    );
}

#[test]
fn valve_stuck_freezes_the_spool() {
    let mut p = plant();
    p.set_fault("bucket.valve", FaultKind::ValveStuck { position: None })
        .unwrap();
    let o = run(&mut *p, 500, |_| [10.0, 0.0]);
    let last = o.last().unwrap();
    println!(
        "valve stuck centred: 10 V for 1 s, spool {:.4}, rod moved {:.3} mm",
        last[out::SPOOL],
        (last[out::POSITION] - 0.2) * 1e3
    );
    assert_eq!(last[out::SPOOL], 0.0);
    assert!((last[out::POSITION] - 0.2).abs() < 1e-3);
    p.set_fault(
        "bucket.valve",
        FaultKind::ValveStuck {
            position: Some(0.3),
        },
    )
    .unwrap();
    let o = run(&mut *p, 100, |_| [-10.0, 0.0]);
    assert!(
        o.last().unwrap()[out::VELOCITY] > 0.05,
        "stuck open at +0.3 extends whatever the command"
    );
}

#[test]
fn valve_offset_moves_the_null() {
    let mut p = plant();
    p.set_fault("bucket.valve", FaultKind::ValveOffset { offset: 0.05 })
        .unwrap();
    let o = run(&mut *p, 500, |_| [0.0, 0.0]);
    let last = o.last().unwrap();
    println!(
        "valve offset 5 %: at 0 V the spool sits at {:.4} and the rod creeps at {:.1} mm/s",
        last[out::SPOOL],
        last[out::VELOCITY] * 1e3
    );
    assert!((last[out::SPOOL] - 0.05).abs() < 1e-3);
    assert!(last[out::VELOCITY] > 0.01);
}

#[test]
fn reduced_valve_gain_scales_the_spool_and_slows_the_rod() {
    let mut healthy = plant();
    let mut weak = plant();
    weak.set_fault("bucket.valve", FaultKind::ValveGain { factor: 0.5 })
        .unwrap();
    let h = run(&mut *healthy, 400, |_| [4.0, 0.0]);
    let w = run(&mut *weak, 400, |_| [4.0, 0.0]);
    let (h, w) = (h.last().unwrap(), w.last().unwrap());
    println!(
        "valve gain 0.5 at 4 V: spool {:.3} vs {:.3}, velocity {:.4} vs {:.4} m/s",
        w[out::SPOOL],
        h[out::SPOOL],
        w[out::VELOCITY],
        h[out::VELOCITY]
    );
    assert!((w[out::SPOOL] / h[out::SPOOL] - 0.5).abs() < 1e-3);
    assert!(w[out::VELOCITY] < 0.6 * h[out::VELOCITY]);
}

#[test]
fn supply_pressure_drop_lowers_the_stall_pressure() {
    let mut p = plant();
    p.set_fault("supply", FaultKind::SupplyPressureDrop { drop: 5e6 })
        .unwrap();
    let o = run(&mut *p, 1500, |_| [10.0, 0.0]); // extend into the stop and stall
    let last = o.last().unwrap();
    println!(
        "supply drop 5 MPa: stalled at the stop ({:.1} mm), cap pressure {:.3} MPa",
        last[out::POSITION] * 1e3,
        last[out::PRESSURE_CAP] / 1e6
    );
    assert!((last[out::PRESSURE_CAP] - 10e6).abs() < 0.1e6);
    assert!(
        p.clear_fault("supply", FaultClass::SupplyPressureDrop)
            .unwrap()
    );
    let o = run(&mut *p, 500, |_| [10.0, 0.0]);
    assert!((o.last().unwrap()[out::PRESSURE_CAP] - 15e6).abs() < 0.1e6);
}

#[test]
fn leakage_increase_lets_the_held_rod_creep() {
    let creep = |leak: Option<f64>| {
        let mut p = plant();
        if let Some(internal) = leak {
            p.set_fault(
                "bucket.cylinder",
                FaultKind::LeakageIncrease {
                    internal,
                    external: 0.0,
                },
            )
            .unwrap();
        }
        // centred valve, 10 kN load pushing in: only leakage lets it move
        let o = run(&mut *p, 1000, |_| [0.0, 10e3]);
        (o[999][out::POSITION] - o[499][out::POSITION]).abs() / 1.0
    };
    let healthy = creep(None);
    let worn = creep(Some(1e-11)); // ~6 L/min at 10 MPa across the piston
    println!(
        "leakage: creep under a held 10 kN load {:.4} mm/s healthy, {:.2} mm/s worn",
        healthy * 1e3,
        worn * 1e3
    );
    assert!(worn > 20.0 * healthy && worn > 1e-3);
}

#[test]
fn fault_api_names_targets_and_classes() {
    let mut p = plant();
    let e = p
        .set_fault("bucket.positon", FaultKind::Bias { bias: 1.0 })
        .unwrap_err();
    assert!(matches!(e, FaultError::UnknownTarget { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("bucket.position") && msg.contains("bucket.valve") && msg.contains("supply"),
        "{msg}"
    );
    let e = p
        .set_fault("bucket.valve", FaultKind::Bias { bias: 1.0 })
        .unwrap_err();
    assert!(matches!(e, FaultError::WrongClass { .. }), "{e}");
    let e = p
        .set_fault("bucket.position", FaultKind::ValveGain { factor: 0.5 })
        .unwrap_err();
    assert!(matches!(e, FaultError::WrongClass { .. }), "{e}");
    let e = p
        .set_fault("bucket.position", FaultKind::Noise { std_dev: f64::NAN })
        .unwrap_err();
    assert!(matches!(e, FaultError::InvalidValue { .. }), "{e}");
    p.set_fault("bucket.valve", FaultKind::ValveOffset { offset: 0.1 })
        .unwrap();
    p.set_fault("bucket.position", FaultKind::Bias { bias: 0.1 })
        .unwrap();
    assert_eq!(p.active_faults().len(), 2);
    assert!(!p.clear_fault("bucket.position", FaultClass::Noise).unwrap());
    let targets = p.fault_targets();
    assert!(
        targets
            .iter()
            .any(|t| t.name == "bucket.cylinder" && t.classes == vec![FaultClass::LeakageIncrease])
    );
    p.reset();
    assert!(p.active_faults().is_empty(), "reset clears faults");
    println!("fault errors: {msg}");
}

mod excavator {
    //! The excavator takes the same physical faults as the bench rig, per cylinder.

    use plant_models::{FaultClass, FaultError, FaultKind, ParamDoc, Plant, Registry};

    use crate::common::{DT, fixtures};

    fn plant() -> Box<dyn Plant> {
        let doc = ParamDoc::from_file(&fixtures().join("excavator.toml")).unwrap();
        Registry::with_builtins().create("excavator", &doc).unwrap()
    }

    /// Steps `n` times with valve commands `u` (boom, arm, bucket); returns the final outputs.
    fn run(p: &mut Box<dyn Plant>, n: usize, u: [f64; 3]) -> Vec<f64> {
        let mut inputs = vec![0.0; p.ports().inputs().len()];
        for c in 0..3 {
            inputs[2 * c] = u[c];
        }
        for _ in 0..n {
            p.step(DT, &inputs).unwrap();
        }
        p.true_outputs().to_vec()
    }

    fn get(p: &dyn Plant, o: &[f64], name: &str) -> f64 {
        o[p.ports().output_port(name).unwrap()]
    }

    /// Rod travel of cylinder `c` over `n` steps of `u`, with and without `fault` on `target`.
    fn travel(c: &str, target: &str, fault: FaultKind, n: usize, u: [f64; 3]) -> (f64, f64) {
        let pos = format!("{c}.position");
        let mut out = [0.0; 2];
        for (i, faulty) in [false, true].into_iter().enumerate() {
            let mut p = plant();
            let x0 = p.output(&pos).unwrap();
            if faulty {
                p.set_fault(target, fault).unwrap();
            }
            let o = run(&mut p, n, u);
            out[i] = get(&p, &o, &pos) - x0;
        }
        (out[0], out[1])
    }

    #[test]
    fn every_cylinder_has_valve_and_leakage_targets_and_the_supply_is_shared() {
        let p = plant();
        let names: Vec<String> = p
            .fault_targets()
            .into_iter()
            .filter(|t| !t.classes.iter().any(|c| c.is_sensor()))
            .map(|t| t.name)
            .collect();
        assert_eq!(
            names,
            [
                "boom.valve",
                "boom.cylinder",
                "arm.valve",
                "arm.cylinder",
                "bucket.valve",
                "bucket.cylinder",
                "supply"
            ]
        );
        let mut p = plant();
        let e = p
            .set_fault("arm.valve", FaultKind::SupplyPressureDrop { drop: 1e6 })
            .unwrap_err();
        assert!(matches!(e, FaultError::WrongClass { .. }), "{e}");
        let e = p
            .set_fault("stick.valve", FaultKind::ValveGain { factor: 0.5 })
            .unwrap_err();
        assert!(matches!(e, FaultError::UnknownTarget { .. }), "{e}");
        println!("{e}");
        p.set_fault("arm.valve", FaultKind::ValveGain { factor: 0.5 })
            .unwrap();
        p.set_fault("supply", FaultKind::SupplyPressureDrop { drop: 2e6 })
            .unwrap();
        assert_eq!(p.active_faults().len(), 2);
        assert!(p.clear_fault("arm.valve", FaultClass::ValveGain).unwrap());
        assert!(!p.clear_fault("arm.valve", FaultClass::ValveGain).unwrap());
        p.reset();
        assert!(p.active_faults().is_empty(), "reset clears the faults");
    }

    #[test]
    fn valve_stuck_offset_and_gain_move_or_slow_their_cylinder() {
        // stuck open at 30 % with no command: the arm runs
        let (healthy, stuck) = travel(
            "arm",
            "arm.valve",
            FaultKind::ValveStuck {
                position: Some(0.3),
            },
            250,
            [0.0; 3],
        );
        println!(
            "arm, 0 V for 0.5 s: healthy {:.2} mm, valve stuck at 30 %: {:.1} mm",
            healthy * 1e3,
            stuck * 1e3
        );
        assert!(healthy.abs() < 1e-3 && stuck > 0.05);
        // null offset of 5 %: the bucket drifts with no command
        let (healthy, drift) = travel(
            "bucket",
            "bucket.valve",
            FaultKind::ValveOffset { offset: -0.05 },
            500,
            [0.0; 3],
        );
        println!(
            "bucket, 0 V for 1 s: healthy {:.2} mm, offset -5 %: {:.1} mm",
            healthy * 1e3,
            drift * 1e3
        );
        assert!(healthy.abs() < 1e-3 && drift < -0.01);
        // half the gain: the boom rises about half as far at 2 V (the flow is ~ the opening)
        let (healthy, weak) = travel(
            "boom",
            "boom.valve",
            FaultKind::ValveGain { factor: 0.5 },
            250,
            [2.0, 0.0, 0.0],
        );
        println!(
            "boom, 2 V for 0.5 s: healthy {:.1} mm, gain x0.5: {:.1} mm (ratio {:.2})",
            healthy * 1e3,
            weak * 1e3,
            weak / healthy
        );
        assert!(healthy > 0.02);
        assert!(
            (0.35..0.65).contains(&(weak / healthy)),
            "{}",
            weak / healthy
        );
    }

    #[test]
    fn supply_drop_lowers_the_stall_pressure_of_every_cylinder() {
        // bucket driven against its end stop: the cap side rises to the supply pressure
        let stall = |drop: Option<f64>| {
            let mut p = plant();
            if let Some(drop) = drop {
                p.set_fault("supply", FaultKind::SupplyPressureDrop { drop })
                    .unwrap();
            }
            let o = run(&mut p, 1000, [0.0, 0.0, 10.0]);
            get(&p, &o, "bucket.pressure_cap")
        };
        let (healthy, dropped) = (stall(None), stall(Some(5e6)));
        println!(
            "bucket at its stop, 10 V: cap {:.2} MPa healthy, {:.2} MPa with the supply 5 MPa down",
            healthy / 1e6,
            dropped / 1e6
        );
        assert!((healthy - 15e6).abs() < 0.3e6);
        assert!((dropped - 10e6).abs() < 0.3e6);
    }

    #[test]
    fn leakage_lets_the_boom_creep_down_under_its_weight() {
        let (healthy, leaky) = travel(
            "boom",
            "boom.cylinder",
            FaultKind::LeakageIncrease {
                internal: 1e-10,
                external: 0.0,
            },
            1000,
            [0.0; 3],
        );
        println!(
            "boom, valve centred for 2 s: healthy {:.3} mm, internal leakage 1e-10 m^3/(s Pa): {:.1} mm",
            healthy * 1e3,
            leaky * 1e3
        );
        // across the piston the oil only moves until both chambers are at F/(A1 - A2): a
        // small creep (the rod side is compressed), much more than the healthy drift
        assert!(healthy.abs() < 0.5e-3);
        assert!(leaky < 10.0 * healthy.min(-1e-5), "creeps down: {leaky}");
        let (_, ext) = travel(
            "boom",
            "boom.cylinder",
            FaultKind::LeakageIncrease {
                internal: 0.0,
                external: 1e-10,
            },
            1000,
            [0.0; 3],
        );
        println!("  external leakage 1e-10: {:.1} mm", ext * 1e3);
        // out of the cap side to the drain: the boom sinks steadily
        assert!(ext < 3.0 * leaky, "creeps down: {ext}");
    }
}
