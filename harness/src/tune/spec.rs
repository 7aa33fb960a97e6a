//! What a tuning is asked to do: the tuned parameters and their search ranges (linear or
//! logarithmic), and the whole [`TuneSpec`].

use std::path::PathBuf;

use hil_engine::scenario::Scenario;
use serde::Serialize;

use super::GainsTemplate;

/// One tuned parameter and its search range.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamRange {
    /// The gain's name (`k1`).
    pub name: String,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// How the swarm moves between the bounds.
    pub scale: Scale,
}

/// The coordinate the swarm flies in for one parameter.
///
/// The paper searches its gains on a linear `1..1000`. A gain whose useful values span
/// decades (an integral gain in 1/s^2 beside proportional ones in 1/s, an adaptation rate)
/// is better searched in its logarithm: on a linear `1..1e6` the first iteration's random
/// particles sit above 1e5 nine times in ten and the swarm never sees the lower decades.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scale {
    /// The value itself (the paper's).
    Linear,
    /// `ln(value)`: each decade of the range gets the same share of the search (`LO > 0`).
    Log,
}

impl ParamRange {
    /// The search-space bounds `(lo, hi)` of this parameter.
    pub fn search_bounds(&self) -> (f64, f64) {
        (self.to_search(self.lower), self.to_search(self.upper))
    }

    /// A value's search-space coordinate.
    pub fn to_search(&self, value: f64) -> f64 {
        match self.scale {
            Scale::Linear => value,
            Scale::Log => value.ln(),
        }
    }

    /// The value at a search-space coordinate; a log coordinate on or past a bound gives
    /// the bound itself (`exp(ln x)` rounds by an ulp, and a swarm on the wall must
    /// evaluate the wall's value).
    pub fn to_value(&self, z: f64) -> f64 {
        match self.scale {
            Scale::Linear => z,
            Scale::Log => {
                let (lo, hi) = self.search_bounds();
                if z <= lo {
                    self.lower
                } else if z >= hi {
                    self.upper
                } else {
                    z.exp()
                }
            }
        }
    }
}

/// The values of a swarm position (search coordinates, one per parameter).
pub(super) fn values_at(params: &[ParamRange], z: &[f64]) -> Vec<f64> {
    params.iter().zip(z).map(|(p, &z)| p.to_value(z)).collect()
}

/// Parses `LO..HI` (e.g. `1..1000`; finite, `0 <= LO < HI`: gains are non-negative) with
/// an optional `:log` (`1..1e6:log`, then `LO > 0`): the bounds and the [`Scale`].
pub fn parse_range(text: &str) -> Result<(f64, f64, Scale), String> {
    let (bounds, scale) = match text.trim().rsplit_once(':') {
        Some((b, "log")) => (b, Scale::Log),
        Some((_, other)) => {
            return Err(format!(
                "`{text}`: unknown scale `{other}` (the only one is `log`: LO..HI:log)"
            ));
        }
        None => (text, Scale::Linear),
    };
    let (lo, hi) = bounds
        .split_once("..")
        .ok_or_else(|| format!("`{text}`: expected LO..HI, e.g. 1..1000"))?;
    let num = |s: &str| {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{text}`: `{s}` is not a finite number"))
    };
    let (lo, hi) = (num(lo)?, num(hi)?);
    if lo >= hi {
        return Err(format!(
            "`{text}`: inverted range: the lower bound {lo} must be below the upper bound {hi}"
        ));
    }
    if lo < 0.0 {
        return Err(format!(
            "`{text}`: the lower bound {lo} is negative; gains must be >= 0"
        ));
    }
    if scale == Scale::Log && lo <= 0.0 {
        return Err(format!(
            "`{text}`: a log range needs a lower bound above 0, got {lo}"
        ));
    }
    Ok((lo, hi, scale))
}

/// Everything a tuning needs.
#[derive(Debug, Clone)]
pub struct TuneSpec {
    /// The scenarios every particle is run on (loaded, overrides applied; at least one;
    /// checked against each other by [`tune`]).
    pub scenarios: Vec<Scenario>,
    /// The start gains.
    pub template: GainsTemplate,
    /// The tuned parameters (checked against the template by [`tune`]).
    pub params: Vec<ParamRange>,
    /// Weight `W` of the valve command's total variation in the fitness: finite, `>= 0`
    /// (0 with one scenario: the paper's ITAE; see the module docs).
    pub tv_weight: f64,
    /// Swarm size (paper: 6).
    pub particles: usize,
    /// Iterations `K_max` (paper: 100).
    pub iterations: usize,
    /// PSO seed.
    pub seed: u64,
    /// Parallel runs.
    pub jobs: usize,
    /// Output directory; evaluations run in `<out>/evals/` (removed unless `keep_runs`),
    /// the start gains' runs in `<out>/start/`.
    pub out_dir: PathBuf,
    /// Keep every evaluation's run directory.
    pub keep_runs: bool,
}
