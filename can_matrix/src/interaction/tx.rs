//! Sending: when each message of a binding is due, and its frame.
//!
//! As a bench's own node does it: each message by its send type and cycle time from the
//! start (after its start delay), not one burst of everything per tick; on-change
//! messages when a bound value changed (no closer than their minimum gap); if-active
//! messages every cycle while a value is non-zero. Time is the caller's (the plant's
//! ticks): a message is due at the first tick at or after its due time, so a cycle the
//! tick period divides goes exactly on time, and the check refuses the others before a
//! run.

use std::time::Duration;

use socketcan::CanAnyFrame;

use crate::binding::{Binding, SendType, TxMessage};
use crate::dbc::{Clamped, DbcError};

#[derive(Debug, Clone, Default)]
struct State {
    next_due: Option<Duration>,
    last_sent: Option<Duration>,
    last_values: Option<Vec<f64>>,
    counter: u64,
}

/// The sending side's state: per message, when it is next due, what it last carried,
/// and its counter; per counter group, the shared counter.
#[derive(Debug, Clone)]
pub struct TxSchedule {
    messages: Vec<State>,
    groups: Vec<(u64, Option<u64>)>,
}

/// One encoded frame and what had to be clamped to encode it.
#[derive(Debug, Clone)]
pub struct TxFrame {
    /// The frame, protected.
    pub frame: CanAnyFrame,
    /// Values outside their signal's range, clamped (never wrapped).
    pub clamped: Vec<Clamped>,
}

impl TxSchedule {
    /// Nothing sent yet: every message due at its start delay.
    pub fn new(binding: &Binding) -> Self {
        TxSchedule {
            messages: vec![State::default(); binding.tx.len()],
            groups: vec![(0, None); binding.counter_groups.len()],
        }
    }

    /// Whether message `m` is due at `now` with these `values` (one per bound signal);
    /// when it is, the schedule counts it as sent.
    pub fn due(&mut self, m: usize, msg: &TxMessage, now: Duration, values: &[f64]) -> bool {
        let t = msg.timing;
        let st = &mut self.messages[m];
        if now < t.start_delay {
            return false;
        }
        let cyclic_due = |st: &mut State| {
            let Some(cycle) = t.cycle.filter(|c| !c.is_zero()) else {
                return false;
            };
            let next = *st.next_due.get_or_insert(t.start_delay);
            if now < next {
                return false;
            }
            // The next due time after `now`, skipping what a late start missed.
            let mut n = next;
            while n <= now {
                n += cycle;
            }
            st.next_due = Some(n);
            true
        };
        let changed = st.last_values.as_deref() != Some(values)
            && st
                .last_sent
                .is_none_or(|last| now.saturating_sub(last) >= t.min_gap);
        let active = values.iter().any(|v| *v != 0.0);
        let due = match t.send {
            SendType::Cyclic => cyclic_due(st),
            SendType::OnChange => changed,
            SendType::IfActive => {
                if active {
                    // Its cycle starts when it becomes active.
                    st.next_due.get_or_insert(now);
                    cyclic_due(st)
                } else {
                    // Inactive: the cycle restarts when it becomes active again.
                    st.next_due = None;
                    false
                }
            }
            SendType::CyclicAndOnChange => cyclic_due(st) | changed,
        };
        if due {
            st.last_sent = Some(now);
            st.last_values = Some(values.to_vec());
        }
        due
    }

    /// The counter value message `m` carries now. A message counts on every
    /// transmission; a counter group counts once per tick (`tick`), every member of the
    /// group sent in that tick carrying the same value.
    pub fn next_counter(&mut self, m: usize, msg: &TxMessage, tick: u64) -> u64 {
        match msg.counter_group {
            Some(g) => {
                let (value, taken) = &mut self.groups[g];
                match taken {
                    Some(t) if *t == tick => *value - 1,
                    _ => {
                        *taken = Some(tick);
                        *value += 1;
                        *value - 1
                    }
                }
            }
            None => {
                let st = &mut self.messages[m];
                st.counter += 1;
                st.counter - 1
            }
        }
    }
}

/// Encodes sent message `msg` of `binding` with `values` (one per bound signal, in the
/// signal's physical unit: the caller has converted) and protects it with `counter`.
/// NaN has no encoding: the caller withholds such a message.
pub fn encode(
    binding: &Binding,
    msg: &TxMessage,
    values: &[f64],
    counter: u64,
) -> Result<TxFrame, DbcError> {
    let def = binding.tx_def(msg);
    let (mut payload, clamped) = if def.is_multiplexed() {
        // The codec sets the multiplexor from the signals given.
        let pairs: Vec<(&str, f64)> = msg
            .signals
            .iter()
            .zip(values)
            .map(|(s, v)| (s.name.as_str(), *v))
            .collect();
        let e = def.encode(&pairs)?;
        (e.payload, e.clamped)
    } else {
        let mut payload = vec![0u8; def.size()];
        let mut clamped = Vec::new();
        for (s, v) in msg.signals.iter().zip(values) {
            if let Some(c) = def.encode_signal(s.signal, *v, &mut payload)? {
                clamped.push(c);
            }
        }
        (payload, clamped)
    };
    msg.protection.protect(&mut payload, counter);
    Ok(TxFrame {
        frame: def.frame(&payload)?,
        clamped,
    })
}
