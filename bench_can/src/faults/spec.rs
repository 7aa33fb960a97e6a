//! Fault specifications: what scenario files write, checked into [`Fault`]s.

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::filter::{CanFilter, FilterSet};
use crate::frame::{CanAnyFrame, EFF_FLAG, EFF_MASK, SFF_MASK};
use crate::log::parse_frame;

/// The kinds of bus fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Frames lost.
    Drop,
    /// Frames held back and released later.
    Delay,
    /// Frames delivered more than once.
    Duplicate,
    /// A frame swapped with the next one.
    Reorder,
    /// Payload bits flipped.
    Corrupt,
    /// The last payload repeated instead of the new one.
    Freeze,
    /// A sender's frames all vanish.
    Silence,
    /// A babbling node floods the bus.
    Flood,
    /// The node is off the bus.
    BusOff,
}

impl FaultKind {
    /// The name used in specs (`drop`, `bus_off`, ...).
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Drop => "drop",
            FaultKind::Delay => "delay",
            FaultKind::Duplicate => "duplicate",
            FaultKind::Reorder => "reorder",
            FaultKind::Corrupt => "corrupt",
            FaultKind::Freeze => "freeze",
            FaultKind::Silence => "silence",
            FaultKind::Flood => "flood",
            FaultKind::BusOff => "bus_off",
        }
    }

    /// The optional fields this kind takes, besides `kind`, `start_s` and `end_s`.
    fn fields(self) -> &'static [&'static str] {
        match self {
            FaultKind::Drop => &["ids", "direction", "probability", "every"],
            FaultKind::Delay => &["ids", "direction", "probability", "delay_s", "jitter_s"],
            FaultKind::Duplicate => &["ids", "direction", "probability", "copies"],
            FaultKind::Reorder => &["ids", "direction", "probability"],
            FaultKind::Corrupt => &["ids", "direction", "probability", "bits"],
            FaultKind::Freeze => &["ids", "direction"],
            FaultKind::Silence => &["ids"],
            FaultKind::Flood => &["frame", "rate_hz"],
            FaultKind::BusOff => &[],
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which frames a fault acts on: those this side sends, those it receives, or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Frames sent through the decorator (the default).
    #[default]
    Send,
    /// Frames received through the decorator.
    Recv,
    /// Both.
    Both,
}

impl Direction {
    /// Whether a fault with this direction acts on frames going `way`.
    pub fn covers(self, way: Direction) -> bool {
        self == Direction::Both || self == way
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Send => "send",
            Direction::Recv => "recv",
            Direction::Both => "both",
        })
    }
}

/// `ids`: one `ID[/MASK]` string or a list of them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum IdsSpec {
    /// One id or id/mask.
    One(String),
    /// Several; a frame matching any of them matches.
    Many(Vec<String>),
}

/// A fault as written in a scenario file, before it is checked.
///
/// In TOML, e.g. `{ kind = "drop", probability = 0.05, ids = "0x180/0x7F0", start_s = 1.0,
/// end_s = 2.0 }`. Which fields each kind takes:
///
/// | kind        | fields (all optional unless marked)                                     |
/// |-------------|-------------------------------------------------------------------------|
/// | `drop`      | `probability`, `every` (n: every n-th matching frame) — at least one    |
/// | `delay`     | `delay_s` (required), `jitter_s` (uniform 0..=jitter added), `probability` |
/// | `duplicate` | `copies` (extra copies, default 1), `probability`                       |
/// | `reorder`   | `probability`                                                           |
/// | `corrupt`   | `bits` (bits flipped per frame, default 1), `probability`               |
/// | `freeze`    | —                                                                       |
/// | `silence`   | — (always the send side)                                                |
/// | `flood`     | `rate_hz` (required), `frame` (`ID#DATA`, default `000#0000000000000000`) |
/// | `bus_off`   | —                                                                       |
///
/// Every kind takes `start_s` (default 0) and `end_s` (default: never ends): the window
/// `[start_s, end_s)` on the bus clock. All but `flood` and `bus_off` take `ids` (default:
/// every frame) and all but those and `silence` take `direction` (`send`, the default,
/// `recv` or `both`). `probability` defaults to 1.
///
/// `ids` is `ID`, `ID/MASK` (or candump's `ID:MASK`), optionally `~` first to invert, in
/// hex with or without `0x`: a frame matches when `frame_id & MASK == ID & MASK`. An id
/// written with more than 3 digits, or above 0x7FF, is extended; standard and extended
/// frames never match each other's specs. The mask defaults to every id bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The kind.
    pub kind: FaultKind,
    /// Window start, seconds on the bus clock (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_s: Option<f64>,
    /// Window end, seconds (default: open-ended).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_s: Option<f64>,
    /// Frames concerned (default: all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ids: Option<IdsSpec>,
    /// Send side, receive side or both (default: send).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<Direction>,
    /// Chance that a matching frame is affected, 0..=1 (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// `drop`: every n-th matching frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every: Option<u64>,
    /// `delay`: how long a frame is held, seconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_s: Option<f64>,
    /// `delay`: up to this much more, uniformly, seconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter_s: Option<f64>,
    /// `duplicate`: extra copies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub copies: Option<u32>,
    /// `corrupt`: bits flipped per frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bits: Option<u32>,
    /// `flood`: the babbling frame, `ID#DATA`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
    /// `flood`: frames per second of bus time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
}

impl FaultSpec {
    /// A spec of this kind with every field left to its default.
    pub fn new(kind: FaultKind) -> Self {
        FaultSpec {
            kind,
            start_s: None,
            end_s: None,
            ids: None,
            direction: None,
            probability: None,
            every: None,
            delay_s: None,
            jitter_s: None,
            copies: None,
            bits: None,
            frame: None,
            rate_hz: None,
        }
    }

    /// The names of the optional fields that are set.
    fn set_fields(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut check = |set: bool, name| {
            if set {
                v.push(name)
            }
        };
        check(self.ids.is_some(), "ids");
        check(self.direction.is_some(), "direction");
        check(self.probability.is_some(), "probability");
        check(self.every.is_some(), "every");
        check(self.delay_s.is_some(), "delay_s");
        check(self.jitter_s.is_some(), "jitter_s");
        check(self.copies.is_some(), "copies");
        check(self.bits.is_some(), "bits");
        check(self.frame.is_some(), "frame");
        check(self.rate_hz.is_some(), "rate_hz");
        v
    }

    /// Checks the spec.
    pub fn validate(&self) -> Result<Fault, FaultSpecError> {
        Fault::try_from(self.clone())
    }
}

/// What is wrong with a fault spec. Each message names the field.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FaultSpecError {
    /// A probability outside 0..=1.
    #[error("probability = {0}: must be between 0 and 1")]
    Probability(f64),
    /// A time that is negative, infinite or NaN.
    #[error("{field} = {value}: must be a finite number of seconds, 0 or more")]
    Time {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// `end_s` not after `start_s`.
    #[error("end_s = {end_s} is not after start_s = {start_s}: the window would be empty")]
    Window {
        /// Window start.
        start_s: f64,
        /// Window end.
        end_s: f64,
    },
    /// A bad `ids` entry.
    #[error("ids = \"{value}\": {what}")]
    Ids {
        /// The entry.
        value: String,
        /// What is wrong with it.
        what: String,
    },
    /// A required field is missing.
    #[error("kind = \"{kind}\" needs {field}")]
    Missing {
        /// The kind.
        kind: FaultKind,
        /// The field(s).
        field: &'static str,
    },
    /// A field the kind does not take.
    #[error("{field} does not apply to kind = \"{kind}\" (it takes: {accepted})")]
    NotApplicable {
        /// The kind.
        kind: FaultKind,
        /// The field.
        field: &'static str,
        /// The fields it does take.
        accepted: String,
    },
    /// Any other out-of-range value.
    #[error("{field}: {what}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        what: String,
    },
}

/// A time window `[start, end)` in nanoseconds of bus time (relative to the decorator's
/// origin, see [`super::FaultyBus::set_origin`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First instant inside.
    pub start_ns: u64,
    /// First instant after (`None`: never closes).
    pub end_ns: Option<u64>,
}

impl Window {
    /// Whether `t` (ns) is inside.
    pub fn contains(&self, t: u64) -> bool {
        t >= self.start_ns && self.end_ns.is_none_or(|e| t < e)
    }
    /// Whether the window has closed at `t`.
    pub fn is_over(&self, t: u64) -> bool {
        self.end_ns.is_some_and(|e| t >= e)
    }
}

/// Which frames a fault concerns (id/mask filters, SocketCAN semantics, error frames
/// never).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IdMatch {
    set: FilterSet,
}

impl IdMatch {
    /// Every data, remote and FD frame.
    pub fn all() -> Self {
        IdMatch {
            set: FilterSet::default(),
        }
    }

    /// Parses one `[~]ID[/MASK]` entry (see [`FaultSpec`]).
    pub fn parse_one(text: &str) -> Result<CanFilter, FaultSpecError> {
        let bad = |what: String| FaultSpecError::Ids {
            value: text.to_string(),
            what,
        };
        let t = text.trim();
        let (inverted, t) = match t.strip_prefix('~') {
            Some(rest) => (true, rest),
            None => (false, t),
        };
        let (id, mask) = match t.split_once(['/', ':']) {
            Some((id, mask)) => (id, Some(mask)),
            None => (t, None),
        };
        let number = |s: &str, what: &str| -> Result<(u32, usize), FaultSpecError> {
            let s = s.trim();
            let digits = s
                .strip_prefix("0x")
                .or_else(|| s.strip_prefix("0X"))
                .unwrap_or(s);
            if digits.is_empty() {
                return Err(bad(format!("missing {what} (hex, e.g. 0x180/0x7F0)")));
            }
            if digits.len() > 8 {
                return Err(bad(format!(
                    "{what} \"{s}\" is over 29 bits (max 0x1FFFFFFF)"
                )));
            }
            let v = u32::from_str_radix(digits, 16)
                .map_err(|_| bad(format!("{what} \"{s}\" is not a hex number")))?;
            Ok((v, digits.len()))
        };
        let (id, width) = number(id, "id")?;
        if id > EFF_MASK {
            return Err(bad(format!("id 0x{id:X} is over 29 bits (max 0x1FFFFFFF)")));
        }
        let extended = width > 3 || id > SFF_MASK;
        let id_bits = if extended { EFF_MASK } else { SFF_MASK };
        let mask = match mask {
            Some(m) => {
                let (m, _) = number(m, "mask")?;
                if m & !id_bits != 0 {
                    let kind = if extended {
                        "an extended id (29 bits)"
                    } else {
                        "a standard id (11 bits)"
                    };
                    return Err(bad(format!("mask 0x{m:X} has bits outside {kind}")));
                }
                m
            }
            None => id_bits,
        };
        let word = if extended { id | EFF_FLAG } else { id };
        // EFF in the mask: standard and extended frames never match each other.
        Ok(if inverted {
            CanFilter::new_inverted(word, mask | EFF_FLAG)
        } else {
            CanFilter::new(word, mask | EFF_FLAG)
        })
    }

    /// Parses the `ids` field.
    pub fn parse(spec: Option<&IdsSpec>) -> Result<Self, FaultSpecError> {
        let entries: Vec<&str> = match spec {
            None => return Ok(IdMatch::all()),
            Some(IdsSpec::One(s)) => vec![s.as_str()],
            Some(IdsSpec::Many(v)) => v.iter().map(String::as_str).collect(),
        };
        if entries.is_empty() {
            return Err(FaultSpecError::Ids {
                value: String::new(),
                what: "empty list".into(),
            });
        }
        let filters = entries
            .into_iter()
            .map(IdMatch::parse_one)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(IdMatch {
            set: FilterSet {
                filters,
                error_mask: 0,
            },
        })
    }

    /// Whether the frame is concerned. Error frames never are.
    pub fn matches(&self, frame: &CanAnyFrame) -> bool {
        !matches!(frame, CanAnyFrame::Error(_)) && self.set.accepts(frame)
    }
}

/// What a fault does, with its checked parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Drop with `probability`, and every `every`-th matching frame.
    Drop {
        /// Chance per frame (0 when only `every` was given).
        probability: f64,
        /// Every n-th matching frame in the window.
        every: Option<u64>,
    },
    /// Hold for `delay_ns` plus up to `jitter_ns`.
    Delay {
        /// Fixed part, ns.
        delay_ns: u64,
        /// Uniform extra, 0..=jitter_ns.
        jitter_ns: u64,
        /// Chance per frame.
        probability: f64,
    },
    /// Deliver `copies` extra copies.
    Duplicate {
        /// Extra copies.
        copies: u32,
        /// Chance per frame.
        probability: f64,
    },
    /// Hold a frame until the next one has passed.
    Reorder {
        /// Chance per frame.
        probability: f64,
    },
    /// Flip `bits` distinct payload bits.
    Corrupt {
        /// Bits per frame.
        bits: u32,
        /// Chance per frame.
        probability: f64,
    },
    /// Repeat the last payload seen before the window.
    Freeze,
    /// Make every matching frame of this side vanish.
    Silence,
    /// Inject `frame` every `interval_ns`.
    Flood {
        /// The babbling frame.
        frame: CanAnyFrame,
        /// Period, ns.
        interval_ns: u64,
    },
    /// Take the node off the bus.
    BusOff,
}

/// A checked fault: kind, window, frames concerned, direction and parameters.
///
/// Deserialises from the same text as [`FaultSpec`], checking it on the way, so a
/// scenario file with a bad fault fails to load with the field named.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(try_from = "FaultSpec")]
pub struct Fault {
    /// The spec it came from.
    pub spec: FaultSpec,
    /// When it acts.
    pub window: Window,
    /// On which frames.
    pub ids: IdMatch,
    /// On which side.
    pub direction: Direction,
    /// What it does.
    pub action: Action,
}

impl Fault {
    /// The kind.
    pub fn kind(&self) -> FaultKind {
        self.spec.kind
    }
}

fn seconds(field: &'static str, value: f64) -> Result<u64, FaultSpecError> {
    if !value.is_finite() || !(0.0..=1.8e10).contains(&value) {
        return Err(FaultSpecError::Time { field, value });
    }
    Ok((value * 1e9).round() as u64)
}

fn probability(p: Option<f64>) -> Result<f64, FaultSpecError> {
    match p {
        None => Ok(1.0),
        Some(p) if (0.0..=1.0).contains(&p) => Ok(p),
        Some(p) => Err(FaultSpecError::Probability(p)),
    }
}

/// A count of at least one (default 1) and at most `max`: duplicate copies, corrupted
/// bits. Zero would make the fault a no-op that still claims to act.
fn count(field: &'static str, value: Option<u32>, max: u32) -> Result<u32, FaultSpecError> {
    let n = value.unwrap_or(1);
    if !(1..=max).contains(&n) {
        return Err(FaultSpecError::Invalid {
            field,
            what: format!("{n}: must be 1 to {max}"),
        });
    }
    Ok(n)
}

impl TryFrom<FaultSpec> for Fault {
    type Error = FaultSpecError;

    fn try_from(spec: FaultSpec) -> Result<Self, Self::Error> {
        let kind = spec.kind;
        let accepted = kind.fields();
        if let Some(field) = spec
            .set_fields()
            .into_iter()
            .find(|f| !accepted.contains(f))
        {
            let accepted = ["start_s", "end_s"]
                .iter()
                .chain(accepted)
                .copied()
                .collect::<Vec<_>>()
                .join(", ");
            return Err(FaultSpecError::NotApplicable {
                kind,
                field,
                accepted,
            });
        }
        let start_ns = seconds("start_s", spec.start_s.unwrap_or(0.0))?;
        let end_ns = spec.end_s.map(|e| seconds("end_s", e)).transpose()?;
        if let Some(end) = end_ns
            && end <= start_ns
        {
            return Err(FaultSpecError::Window {
                start_s: spec.start_s.unwrap_or(0.0),
                end_s: spec.end_s.unwrap_or(0.0),
            });
        }
        let window = Window { start_ns, end_ns };
        let ids = IdMatch::parse(spec.ids.as_ref())?;
        let direction = spec.direction.unwrap_or_default();
        let p = probability(spec.probability)?;
        let action = match kind {
            FaultKind::Drop => {
                if spec.probability.is_none() && spec.every.is_none() {
                    return Err(FaultSpecError::Missing {
                        kind,
                        field: "probability or every",
                    });
                }
                if spec.every == Some(0) {
                    return Err(FaultSpecError::Invalid {
                        field: "every",
                        what: "must be 1 or more (every n-th frame)".into(),
                    });
                }
                Action::Drop {
                    probability: spec.probability.map_or(0.0, |_| p),
                    every: spec.every,
                }
            }
            FaultKind::Delay => {
                let delay = spec.delay_s.ok_or(FaultSpecError::Missing {
                    kind,
                    field: "delay_s",
                })?;
                Action::Delay {
                    delay_ns: seconds("delay_s", delay)?,
                    jitter_ns: seconds("jitter_s", spec.jitter_s.unwrap_or(0.0))?,
                    probability: p,
                }
            }
            FaultKind::Duplicate => Action::Duplicate {
                copies: count("copies", spec.copies, 100)?,
                probability: p,
            },
            FaultKind::Reorder => Action::Reorder { probability: p },
            FaultKind::Corrupt => Action::Corrupt {
                bits: count("bits", spec.bits, 512)?,
                probability: p,
            },
            FaultKind::Freeze => Action::Freeze,
            FaultKind::Silence => Action::Silence,
            FaultKind::Flood => {
                let rate = spec.rate_hz.ok_or(FaultSpecError::Missing {
                    kind,
                    field: "rate_hz",
                })?;
                if !rate.is_finite() || rate <= 0.0 || rate > 1e6 {
                    return Err(FaultSpecError::Invalid {
                        field: "rate_hz",
                        what: format!("{rate}: must be above 0 and at most 1000000 frames/s"),
                    });
                }
                let text = spec.frame.as_deref().unwrap_or("000#0000000000000000");
                let frame = parse_frame(text).map_err(|e| FaultSpecError::Invalid {
                    field: "frame",
                    what: format!("\"{text}\": {e}"),
                })?;
                if matches!(frame, CanAnyFrame::Error(_)) {
                    return Err(FaultSpecError::Invalid {
                        field: "frame",
                        what: format!("\"{text}\" is an error frame"),
                    });
                }
                Action::Flood {
                    frame,
                    interval_ns: ((1e9 / rate).round() as u64).max(1),
                }
            }
            FaultKind::BusOff => Action::BusOff,
        };
        Ok(Fault {
            spec,
            window,
            ids,
            direction: if kind == FaultKind::Silence {
                Direction::Send
            } else {
                direction
            },
            action,
        })
    }
}

/// A seed and the faults to inject, in the order frames pass through them.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    /// Seed of every random choice (default 0).
    #[serde(default)]
    pub seed: u64,
    /// The faults.
    #[serde(default)]
    pub faults: Vec<Fault>,
}

/// A fault of a plan that failed its check.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("fault {index} ({kind}): {error}")]
pub struct PlanError {
    /// Index in the list (from 0).
    pub index: usize,
    /// Its kind.
    pub kind: FaultKind,
    /// What is wrong.
    pub error: FaultSpecError,
}

impl FaultPlan {
    /// Checks every spec.
    pub fn new(seed: u64, specs: impl IntoIterator<Item = FaultSpec>) -> Result<Self, PlanError> {
        let faults = specs
            .into_iter()
            .enumerate()
            .map(|(index, s)| {
                let kind = s.kind;
                Fault::try_from(s).map_err(|error| PlanError { index, kind, error })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FaultPlan { seed, faults })
    }
}
