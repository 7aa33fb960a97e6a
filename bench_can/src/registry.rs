//! Opening a bus by name: `BACKEND:CHANNEL`.
//!
//! As with python-can's `interface` + `channel`, one string chooses the backend, so a
//! scenario moves from the virtual bus to a real interface by changing one line. The
//! backends live in one table; an unknown name is an error that lists the table.

use crate::bus::CanBus;
use crate::error::OpenError;
use crate::{socketcan_bus, virtual_bus};

/// A parsed bus string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// `socketcan:IFACE`: a Linux SocketCAN interface (vcan0, can0, ...).
    SocketCan {
        /// Interface name.
        iface: String,
    },
    /// `virtual:NAME`: the user-space virtual bus served under NAME.
    Virtual {
        /// Bus name.
        name: String,
    },
}

/// One registered backend.
pub struct Backend {
    /// The name before the colon.
    pub name: &'static str,
    /// What it is, for `--help` and error messages.
    pub description: &'static str,
    /// Example channel.
    pub example: &'static str,
}

const BACKENDS: &[Backend] = &[
    Backend {
        name: "socketcan",
        description: "Linux SocketCAN interface (vcan, can0, ...)",
        example: "socketcan:vcan0",
    },
    Backend {
        name: "virtual",
        description: "user-space virtual bus between processes (no kernel CAN needed)",
        example: "virtual:bench",
    },
];

/// The registered backends.
pub fn backends() -> &'static [Backend] {
    BACKENDS
}

fn valid_names() -> String {
    BACKENDS
        .iter()
        .map(|b| b.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Checks an interface or bus name: non-empty, printable, no path separators.
fn check_channel(spec: &str, what: &str, channel: &str, max: usize) -> Result<(), OpenError> {
    let bad = |why: String| OpenError::BadChannel {
        spec: spec.to_string(),
        what: why,
    };
    if channel.is_empty() {
        return Err(bad(format!(
            "missing {what} after the colon (e.g. {})",
            example_for(spec)
        )));
    }
    if channel.len() > max {
        return Err(bad(format!(
            "{what} '{channel}' is longer than {max} characters"
        )));
    }
    if let Some(c) = channel
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || "_-.".contains(*c)))
    {
        return Err(bad(format!(
            "{what} '{channel}' contains '{c}': use letters, digits, '_', '-', '.'"
        )));
    }
    Ok(())
}

fn example_for(spec: &str) -> &'static str {
    let backend = spec.split(':').next().unwrap_or_default();
    BACKENDS
        .iter()
        .find(|b| b.name == backend)
        .map(|b| b.example)
        .unwrap_or("virtual:bench")
}

impl BusSpec {
    /// Parses `BACKEND:CHANNEL`.
    pub fn parse(spec: &str) -> Result<Self, OpenError> {
        let Some((backend, channel)) = spec.split_once(':') else {
            return Err(OpenError::Malformed {
                spec: spec.to_string(),
                valid: valid_names(),
            });
        };
        match backend {
            "socketcan" => {
                // IFNAMSIZ is 16 including the terminating NUL.
                check_channel(spec, "interface name", channel, 15)?;
                Ok(BusSpec::SocketCan {
                    iface: channel.to_string(),
                })
            }
            "virtual" => {
                check_channel(spec, "bus name", channel, 64)?;
                Ok(BusSpec::Virtual {
                    name: channel.to_string(),
                })
            }
            other => Err(OpenError::UnknownBackend {
                spec: spec.to_string(),
                backend: other.to_string(),
                valid: valid_names(),
            }),
        }
    }
}

impl std::fmt::Display for BusSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BusSpec::SocketCan { iface } => write!(f, "socketcan:{iface}"),
            BusSpec::Virtual { name } => write!(f, "virtual:{name}"),
        }
    }
}

/// Opens a bus from its string, e.g. `socketcan:vcan0` or `virtual:bench`.
///
/// A virtual bus must already be served (by `hil bus serve NAME`, or by a harness run
/// that hosts it); this joins it as one more participant.
pub fn open(spec: &str) -> Result<Box<dyn CanBus>, OpenError> {
    match BusSpec::parse(spec)? {
        BusSpec::SocketCan { iface } => Ok(Box::new(socketcan_bus::SocketCanBus::open(&iface)?)),
        BusSpec::Virtual { name } => Ok(Box::new(virtual_bus::Client::connect(&name)?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_valid_forms() {
        assert_eq!(
            BusSpec::parse("socketcan:vcan0").unwrap(),
            BusSpec::SocketCan {
                iface: "vcan0".into()
            }
        );
        assert_eq!(
            BusSpec::parse("virtual:bench-1").unwrap(),
            BusSpec::Virtual {
                name: "bench-1".into()
            }
        );
    }

    #[test]
    fn unknown_backend_lists_the_valid_ones() {
        let e = BusSpec::parse("pcan:usb1").unwrap_err().to_string();
        assert!(
            e.contains("unknown backend 'pcan'") && e.contains("socketcan, virtual"),
            "{e}"
        );
        let e = BusSpec::parse("vcan0").unwrap_err().to_string();
        assert!(
            e.contains("BACKEND:CHANNEL") && e.contains("socketcan, virtual"),
            "{e}"
        );
    }

    #[test]
    fn missing_or_bad_channel_is_named() {
        let e = BusSpec::parse("socketcan:").unwrap_err().to_string();
        assert!(e.contains("missing interface name"), "{e}");
        let e = BusSpec::parse("virtual:a/b").unwrap_err().to_string();
        assert!(e.contains("contains '/'"), "{e}");
        let e = BusSpec::parse("socketcan:averyveryverylongname")
            .unwrap_err()
            .to_string();
        assert!(e.contains("longer than 15"), "{e}");
    }
}
