//! Per-session state: what one sender or one receiver remembers between frames.
//!
//! The codec is stateless and shared; counters are not. Each sender owns an [`Encoder`]
//! (its alive counters), each receiver an [`AliveMonitor`] (the counters it has seen)
//! and a [`ReferenceAssembler`] (the reference halves it holds). They see the codec
//! only through [`EncodeMessage`] and [`DecodedFrame`], so a codec bound to a DBC at
//! run time serves them unchanged.

use std::collections::HashMap;

use super::codec::Protocol;
use super::e2e::{ALIVE_MODULUS, AliveEvent, AliveTracker};
use super::error::ProtocolError;
use super::kind::MessageKind;
use super::message::{BenchMessage, DecodedFrame, EncodeMessage, EncodedFrame};
use super::types::{Cylinder, RefDynMsg, RefPosVelMsg, ReferenceMsg};

/// A sender's alive counters: one per message, +1 modulo 16 per frame.
///
/// Generic over the codec so that any [`EncodeMessage`] can stand behind it; the
/// default is the compiled-in [`Protocol`], which is what `Encoder<'p>` names.
#[derive(Debug)]
pub struct Encoder<'p, C: ?Sized = Protocol> {
    protocol: &'p C,
    counters: [u8; MessageKind::COUNT],
}

impl<'p, C: EncodeMessage + ?Sized> Encoder<'p, C> {
    /// An encoder whose counters all start at 0.
    pub fn new(protocol: &'p C) -> Self {
        Encoder {
            protocol,
            counters: [0; MessageKind::COUNT],
        }
    }

    /// The protocol.
    pub fn protocol(&self) -> &'p C {
        self.protocol
    }

    /// The counter the next frame of this message will carry.
    pub fn next_alive(&self, kind: MessageKind) -> u8 {
        self.counters[kind.index()]
    }

    fn advance(&mut self, kind: MessageKind) -> u8 {
        let c = &mut self.counters[kind.index()];
        let now = *c;
        *c = (now + 1) % ALIVE_MODULUS;
        now
    }

    /// Encodes a message with its next alive counter.
    pub fn encode(&mut self, message: &BenchMessage) -> Result<EncodedFrame, ProtocolError> {
        let kind = message.kind();
        let alive = self.next_alive(kind);
        let frame = self.protocol.encode(message, alive)?;
        self.advance(kind);
        Ok(frame)
    }

    /// Encodes a reference as `<Cyl>_Ref` and `<Cyl>_RefDyn` with one shared counter.
    pub fn encode_reference(
        &mut self,
        cylinder: Cylinder,
        m: &ReferenceMsg,
    ) -> Result<[EncodedFrame; 2], ProtocolError> {
        let alive = self.next_alive(MessageKind::Ref(cylinder));
        let frames = self.protocol.encode_reference(cylinder, m, alive)?;
        self.advance(MessageKind::Ref(cylinder));
        self.counters[MessageKind::RefDyn(cylinder).index()] =
            self.next_alive(MessageKind::Ref(cylinder));
        Ok(frames)
    }
}

/// A receiver's alive trackers: one per message.
#[derive(Debug, Clone, Default)]
pub struct AliveMonitor {
    trackers: HashMap<MessageKind, AliveTracker>,
}

impl AliveMonitor {
    /// Empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds a decoded frame to its message's tracker.
    pub fn observe(&mut self, frame: &DecodedFrame) -> AliveEvent {
        self.trackers
            .entry(frame.kind())
            .or_default()
            .observe(frame.alive)
    }

    /// The tracker of one message, if any frame of it was seen.
    pub fn tracker(&self, kind: MessageKind) -> Option<&AliveTracker> {
        self.trackers.get(&kind)
    }

    /// Resets one message's tracker (after its timeout).
    pub fn reset(&mut self, kind: MessageKind) {
        if let Some(t) = self.trackers.get_mut(&kind) {
            t.reset();
        }
    }
}

/// Pairs `<Cyl>_Ref` and `<Cyl>_RefDyn` into full references, and takes `Ref_All`.
///
/// The two classical halves of one tick carry the same alive counter; a reference is
/// available only when the halves held for a cylinder agree, so a lost half never
/// yields a position from one tick with an acceleration from another.
#[derive(Debug, Clone, Default)]
pub struct ReferenceAssembler {
    pos_vel: [Option<(u8, RefPosVelMsg)>; 3],
    dyn_: [Option<(u8, RefDynMsg)>; 3],
    full: [Option<ReferenceMsg>; 3],
}

impl ReferenceAssembler {
    /// Empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes a decoded frame; returns true if it completed a reference.
    pub fn update(&mut self, frame: &DecodedFrame) -> bool {
        match frame.message {
            BenchMessage::Ref(c, m) => {
                self.pos_vel[c.index()] = Some((frame.alive, m));
                self.pair(c)
            }
            BenchMessage::RefDyn(c, m) => {
                self.dyn_[c.index()] = Some((frame.alive, m));
                self.pair(c)
            }
            BenchMessage::RefAll(r) => {
                self.full = r.map(Some);
                true
            }
            _ => false,
        }
    }

    fn pair(&mut self, c: Cylinder) -> bool {
        let i = c.index();
        match (self.pos_vel[i], self.dyn_[i]) {
            (Some((a, pv)), Some((b, d))) if a == b => {
                self.full[i] = Some(ReferenceMsg::from_parts(pv, d));
                true
            }
            _ => false,
        }
    }

    /// The latest complete reference of a cylinder.
    pub fn reference(&self, cylinder: Cylinder) -> Option<ReferenceMsg> {
        self.full[cylinder.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoder_pairs_reference_halves() {
        let p = Protocol::bench();
        let mut enc = Encoder::new(p);
        let r = ReferenceMsg {
            position: 0.1,
            velocity: 0.01,
            acceleration: 0.5,
            jerk: 2.0,
        };
        let mut asm = ReferenceAssembler::new();
        for _ in 0..20 {
            let [a, b] = enc.encode_reference(Cylinder::Bucket, &r).unwrap();
            assert_eq!(a.alive, b.alive);
            assert!(!asm.update(&p.decode(&a.frame).unwrap()));
            assert!(asm.update(&p.decode(&b.frame).unwrap()));
        }
        let got = asm.reference(Cylinder::Bucket).unwrap();
        assert!((got.position - 0.1).abs() < 1e-6 && (got.jerk - 2.0).abs() < 1e-3);
    }

    #[test]
    fn any_codec_behind_the_seam_gets_the_same_counters() {
        let p = Protocol::bench();
        let mut concrete = Encoder::new(p);
        let mut behind: Encoder<dyn EncodeMessage> = Encoder::new(p);
        let r = ReferenceMsg::default();
        for kind in MessageKind::ALL {
            let m = BenchMessage::sample(kind);
            assert_eq!(concrete.encode(&m).unwrap(), behind.encode(&m).unwrap());
        }
        let a = concrete.encode_reference(Cylinder::Arm, &r).unwrap();
        assert_eq!(a, behind.encode_reference(Cylinder::Arm, &r).unwrap());
        for kind in MessageKind::ALL {
            assert_eq!(concrete.next_alive(kind), behind.next_alive(kind), "{kind}");
        }
    }
}
