//! A binding file resolved against its DBC: messages and signals found, timing taken
//! from the DBC where the binding is silent, end-to-end profiles checked against the
//! messages' layouts. What is left are port names, which only the side that has the
//! plant can check (`hil_engine` does, with [`super::units`] for the conversions).

use std::collections::BTreeMap;
use std::time::Duration;

use socketcan::{ExtendedId, Id, StandardId};

use super::spec::{
    BindingFile, MessageRef, OnTimeout, PortSpec, RxRole, RxSpec, SendType, SignalPort, TxSpec,
};
use crate::dbc::{AttrValue, Dbc, MessageDef};
use crate::e2e::Protection;

/// Something in a binding that does not fit its DBC: the field (a path into the
/// binding file, `tx[2].signals.Bucket_Pos`) and what is wrong. The loader adds the
/// file and line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    /// Where in the binding file.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

fn err(field: impl Into<String>, message: impl Into<String>) -> FieldError {
    FieldError {
        field: field.into(),
        message: message.into(),
    }
}

/// The ports whose values are named states rather than numbers: their signals are
/// encoded and decoded through a value table.
pub const STATE_PORTS: [&str; 4] = [
    "status.mode",
    "estop.source",
    "estop.reason",
    "controller.state",
];

/// When and how often a sent message goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Its send type.
    pub send: SendType,
    /// Its cycle time (cyclic kinds).
    pub cycle: Option<Duration>,
    /// Delay of its first transmission after the start.
    pub start_delay: Duration,
    /// Shortest gap between two transmissions on change.
    pub min_gap: Duration,
}

/// One signal bound to a port.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundSignal {
    /// The signal's index in its message.
    pub signal: usize,
    /// Its name.
    pub name: String,
    /// The port.
    pub port: String,
    /// `signal = port * scale + offset`; `None`: from the units (see [`super::units`]).
    pub scale: Option<f64>,
    /// See `scale`.
    pub offset: f64,
    /// The plant may lack the port (sent as 0).
    pub optional: bool,
    /// The index of the enable signal that gates it (received only).
    pub enabled_by: Option<usize>,
    /// A state port's values: state name (snake case) -> raw value.
    pub states: Option<Vec<(String, i64)>>,
    /// Where in the binding file.
    pub field: String,
}

impl BoundSignal {
    /// The raw value of the named state (`running`, `e_stop`, `operator`): names compare
    /// case- and underscore-insensitively, so `EStop`, `e_stop` and `estop` are one.
    pub fn state_raw(&self, name: &str) -> Option<i64> {
        let want = loose(name);
        self.states
            .as_ref()?
            .iter()
            .find(|(n, _)| loose(n) == want)
            .map(|(_, v)| *v)
    }

    /// The name (snake case) of a raw state value.
    pub fn state_name(&self, raw: i64) -> Option<&str> {
        self.states
            .as_ref()?
            .iter()
            .find(|(_, v)| *v == raw)
            .map(|(n, _)| n.as_str())
    }
}

fn loose(s: &str) -> String {
    s.chars()
        .filter(|c| *c != '_')
        .map(|c| c.to_ascii_lowercase())
        .collect()
}

/// A message the plant's side sends.
#[derive(Debug, Clone)]
pub struct TxMessage {
    /// Its index in [`Binding::dbc`]'s messages.
    pub message: usize,
    /// Where in the binding file (`tx[3]`).
    pub field: String,
    /// Its bound signals.
    pub signals: Vec<BoundSignal>,
    /// When it goes.
    pub timing: Timing,
    /// Its end-to-end protection.
    pub protection: Protection,
    /// Its counter group (an index into [`Binding::counter_groups`]).
    pub counter_group: Option<usize>,
    /// The profiles it belongs to (`None`: every profile).
    pub profiles: Option<Vec<String>>,
}

/// A message the plant's side receives.
#[derive(Debug, Clone)]
pub struct RxMessage {
    /// Its index in [`Binding::dbc`]'s messages.
    pub message: usize,
    /// Where in the binding file (`rx[0]`).
    pub field: String,
    /// Its bound signals.
    pub signals: Vec<BoundSignal>,
    /// What it means beyond its signals.
    pub role: Option<RxRole>,
    /// Its cycle time (the DBC's), the reference of its period and jitter figures.
    pub cycle: Option<Duration>,
    /// Stale after this long without one (`None`: never).
    pub timeout: Option<Duration>,
    /// What its inputs do when stale.
    pub on_timeout: OnTimeout,
    /// Its end-to-end protection.
    pub protection: Protection,
}

/// The per-tick handshake of a paced controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pacing {
    /// The index in [`Binding::tx`] of the message that starts each tick.
    pub tick: usize,
    /// The index in [`Binding::rx`] of the controller's last message of each tick.
    pub answer: usize,
}

/// A profile: a message set chosen by the cylinders a run controls.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Profile {
    /// Its name.
    pub name: String,
    /// The cylinders whose references it carries.
    pub references: Vec<String>,
}

/// A binding resolved against its DBC.
#[derive(Debug, Clone)]
pub struct Binding {
    /// The DBC.
    pub dbc: Dbc,
    /// Sent messages, in transmission order within a tick.
    pub tx: Vec<TxMessage>,
    /// Received messages.
    pub rx: Vec<RxMessage>,
    /// The paced handshake, if the controller is paced.
    pub pacing: Option<Pacing>,
    /// The profiles, in selection order.
    pub profiles: Vec<Profile>,
    /// The counter groups' names.
    pub counter_groups: Vec<String>,
}

impl Binding {
    /// Resolves `file` against `dbc`; every error found, not only the first.
    pub fn resolve(file: &BindingFile, dbc: Dbc) -> Result<Binding, Vec<FieldError>> {
        let mut errors = Vec::new();
        let mut groups: Vec<String> = Vec::new();
        let mut used: BTreeMap<u32, String> = BTreeMap::new();
        let mut claim = |msg: &MessageDef, field: &str, errors: &mut Vec<FieldError>| {
            if let Some(first) = used.insert(msg.id_word(), field.to_string()) {
                errors.push(err(
                    format!("{field}.message"),
                    format!(
                        "message {} (id {}) is bound twice: {first} binds it too",
                        msg.name(),
                        crate::dbc::format_id(msg.id())
                    ),
                ));
            }
        };
        let profile_attr = file.profiles.as_ref().and_then(|p| p.attribute.clone());
        let mut tx = Vec::new();
        for (i, spec) in file.tx.iter().enumerate() {
            let field = format!("tx[{i}]");
            let Some(index) = find(&dbc, &spec.message, &field, &mut errors) else {
                continue;
            };
            let msg = &dbc.messages()[index];
            claim(msg, &field, &mut errors);
            if let Some(m) = tx_message(
                &dbc,
                file,
                spec,
                index,
                &field,
                &mut groups,
                &profile_attr,
                &mut errors,
            ) {
                tx.push(m);
            }
        }
        let mut rx = Vec::new();
        let mut inputs: BTreeMap<String, String> = BTreeMap::new();
        for (i, spec) in file.rx.iter().enumerate() {
            let field = format!("rx[{i}]");
            let Some(index) = find(&dbc, &spec.message, &field, &mut errors) else {
                continue;
            };
            let msg = &dbc.messages()[index];
            claim(msg, &field, &mut errors);
            if let Some(m) = rx_message(&dbc, file, spec, index, &field, &mut errors) {
                for s in &m.signals {
                    if let Some(first) = inputs.insert(s.port.clone(), s.field.clone()) {
                        errors.push(err(
                            &s.field,
                            format!("port {} is bound twice: {first} drives it too", s.port),
                        ));
                    }
                }
                rx.push(m);
            }
        }
        let pacing = file.pacing.as_ref().and_then(|p| {
            let position = |list: &[usize], r: &MessageRef| {
                dbc_index(&dbc, r).and_then(|i| list.iter().position(|m| *m == i))
            };
            let tx_ids: Vec<usize> = tx.iter().map(|m| m.message).collect();
            let rx_ids: Vec<usize> = rx.iter().map(|m| m.message).collect();
            let tick = position(&tx_ids, &p.tick);
            let answer = position(&rx_ids, &p.answer);
            if tick.is_none() {
                errors.push(err(
                    "pacing.tick",
                    format!("{} is not a [[tx]] message of this binding", p.tick),
                ));
            }
            if answer.is_none() {
                errors.push(err(
                    "pacing.answer",
                    format!("{} is not an [[rx]] message of this binding", p.answer),
                ));
            }
            Some(Pacing {
                tick: tick?,
                answer: answer?,
            })
        });
        let profiles = file
            .profiles
            .as_ref()
            .map(|p| {
                p.select
                    .iter()
                    .map(|s| Profile {
                        name: s.name.clone(),
                        references: s.references.clone(),
                    })
                    .collect()
            })
            .unwrap_or_default();
        if errors.is_empty() {
            Ok(Binding {
                dbc,
                tx,
                rx,
                pacing,
                profiles,
                counter_groups: groups,
            })
        } else {
            Err(errors)
        }
    }

    /// The DBC definition of a sent message.
    pub fn tx_def(&self, m: &TxMessage) -> &MessageDef {
        &self.dbc.messages()[m.message]
    }

    /// The DBC definition of a received message.
    pub fn rx_def(&self, m: &RxMessage) -> &MessageDef {
        &self.dbc.messages()[m.message]
    }

    /// The received message with this id word (SocketCAN id with `CAN_EFF_FLAG`).
    pub fn rx_by_id(&self, id_word: u32) -> Option<usize> {
        self.rx
            .iter()
            .position(|m| self.dbc.messages()[m.message].id_word() == id_word)
    }

    /// The profile for a run controlling `cylinders`: the first whose references
    /// include them all (`None` with no profiles, or none that fits).
    pub fn profile_for(&self, cylinders: &[String]) -> Option<&Profile> {
        self.profiles
            .iter()
            .find(|p| cylinders.iter().all(|c| p.references.contains(c)))
    }
}

fn dbc_index(dbc: &Dbc, r: &MessageRef) -> Option<usize> {
    match r {
        MessageRef::Name(n) => dbc.messages().iter().position(|m| m.name() == n),
        MessageRef::Id(id) => {
            let as_std = u16::try_from(*id)
                .ok()
                .and_then(StandardId::new)
                .map(Id::Standard);
            let as_ext = ExtendedId::new(*id & 0x1FFF_FFFF).map(Id::Extended);
            as_std
                .and_then(|i| dbc.index_of_id(i))
                .or_else(|| as_ext.and_then(|i| dbc.index_of_id(i)))
        }
    }
}

fn find(dbc: &Dbc, r: &MessageRef, field: &str, errors: &mut Vec<FieldError>) -> Option<usize> {
    let i = dbc_index(dbc, r);
    if i.is_none() {
        let names: Vec<&str> = dbc.messages().iter().map(MessageDef::name).collect();
        errors.push(err(
            format!("{field}.message"),
            format!(
                "{} has no message {r}; its messages: {}",
                dbc.source_name(),
                names.join(", ")
            ),
        ));
    }
    i
}

fn ms(v: f64, field: &str, errors: &mut Vec<FieldError>) -> Option<Duration> {
    if v.is_finite() && (0.0..=3.6e6).contains(&v) {
        Some(Duration::from_secs_f64(v / 1e3))
    } else {
        errors.push(err(
            field,
            format!("must be a time in ms from 0 to 3600000, got {v}"),
        ));
        None
    }
}

fn attr_ms(dbc: &Dbc, msg: &MessageDef, name: &str) -> Option<Duration> {
    dbc.message_attribute(msg, name)
        .and_then(|v| v.as_i64())
        .filter(|v| *v > 0)
        .map(|v| Duration::from_millis(v as u64))
}

/// The send type the DBC's `GenMsgSendType` names, as CANoe's interaction layer and
/// cantools read its usual enumerations.
fn dbc_send_type(dbc: &Dbc, msg: &MessageDef) -> Result<Option<SendType>, String> {
    let Some(v) = dbc.message_attribute(msg, "GenMsgSendType") else {
        return Ok(None);
    };
    let name = match v {
        AttrValue::Str(s) => s,
        other => {
            return Err(format!(
                "GenMsgSendType {other:?} is not an enumeration name"
            ));
        }
    };
    let n = name.to_ascii_lowercase().replace(['_', ' '], "");
    Ok(match n.as_str() {
        "cyclic" => Some(SendType::Cyclic),
        "event"
        | "onchange"
        | "onwrite"
        | "spontaneous"
        | "onwritewithrepetition"
        | "onchangewithrepetition" => Some(SendType::OnChange),
        "ifactive" | "cyclicifactive" | "ifactivewithrepetition" => Some(SendType::IfActive),
        "cyclicandonchange" | "cyclicandonwrite" | "cyclicandspontaneous" => {
            Some(SendType::CyclicAndOnChange)
        }
        "nomsgsendtype" | "notused" | "none" => None,
        _ => {
            return Err(format!(
                "GenMsgSendType {name} of message {} is not one this layer knows (Cyclic, OnChange/Event, IfActive/CyclicIfActive, CyclicAndOnChange)",
                msg.name()
            ));
        }
    })
}

#[allow(clippy::too_many_arguments)]
fn tx_message(
    dbc: &Dbc,
    file: &BindingFile,
    spec: &TxSpec,
    index: usize,
    field: &str,
    groups: &mut Vec<String>,
    profile_attr: &Option<String>,
    errors: &mut Vec<FieldError>,
) -> Option<TxMessage> {
    let msg = &dbc.messages()[index];
    let before = errors.len();
    let signals = bind_signals(msg, &spec.signals, field, false, errors);
    let dbc_send = match dbc_send_type(dbc, msg) {
        Ok(s) => s,
        Err(e) => {
            errors.push(err(format!("{field}.message"), e));
            None
        }
    };
    let cycle = match spec.cycle_ms {
        Some(v) => ms(v, &format!("{field}.cycle_ms"), errors).filter(|d| !d.is_zero()),
        None => msg.cycle_time(),
    };
    let send = spec.send.or(dbc_send).unwrap_or(if cycle.is_some() {
        SendType::Cyclic
    } else {
        SendType::OnChange
    });
    if matches!(
        send,
        SendType::Cyclic | SendType::IfActive | SendType::CyclicAndOnChange
    ) && cycle.is_none()
    {
        errors.push(err(
            format!("{field}.cycle_ms"),
            format!(
                "message {} is sent cyclically but has no cycle time: give cycle_ms, or GenMsgCycleTime in the DBC",
                msg.name()
            ),
        ));
    }
    let start_delay = match spec.start_delay_ms {
        Some(v) => ms(v, &format!("{field}.start_delay_ms"), errors),
        None => attr_ms(dbc, msg, "GenMsgStartDelayTime"),
    }
    .unwrap_or_default();
    let min_gap = match spec.min_gap_ms {
        Some(v) => ms(v, &format!("{field}.min_gap_ms"), errors),
        None => attr_ms(dbc, msg, "GenMsgDelayTime"),
    }
    .unwrap_or_default();
    let protection = protection(
        spec.e2e.as_ref().unwrap_or(&file.defaults.e2e),
        msg,
        field,
        errors,
    );
    let counter_group = spec.counter_group.as_ref().map(|g| {
        groups.iter().position(|x| x == g).unwrap_or_else(|| {
            groups.push(g.clone());
            groups.len() - 1
        })
    });
    let profiles = profile_attr.as_ref().and_then(|a| {
        dbc.message_attribute(msg, a)
            .and_then(|v| v.as_str().map(str::to_string))
            .map(|s| s.split_whitespace().map(str::to_string).collect())
    });
    (errors.len() == before).then(|| TxMessage {
        message: index,
        field: field.to_string(),
        signals,
        timing: Timing {
            send,
            cycle,
            start_delay,
            min_gap,
        },
        protection: protection.expect("no error: resolved"),
        counter_group,
        profiles,
    })
}

fn rx_message(
    dbc: &Dbc,
    file: &BindingFile,
    spec: &RxSpec,
    index: usize,
    field: &str,
    errors: &mut Vec<FieldError>,
) -> Option<RxMessage> {
    let msg = &dbc.messages()[index];
    let before = errors.len();
    let signals = bind_signals(msg, &spec.signals, field, true, errors);
    let cycle = msg.cycle_time();
    let timeout = match spec.timeout_ms {
        Some(v) => ms(v, &format!("{field}.timeout_ms"), errors).filter(|d| !d.is_zero()),
        None => cycle.map(|c| c.mul_f64(file.defaults.timeout_cycles.max(1.0))),
    };
    let protection = protection(
        spec.e2e.as_ref().unwrap_or(&file.defaults.e2e),
        msg,
        field,
        errors,
    );
    let _ = dbc;
    (errors.len() == before).then(|| RxMessage {
        message: index,
        field: field.to_string(),
        signals,
        role: spec.role,
        cycle,
        timeout,
        on_timeout: spec.on_timeout.unwrap_or(file.defaults.on_timeout),
        protection: protection.expect("no error: resolved"),
    })
}

fn protection(
    spec: &crate::e2e::ProfileSpec,
    msg: &MessageDef,
    field: &str,
    errors: &mut Vec<FieldError>,
) -> Option<Protection> {
    match Protection::resolve(spec, msg) {
        Ok(p) => Some(p),
        Err(e) => {
            errors.push(err(format!("{field}.e2e"), e.what));
            None
        }
    }
}

/// `ControllerFault` -> `controller_fault` (the report's spelling of state names).
pub fn snake(name: &str) -> String {
    let mut out = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 && !out.ends_with('_') {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else if c == ' ' || c == '-' {
            out.push('_');
        } else {
            out.push(c);
        }
    }
    out
}

fn bind_signals(
    msg: &MessageDef,
    signals: &BTreeMap<String, SignalPort>,
    field: &str,
    received: bool,
    errors: &mut Vec<FieldError>,
) -> Vec<BoundSignal> {
    let mut out = Vec::new();
    for (name, port) in signals {
        let f = format!("{field}.signals.{name}");
        let spec: PortSpec = port.spec();
        let Ok(index) = msg.signal_index(name) else {
            let known: Vec<&str> = msg.signals().iter().map(|s| s.name()).collect();
            errors.push(err(
                &f,
                format!(
                    "message {} has no signal {name}; its signals: {}",
                    msg.name(),
                    known.join(", ")
                ),
            ));
            continue;
        };
        if let Some(s) = spec.scale
            && !(s.is_finite() && s != 0.0)
        {
            errors.push(err(
                format!("{f}.scale"),
                format!("must be finite and non-zero, got {s}"),
            ));
        }
        if let Some(o) = spec.offset
            && !o.is_finite()
        {
            errors.push(err(
                format!("{f}.offset"),
                format!("must be finite, got {o}"),
            ));
        }
        let enabled_by = match &spec.enabled_by {
            Some(e) if !received => {
                errors.push(err(
                    format!("{f}.enabled_by"),
                    format!("only a received signal can be enabled by {e}"),
                ));
                None
            }
            Some(e) => match msg.signal_index(e) {
                Ok(i) => Some(i),
                Err(_) => {
                    errors.push(err(
                        format!("{f}.enabled_by"),
                        format!("message {} has no signal {e}", msg.name()),
                    ));
                    None
                }
            },
            None => None,
        };
        let states = if STATE_PORTS.contains(&spec.port.as_str()) || spec.values.is_some() {
            match &spec.values {
                Some(v) => Some(v.iter().map(|(k, v)| (snake(k), *v)).collect()),
                None => {
                    let table = msg.signals()[index].value_table();
                    if table.is_empty() {
                        errors.push(err(
                            format!("{f}.values"),
                            format!(
                                "port {} takes named states, and signal {name} has no value table: give values = {{ name = raw, ... }}",
                                spec.port
                            ),
                        ));
                        None
                    } else {
                        Some(table.iter().map(|(v, n)| (snake(n), *v)).collect())
                    }
                }
            }
        } else {
            None
        };
        out.push(BoundSignal {
            signal: index,
            name: name.clone(),
            port: spec.port.clone(),
            scale: spec.scale,
            offset: spec.offset.unwrap_or(0.0),
            optional: spec.optional,
            enabled_by,
            states,
            field: f,
        });
    }
    out
}
