//! A cylinder's position reference (`[reference.<cylinder>]`): one of the shared
//! [`Waveform`]s or a CSV trajectory, chosen by `kind`; and the steps it makes, which the
//! step metrics are computed for.

use std::path::Path;

use serde::Deserialize;

use plant_models::config::Validator;

use crate::types::StepSpan;

use super::trajectory::{CsvError, CsvReference};
use super::waveform::{
    Chirp, MultiStep, Ramp, Sample, Sine, Smooth, Step, Trapezoid, Triangle, Waveform,
};

/// A cylinder's position reference (`[reference.<cylinder>]`, chosen by `kind`), m.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Reference {
    /// `from` until `at`, then `to` (an ideal step).
    Step(Step),
    /// `from`, then a jump to each `steps[i].to` at `steps[i].at`.
    MultiStep(MultiStep),
    /// `offset + amplitude * sin(2 pi freq_hz t + phase)`.
    Sine(Sine),
    /// `from` until `at`, then rising at `slope`.
    Ramp(Ramp),
    /// A quintic point-to-point move.
    Smooth(Smooth),
    /// A linear frequency sweep.
    Chirp(Chirp),
    /// Straight up and down, repeating.
    Triangle(Triangle),
    /// Rise, hold, fall, once or repeating.
    Trapezoid(Trapezoid),
    /// A trajectory from a CSV file.
    Csv(CsvReference),
}

impl Reference {
    /// The shape.
    pub fn waveform(&self) -> &dyn Waveform {
        match self {
            Reference::Step(w) => w,
            Reference::MultiStep(w) => w,
            Reference::Sine(w) => w,
            Reference::Ramp(w) => w,
            Reference::Smooth(w) => w,
            Reference::Chirp(w) => w,
            Reference::Triangle(w) => w,
            Reference::Trapezoid(w) => w,
            Reference::Csv(w) => w,
        }
    }

    /// The reference at time `t` (s).
    pub fn sample(&self, t: f64) -> Sample {
        self.waveform().sample(t)
    }

    /// Reads the file of a `csv` reference (relative to `dir`, the scenario file's
    /// directory); `field` is the reference's field, `reference.bucket`. Other kinds
    /// have nothing to read.
    pub fn load_files(&mut self, dir: &Path, field: &str) -> Result<(), CsvError> {
        match self {
            Reference::Csv(c) => c.load(dir, &format!("{field}.file")),
            _ => Ok(()),
        }
    }

    /// The step this reference makes, if it is a single step: `(from, to, at)`. Step
    /// metrics (overshoot, settling time) are computed for these.
    pub fn single_step(&self) -> Option<(f64, f64, f64)> {
        match *self {
            Reference::Step(Step { from, to, at }) if from != to => Some((from, to, at)),
            _ => None,
        }
    }

    /// The steps this reference makes, in time order, each held until the next (step
    /// metrics are computed per step): a step's one, a multi-step's every jump that
    /// changes the position; none for the other shapes.
    pub fn steps(&self) -> Vec<StepSpan> {
        match self {
            Reference::Step(Step { from, to, at }) if from != to => vec![StepSpan {
                from: *from,
                to: *to,
                at: *at,
                until: None,
            }],
            Reference::MultiStep(MultiStep { from, steps }) => {
                let mut out: Vec<StepSpan> = Vec::new();
                let mut level = *from;
                for s in steps {
                    if s.to == level {
                        continue;
                    }
                    if let Some(prev) = out.last_mut() {
                        prev.until = Some(s.at);
                    }
                    out.push(StepSpan {
                        from: level,
                        to: s.to,
                        at: s.at,
                        until: None,
                    });
                    level = s.to;
                }
                out
            }
            _ => Vec::new(),
        }
    }

    /// Checks the parameters (finite, positive where they must be).
    pub fn validate(&self, v: &mut Validator) {
        self.waveform().validate(v);
    }
}

#[cfg(test)]
mod tests {
    use super::super::waveform::StepPoint;
    use super::*;

    #[test]
    fn steps_of_step_and_multi_step() {
        let m = Reference::MultiStep(MultiStep {
            from: 0.1,
            steps: vec![
                StepPoint { at: 1.0, to: 0.2 },
                StepPoint { at: 1.5, to: 0.2 },
                StepPoint { at: 2.0, to: 0.15 },
            ],
        });
        let spans = m.steps();
        assert_eq!(spans.len(), 2, "a jump to the same level is no step");
        assert_eq!(
            (spans[0].from, spans[0].to, spans[0].at, spans[0].until),
            (0.1, 0.2, 1.0, Some(2.0))
        );
        assert_eq!(
            (spans[1].from, spans[1].to, spans[1].until),
            (0.2, 0.15, None)
        );
        let step = |from, to| Reference::Step(Step { from, to, at: 0.5 });
        assert_eq!(step(0.0, 0.1).steps().len(), 1);
        assert_eq!(step(0.0, 0.1).single_step(), Some((0.0, 0.1, 0.5)));
        assert!(step(0.1, 0.1).steps().is_empty());
        assert_eq!(step(0.1, 0.1).single_step(), None);
    }

    /// The reference's tables keep their defaults: a step's `at` and a sine's `phase` are
    /// 0; its `from` and `offset` are required.
    #[test]
    fn reference_tables_have_their_own_defaults() {
        let r: Reference = toml::from_str("kind = \"step\"\nfrom = 0.1\nto = 0.2\n").unwrap();
        assert_eq!(r.single_step(), Some((0.1, 0.2, 0.0)));
        let e = toml::from_str::<Reference>("kind = \"step\"\nto = 0.2\n").unwrap_err();
        assert!(e.to_string().contains("missing field `from`"), "{e}");
        let e = toml::from_str::<Reference>("kind = \"sine\"\namplitude = 0.1\nfreq_hz = 1.0\n")
            .unwrap_err();
        assert!(e.to_string().contains("missing field `offset`"), "{e}");
        let e = toml::from_str::<Reference>("kind = \"step\"\nfrom = 0.0\nto = 0.1\nslope = 1\n")
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("unknown field `slope`, expected one of `from`, `to`, `at`"),
            "{e}"
        );
    }
}
