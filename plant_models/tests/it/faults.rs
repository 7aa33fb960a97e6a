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
