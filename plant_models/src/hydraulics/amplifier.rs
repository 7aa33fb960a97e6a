//! Proportional amplifier: valve command voltage to solenoid current.
//!
//! The bench's RC28-14 controller drives the valve through a proportional amplifier
//! (paper, Table 1: "gain 30", `i = 30*u`). We read the gain as 30 mA/V, i.e. 0.030 A/V
//! in SI, so that the full command of 10 V gives 300 mA, a typical proportional-solenoid
//! current. The amplifier is fast compared with the 3 Hz spool, so it is static: the
//! current follows the command at once, after the input saturation.
//!
//! | quantity | equation / value | unit | source |
//! |---|---|---|---|
//! | input `u` | valve command, saturated to `[-u_max, u_max]` | V | - |
//! | `u_max` | 10 | V | DBC range of `Valve_*_Cmd`, usual +-10 V valve interface |
//! | gain `k_a` | 0.030 (30 mA/V) | A/V | Table 1 |
//! | output `i` | `k_a * clamp(u, -u_max, u_max)` | A | - |

use serde::{Deserialize, Serialize};

use crate::config::Validator;

/// Amplifier parameters (`[amplifier]` in a parameter file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AmplifierParams {
    /// Current per volt of command, A/V. Table 1: 30 (mA/V).
    pub gain: f64,
    /// Input saturation, V (the command is clamped to `[-input_limit, input_limit]`).
    pub input_limit: f64,
}

impl Default for AmplifierParams {
    fn default() -> Self {
        Self {
            gain: 0.030,
            input_limit: 10.0,
        }
    }
}

impl AmplifierParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.positive("gain", self.gain);
        v.positive("input_limit", self.input_limit);
    }
}

/// The static amplifier.
#[derive(Debug, Clone, PartialEq)]
pub struct Amplifier {
    params: AmplifierParams,
}

impl Amplifier {
    /// An amplifier with validated parameters.
    pub fn new(params: AmplifierParams) -> Self {
        Self { params }
    }

    /// The parameters.
    pub fn params(&self) -> &AmplifierParams {
        &self.params
    }

    /// Solenoid current in A for a command `u` in V (saturated).
    #[inline]
    pub fn current(&self, u: f64) -> f64 {
        let lim = self.params.input_limit;
        self.params.gain * u.clamp(-lim, lim)
    }

    /// The current at full command, A.
    pub fn max_current(&self) -> f64 {
        self.params.gain * self.params.input_limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_and_saturation() {
        let a = Amplifier::new(AmplifierParams::default());
        assert!((a.current(1.0) - 0.030).abs() < 1e-15);
        assert_eq!(a.current(25.0), a.current(10.0));
        assert_eq!(a.current(-25.0), -a.max_current());
    }
}
