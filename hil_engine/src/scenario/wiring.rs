//! Stage 2 of a binding: its signals wired to this run's plant ports and the harness's
//! own signals, with the conversions, and every check that needs the plant, the
//! references or the period.
//!
//! The binding (crate `can_matrix`) knows its DBC and port *names*; only here are the
//! names found on the plant (`bucket.position` -> output 0, in m) and among the
//! harness's signals (`reference.bucket.velocity`, `tick.count`, `status.mode`, ...),
//! the unit conversions computed, and what a run cannot work with refused: a port the
//! plant lacks, a controlled cylinder whose valve no received signal drives, a signal
//! whose range or resolution cannot carry its port, a cycle time the plant's period
//! cannot serve, a free-running controller in lockstep. Each error names the binding
//! file, the line and the field.

use std::sync::Arc;

use can_matrix::binding::{BoundSignal, Loaded, RxMessage, RxRole, TxMessage, units};
use plant_models::{InputPort, OutputPort, Plant};

use super::Mode;

/// Where a sent signal's value comes from (before its conversion).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SourceKind {
    /// A plant output (the sensor view).
    Output(OutputPort),
    /// Part of a controlled cylinder's reference (by index in the run's cylinders).
    Reference {
        /// The cylinder.
        cylinder: usize,
        /// Which derivative.
        part: RefPart,
    },
    /// The tick counter.
    TickCount,
    /// The control period, s.
    TickPeriod,
    /// The plant's mode, as the signal's state values.
    Mode {
        /// Raw value of `running`.
        running: f64,
        /// Raw value of `safe_state`.
        safe_state: f64,
        /// Raw value of `estop`.
        estop: f64,
        /// Raw value of `finished`.
        finished: f64,
    },
    /// A status flag, 0 or 1.
    Flag(Flag),
    /// Nothing to send (an optional port the run does not have): 0.
    Zero,
}

/// A derivative of a reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefPart {
    /// m.
    Position,
    /// m/s.
    Velocity,
    /// m/s^2.
    Acceleration,
    /// m/s^3.
    Jerk,
}

/// A status flag of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flag {
    /// Valves centred (safe state or E-stop).
    SafeState,
    /// E-stop latched.
    EStop,
    /// A sensor fault is on.
    FaultSensor,
    /// A valve fault is on.
    FaultValve,
    /// The watchdog tripped.
    FaultCtrlTimeout,
    /// A frame from the controller failed its CRC.
    FaultCtrlCrc,
}

/// One sent signal: its source and `signal = value * scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Source {
    /// Where the value comes from.
    pub kind: SourceKind,
    /// Scale.
    pub scale: f64,
    /// Offset.
    pub offset: f64,
}

/// Where a received signal's value goes (after its conversion).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SinkKind {
    /// A plant input.
    Input(InputPort),
    /// Who asked for an E-stop (a state name).
    EstopSource,
    /// Why (a state name).
    EstopReason,
    /// The controller's state (a state name; recorded, not acted on).
    ControllerState,
    /// Nowhere (an optional port the plant lacks).
    Ignore,
}

/// One received signal: its sink and `port = (signal - offset) / scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sink {
    /// Where the value goes.
    pub kind: SinkKind,
    /// Scale.
    pub scale: f64,
    /// Offset.
    pub offset: f64,
}

/// A sent message of this run.
#[derive(Debug, Clone)]
pub struct TxWire {
    /// Its index in the binding's `tx`.
    pub message: usize,
    /// One source per bound signal.
    pub sources: Vec<Source>,
}

/// A received message of this run.
#[derive(Debug, Clone)]
pub struct RxWire {
    /// One sink per bound signal.
    pub sinks: Vec<Sink>,
}

/// The run's bus: the binding and how its signals are wired.
#[derive(Debug, Clone)]
pub struct BusWiring {
    /// The binding, loaded.
    pub loaded: Arc<Loaded>,
    /// The profile the run uses (the cylinders it controls chose it).
    pub profile: Option<String>,
    /// The messages the run sends, in transmission order.
    pub tx: Vec<TxWire>,
    /// Per message of the binding's `rx`, its sinks.
    pub rx: Vec<RxWire>,
    /// The paced handshake: the position in `tx` of the tick message, the index in the
    /// binding's `rx` of the answer.
    pub pacing: Option<(usize, usize)>,
    /// The binding's `rx` index of the heartbeat, if any.
    pub heartbeat: Option<usize>,
    /// The plant inputs the controller drives (zero when the plant is halted).
    pub commanded: Vec<InputPort>,
}

/// What does not fit: a field of the binding file and what is wrong.
pub struct WiringError {
    /// The field (`tx[3].signals.Bucket_Pos`, or a top-level name).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

fn werr(field: impl Into<String>, message: impl Into<String>) -> WiringError {
    WiringError {
        field: field.into(),
        message: message.into(),
    }
}

/// The run's facts the wiring checks against.
pub struct RunFacts<'a> {
    /// The plant.
    pub plant: &'a dyn Plant,
    /// Its registry name, for messages.
    pub plant_name: &'a str,
    /// The controlled cylinders, in the run's order.
    pub cylinders: &'a [String],
    /// The control period, s.
    pub period: f64,
    /// Lockstep or real time.
    pub mode: Mode,
}

/// The harness's own ports a sent signal can carry, with their units (SI symbols).
fn harness_source(port: &str, facts: &RunFacts<'_>) -> Option<(SourceKind, &'static str)> {
    Some(match port {
        "tick.count" => (SourceKind::TickCount, ""),
        "tick.period" => (SourceKind::TickPeriod, "s"),
        "status.safe_state" => (SourceKind::Flag(Flag::SafeState), ""),
        "status.estop" => (SourceKind::Flag(Flag::EStop), ""),
        "status.fault.sensor" => (SourceKind::Flag(Flag::FaultSensor), ""),
        "status.fault.valve" => (SourceKind::Flag(Flag::FaultValve), ""),
        "status.fault.ctrl_timeout" => (SourceKind::Flag(Flag::FaultCtrlTimeout), ""),
        "status.fault.ctrl_crc" => (SourceKind::Flag(Flag::FaultCtrlCrc), ""),
        _ => {
            let rest = port.strip_prefix("reference.")?;
            let (cyl, part) = rest.rsplit_once('.')?;
            let (part, unit) = match part {
                "position" => (RefPart::Position, "m"),
                "velocity" => (RefPart::Velocity, "m/s"),
                "acceleration" => (RefPart::Acceleration, "m/s^2"),
                "jerk" => (RefPart::Jerk, "m/s^3"),
                _ => return None,
            };
            // A cylinder the run does not control has no reference: 0.
            let kind = match facts.cylinders.iter().position(|c| c == cyl) {
                Some(cylinder) => SourceKind::Reference { cylinder, part },
                None => SourceKind::Zero,
            };
            (kind, unit)
        }
    })
}

/// The factor from a port's unit to its signal's, or an error saying to give `scale`.
fn scale_of(
    s: &BoundSignal,
    port_unit: &str,
    signal_unit: &str,
) -> Result<(f64, f64), WiringError> {
    match s.scale {
        Some(k) => Ok((k, s.offset)),
        None => units::factor(port_unit, signal_unit)
            .map(|k| (k, s.offset))
            .ok_or_else(|| {
                werr(
                    &s.field,
                    format!(
                        "port {} is in {} and signal {} in {signal_unit:?}: give scale (signal = port * scale + offset)",
                        s.port,
                        if port_unit.is_empty() { "1" } else { port_unit },
                        s.name
                    ),
                )
            }),
    }
}

/// Checks that a signal can carry its port: the port's range inside the signal's, and
/// enough resolution over it.
fn check_carry(
    s: &BoundSignal,
    sig: &can_matrix::dbc::SignalDef,
    range: Option<(f64, f64)>,
    (scale, offset): (f64, f64),
    unit: &str,
    sent: bool,
) -> Result<(), WiringError> {
    let Some((lo, hi)) = range.filter(|(lo, hi)| lo.is_finite() && hi.is_finite() && hi > lo)
    else {
        return Ok(());
    };
    let (a, b) = (lo * scale + offset, hi * scale + offset);
    let (slo, shi) = (a.min(b), a.max(b));
    let (plo, phi) = sig.physical_limits();
    let tol = sig.resolution() * 0.5;
    if sent && (slo < plo - tol || shi > phi + tol) {
        return Err(werr(
            &s.field,
            format!(
                "signal {} carries [{plo}, {phi}] {}, but port {} ranges over [{lo}, {hi}] {unit} = [{slo}, {shi}] in the signal's unit: it would be clamped",
                s.name,
                sig.unit(),
                s.port
            ),
        ));
    }
    let step = sig.resolution() / scale.abs();
    let steps = (hi - lo) / step;
    if steps < MIN_STEPS {
        return Err(werr(
            &s.field,
            format!(
                "signal {} has a resolution of {step} {unit} in port {}'s unit: {steps:.0} steps over its range [{lo}, {hi}] {unit}, at least {MIN_STEPS} needed",
                s.name, s.port
            ),
        ));
    }
    Ok(())
}

/// Fewest distinct values a signal must give over its port's range.
const MIN_STEPS: f64 = 100.0;

/// Wires `loaded` for a run: every error, not only the first.
pub fn wire(loaded: Arc<Loaded>, facts: &RunFacts<'_>) -> Result<BusWiring, Vec<WiringError>> {
    let b = &loaded.binding;
    let ports = facts.plant.ports();
    let mut errors = Vec::new();
    let profile = if b.profiles.is_empty() {
        None
    } else {
        match b.profile_for(facts.cylinders) {
            Some(p) => Some(p.name.clone()),
            None => {
                errors.push(werr(
                    "profiles",
                    format!(
                        "no profile carries the references of {}; profiles: {}",
                        facts.cylinders.join(", "),
                        b.profiles
                            .iter()
                            .map(|p| format!("{} ({})", p.name, p.references.join(", ")))
                            .collect::<Vec<_>>()
                            .join("; ")
                    ),
                ));
                None
            }
        }
    };
    let in_profile = |m: &TxMessage| match (&profile, &m.profiles) {
        (Some(p), Some(list)) => list.contains(p),
        _ => true,
    };
    let period_ns = (facts.period * 1e9).round() as u128;
    let mut tx = Vec::new();
    let mut pacing_tick = None;
    for (i, m) in b.tx.iter().enumerate() {
        if !in_profile(m) {
            continue;
        }
        let def = b.tx_def(m);
        for (what, d) in [
            ("cycle_ms", m.timing.cycle),
            ("start_delay_ms", Some(m.timing.start_delay)),
        ] {
            if let Some(d) = d
                && period_ns > 0
                && d.as_nanos() % period_ns != 0
            {
                errors.push(werr(
                    format!("{}.{what}", m.field),
                    format!(
                        "message {}: {} ms is not a multiple of the plant's period {} ms: the plant sends at its ticks, so it would go every {} ms instead",
                        def.name(),
                        d.as_secs_f64() * 1e3,
                        facts.period * 1e3,
                        (d.as_nanos() / period_ns + 1) as f64 * facts.period * 1e3
                    ),
                ));
            }
        }
        let mut sources = Vec::new();
        for s in &m.signals {
            let sig = &def.signals()[s.signal];
            let (kind, unit, range) = if let Some(o) = ports.output_port(&s.port) {
                let p = &ports[o];
                (SourceKind::Output(o), p.unit.symbol(), p.range)
            } else if s.port == "status.mode" {
                let raw = |name: &str| {
                    s.state_raw(name).map(|v| v as f64).ok_or_else(|| {
                        werr(
                            &s.field,
                            format!(
                                "port status.mode: the values of signal {} have no state `{name}`",
                                s.name
                            ),
                        )
                    })
                };
                match (
                    raw("running"),
                    raw("safe_state"),
                    raw("estop"),
                    raw("finished"),
                ) {
                    (Ok(running), Ok(safe_state), Ok(estop), Ok(finished)) => {
                        sources.push(Source {
                            kind: SourceKind::Mode {
                                running,
                                safe_state,
                                estop,
                                finished,
                            },
                            scale: 1.0,
                            offset: 0.0,
                        });
                    }
                    (a, b2, c, d) => {
                        errors.extend([a, b2, c, d].into_iter().filter_map(Result::err))
                    }
                }
                continue;
            } else if let Some((kind, unit)) = harness_source(&s.port, facts) {
                (kind, unit, None)
            } else if s.optional {
                (SourceKind::Zero, "", None)
            } else {
                errors.push(werr(
                    &s.field,
                    format!(
                        "plant `{}` has no output {} (nor is it a harness signal: tick.count, tick.period, reference.<cylinder>.<position|velocity|acceleration|jerk>, status.*); mark it optional = true if the plant may lack it",
                        facts.plant_name,
                        s.port
                    ),
                ));
                continue;
            };
            match scale_of(s, unit, sig.unit()) {
                Ok((scale, offset)) => {
                    if let Err(e) = check_carry(s, sig, range, (scale, offset), unit, true) {
                        errors.push(e);
                    }
                    sources.push(Source {
                        kind,
                        scale,
                        offset,
                    });
                }
                Err(e) => errors.push(e),
            }
        }
        if b.pacing.is_some_and(|p| p.tick == i) {
            pacing_tick = Some(tx.len());
            if m.timing.cycle.map(|c| c.as_nanos()) != Some(period_ns) {
                errors.push(werr(
                    "pacing.tick",
                    format!(
                        "the tick message {} must go every period ({} ms), its cycle is {:?}",
                        def.name(),
                        facts.period * 1e3,
                        m.timing.cycle
                    ),
                ));
            }
        }
        tx.push(TxWire {
            message: i,
            sources,
        });
    }
    let mut rx = Vec::new();
    let mut commanded = Vec::new();
    let mut heartbeat = None;
    for (i, m) in b.rx.iter().enumerate() {
        if m.role == Some(RxRole::Heartbeat) {
            heartbeat = Some(i);
        }
        rx.push(RxWire {
            sinks: rx_sinks(b.rx_def(m), m, facts, &mut commanded, &mut errors),
        });
    }
    // Every controlled cylinder's valve must be driven by something the controller sends.
    for c in facts.cylinders {
        let port = format!("{c}.valve_command");
        if let Some(i) = ports.input_port(&port)
            && !commanded.contains(&i)
        {
            errors.push(werr(
                "rx",
                format!("no received signal drives {port}: the run controls cylinder {c}, so a [[rx]] signal must be bound to it"),
            ));
        }
    }
    let pacing = match (b.pacing, facts.mode) {
        (Some(p), _) => pacing_tick.map(|t| (t, p.answer)),
        (None, Mode::Lockstep) => {
            errors.push(werr(
                "pacing",
                "the binding has no [pacing]: its controller runs on its own timer, which lockstep cannot pace; use mode = \"realtime\" (or give [pacing] tick and answer if the controller answers a tick message)",
            ));
            None
        }
        (None, Mode::Realtime) => None,
    };
    if b.pacing.is_some() && pacing.is_none() && errors.is_empty() {
        errors.push(werr(
            "pacing.tick",
            "the tick message is not in the run's profile",
        ));
    }
    if errors.is_empty() {
        Ok(BusWiring {
            loaded,
            profile,
            tx,
            rx,
            pacing,
            heartbeat,
            commanded,
        })
    } else {
        Err(errors)
    }
}

fn rx_sinks(
    def: &can_matrix::dbc::MessageDef,
    m: &RxMessage,
    facts: &RunFacts<'_>,
    commanded: &mut Vec<InputPort>,
    errors: &mut Vec<WiringError>,
) -> Vec<Sink> {
    let ports = facts.plant.ports();
    let mut sinks = Vec::new();
    for s in &m.signals {
        let sig = &def.signals()[s.signal];
        let state = |kind| Sink {
            kind,
            scale: 1.0,
            offset: 0.0,
        };
        let sink = match s.port.as_str() {
            "estop.source" => state(SinkKind::EstopSource),
            "estop.reason" => state(SinkKind::EstopReason),
            "controller.state" => state(SinkKind::ControllerState),
            port => match ports.input_port(port) {
                Some(i) => {
                    let p = &ports[i];
                    match scale_of(s, p.unit.symbol(), sig.unit()) {
                        Ok(k) => {
                            if let Err(e) = check_carry(s, sig, p.range, k, p.unit.symbol(), false)
                            {
                                errors.push(e);
                            }
                            commanded.push(i);
                            Sink {
                                kind: SinkKind::Input(i),
                                scale: k.0,
                                offset: k.1,
                            }
                        }
                        Err(e) => {
                            errors.push(e);
                            continue;
                        }
                    }
                }
                None if s.optional => state(SinkKind::Ignore),
                None => {
                    errors.push(werr(
                        &s.field,
                        format!(
                            "plant `{}` has no input {port} (nor is it a harness signal: estop.source, estop.reason, controller.state); mark it optional = true if the plant may lack it",
                            facts.plant_name
                        ),
                    ));
                    continue;
                }
            },
        };
        sinks.push(sink);
    }
    sinks
}
