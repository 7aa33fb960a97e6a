//! The typed messages of the bench protocol, in SI units.

use std::fmt;

/// One of the excavator's three hydraulic cylinders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Cylinder {
    /// The bucket cylinder: the paper's test bench and the `BucketOnly` profile.
    Bucket,
    /// The arm (stick) cylinder.
    Arm,
    /// The boom cylinder.
    Boom,
}

impl Cylinder {
    /// All three, in DBC order (bucket, arm, boom).
    pub const ALL: [Cylinder; 3] = [Cylinder::Bucket, Cylinder::Arm, Cylinder::Boom];

    /// 0, 1, 2: the index into per-cylinder arrays such as [`ValveCmdMsg::volts`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The prefix of the cylinder's messages and signals in the DBC.
    pub fn name(self) -> &'static str {
        match self {
            Cylinder::Bucket => "Bucket",
            Cylinder::Arm => "Arm",
            Cylinder::Boom => "Boom",
        }
    }
}

impl fmt::Display for Cylinder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Start of a control tick (`Sync`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncMsg {
    /// Tick counter, 0 at the first tick of a run.
    pub tick: u32,
    /// Control period, s (1 µs resolution; 0.002 on the bench).
    pub period: f64,
}

impl SyncMsg {
    /// Virtual time of this tick, s: `tick * period`. The frame carries tick and
    /// period rather than a time because 8 bytes cannot hold the E2E header, a 32-bit
    /// tick and a time that does not wrap; the product is exact and never drifts.
    pub fn time(&self) -> f64 {
        f64::from(self.tick) * self.period
    }
}

/// A cylinder's motion sensors (`<Cyl>_Motion`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionMsg {
    /// Rod position from the retracted end stop, m (1 µm resolution, 0..1.048575).
    pub position: f64,
    /// Rod velocity, m/s, positive extending (0.1 mm/s resolution, ±3).
    pub velocity: f64,
    /// Load force on the rod, N, positive opposing extension (10 N resolution, ±300 kN).
    pub force: f64,
}

/// A cylinder's chamber pressures and measured spool position (`<Cyl>_Pressure`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PressureMsg {
    /// Cap-side (rodless) chamber gauge pressure, Pa (1 kPa = 0.01 bar resolution, 0..40 MPa).
    pub cap: f64,
    /// Rod-side chamber gauge pressure, Pa (same scale).
    pub rod: f64,
    /// Measured spool position normalised to -1..1 (1e-4 resolution).
    pub spool: f64,
}

/// A reference trajectory sample: position and its first three derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceMsg {
    /// m (1 µm resolution, 0..1.048575).
    pub position: f64,
    /// m/s (1 µm/s resolution, ±3).
    pub velocity: f64,
    /// m/s² (1e-5 resolution, ±300).
    pub acceleration: f64,
    /// m/s³ (1e-3 resolution, ±30000).
    pub jerk: f64,
}

impl ReferenceMsg {
    /// Joins the two classical halves.
    pub fn from_parts(a: RefPosVelMsg, b: RefDynMsg) -> ReferenceMsg {
        ReferenceMsg {
            position: a.position,
            velocity: a.velocity,
            acceleration: b.acceleration,
            jerk: b.jerk,
        }
    }
    /// Splits into the two classical halves (`<Cyl>_Ref`, `<Cyl>_RefDyn`).
    pub fn split(&self) -> (RefPosVelMsg, RefDynMsg) {
        (
            RefPosVelMsg {
                position: self.position,
                velocity: self.velocity,
            },
            RefDynMsg {
                acceleration: self.acceleration,
                jerk: self.jerk,
            },
        )
    }
}

/// First half of a classical reference (`<Cyl>_Ref`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefPosVelMsg {
    /// m.
    pub position: f64,
    /// m/s.
    pub velocity: f64,
}

/// Second half of a classical reference (`<Cyl>_RefDyn`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefDynMsg {
    /// m/s².
    pub acceleration: f64,
    /// m/s³.
    pub jerk: f64,
}

/// The valve commands of the three cylinders (`Valve_Cmd`), indexed by
/// [`Cylinder::index`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValveCmdMsg {
    /// Command voltage, V, -10..10 (1 mV resolution), positive extends.
    pub volts: [f64; 3],
    /// Enable; a disabled valve is centred by the plant whatever its voltage.
    pub enable: [bool; 3],
}

/// Plant fault bits (`Plant_Fault_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlantFaults {
    /// A sensor fault is active.
    pub sensor: bool,
    /// A valve fault is active.
    pub valve: bool,
    /// No valid command or heartbeat from the controller within its timeout.
    pub ctrl_timeout: bool,
    /// A frame from the controller failed its CRC.
    pub ctrl_crc: bool,
    /// An alive-counter error on a frame from the controller.
    pub ctrl_alive: bool,
    /// A command arrived out of its DBC range.
    pub cmd_range: bool,
    /// The plant overran its step budget.
    pub overrun: bool,
    /// A cylinder is at an end stop.
    pub end_stop: bool,
}

impl PlantFaults {
    /// Whether any bit is set.
    pub fn any(&self) -> bool {
        self.as_array().iter().any(|&b| b)
    }
    pub(crate) fn as_array(&self) -> [bool; 8] {
        [
            self.sensor,
            self.valve,
            self.ctrl_timeout,
            self.ctrl_crc,
            self.ctrl_alive,
            self.cmd_range,
            self.overrun,
            self.end_stop,
        ]
    }
    pub(crate) fn from_array(a: [bool; 8]) -> PlantFaults {
        PlantFaults {
            sensor: a[0],
            valve: a[1],
            ctrl_timeout: a[2],
            ctrl_crc: a[3],
            ctrl_alive: a[4],
            cmd_range: a[5],
            overrun: a[6],
            end_stop: a[7],
        }
    }
}

macro_rules! value_table_enum {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $value:expr),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        pub enum $name {
            $($(#[$vdoc])* $variant = $value),+
        }

        impl $name {
            /// Every value, in raw order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The value of the raw integer, if it is one.
            pub fn from_raw(raw: i64) -> Option<$name> {
                match raw {
                    $(x if x == $value => Some($name::$variant),)+
                    _ => None,
                }
            }

            /// The raw integer.
            pub fn raw(self) -> i64 {
                self as i64
            }

            /// The name, as in the DBC's `VAL_` table.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => stringify!($variant)),+
                }
            }
        }
    };
}

value_table_enum! {
    /// Plant operating mode (`Plant_Mode`).
    PlantMode {
        /// Starting up, not yet ready.
        #[default]
        Init = 0,
        /// Ready, waiting for the controller.
        Ready = 1,
        /// Running a scenario; commands are applied.
        Running = 2,
        /// Safe state: valves centred and disabled.
        SafeState = 3,
        /// Emergency stop latched.
        EStop = 4,
        /// A fault stopped the run.
        Fault = 5,
        /// Scenario finished.
        Finished = 6,
    }
}

value_table_enum! {
    /// Controller state (`Ctrl_State`).
    CtrlState {
        /// Starting up.
        #[default]
        Init = 0,
        /// Ready, valves not yet driven.
        Ready = 1,
        /// Controlling.
        Active = 2,
        /// The controller detected a fault.
        Fault = 3,
        /// Shutting down.
        Stopping = 4,
    }
}

value_table_enum! {
    /// Who requests an emergency stop (`EStop_Source`).
    EStopSource {
        /// Not said.
        #[default]
        Unknown = 0,
        /// The controller under test.
        Controller = 1,
        /// A human operator.
        Operator = 2,
        /// The harness (supervision, pass criteria).
        Harness = 3,
    }
}

value_table_enum! {
    /// Why an emergency stop is requested (`EStop_Reason`).
    EStopReason {
        /// Not said.
        #[default]
        Unspecified = 0,
        /// An E-stop button.
        Button = 1,
        /// The controller found a fault in itself.
        ControllerFault = 2,
        /// Tracking error beyond its limit.
        TrackingError = 3,
        /// Communication lost.
        CommLoss = 4,
        /// A watchdog expired.
        Watchdog = 5,
    }
}

/// Plant status (`Plant_Status`), every tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlantStatusMsg {
    /// Operating mode.
    pub mode: PlantMode,
    /// Fault bits.
    pub faults: PlantFaults,
    /// Valves centred and disabled, commands ignored.
    pub safe_state: bool,
    /// Emergency stop latched.
    pub estop: bool,
}

/// Controller heartbeat (`Ctrl_Heartbeat`), every 20 ms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HeartbeatMsg {
    /// Controller state.
    pub state: CtrlState,
    /// Heartbeat counter, +1 per heartbeat, wrapping at 65536.
    pub counter: u16,
}

/// Emergency stop request (`EStop_Req`), any node to the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EStopMsg {
    /// Who asks.
    pub source: EStopSource,
    /// Why.
    pub reason: EStopReason,
}
