//! Typed errors of the bus layer.
//!
//! Two families: [`OpenError`] when a bus cannot be opened (bad spec string, no CAN in
//! the kernel, no such interface, no such virtual bus) and [`BusError`] once it is open.
//! Messages say what is missing and what to do instead, because the person reading
//! them is usually setting up a bench or a CI machine for the first time.

use std::io;
use std::path::PathBuf;

use thiserror::Error;

use crate::frame::RawFrameError;

/// Why a bus could not be opened.
#[derive(Debug, Error)]
pub enum OpenError {
    /// The spec string has no `backend:channel` form.
    #[error(
        "bus '{spec}': expected BACKEND:CHANNEL (e.g. socketcan:vcan0, virtual:bench); valid backends: {valid}"
    )]
    Malformed {
        /// The string given.
        spec: String,
        /// The valid backend names.
        valid: String,
    },
    /// The backend name is not registered.
    #[error("bus '{spec}': unknown backend '{backend}'; valid backends: {valid}")]
    UnknownBackend {
        /// The string given.
        spec: String,
        /// The backend part.
        backend: String,
        /// The valid backend names.
        valid: String,
    },
    /// `socketcan:` or `virtual:` with nothing after the colon, or a bad name.
    #[error("bus '{spec}': {what}")]
    BadChannel {
        /// The string given.
        spec: String,
        /// What is wrong with the channel.
        what: String,
    },
    /// `socket(PF_CAN)` failed with `EAFNOSUPPORT`.
    #[error(
        "bus '{spec}': this kernel has no SocketCAN support (socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: \
         EAFNOSUPPORT). Load the modules (`modprobe can can-raw vcan`) on a kernel built with CAN, \
         or use the user-space virtual bus instead: `virtual:NAME` (serve it with `hil bus serve NAME`)"
    )]
    NoCanInKernel {
        /// The string given.
        spec: String,
    },
    /// The interface does not exist (`ENODEV`).
    #[error(
        "bus '{spec}': no CAN interface named '{iface}' (ENODEV). Create a virtual one with \
         `ip link add dev {iface} type vcan && ip link set up {iface}`, check `ip link show`, \
         or use the user-space virtual bus: `virtual:NAME`"
    )]
    NoSuchInterface {
        /// The string given.
        spec: String,
        /// The interface name.
        iface: String,
    },
    /// No broker serves this virtual bus.
    #[error(
        "bus '{spec}': no virtual bus named '{name}' is being served (no socket at {path}). \
         Start one with `hil bus serve {name}`, or let `hil run` host it"
    )]
    NoSuchVirtualBus {
        /// The string given.
        spec: String,
        /// The bus name.
        name: String,
        /// Where its socket would be.
        path: PathBuf,
    },
    /// A broker already serves this name.
    #[error("virtual bus '{name}' is already served (socket {path} answers); pick another name")]
    AlreadyServed {
        /// The bus name.
        name: String,
        /// Its socket.
        path: PathBuf,
    },
    /// The directory for virtual-bus sockets is unusable.
    #[error("virtual bus directory {path}: {what}")]
    BadDirectory {
        /// The directory.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// This process has no file descriptor left for the bus's socket.
    #[error("bus '{spec}': {what}")]
    NoDescriptors {
        /// The string given.
        spec: String,
        /// What happened and the limit.
        what: String,
    },
    /// The handshake with the broker failed.
    #[error("bus '{spec}': broker handshake failed: {what}")]
    Handshake {
        /// The string given.
        spec: String,
        /// What went wrong.
        what: String,
    },
    /// Any other OS error while opening.
    #[error("bus '{spec}': {source}")]
    Io {
        /// The string given.
        spec: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

/// An error on an open bus.
#[derive(Debug, Error)]
pub enum BusError {
    /// The other end is gone: the broker died or the interface went down.
    #[error("bus '{bus}': disconnected ({what})")]
    Disconnected {
        /// The bus.
        bus: String,
        /// What was seen.
        what: String,
    },
    /// The transmit queue is full (`ENOBUFS`); the frame was not sent.
    #[error("bus '{bus}': transmit queue full, frame dropped")]
    TxQueueFull {
        /// The bus.
        bus: String,
    },
    /// This node is bus-off and cannot transmit.
    #[error("bus '{bus}': node is bus-off, frame not sent")]
    BusOff {
        /// The bus.
        bus: String,
    },
    /// The frame cannot go on this bus (e.g. CAN FD on a classical interface).
    #[error("bus '{bus}': frame refused: {what}")]
    FrameRefused {
        /// The bus.
        bus: String,
        /// Why.
        what: String,
    },
    /// The broker turned this participant or one of its messages away (its
    /// `Error` message: e.g. it has no file descriptor left for a newcomer).
    #[error("bus '{bus}': the broker refused: {what}")]
    Refused {
        /// The bus.
        bus: String,
        /// The broker's words.
        what: String,
    },
    /// The broker did not answer a request in time.
    #[error(
        "bus '{bus}': the broker did not answer {what} within {waited:?}: is it stuck, or \
         overloaded? (its log may say)"
    )]
    NoReply {
        /// The bus.
        bus: String,
        /// The request.
        what: String,
        /// How long we waited.
        waited: std::time::Duration,
    },
    /// Bytes from the other end are not a valid message.
    #[error("bus '{bus}': malformed message from the broker: {what}")]
    Protocol {
        /// The bus.
        bus: String,
        /// What is wrong.
        what: String,
    },
    /// Bytes that claim to be a frame are invalid.
    #[error("bus '{bus}': invalid frame: {source}")]
    RawFrame {
        /// The bus.
        bus: String,
        /// What is wrong with it.
        #[source]
        source: RawFrameError,
    },
    /// An OS error.
    #[error("bus '{bus}': {source}")]
    Io {
        /// The bus.
        bus: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}
