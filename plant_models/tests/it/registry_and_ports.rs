//! Ports are declared with units; plants are chosen by name; third parties can register.

use plant_models::{
    ConfigError, ParamDoc, Plant, PortSpec, Registry, RegistryError, StepError, Unit,
};

use crate::common::bench_file;

#[test]
fn bench_cylinder_declares_its_ports_with_units() {
    let p = Registry::with_builtins()
        .create_from_file(
            "bench_cylinder",
            Some(&bench_file()),
            &["name = \"bucket\""],
        )
        .unwrap();
    let ports = p.ports();
    let ins: Vec<(&str, Unit)> = ports
        .inputs()
        .iter()
        .map(|p| (p.name.as_str(), p.unit))
        .collect();
    let outs: Vec<(&str, Unit)> = ports
        .outputs()
        .iter()
        .map(|p| (p.name.as_str(), p.unit))
        .collect();
    assert_eq!(
        ins,
        [
            ("bucket.valve_command", Unit::Volt),
            ("bucket.external_force", Unit::Newton)
        ]
    );
    assert_eq!(
        outs,
        [
            ("bucket.position", Unit::Metre),
            ("bucket.velocity", Unit::MetrePerSecond),
            ("bucket.pressure_cap", Unit::Pascal),
            ("bucket.pressure_rod", Unit::Pascal),
            ("bucket.load_force", Unit::Newton),
            ("bucket.spool_position", Unit::Dimensionless),
        ]
    );
    println!("{ports}");
}

#[test]
fn overrides_rename_and_reparameterise() {
    let p = Registry::with_builtins()
        .create_from_file(
            "bench_cylinder",
            None,
            &["name = \"arm\"", "initial.position = 0.1"],
        )
        .unwrap();
    assert_eq!(p.output("arm.position"), Some(0.1));
    assert_eq!(p.type_name(), "bench_cylinder");
}

#[test]
fn step_refuses_bad_inputs() {
    let mut p = Registry::with_builtins()
        .create("bench_cylinder", &ParamDoc::defaults())
        .unwrap();
    assert!(matches!(
        p.step(0.002, &[1.0]),
        Err(StepError::InputCount {
            expected: 2,
            got: 1,
            ..
        })
    ));
    assert_eq!(
        p.step(0.002, &[f64::NAN, 0.0]).unwrap_err().to_string(),
        "input `bucket.valve_command` is not finite: NaN"
    );
    assert!(matches!(
        p.step(0.0, &[0.0, 0.0]),
        Err(StepError::BadTimeStep(_))
    ));
    assert_eq!(p.time(), 0.0, "a refused step does not advance");
}

/// A minimal third-party plant: a first-order lag.
struct Lag {
    ports: PortSpec,
    tau: f64,
    y: [f64; 1],
    t: f64,
}

impl Plant for Lag {
    fn type_name(&self) -> &str {
        "lag"
    }
    fn ports(&self) -> &PortSpec {
        &self.ports
    }
    fn reset(&mut self) {
        self.y = [0.0];
        self.t = 0.0;
    }
    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        self.ports.check_inputs(inputs)?;
        self.y[0] += (inputs[0] - self.y[0]) * (1.0 - (-dt / self.tau).exp());
        self.t += dt;
        Ok(())
    }
    fn outputs(&self) -> &[f64] {
        &self.y
    }
    fn time(&self) -> f64 {
        self.t
    }
}

#[test]
fn a_third_party_plant_registers_and_gets_sensor_faults() {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct LagParams {
        tau: f64,
    }
    let mut r = Registry::with_builtins();
    r.register("lag", "first-order lag", |doc: &ParamDoc| {
        let p: LagParams = doc.deserialize()?;
        if p.tau.is_nan() || p.tau <= 0.0 {
            return Err(ConfigError {
                file: doc.source().to_owned(),
                line: None,
                field: "tau".into(),
                message: format!("must be > 0, got {}", p.tau),
            });
        }
        let ports = PortSpec::new()
            .input("lag.u", Unit::Volt, "input", None)
            .and_then(|s| s.output("lag.y", Unit::Volt, "output", None))
            .unwrap();
        Ok(Box::new(Lag {
            ports,
            tau: p.tau,
            y: [0.0],
            t: 0.0,
        }))
    })
    .unwrap();
    assert_eq!(r.names(), ["bench_cylinder", "excavator", "lag"]);
    assert!(matches!(
        r.register("lag", "", |_| unreachable!()),
        Err(RegistryError::Duplicate(_))
    ));
    let doc = ParamDoc::from_text("lag.toml", "tau = 0.1").unwrap();
    let mut p = r.create("lag", &doc).unwrap();
    p.set_fault("lag.y", plant_models::FaultKind::Bias { bias: 1.0 })
        .unwrap();
    p.step(0.1, &[1.0]).unwrap();
    assert!((p.true_outputs()[0] - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    assert!((p.outputs()[0] - p.true_outputs()[0] - 1.0).abs() < 1e-12);
    let e = p
        .set_fault("lag", plant_models::FaultKind::ValveGain { factor: 0.5 })
        .unwrap_err();
    println!("{e}");
}
