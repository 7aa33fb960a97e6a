//! Load disturbances: a force on a cylinder's rod as a function of time
//! (`[disturbance.<cylinder>]`), made of the shared [`Waveform`]s plus two of its own, a
//! constant and band-limited noise.
//!
//! Why the noise is a multisine drawn once: a fixed function of time, it is the same at a
//! tick's virtual time on every run with the scenario's seed, has an exact spectrum (flat
//! over its band, nothing outside) and needs no state the runner would have to step.

use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer};

use plant_models::config::Validator;

use super::waveform::{Sample, Sine, Step, Waveform, hold};

/// A load force on a cylinder's rod (`[disturbance.<cylinder>]`), N, + pushes the rod
/// in (the plant's `<cyl>.external_force` convention).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Disturbance {
    /// `force` all the time.
    Constant(Constant),
    /// `from` (default 0 N) until `at`, then `to`.
    Step(#[serde(deserialize_with = "step_of_force")] Step),
    /// `offset + amplitude * sin(2 pi freq_hz t + phase)`, N (`offset` default 0).
    Sine(#[serde(deserialize_with = "sine_of_force")] Sine),
    /// Band-limited noise (see [`Random`]).
    Random(Random),
}

/// A disturbance table's `step`: as a reference's, but `from` defaults to 0 N and `at`
/// has no default.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StepOfForce {
    #[serde(default)]
    from: f64,
    to: f64,
    at: f64,
}

fn step_of_force<'de, D: Deserializer<'de>>(d: D) -> Result<Step, D::Error> {
    let StepOfForce { from, to, at } = StepOfForce::deserialize(d)?;
    Ok(Step { from, to, at })
}

/// A disturbance table's `sine`: as a reference's, but `offset` defaults to 0 N.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SineOfForce {
    #[serde(default)]
    offset: f64,
    amplitude: f64,
    freq_hz: f64,
    #[serde(default)]
    phase: f64,
}

fn sine_of_force<'de, D: Deserializer<'de>>(d: D) -> Result<Sine, D::Error> {
    let SineOfForce {
        offset,
        amplitude,
        freq_hz,
        phase,
    } = SineOfForce::deserialize(d)?;
    Ok(Sine {
        offset,
        amplitude,
        freq_hz,
        phase,
    })
}

/// A force that does not change.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constant {
    /// N.
    pub force: f64,
}

impl Waveform for Constant {
    fn sample(&self, _t: f64) -> Sample {
        hold(self.force)
    }

    fn validate(&self, v: &mut Validator) {
        v.finite("force", self.force);
    }
}

/// Band-limited noise: `offset + sum_k a sin(2 pi f_k t + phi_k)`, a random-phase
/// multisine of [`RANDOM_COMPONENTS`] lines, one drawn uniformly in each of as many equal
/// slices of `[low_hz, high_hz]`, with uniform random phases and `a = std * sqrt(2 / N)`:
/// its spectrum is flat over the band (one-sided power density `std^2 / (high_hz -
/// low_hz)`), nothing outside it, and its standard deviation over a long window is `std`.
/// Drawn from the scenario's seed (and the cylinder: each gets its own stream) by
/// [`Disturbance::seeded`], so a run is reproducible and `--seed` changes it. Until
/// seeded it is `offset`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Random {
    /// Mean force, N.
    #[serde(default)]
    pub offset: f64,
    /// Standard deviation, N.
    pub std: f64,
    /// Upper band edge, Hz (below the Nyquist frequency `1 / (2 period)`).
    pub high_hz: f64,
    /// Lower band edge, Hz.
    #[serde(default)]
    pub low_hz: f64,
    /// The drawn lines, `(2 pi f_k, phi_k)`, and the amplitude.
    #[serde(skip)]
    pub lines: Option<Arc<RandomLines>>,
}

/// Lines of a [`Random`] multisine.
pub const RANDOM_COMPONENTS: usize = 64;

/// The drawn lines of a [`Random`].
#[derive(Debug, Clone, PartialEq)]
pub struct RandomLines {
    /// Amplitude of each line, N.
    pub amplitude: f64,
    /// `(angular frequency rad/s, phase rad)` of each line.
    pub lines: Vec<(f64, f64)>,
}

impl Random {
    /// Draws the lines from `seed` on stream `stream`.
    fn draw(&mut self, seed: u64, stream: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Streams apart from the plant's and the bus faults' (which use stream 0).
        rng.set_stream(0x6469_7374_0000_0000 | stream);
        let n = RANDOM_COMPONENTS;
        let slice = (self.high_hz - self.low_hz) / n as f64;
        let drawn = (0..n)
            .map(|k| {
                let f = self.low_hz + (k as f64 + rng.random::<f64>()) * slice;
                let phi = std::f64::consts::TAU * rng.random::<f64>();
                (std::f64::consts::TAU * f, phi)
            })
            .collect();
        self.lines = Some(Arc::new(RandomLines {
            amplitude: self.std * (2.0 / n as f64).sqrt(),
            lines: drawn,
        }));
    }
}

impl Waveform for Random {
    fn sample(&self, t: f64) -> Sample {
        let Some(l) = self.lines.as_ref() else {
            return hold(self.offset);
        };
        let (mut velocity, mut acceleration, mut jerk) = (0.0, 0.0, 0.0);
        for &(w, phi) in &l.lines {
            let (s, c) = (w * t + phi).sin_cos();
            velocity += w * c;
            acceleration -= w * w * s;
            jerk -= w * w * w * c;
        }
        Sample {
            position: self.value(t),
            velocity: l.amplitude * velocity,
            acceleration: l.amplitude * acceleration,
            jerk: l.amplitude * jerk,
        }
    }

    /// Only the sum of sines: what the runner asks for every tick.
    fn value(&self, t: f64) -> f64 {
        self.offset
            + self.lines.as_ref().map_or(0.0, |l| {
                l.amplitude
                    * l.lines
                        .iter()
                        .map(|(w, phi)| (w * t + phi).sin())
                        .sum::<f64>()
            })
    }

    fn validate(&self, v: &mut Validator) {
        v.finite("offset", self.offset);
        v.non_negative("std", self.std);
        v.non_negative("low_hz", self.low_hz);
        v.positive("high_hz", self.high_hz);
        if self.high_hz <= self.low_hz {
            v.fail(
                "high_hz",
                format!(
                    "must be above low_hz = {}, got {}",
                    self.low_hz, self.high_hz
                ),
            );
        }
    }

    fn max_frequency_hz(&self) -> f64 {
        self.high_hz
    }
}

impl Disturbance {
    /// The shape.
    pub fn waveform(&self) -> &dyn Waveform {
        match self {
            Disturbance::Constant(w) => w,
            Disturbance::Step(w) => w,
            Disturbance::Sine(w) => w,
            Disturbance::Random(w) => w,
        }
    }

    /// The force at time `t`, N.
    pub fn force(&self, t: f64) -> f64 {
        self.waveform().value(t)
    }

    /// The disturbance with its random parts drawn from `seed` on stream `stream` (the
    /// runner uses the cylinder's bus index): the lines of a `random` disturbance. The
    /// other kinds are returned as they are.
    pub fn seeded(mut self, seed: u64, stream: u64) -> Disturbance {
        if let Disturbance::Random(r) = &mut self {
            r.draw(seed, stream);
        }
        self
    }

    /// The highest frequency in the disturbance, Hz (checked against the control
    /// period's Nyquist frequency).
    pub fn max_frequency_hz(&self) -> f64 {
        self.waveform().max_frequency_hz()
    }

    /// Checks the parameters.
    pub fn validate(&self, v: &mut Validator) {
        self.waveform().validate(v);
    }
}

#[cfg(test)]
mod tests {
    use super::super::waveform::tests::check_derivatives;
    use super::*;

    fn unseeded() -> Random {
        Random {
            offset: 100.0,
            std: 500.0,
            high_hz: 20.0,
            low_hz: 2.0,
            lines: None,
        }
    }

    fn random(seed: u64, stream: u64) -> Disturbance {
        Disturbance::Random(unseeded()).seeded(seed, stream)
    }

    #[test]
    fn random_disturbance_is_reproducible_band_limited_and_has_its_std() {
        assert_eq!(Disturbance::Random(unseeded()).force(1.0), 100.0);
        let (a, b, c, d) = (random(7, 0), random(7, 0), random(8, 0), random(7, 1));
        let times: Vec<f64> = (0..200_000).map(|k| k as f64 * 0.002).collect();
        let fa: Vec<f64> = times.iter().map(|&t| a.force(t)).collect();
        assert!(
            times
                .iter()
                .zip(&fa)
                .all(|(&t, &f)| b.force(t).to_bits() == f.to_bits())
        );
        assert!(
            times.iter().take(100).any(|&t| c.force(t) != a.force(t)),
            "seed changes it"
        );
        assert!(
            times.iter().take(100).any(|&t| d.force(t) != a.force(t)),
            "stream changes it"
        );
        // Over 400 s (800 periods of the lowest line) mean and std are the set ones.
        let n = fa.len() as f64;
        let mean = fa.iter().sum::<f64>() / n;
        let std = (fa.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 100.0).abs() < 5.0, "mean {mean}");
        assert!((std - 500.0).abs() < 10.0, "std {std}");
        // Every line inside the band, one per slice.
        let Disturbance::Random(Random { lines: Some(l), .. }) = &a else {
            panic!("not seeded")
        };
        assert_eq!(l.lines.len(), RANDOM_COMPONENTS);
        let slice = 18.0 / RANDOM_COMPONENTS as f64;
        for (k, (w, _)) in l.lines.iter().enumerate() {
            let f = w / std::f64::consts::TAU;
            assert!(
                f >= 2.0 + k as f64 * slice && f < 2.0 + (k + 1) as f64 * slice,
                "line {k}: {f} Hz"
            );
        }
        assert_eq!(a.max_frequency_hz(), 20.0);
        let Disturbance::Random(r) = &a else {
            unreachable!()
        };
        check_derivatives(r, &[0.13, 0.41, 0.77]);
    }

    /// The disturbance's tables keep their own defaults: a step's `from` and a sine's
    /// `offset` are 0 N, a step's `at` is required (a reference's defaults to 0).
    #[test]
    fn disturbance_tables_have_their_own_defaults() {
        let d: Disturbance = toml::from_str("kind = \"step\"\nto = 5.0\nat = 1.0\n").unwrap();
        assert_eq!((d.force(0.5), d.force(1.0)), (0.0, 5.0));
        let e = toml::from_str::<Disturbance>("kind = \"step\"\nto = 5.0\n").unwrap_err();
        assert!(e.to_string().contains("missing field `at`"), "{e}");
        let d: Disturbance =
            toml::from_str("kind = \"sine\"\namplitude = 2.0\nfreq_hz = 0.25\n").unwrap();
        assert_eq!(d.force(1.0), 2.0);
        let e = toml::from_str::<Disturbance>(
            "kind = \"sine\"\namplitude = 2.0\nfreq_hz = 1.0\nfrom = 1.0\n",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains(
                "unknown field `from`, expected one of `offset`, `amplitude`, `freq_hz`, `phase`"
            ),
            "{e}"
        );
    }
}
