//! [`SensorFaultLayer`]: sensor faults for any plant, as a decorator on its outputs (the
//! physics is not touched, so the layer needs to know nothing of the plant). Noise is one
//! seeded ChaCha8 stream per output port, so that switching noise on one port leaves every
//! other port's sequence as it was.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::plant::{Plant, PortSpec, StepError};

use super::{DropoutMode, FaultClass, FaultError, FaultKind, FaultTargetSpec};

#[derive(Debug, Clone, Default)]
struct PortFaults {
    bias: Option<f64>,
    drift: Option<(f64, f64)>,
    noise: Option<f64>,
    stuck: Option<f64>,
    dropout: Option<DropoutMode>,
}

impl PortFaults {
    fn any(&self) -> bool {
        self.bias.is_some()
            || self.drift.is_some()
            || self.noise.is_some()
            || self.stuck.is_some()
            || self.dropout.is_some()
    }
}

/// Sensor-fault decorator around any plant. See the [module docs](super).
#[derive(Debug)]
pub struct SensorFaultLayer<P> {
    inner: P,
    seed: u64,
    faults: Vec<PortFaults>,
    rngs: Vec<ChaCha8Rng>,
    measured: Vec<f64>,
    last_valid: Vec<f64>,
}

impl<P: Plant> SensorFaultLayer<P> {
    /// Wraps `inner`, seeding the noise with `inner.seed()`.
    pub fn new(inner: P) -> Self {
        let n = inner.ports().outputs().len();
        let measured = inner.outputs().to_vec();
        let seed = inner.seed();
        let mut s = Self {
            inner,
            seed,
            faults: vec![PortFaults::default(); n],
            rngs: Vec::new(),
            last_valid: measured.clone(),
            measured,
        };
        s.make_rngs();
        s
    }

    /// The wrapped plant.
    pub fn inner(&self) -> &P {
        &self.inner
    }

    /// The wrapped plant, mutably (bypassing the layer: outputs refresh at the next step).
    pub fn inner_mut(&mut self) -> &mut P {
        &mut self.inner
    }

    fn make_rngs(&mut self) {
        self.rngs = (0..self.faults.len())
            .map(|i| {
                let mut r = ChaCha8Rng::seed_from_u64(self.seed);
                r.set_stream(i as u64);
                r
            })
            .collect();
    }

    fn apply(&mut self) {
        let t = self.inner.time();
        let truth = self.inner.outputs();
        for (i, &raw) in truth.iter().enumerate() {
            let f = &self.faults[i];
            let mut v = raw;
            if f.any() {
                if let Some(s) = f.stuck {
                    v = s;
                }
                if let Some(b) = f.bias {
                    v += b;
                }
                if let Some((rate, t_on)) = f.drift {
                    v += rate * (t - t_on);
                }
                if let Some(sd) = f.noise {
                    v += sd * self.rngs[i].sample::<f64, _>(StandardNormal);
                }
                match f.dropout {
                    Some(DropoutMode::Nan) => v = f64::NAN,
                    Some(DropoutMode::HoldLast) => v = self.last_valid[i],
                    None => {}
                }
            }
            if f.dropout.is_none() && v.is_finite() {
                self.last_valid[i] = v;
            }
            self.measured[i] = v;
        }
    }

    /// The place of output `target` in the layer's per-output tables.
    fn port(&self, target: &str) -> Option<usize> {
        self.inner.ports().output_port(target).map(|p| p.index())
    }

    fn unknown_target(&self, target: &str) -> FaultError {
        FaultError::UnknownTarget {
            target: target.to_owned(),
            valid: self.fault_targets().into_iter().map(|t| t.name).collect(),
        }
    }
}

impl<P: Plant> Plant for SensorFaultLayer<P> {
    fn type_name(&self) -> &str {
        self.inner.type_name()
    }

    fn ports(&self) -> &PortSpec {
        self.inner.ports()
    }

    fn reset(&mut self) {
        self.inner.reset();
        for f in &mut self.faults {
            *f = PortFaults::default();
        }
        self.make_rngs();
        self.measured.copy_from_slice(self.inner.outputs());
        self.last_valid.copy_from_slice(self.inner.outputs());
    }

    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        self.inner.step(dt, inputs)?;
        self.apply();
        Ok(())
    }

    fn outputs(&self) -> &[f64] {
        &self.measured
    }

    fn true_outputs(&self) -> &[f64] {
        self.inner.true_outputs()
    }

    fn time(&self) -> f64 {
        self.inner.time()
    }

    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        let mut t: Vec<FaultTargetSpec> = self
            .inner
            .ports()
            .outputs()
            .iter()
            .map(|p| FaultTargetSpec {
                name: p.name.clone(),
                classes: FaultClass::SENSOR.to_vec(),
            })
            .collect();
        t.extend(self.inner.fault_targets());
        t
    }

    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        kind.validate()?;
        let class = kind.class();
        if !class.is_sensor() {
            return match self.inner.set_fault(target, kind) {
                Err(FaultError::UnknownTarget { .. }) | Err(FaultError::Unsupported { .. })
                    if self.port(target).is_none() =>
                {
                    Err(self.unknown_target(target))
                }
                Err(FaultError::Unsupported { .. }) | Err(FaultError::UnknownTarget { .. }) => {
                    Err(FaultError::WrongClass {
                        target: target.to_owned(),
                        class,
                        accepted: FaultClass::SENSOR.to_vec(),
                    })
                }
                other => other,
            };
        }
        let Some(i) = self.port(target) else {
            let targets = self.inner.fault_targets();
            return Err(match targets.into_iter().find(|t| t.name == target) {
                Some(t) => FaultError::WrongClass {
                    target: target.to_owned(),
                    class,
                    accepted: t.classes,
                },
                None => self.unknown_target(target),
            });
        };
        let t = self.inner.time();
        let last = self.measured[i];
        let f = &mut self.faults[i];
        match kind {
            FaultKind::Bias { bias } => f.bias = Some(bias),
            FaultKind::Drift { rate } => f.drift = Some((rate, t)),
            FaultKind::Noise { std_dev } => f.noise = Some(std_dev),
            FaultKind::Stuck { value } => {
                f.stuck = Some(value.unwrap_or(if last.is_finite() {
                    last
                } else {
                    self.last_valid[i]
                }))
            }
            FaultKind::Dropout { mode } => f.dropout = Some(mode),
            _ => unreachable!("sensor classes only"),
        }
        Ok(())
    }

    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        if !class.is_sensor() {
            return self.inner.clear_fault(target, class);
        }
        let Some(i) = self.port(target) else {
            return Err(self.unknown_target(target));
        };
        let f = &mut self.faults[i];
        let was = match class {
            FaultClass::Bias => f.bias.take().is_some(),
            FaultClass::Drift => f.drift.take().is_some(),
            FaultClass::Noise => f.noise.take().is_some(),
            FaultClass::Stuck => f.stuck.take().is_some(),
            FaultClass::Dropout => f.dropout.take().is_some(),
            _ => unreachable!("sensor classes only"),
        };
        Ok(was)
    }

    fn clear_all_faults(&mut self) {
        for f in &mut self.faults {
            *f = PortFaults::default();
        }
        self.inner.clear_all_faults();
    }

    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        let mut out = Vec::new();
        for (p, f) in self.inner.ports().outputs().iter().zip(&self.faults) {
            let name = || p.name.clone();
            if let Some(bias) = f.bias {
                out.push((name(), FaultKind::Bias { bias }));
            }
            if let Some((rate, _)) = f.drift {
                out.push((name(), FaultKind::Drift { rate }));
            }
            if let Some(std_dev) = f.noise {
                out.push((name(), FaultKind::Noise { std_dev }));
            }
            if let Some(v) = f.stuck {
                out.push((name(), FaultKind::Stuck { value: Some(v) }));
            }
            if let Some(mode) = f.dropout {
                out.push((name(), FaultKind::Dropout { mode }));
            }
        }
        out.extend(self.inner.active_faults());
        out
    }

    fn reseed(&mut self, seed: u64) {
        self.seed = seed;
        self.make_rngs();
        self.inner.reseed(seed);
    }

    fn seed(&self) -> u64 {
        self.seed
    }
}
