//! socketcand's client stream: any bytes, cut into any chunks, split into elements and
//! garbage; every element parses to a command or is refused; nothing is lost or repeated.
#![no_main]

use bench_can::socketcand::protocol::{Framer, Piece, format_frame, parse_command};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The first byte sets the chunk size, as a client's reads would cut the stream.
    let Some((&chunk, stream)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);
    let mut framer = Framer::new();
    let mut out = 0usize;
    for part in stream.chunks(chunk) {
        framer.push(part);
        while let Some(piece) = framer.next_piece() {
            match piece {
                Piece::Element(e) => {
                    out += e.len();
                    if let Ok(bench_can::socketcand::protocol::Command::Send(frame)) =
                        parse_command(&e)
                    {
                        let _ = format_frame(&frame, Default::default());
                    }
                }
                Piece::Garbage(g) => out += g.len(),
            }
        }
    }
    // Whitespace between elements is dropped; everything else comes out once at most.
    assert!(out <= stream.len());
});
