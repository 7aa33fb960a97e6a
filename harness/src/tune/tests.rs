use super::spec::values_at;
use super::*;
use controllers::{Pso, PsoConfig};
use hil_engine::report::Evidence;
use hil_engine::scenario::Scenario;

/// The paper's swarm (6 x 100) on one parameter in `1..1e6`, minimising the squared
/// decades from `best`: the best value it reports.
fn swarm_best(scale: Scale, best: f64) -> f64 {
    let p = ParamRange {
        name: "ki".into(),
        lower: 1.0,
        upper: 1e6,
        scale,
    };
    let (lo, hi) = p.search_bounds();
    let pso = Pso::new(PsoConfig {
        lower: vec![lo],
        upper: vec![hi],
        ..PsoConfig::paper(1, 3)
    })
    .unwrap();
    let params = [p];
    let r = pso
        .minimize(|swarm| {
            swarm
                .iter()
                .map(|z| (values_at(&params, z)[0] / best).log10().powi(2))
                .collect()
        })
        .unwrap();
    values_at(&params, &r.best_position)[0]
}

#[test]
fn log_scale_finds_a_minimum_in_the_lowest_decades() {
    // 30 sits in the second of six decades: a log search finds it within 1 %.
    let log = swarm_best(Scale::Log, 30.0);
    assert!((log / 30.0 - 1.0).abs() < 0.01, "{log}");
    // Every coordinate maps back inside the range, and the bounds onto themselves.
    let p = ParamRange {
        name: "ki".into(),
        lower: 1.0,
        upper: 1e6,
        scale: Scale::Log,
    };
    let (lo, hi) = p.search_bounds();
    assert_eq!((p.to_value(lo), p.to_value(hi)), (1.0, 1e6));
    assert_eq!(p.to_value(hi + 1.0), 1e6);
    assert!((p.to_value(p.to_search(1234.5)) - 1234.5).abs() < 1e-9);
    // A linear range leaves the coordinate alone.
    let lin = ParamRange {
        scale: Scale::Linear,
        ..p
    };
    assert_eq!(lin.to_value(lin.to_search(1234.5)), 1234.5);
}

#[test]
fn ranges_parse_and_refuse() {
    assert_eq!(parse_range("1..1000"), Ok((1.0, 1000.0, Scale::Linear)));
    assert_eq!(parse_range(" 0 .. 2.5"), Ok((0.0, 2.5, Scale::Linear)));
    assert_eq!(parse_range("1..1e6:log"), Ok((1.0, 1e6, Scale::Log)));
    assert!(parse_range("0..1e6:log").unwrap_err().contains("above 0"));
    assert!(
        parse_range("1..10:ln")
            .unwrap_err()
            .contains("unknown scale `ln`")
    );
    assert!(
        parse_range("1000..1")
            .unwrap_err()
            .contains("inverted range")
    );
    assert!(parse_range("5..5").unwrap_err().contains("inverted range"));
    assert!(parse_range("-1..1").unwrap_err().contains("negative"));
    assert!(parse_range("1-10").unwrap_err().contains("LO..HI"));
    assert!(parse_range("1..inf").unwrap_err().contains("finite"));
}

#[test]
fn itae_sums_the_named_cylinders_of_the_evidence() {
    // e = 2 mm constant for t in 0..1 s: integral t * 0.002 dt = 0.001 per cylinder.
    let mut rec = hil_engine::metrics::TrackingRecorder::default();
    for i in 0..=100 {
        rec.push(i as f64 * 0.01, 0.1, 0.102, 0.0);
    }
    let evidence = Evidence {
        cylinders: vec![("bucket".into(), rec.clone()), ("arm".into(), rec)],
        latency_us: Default::default(),
    };
    let one = itae_of(&evidence, &["bucket".into()]).unwrap();
    assert!((one - 0.001).abs() < 1e-12, "{one}");
    let both = itae_of(&evidence, &["bucket".into(), "arm".into()]).unwrap();
    assert!((both - 0.002).abs() < 1e-12, "{both}");
    assert_eq!(itae_of(&evidence, &["boom".into()]), None);
}

fn case(itae: f64, tv: f64) -> CaseResult {
    CaseResult {
        scenario: "c".into(),
        itae: Some(itae),
        tv: Some(tv),
        status: EvalStatus::Completed,
        deadline_misses: 0,
    }
}

#[test]
fn objective_normalises_each_case_by_the_start() {
    let w = 0.5;
    let o = Objective::Normalised {
        tv_weight: w,
        start: vec![(0.01, 100.0), (2.0, 4.0)],
    };
    let start = [case(0.01, 100.0), case(2.0, 4.0)];
    assert_eq!(o.fitness(&start), 2.0 * (1.0 + w));
    // Halving one case's ITAE and doubling the other's TV.
    let j = o.fitness(&[case(0.005, 100.0), case(2.0, 8.0)]);
    assert!((j - (0.5 + w + 1.0 + 2.0 * w)).abs() < 1e-12, "{j}");
    // One failed case penalises the whole particle.
    let mut failed = case(1e-9, 1e-9);
    failed.status = EvalStatus::Penalised("crash".into());
    assert_eq!(o.fitness(&[case(0.001, 1.0), failed]), PENALTY);
    // W = 0 ignores TV, even a missing one.
    let o0 = Objective::Normalised {
        tv_weight: 0.0,
        start: vec![(0.01, f64::NAN)],
    };
    let mut no_tv = case(0.02, 0.0);
    no_tv.tv = None;
    assert_eq!(o0.fitness(&[no_tv]), 2.0);
    // The paper's ITAE is the one case's ITAE, unnormalised.
    assert_eq!(Objective::Itae.fitness(&[case(0.0123, 5.0)]), 0.0123);
}

#[test]
fn a_zero_to_normalise_by_is_refused_naming_the_file() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/paper/ramp.toml");
    let s = vec![Scenario::load(&path).unwrap()];
    assert_eq!(
        Objective::from_start(&s, 0.0, &[case(0.0, 0.0)]).unwrap(),
        Objective::Itae
    );
    for (start, w, what) in [
        (case(0.0, 1.0), 1.0, "ITAE"),
        (case(1.0, 0.0), 1.0, "total variation"),
    ] {
        let e = Objective::from_start(&s, w, &[start])
            .unwrap_err()
            .to_string();
        assert!(e.contains("ramp.toml") && e.contains(what), "{e}");
    }
    // Without a TV term, a still valve is no obstacle.
    let two = vec![s[0].clone(), s[0].clone()];
    assert!(Objective::from_start(&two, 0.0, &[case(1.0, 0.0), case(1.0, 0.0)]).is_ok());
}

#[test]
fn generic_template_checks_its_values() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.toml");
    std::fs::write(&p, "kp = 2\nki = -1.0\nkd = nan\nname = \"x\"\n").unwrap();
    let t = GainsTemplate::load(&p, None).unwrap();
    assert_eq!(t.algorithm(), None);
    assert_eq!(t.default_params(), None);
    assert_eq!(t.get("kp").unwrap(), 2.0);
    for (name, needle) in [
        ("ki", "negative"),
        ("kd", "finite"),
        ("name", "number"),
        ("tf", "missing"),
    ] {
        let e = t.get(name).unwrap_err().to_string();
        assert!(e.contains(needle) && e.contains(name), "{e}");
    }
    let t2 = t.with(&["kp".into()], &[7.5]).unwrap();
    assert!(t2.to_toml_string().contains("kp = 7.5"));
    // With --algo the file is a registered algorithm's and checked by it.
    let e = GainsTemplate::load(&p, Some("pid"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("g.toml"), "{e}");
    let e = GainsTemplate::load(&p, Some("lqr"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown algorithm `lqr`"), "{e}");
}
