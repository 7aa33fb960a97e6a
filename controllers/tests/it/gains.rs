//! Gains files: good ones, and each kind of bad one with the message it gets.

use controllers::{Algorithm, Gains, GainsError, Measurement, Reference};

const SMBC: &str = "algorithm = \"smbc\"\nc = 1\nh = 150\neta = 4\nk1 = 456\nk2 = 158\n";

#[test]
fn paper_gains_load_and_build() {
    let g = Gains::from_toml_str(SMBC, "smbc.toml").unwrap();
    assert_eq!(g, Algorithm::Smbc.paper_gains());
    let pid =
        Gains::from_toml_str("algorithm = \"pid\"\nkp = 3000\nki = 50.0\nkd = 10\n", "p").unwrap();
    assert_eq!(pid, Algorithm::Pid.paper_gains());
    let text = "algorithm = \"nndo-smbc\"\nc = 1\nh = 150\neta = 4\nk1 = 456\nk2 = 158\n\
                boundary_layer = 0.5\n[model]\nmoving_mass = 900\n[observer]\nbandwidth = 60\n";
    let g = Gains::from_toml_str(text, "n.toml").unwrap();
    let Gains::NndoSmbc(p) = &g else { panic!() };
    assert_eq!(p.smbc.model.moving_mass, 900.0);
    assert_eq!(p.observer.bandwidth, 60.0);
    assert_eq!(p.smbc.boundary_layer, Some(0.5));
    for algo in Algorithm::NAMES {
        let g = algo.parse::<Algorithm>().unwrap().paper_gains();
        let mut c = g.build().unwrap();
        assert_eq!(c.name(), algo);
        let m = Measurement {
            position: 0.2,
            velocity: 0.0,
            p_cap: 7e6,
            p_rod: 8e6,
            load_force: 0.0,
        };
        assert!(
            c.update(0.002, &m, &Reference::hold(0.21))
                .volts
                .is_finite()
        );
        // Round trip through TOML.
        let back = Gains::from_toml_str(&g.to_toml_string(), "roundtrip").unwrap();
        assert_eq!(back, g, "{}", g.to_toml_string());
    }
    // --algo with a file without `algorithm`.
    let g = Gains::from_toml_str_for(
        Algorithm::Smbc,
        "c = 1\nh = 150\neta = 4\nk1 = 456\nk2 = 158\n",
        "x",
    )
    .unwrap();
    assert_eq!(g.algorithm(), Algorithm::Smbc);
}

fn err(text: &str) -> GainsError {
    let e = Gains::from_toml_str(text, "gains/bad.toml").unwrap_err();
    println!("{e}");
    assert!(e.to_string().starts_with("gains/bad.toml"), "{e}");
    e
}

/// The line a file's error is placed on.
fn line(e: &GainsError) -> Option<usize> {
    match e {
        GainsError::File(c) => c.line,
        other => panic!("not placed in the file: {other:?}"),
    }
}

#[test]
fn missing_gain() {
    let e = err(&SMBC.replace("k2 = 158\n", ""));
    assert_eq!(e.field(), Some("k2"));
    assert_eq!(
        e.to_string(),
        "gains/bad.toml: k2: missing gain (required by `smbc`)"
    );
    let e = err("algorithm = \"pid\"\nkp = 1\nkd = 1\n");
    assert_eq!(e.field(), Some("ki"));
}

#[test]
fn negative_gain() {
    let e = err(&SMBC.replace("k1 = 456", "k1 = -456"));
    assert_eq!(
        e.to_string(),
        "gains/bad.toml:5: k1: must not be negative, got -456"
    );
}

#[test]
fn nan_gain() {
    let e = err(&SMBC.replace("h = 150", "h = nan"));
    assert_eq!(
        e.to_string(),
        "gains/bad.toml:3: h: must be a finite number, got NaN"
    );
    let e = err(&format!("{SMBC}[model]\nmoving_mass = nan\n"));
    assert_eq!((e.field(), line(&e)), (Some("model.moving_mass"), Some(8)));
    let e = err(&format!(
        "algorithm = \"nndo-smbc\"\n{}[observer]\nbandwidth = -1\n",
        &SMBC[19..]
    ));
    assert_eq!((e.field(), line(&e)), (Some("observer.bandwidth"), Some(8)));
}

#[test]
fn unknown_algorithm_and_fields() {
    let e = err("algorithm = \"lqr\"\n");
    assert_eq!(
        e.to_string(),
        "gains/bad.toml:1: algorithm: unknown algorithm `lqr` (valid: pid, smbc, nndo-smbc)"
    );
    let e = "fuzzy".parse::<Algorithm>().unwrap_err();
    assert_eq!(
        e.to_string(),
        "unknown algorithm `fuzzy` (valid: pid, smbc, nndo-smbc)"
    );
    let e = err(&format!("{SMBC}k3 = 1\n"));
    assert_eq!((e.field(), line(&e)), (Some("k3"), Some(7)));
    assert!(e.to_string().contains("unknown field `k3`"), "{e}");
    let e = err(&format!("{SMBC}[model]\nmass = 1\n"));
    assert_eq!((e.field(), line(&e)), (Some("model.mass"), Some(8)), "{e}");
    let e = err(&SMBC.replace("c = 1", "c = \"one\""));
    assert_eq!((e.field(), line(&e)), (Some("c"), Some(2)));
    let e = err("c = 1\n");
    assert_eq!(e.field(), Some("algorithm"));
    assert!(e.to_string().contains("missing"), "{e}");
    let e = Gains::from_toml_str_for(Algorithm::Pid, SMBC, "f").unwrap_err();
    assert_eq!(
        e.to_string(),
        "f:1: algorithm: the file is for `smbc` but `pid` was requested"
    );
    let e = err("algorithm = ");
    assert_eq!(
        (e.field(), line(&e)),
        (None, Some(1)),
        "a syntax error: {e}"
    );
}

#[test]
fn set_gain_by_name() {
    let mut g = Algorithm::NndoSmbc.paper_gains();
    g.set("k1", 300.0).unwrap();
    let Gains::NndoSmbc(p) = &g else { panic!() };
    assert_eq!(p.smbc.k1, 300.0);
    assert_eq!(g.set("kp", 1.0).unwrap_err().field(), Some("kp"));
    assert!(g.set("k2", f64::NAN).is_err());
    assert_eq!(g.get("k1").unwrap(), 300.0);
    assert_eq!(g.get("k2").unwrap(), 158.0);
    assert_eq!(g.get("kp").unwrap_err().field(), Some("kp"));
    let pid = Algorithm::Pid.paper_gains();
    assert_eq!(pid.get("kd").unwrap(), 10.0);
    assert!(pid.get("k1").is_err());
}

#[test]
fn pid_options() {
    let base = "algorithm = \"pid\"\nkp = 3000\nki = 50\nkd = 10\n";
    let g = Gains::from_toml_str(
        &format!("{base}anti_windup = \"back-calculation\"\ntracking_time = 0.2\nderivative_on = \"measurement\"\n"),
        "p",
    )
    .unwrap();
    let Gains::Pid(p) = g else { panic!() };
    assert_eq!(p.tracking_time(), Some(0.2));
    let e = err(&format!("{base}tracking_time = 0.2\n"));
    assert_eq!(e.field(), Some("tracking_time"));
    let e = err(&format!("{base}derivative_on = \"setpoint\"\n"));
    assert_eq!(e.field(), Some("derivative_on"));
    let e = err(&format!(
        "{base}anti_windup = \"back-calculation\"\ntracking_time = -1\n"
    ));
    assert_eq!(e.field(), Some("tracking_time"));
}

#[test]
fn every_shipped_gains_file_loads_and_builds() {
    // fixtures/gains and its subdirectories (alternative tunings for `hil paper --gains-dir`).
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/gains");
    let mut dirs = vec![root];
    let mut seen = 0;
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let g = Gains::from_toml_str(&text, &path.display().to_string())
                    .unwrap_or_else(|e| panic!("{e}"));
                g.build()
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                seen += 1;
            }
        }
    }
    assert!(seen >= 7, "only {seen} gains files found");
}

#[test]
fn every_required_gain_is_refused_when_missing_and_the_tuned_ones_are_tunable() {
    for algo in Algorithm::NAMES.map(|n| n.parse::<Algorithm>().unwrap()) {
        let text = algo.paper_gains().to_toml_string();
        for &gain in algo.required_gains() {
            let without: String = text
                .lines()
                .filter(|l| !l.starts_with(&format!("{gain} = ")))
                .map(|l| format!("{l}\n"))
                .collect();
            assert_ne!(without, text, "{algo}: the written gains have {gain}");
            let e = Gains::from_toml_str(&without, "g.toml").unwrap_err();
            assert_eq!(
                e.to_string(),
                format!("g.toml: {gain}: missing gain (required by `{algo}`)")
            );
        }
        for &name in algo.paper_tuned() {
            assert!(algo.tunable().contains(&name), "{algo}: {name}");
            assert!(algo.required_gains().contains(&name), "{algo}: {name}");
        }
    }
}
