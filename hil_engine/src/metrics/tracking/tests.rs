use super::*;

/// A recorder judging one step `from -> to` at `at`.
fn single_step(from: f64, to: f64, at: f64) -> TrackingRecorder {
    TrackingRecorder::with_steps(&[StepSpan {
        from,
        to,
        at,
        until: None,
    }])
}

#[test]
fn itae_of_a_constant_error() {
    // integral_0^2 t * 0.5 dt = 1.
    let t: Vec<f64> = (0..=200).map(|i| i as f64 * 0.01).collect();
    let e = vec![-0.5; t.len()];
    assert!((itae(&t, &e).unwrap() - 1.0).abs() < 1e-12);
    assert_eq!(itae(&t[..3], &e[..2]), None);
    assert_eq!(itae(&[], &[]), Some(0.0));
    assert_eq!(itae(&[0.0, 1.0], &[0.0, f64::NAN]), None);
    assert_eq!(itae(&[1.0, 0.5], &[0.0, 0.0]), None, "time going back");
    let mut rec = TrackingRecorder::default();
    for &ti in &t {
        rec.push(ti, 0.1, 0.6, 0.0);
    }
    assert!((rec.itae().unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn paper_definitions() {
    let mut r = TrackingRecorder::default();
    // errors: +1 mm, -3 mm -> |e| = 1, 3: max 3, mean 2, std 1, rmse sqrt(5)
    r.push(0.0, 0.001, 0.0, 0.0);
    r.push(0.002, 0.0, 0.003, 1.0);
    let m = r.metrics();
    assert!((m.max_abs_error_mm - 3.0).abs() < 1e-9);
    assert!((m.mean_abs_error_mm - 2.0).abs() < 1e-9);
    assert!((m.std_error_mm - 1.0).abs() < 1e-9);
    assert!((m.rmse_mm - 5f64.sqrt()).abs() < 1e-9);
    assert!((m.command_total_variation_v - 1.0).abs() < 1e-12);
    assert_eq!(
        TrackingRecorder::default().metrics(),
        TrackingMetrics::default()
    );
}

#[test]
fn step_overshoot_and_settling() {
    let mut r = single_step(0.0, 0.1, 0.0);
    // 0 -> 0.1 at t = 0; response 0, 0.05, 0.11, 0.101, 0.1, 0.1
    for (k, y) in [0.0, 0.05, 0.11, 0.101, 0.1, 0.1].into_iter().enumerate() {
        r.push(k as f64 * 0.1, 0.1, y, 0.0);
    }
    let s = r.metrics().step.unwrap();
    assert!((s.overshoot_percent - 10.0).abs() < 1e-9);
    // last outside the 2 mm band at t = 0.2 (0.11): settled from 0.3
    assert!((s.settling_time_s.unwrap() - 0.3).abs() < 1e-9);
}

/// A hand-made step response sampled every 0.1 s: 0 -> 100 mm at t = 0.
fn step_recorder(ys: &[f64]) -> TrackingRecorder {
    let mut r = single_step(0.0, 0.1, 0.0);
    for (k, &y) in ys.iter().enumerate() {
        r.push(k as f64 * 0.1, 0.1, y, 0.0);
    }
    r
}

#[test]
fn rise_time_interpolates_the_10_and_90_percent_crossings() {
    // 0, 0.05, 0.1: 10 % (0.01) is crossed at 0.02 s, 90 % (0.09) at 0.18 s.
    let r = step_recorder(&[0.0, 0.05, 0.1, 0.1]);
    let s = r.metrics().step.unwrap();
    assert!((s.rise_time_s.unwrap() - 0.16).abs() < 1e-12, "{s:?}");
    assert_eq!(s.size_mm, 100.0);
    // Never reaching 90 %: no rise time, and never settled.
    let r = step_recorder(&[0.0, 0.05, 0.08, 0.085]);
    let s = r.metrics().step.unwrap();
    assert_eq!((s.rise_time_s, s.settling_time_s), (None, None));
    assert!((s.steady_state_error_mm - 15.0).abs() < 1e-9);
    // Already inside the band at the step's first sample: settled at once.
    let s = step_recorder(&[0.1, 0.1]).metrics().step.unwrap();
    assert_eq!(s.settling_time_s, Some(0.0));
}

#[test]
fn downward_step_overshoot_in_mm_and_percent() {
    // 0.11 -> 0.01 (a 100 mm retraction) undershooting to 0.005: 5 mm, 5 %.
    let mut r = single_step(0.11, 0.01, 0.0);
    for (k, y) in [0.11, 0.06, 0.005, 0.01, 0.01].into_iter().enumerate() {
        r.push(k as f64 * 0.1, 0.01, y, 0.0);
    }
    let s = r.metrics().step.unwrap();
    assert!((s.overshoot_mm - 5.0).abs() < 1e-9 && (s.overshoot_percent - 5.0).abs() < 1e-9);
    assert!((s.settling_time_s.unwrap() - 0.3).abs() < 1e-12);
}

fn two_steps() -> [StepSpan; 2] {
    [
        StepSpan {
            from: 0.0,
            to: 0.1,
            at: 0.0,
            until: Some(0.3),
        },
        StepSpan {
            from: 0.1,
            to: 0.0,
            at: 0.3,
            until: None,
        },
    ]
}

#[test]
fn multi_step_spans_are_judged_separately() {
    // 0 -> 0.1 at 0 s, -> 0 at 0.3 s; samples every 0.1 s.
    let mut r = TrackingRecorder::with_steps(&two_steps());
    let refs = [0.1, 0.1, 0.1, 0.0, 0.0, 0.0];
    let ys = [0.0, 0.12, 0.1, 0.1, 0.0, 0.0];
    for k in 0..6 {
        r.push(k as f64 * 0.1, refs[k], ys[k], 0.0);
    }
    let m = r.metrics();
    assert!(m.step.is_none());
    assert_eq!(m.steps.len(), 2);
    // First span: 20 % overshoot at 0.1 s, settled from 0.2 s.
    assert!((m.steps[0].overshoot_percent - 20.0).abs() < 1e-9);
    assert!((m.steps[0].settling_time_s.unwrap() - 0.2).abs() < 1e-12);
    // Second: no overshoot, settled from 0.4 s, i.e. 0.1 s after its step.
    assert_eq!(m.steps[1].overshoot_percent, 0.0);
    assert!((m.steps[1].settling_time_s.unwrap() - 0.1).abs() < 1e-12);
    assert!((m.worst_step(|s| Some(s.overshoot_percent)).unwrap() - 20.0).abs() < 1e-9);
    assert!((m.worst_step(|s| s.settling_time_s).unwrap() - 0.2).abs() < 1e-12);
}

#[test]
fn a_step_after_the_run_has_no_metrics_and_a_null_step_is_none() {
    let mut r = TrackingRecorder::with_steps(&[
        StepSpan {
            from: 0.0,
            to: 0.0,
            at: 0.0,
            until: None,
        },
        StepSpan {
            from: 0.0,
            to: 0.1,
            at: 5.0,
            until: None,
        },
    ]);
    r.push(0.0, 0.0, 0.0, 0.0);
    assert!(r.metrics().steps.is_empty());
}

#[test]
fn worst_step_is_none_when_any_step_has_none() {
    let m = TrackingMetrics {
        steps: vec![
            StepMetrics {
                settling_time_s: Some(0.5),
                ..StepMetrics::default()
            },
            StepMetrics {
                settling_time_s: None,
                ..StepMetrics::default()
            },
        ],
        ..TrackingMetrics::default()
    };
    assert_eq!(m.worst_step(|s| s.settling_time_s), None);
    assert_eq!(
        TrackingMetrics::default().worst_step(|s| s.settling_time_s),
        None
    );
}

#[test]
fn command_total_variation_and_rate() {
    let mut r = TrackingRecorder::default();
    // u = 0, 2, -1, -1 over 3 s: TV = 2 + 3 + 0 = 5 V, 5/3 V/s.
    for (k, u) in [0.0, 2.0, -1.0, -1.0].into_iter().enumerate() {
        r.push(k as f64, 0.0, 0.0, u);
    }
    let m = r.metrics();
    assert_eq!(m.command_total_variation_v, 5.0);
    assert!((m.command_total_variation_v_per_s - 5.0 / 3.0).abs() < 1e-12);
    let u: Vec<f64> = r
        .series()
        .curve(Channel::Command)
        .iter()
        .map(|p| p.1)
        .collect();
    assert_eq!(u, [0.0, 2.0, -1.0, -1.0]);
    assert!(
        r.series()
            .curve(Channel::PressureCap)
            .iter()
            .all(|p| p.1.is_nan())
    );
}

#[test]
fn push_row_keeps_the_pressures() {
    let mut r = TrackingRecorder::default();
    let row = CylinderRow {
        reference: 0.1,
        position: 0.09,
        pressure_cap: 5e6,
        pressure_rod: 2e6,
        command: 1.5,
        ..CylinderRow::default()
    };
    r.push_row(0.0, &row);
    assert_eq!(r.series().curve(Channel::PressureCap), [(0.0, 5e6)]);
    assert_eq!(r.series().curve(Channel::PressureRod), [(0.0, 2e6)]);
    assert!((r.metrics().max_abs_error_mm - 10.0).abs() < 1e-9);
}

/// The metrics as one pass over every sample computes them (how the recorder computed
/// them when it kept the samples): the reference the running sums must equal.
fn batch(times: &[f64], refs: &[f64], ys: &[f64], us: &[f64]) -> (f64, f64, f64, f64, f64, f64) {
    let e: Vec<f64> = refs.iter().zip(ys).map(|(r, y)| r - y).collect();
    let n = e.len() as f64;
    let max = e.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    let mean = e.iter().map(|e| e.abs()).sum::<f64>() / n;
    let var = e.iter().map(|e| (e.abs() - mean).powi(2)).sum::<f64>() / n;
    let rms = (e.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let tv: f64 = us.windows(2).map(|w| (w[1] - w[0]).abs()).sum();
    let mut itae = 0.0;
    for i in 1..times.len() {
        let (ta, tb) = (times[i - 1] - times[0], times[i] - times[0]);
        itae += 0.5 * (tb - ta) * (ta * e[i - 1].abs() + tb * e[i].abs());
    }
    (max * 1e3, mean * 1e3, var.sqrt() * 1e3, rms * 1e3, tv, itae)
}

#[test]
fn running_sums_are_the_one_pass_figures() {
    // A lightly damped multi-step response with noise-like wiggles, 200 k samples:
    // long enough that the series is thinned.
    let spans = two_steps();
    let (mut times, mut refs, mut ys, mut us) = (vec![], vec![], vec![], vec![]);
    let mut rec = TrackingRecorder::with_steps(&spans);
    for k in 0..200_000u32 {
        let t = f64::from(k) * 2e-6;
        let r = if t < 0.3 { 0.1 } else { 0.0 };
        let y = r
            + 0.02 * (-(t % 0.3) * 20.0).exp() * (t * 300.0).cos()
            + 1e-4 * (f64::from(k) * 0.7).sin();
        let u = (t * 1e3).sin();
        rec.push(t, r, y, u);
        times.push(t);
        refs.push(r);
        ys.push(y);
        us.push(u);
    }
    let m = rec.metrics();
    let (max, mean, std, rms, tv, itae) = batch(&times, &refs, &ys, &us);
    // Bit for bit: the same sums in the same order.
    assert_eq!(m.max_abs_error_mm.to_bits(), max.to_bits());
    assert_eq!(m.mean_abs_error_mm.to_bits(), mean.to_bits());
    assert_eq!(m.rmse_mm.to_bits(), rms.to_bits());
    assert_eq!(m.command_total_variation_v.to_bits(), tv.to_bits());
    assert_eq!(rec.itae().unwrap().to_bits(), itae.to_bits());
    // Welford against two passes: the last bits only.
    assert!(
        ((m.std_error_mm - std) / std).abs() < 1e-12,
        "{} vs {std}",
        m.std_error_mm
    );
    assert_eq!(m.samples, 200_000);
    assert!(!rec.series().is_exact());
    assert_eq!(m.steps.len(), 2);
}

/// Regression: `hil view` of any run whose reference has no step (a sine, a smooth move:
/// `excavator_soil.toml`) failed with "report.json:36: missing field `steps`": the list
/// was left out of the JSON when empty but required when read back.
#[test]
fn metrics_without_steps_read_back_from_their_json() {
    let m = TrackingMetrics {
        samples: 3,
        max_abs_error_mm: 1.5,
        ..TrackingMetrics::default()
    };
    let json = serde_json::to_string(&m).unwrap();
    assert!(!json.contains("steps"), "{json}");
    let back: TrackingMetrics = serde_json::from_str(&json).unwrap();
    assert_eq!(back, m);
}
