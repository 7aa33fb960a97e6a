//! A third-party-style bucket controller: proportional position control with velocity
//! feed-forward, speaking nothing but the bench's CAN protocol.
//!
//! It depends on `bench_can` and `can_matrix` only — not on the harness — which is the point: a team's
//! own controller talks to `hil run` the way it would talk to the bench.
//!
//! ```text
//! p_controller --bus virtual:NAME [--kp V_PER_M] [--kff V_PER_M_PER_S]
//!              [--die-after-ticks N] [--hang-after-ticks N] [--garbage N]
//!              [--compute-us N]
//! ```
//!
//! The tick contract (`docs/scenario.md`): after joining it sends a heartbeat; on each
//! `Sync` it waits for that tick's `Bucket_Motion` and the complete reference
//! (`Bucket_Ref` + `Bucket_RefDyn`), computes `u = kp (r - y) + kff r'`, and sends a
//! heartbeat every 10 ticks followed by `Valve_Cmd` (the command is the tick's last
//! frame). `Plant_Status` in mode `Finished` ends it with status 0.
//!
//! `--die-after-ticks N` exits with status 1 after answering N ticks and
//! `--hang-after-ticks N` stops answering (but stays alive): for the supervision tests.
//! `--garbage N` sends, every N ticks before its `Valve_Cmd`, four bad frames: an
//! unknown id (0x7AB), a `Valve_Cmd` of 4 bytes (wrong DLC), a `Valve_Cmd` with a bad
//! CRC and one with a correct CRC whose bucket command is 32.767 V (outside the DBC's
//! ±10 V) — from a second encoder, so its real commands keep their alive sequence.
//! `--compute-us N` waits N µs between a tick's last input and its `Valve_Cmd`, as a
//! controller with a computation time does.

use std::process::ExitCode;

use bench_can::frame::{self, CanAnyFrame};
use bench_can::{CanBus, open};
use can_matrix::protocol::crc8;
use can_matrix::protocol::{
    BenchMessage, CtrlState, Cylinder, Encoder, HeartbeatMsg, PlantMode, Protocol,
    ReferenceAssembler, ValveCmdMsg,
};

/// The four bad frames of `--garbage`, built from a valid `Valve_Cmd` of `genc`.
fn garbage(genc: &mut Encoder) -> Result<Vec<CanAnyFrame>, Box<dyn std::error::Error>> {
    let valid = genc
        .encode(&BenchMessage::ValveCmd(ValveCmdMsg {
            volts: [1.0, 0.0, 0.0],
            enable: [true, false, false],
        }))?
        .frame;
    let id = frame::id_word(&valid);
    let data = frame::payload(&valid).to_vec();
    let unknown = frame::build(0x7AB, &[0u8; 8], false, 0)?;
    let short = frame::build(id, &data[..4], false, 0)?;
    let mut bad_crc = data.clone();
    bad_crc[0] ^= 0x5A;
    let bad_crc = frame::build(id, &bad_crc, false, 0)?;
    // Valve_Bucket_Cmd: bits 12..28, little endian, signed, 1 mV: raw 0x7FFF = 32.767 V.
    let mut word = u64::from_le_bytes(data[..8].try_into()?);
    word = (word & !(0xFFFF << 12)) | (0x7FFF << 12);
    let mut range = word.to_le_bytes();
    let can_id = match valid {
        CanAnyFrame::Normal(f) => bench_can::EmbeddedFrame::id(&f),
        _ => return Err("Valve_Cmd is a classical frame".into()),
    };
    range[0] = crc8(can_id, &range);
    let range = frame::build(id, &range, false, 0)?;
    Ok(vec![unknown, short, bad_crc, range])
}

struct Opts {
    bus: String,
    kp: f64,
    kff: f64,
    die_after: Option<u64>,
    hang_after: Option<u64>,
    garbage_every: Option<u64>,
    compute: std::time::Duration,
}

fn parse() -> Result<Opts, String> {
    let mut o = Opts {
        bus: String::new(),
        kp: 150.0,
        kff: 22.0,
        die_after: None,
        hang_after: None,
        garbage_every: None,
        compute: std::time::Duration::ZERO,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--bus" => o.bus = value()?,
            "--kp" => o.kp = value()?.parse().map_err(|e| format!("--kp: {e}"))?,
            "--kff" => o.kff = value()?.parse().map_err(|e| format!("--kff: {e}"))?,
            "--die-after-ticks" => {
                o.die_after = Some(
                    value()?
                        .parse()
                        .map_err(|e| format!("--die-after-ticks: {e}"))?,
                )
            }
            "--hang-after-ticks" => {
                o.hang_after = Some(
                    value()?
                        .parse()
                        .map_err(|e| format!("--hang-after-ticks: {e}"))?,
                )
            }
            "--garbage" => {
                let n: u64 = value()?.parse().map_err(|e| format!("--garbage: {e}"))?;
                if n == 0 {
                    return Err("--garbage: must be 1 or more (every N ticks)".into());
                }
                o.garbage_every = Some(n);
            }
            "--compute-us" => {
                let us: u64 = value()?.parse().map_err(|e| format!("--compute-us: {e}"))?;
                o.compute = std::time::Duration::from_micros(us);
            }
            other => return Err(format!("unknown argument {other}")),
        }
    }
    if o.bus.is_empty() {
        return Err("--bus BUS is required".into());
    }
    Ok(o)
}

fn main() -> ExitCode {
    let o = match parse() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("p_controller: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&o) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("p_controller: {e}");
            ExitCode::from(1)
        }
    }
}

fn run(o: &Opts) -> Result<(), Box<dyn std::error::Error>> {
    let protocol = Protocol::bench();
    let mut bus = open(&o.bus)?;
    let mut enc = Encoder::new(protocol);
    let mut hb_counter: u16 = 0;
    let mut heartbeat = |enc: &mut Encoder,
                         bus: &mut Box<dyn CanBus>,
                         state|
     -> Result<(), Box<dyn std::error::Error>> {
        let f = enc.encode(&BenchMessage::Heartbeat(HeartbeatMsg {
            state,
            counter: hb_counter,
        }))?;
        hb_counter = hb_counter.wrapping_add(1);
        bus.send(&f.frame)?;
        Ok(())
    };
    heartbeat(&mut enc, &mut bus, CtrlState::Ready)?;
    eprintln!(
        "p_controller: on {} with kp {} V/m, kff {} V s/m",
        o.bus, o.kp, o.kff
    );

    let mut genc = Encoder::new(protocol);
    let mut refs = ReferenceAssembler::new();
    // The tick being served, and what of its inputs has arrived.
    let mut tick: Option<u32> = None;
    let (mut have_motion, mut have_ref) = (false, false);
    let mut position = 0.0;
    let mut answered: u64 = 0;
    loop {
        let Some(rx) = bus.recv(None)? else { continue };
        let Ok(d) = protocol.decode(&rx.frame) else {
            continue; // not ours to judge: the plant counts bad frames
        };
        match d.message {
            BenchMessage::Sync(s) => {
                tick = Some(s.tick);
                have_motion = false;
                have_ref = false;
            }
            BenchMessage::Motion(Cylinder::Bucket, m) => {
                position = m.position;
                have_motion = true;
            }
            BenchMessage::Ref(..) | BenchMessage::RefDyn(..) | BenchMessage::RefAll(..) => {
                // A reference is complete when its two halves (same alive counter) are in.
                have_ref |= refs.update(&d);
            }
            BenchMessage::PlantStatus(s) if s.mode == PlantMode::Finished => return Ok(()),
            _ => {}
        }
        let Some(k) = tick else { continue };
        if !(have_motion && have_ref) {
            continue;
        }
        tick = None;
        if o.hang_after.is_some_and(|n| answered >= n) {
            continue;
        }
        let Some(r) = refs.reference(Cylinder::Bucket) else {
            continue;
        };
        let u = (o.kp * (r.position - position) + o.kff * r.velocity).clamp(-10.0, 10.0);
        if k % 10 == 0 {
            heartbeat(&mut enc, &mut bus, CtrlState::Active)?;
        }
        if o.garbage_every.is_some_and(|n| u64::from(k) % n == 0) {
            for f in garbage(&mut genc)? {
                bus.send(&f)?;
            }
        }
        if !o.compute.is_zero() {
            std::thread::sleep(o.compute);
        }
        let cmd = ValveCmdMsg {
            volts: [u, 0.0, 0.0],
            enable: [true, false, false],
        };
        bus.send(&enc.encode(&BenchMessage::ValveCmd(cmd))?.frame)?;
        answered += 1;
        if o.die_after.is_some_and(|n| answered >= n) {
            eprintln!("p_controller: dying after {answered} ticks, as asked");
            std::process::exit(1);
        }
    }
}
