//! Reference trajectories and load disturbances as functions of time.
//!
//! Why analytic: a controller under test gets the reference *and* its first three
//! derivatives (`<Cyl>_Ref`, `<Cyl>_RefDyn`), as a trajectory generator on the bench
//! supplies them. Differentiating a sampled signal numerically would hand the
//! controller noise and a half-period lag; every shape here has closed-form
//! derivatives, evaluated at the tick's virtual time, so the values are exact and the
//! same on every run.
//!
//! Two shapes are not closed-form: a `csv` reference (a recorded or planned trajectory
//! in a file) is a natural cubic spline through the file's positions, and its
//! derivatives are the spline's (columns the file gives are used instead; see
//! [`CsvTrajectory`]); a `random` load disturbance is a random-phase multisine drawn from
//! the scenario's seed, a fixed function of time once drawn (see [`Random`]). Both are
//! filled in after parsing ([`Reference::load_files`], [`Disturbance::seeded`]): the
//! file's rows and the seed are not in the scenario's TOML value.
//!
//! | file | job |
//! |---|---|
//! | `waveform.rs` | [`Waveform`] and the shapes both kinds of signal use (`step`, `sine`, ...) |
//! | `reference.rs` | [`Reference`]: the `[reference.<cyl>]` kinds, the steps it makes |
//! | `trajectory.rs` | the `csv` kind: the file read, checked and splined |
//! | `disturbance.rs` | [`Disturbance`]: the `[disturbance.<cyl>]` kinds, the seeded noise |

mod disturbance;
mod reference;
mod trajectory;
mod waveform;

pub use disturbance::{Constant, Disturbance, RANDOM_COMPONENTS, Random, RandomLines};
pub use reference::Reference;
pub use trajectory::{CsvError, CsvReference, CsvTrajectory};
pub use waveform::{
    Chirp, MultiStep, Ramp, Sample, Sine, Smooth, Step, StepPoint, Trapezoid, Triangle, Waveform,
};
