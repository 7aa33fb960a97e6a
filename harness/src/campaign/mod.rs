//! Campaigns: many runs of one scenario — fault matrices, sweeps, Monte Carlo — in
//! parallel on one machine, or sharded over a batch engine, with one set of results.
//!
//! A campaign file (TOML, schema in `docs/campaign.md`) names a base scenario, fixed
//! assignments onto it (`[set]`, `[criteria]`) and axes (`[[axis]]`): lists of values, grids
//! and Monte Carlo draws over any scenario field or plant parameter by its dotted path,
//! lists of `[[faults]]` entries, of controller command lines and of seeds. The runs are the
//! cartesian product of the list axes, crossed with `draws` joint samples of the draw axes.
//!
//! The flow, each step its own module:
//!
//! 1. [`spec`] reads the file; every error names the file, the line and the field
//!    (`sweep.toml:14: axis[1].draw.max: ...`).
//! 2. [`plan`] expands the runs deterministically from the campaign's seed (each draw axis
//!    has its own random stream, so adding an axis does not change another's draws), gives
//!    each a stable id made of its axis labels, and checks every run *as a scenario*: the
//!    assignments are merged onto the base scenario's TOML before it is loaded
//!    ([`hil_engine::scenario::Scenario::load_with`]), so every scenario check applies, and a
//!    failure is blamed on the campaign line of the axis value that caused it. Nothing
//!    runs unless every run of the campaign is valid.
//! 3. [`exec`] runs them on worker threads calling [`hil_engine::runner::run`] in-process,
//!    each with its own virtual bus and run directory `DIR/runs/<id>/`; a run directory
//!    with a `report.json` that is not `aborted` is complete and skipped on a restart.
//! 4. [`results`] turns the run reports into `campaign.json`, `campaign.csv`, `summary.md`
//!    (pass rate per axis value, a fault x controller matrix, the worst runs, SVG plots),
//!    `junit.xml`, and the campaign verdict; `merge` builds the same files from the
//!    directories of several shards.
//!
//! Why everything deterministic (ids, order, draws, the content of the results): a campaign
//! run whole and the same campaign run as shards on a cluster and merged must give the same
//! `campaign.csv`, byte for byte, so results can be compared and diffed across machines.
//! Wall-clock figures therefore stay in the run reports and `junit.xml`, never in the
//! merged results.

pub mod draw;
pub mod exec;
pub mod plan;
pub mod results;
pub mod spec;

use std::path::PathBuf;

use plant_models::ConfigError;

pub use plan::{Plan, PlannedRun, Shard};
pub use results::{CampaignVerdict, RunResult};
pub use spec::Campaign;

/// Why a campaign cannot be planned, run or merged.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// A field of the campaign file (or of the scenario a run builds): `FILE:LINE: FIELD: MESSAGE`.
    #[error(transparent)]
    Field(#[from] ConfigError),
    /// Other invalid input: a shard out of range, an output directory of another campaign,
    /// shards of different campaigns.
    #[error("{0}")]
    Input(String),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// A chart could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

impl CampaignError {
    /// Whether the user's input is at fault (exit 2) rather than the world (exit 4).
    pub fn is_input(&self) -> bool {
        matches!(self, CampaignError::Field(_) | CampaignError::Input(_))
    }

    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> CampaignError {
        let path = path.into();
        move |source| CampaignError::Io { path, source }
    }
}

/// FNV-1a, 64 bit: a stable hash for run ids, shards, streams and fingerprints. Not
/// `std`'s `DefaultHasher`, whose output may change between Rust releases: a run must land
/// in the same shard on every machine and with every build.
pub fn stable_hash(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stable_hash_is_fnv1a() {
        // Reference values of FNV-1a 64.
        assert_eq!(stable_hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(stable_hash(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
