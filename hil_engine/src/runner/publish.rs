//! What the plant's side sends: each of the run's messages when the interaction layer
//! says it is due, its signals taken from the plant's outputs, the references, the tick
//! and the plant's status, converted as the binding says, encoded and protected.
//!
//! Why apart from the tick: the tick decides *when* the plant publishes (the tick
//! message first, the rest after what preceded it on the bus was read); this decides
//! *what* a message carries, the one place the run's values meet the matrix.

use std::time::Duration;

use can_matrix::interaction;
use can_matrix::protocol::ReferenceMsg;

use super::tick::send;
use super::{Run, RunBus, RunError};
use crate::scenario::wiring::{Flag, RefPart, Source, SourceKind};

/// The plant's status in a tick, as status signals carry it.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Status {
    /// The watchdog put the plant in its safe state.
    pub(super) safe: bool,
    /// The E-stop is latched.
    pub(super) estopped: bool,
    /// The run is over (the last status frame).
    pub(super) finished: bool,
    /// A sensor fault is on.
    pub(super) sensor_fault: bool,
    /// A valve fault is on.
    pub(super) valve_fault: bool,
    /// A frame from the controller failed its CRC.
    pub(super) ctrl_crc: bool,
}

/// What the run knows in a tick, for the sources to read.
struct Values<'a> {
    outputs: &'a [f64],
    refs: &'a [ReferenceMsg],
    tick: u64,
    period: f64,
    status: Status,
}

impl Values<'_> {
    /// The value of one source, converted into its signal's unit.
    fn of(&self, s: &Source) -> f64 {
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let st = &self.status;
        let v = match s.kind {
            SourceKind::Output(i) => self.outputs[i],
            SourceKind::Reference { cylinder, part } => {
                let r = &self.refs[cylinder];
                match part {
                    RefPart::Position => r.position,
                    RefPart::Velocity => r.velocity,
                    RefPart::Acceleration => r.acceleration,
                    RefPart::Jerk => r.jerk,
                }
            }
            SourceKind::TickCount => self.tick as f64,
            SourceKind::TickPeriod => self.period,
            SourceKind::Mode {
                running,
                safe_state,
                estop,
                finished,
            } => {
                return if st.finished {
                    finished
                } else if st.estopped {
                    estop
                } else if st.safe {
                    safe_state
                } else {
                    running
                };
            }
            SourceKind::Flag(f) => {
                // The last status of a run says it is finished, nothing else.
                if st.finished {
                    return 0.0;
                }
                flag(match f {
                    Flag::SafeState => st.safe || st.estopped,
                    Flag::EStop => st.estopped,
                    Flag::FaultSensor => st.sensor_fault,
                    Flag::FaultValve => st.valve_fault,
                    Flag::FaultCtrlTimeout => st.safe,
                    Flag::FaultCtrlCrc => st.ctrl_crc,
                })
            }
            SourceKind::Zero => 0.0,
        };
        v * s.scale + s.offset
    }
}

impl<B: RunBus> Run<'_, B> {
    /// Sends the run's message at position `pos` (in the wiring's `tx`) of tick `self.k`
    /// at run time `t`, if it is due (`always`: whether due or not, for the last status);
    /// returns how many frames went on the wire now. A message with a NaN value (a
    /// sensor dropout) has no encoding: it is withheld and counted.
    pub(super) fn publish_message(
        &mut self,
        pos: usize,
        t: f64,
        status: Status,
        always: bool,
    ) -> Result<usize, RunError> {
        let wiring = std::sync::Arc::clone(&self.wiring);
        let binding = &wiring.loaded.binding;
        let w = &wiring.tx[pos];
        let msg = &binding.tx[w.message];
        let values = Values {
            outputs: self.prepared.plant.outputs(),
            refs: &self.refs,
            tick: self.k,
            period: self.period,
            status,
        };
        self.tx_values.clear();
        self.tx_values
            .extend(w.sources.iter().map(|s| values.of(s)));
        let now = Duration::from_nanos(self.k * self.period_ns);
        let due = self.tx.due(w.message, msg, now, &self.tx_values);
        if !(due || always) {
            return Ok(0);
        }
        if self.tx_values.iter().any(|v| v.is_nan()) {
            self.counters.sensor_withheld += 1;
            self.counters.event(
                t,
                "sensor_invalid",
                format!(
                    "{} not sent: a reading is NaN (sensor dropout)",
                    binding.tx_def(msg).name()
                ),
            );
            return Ok(0);
        }
        let counter = self.tx.next_counter(w.message, msg, self.k);
        let frame = interaction::encode(binding, msg, &self.tx_values, counter)?;
        send(&mut self.bus, &frame.frame, &mut self.counters)
    }

    /// The plant's status now: the supervision's state and the plant faults on.
    pub(super) fn status(&self, safe: bool, estopped: bool) -> Status {
        let active =
            |sensor| super::plant_faults::any_on(&self.schedule.plant, &self.plant_on, sensor);
        Status {
            safe,
            estopped,
            finished: false,
            sensor_fault: active(true),
            valve_fault: active(false),
            ctrl_crc: self.counters.bad.crc_errors > 0,
        }
    }
}
