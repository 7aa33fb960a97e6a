//! A socketcand server on any bench_can bus, so that python-can (and any other socketcand
//! client, e.g. Kayak or socketcandcl) can join a bus without kernel CAN.
//!
//! Why socketcand: python-can has no way to reach the project's user-space virtual bus,
//! but it ships a `socketcand` interface (`can.Bus(interface="socketcand", host=...,
//! port=..., channel=...)`), and socketcand's protocol is a few ASCII elements over TCP
//! ([`protocol`]). Serving that protocol on top of [`crate::open`] lets a controller
//! written in Python take part in a lockstep run on the virtual bus, unchanged on a real
//! bench where socketcand serves `can0`.
//!
//! Access ([`Access`]): a TCP port, even on loopback, is open to every local user, and
//! whoever opens the channel can put any frame on the bus (an `EStop_Req`, valve
//! commands) and read all of it, bypassing the private directory of the virtual bus. So
//! by default a client must give the server's token after the channel name, `< open
//! CHANNEL TOKEN >` — an extension of the protocol that python-can's client speaks
//! unmodified, since it sends its `channel` as it is (`channel="vcan0 TOKEN"`).
//! [`Access::Anyone`] is the explicit way back to plain socketcand.
//!
//! The server ([`Server`]) speaks *raw mode*, which is what python-can uses: after
//! `< hi >`, `< open CHANNEL >` and `< rawmode >` every frame on the bus is written to the
//! client, and the client's `< send ... >` frames go onto the bus. Each TCP client is a
//! participant of its own on the bus, as each socketcand client has its own CAN_RAW
//! socket: it does not see its own frames, every other participant (and every other
//! client) does.
//!
//! How a client is served (one thread per direction): the TCP reader parses commands
//! and transmits through one bus handle, a second handle receives and writes frames to
//! the client. Two handles, because a [`CanBus`](crate::CanBus) is used from one thread
//! and a blocking receive cannot be interrupted to send; the receiving handle drops the
//! echoes of what the transmitting handle sent, so the client's view is that of one
//! socket.
//!
//! Robustness: a malformed command is answered with `< error ... >` and reported as an
//! [`Event`]; a client that disconnects, even in the middle of an element, is reported
//! and forgotten; a client that stops reading is disconnected once a write has been
//! blocked for [`ServerConfig::write_timeout`]. None of it stops the server or the
//! other clients.
//!
//! Limits: at most [`ServerConfig::max_clients`] clients at once (64 by default; one
//! more is answered `< error too many clients ... >` and disconnected), and a client
//! that has not opened the channel within [`ServerConfig::idle_timeout`] (10 s) of
//! connecting is disconnected. A server (or the bus's broker) out of file descriptors
//! turns the one newcomer away with an `< error ... >` naming the limit and serves the
//! others on: it holds a descriptor in reserve to accept the newcomer with, rather than
//! spin on a listener it cannot accept from.
//!
//! One compatibility measure: python-can's client reads the `< ok >` of `< rawmode >`
//! with a single `recv` and compares it with `"< ok >"`, so frames written right behind
//! it in the same TCP segment make its constructor fail. Frames are therefore held back
//! (not dropped) after `< ok >` until the client sends its next element or
//! [`ServerConfig::rawmode_settle`] has passed.

pub mod protocol;
mod server;
mod session;

pub use server::{
    Access, Event, EventKind, OpenBus, Running, Server, ServerConfig, ServerStats, SocketcandError,
};
