//! The controller's stdout and stderr, each into its file through a cap.
//!
//! Why not the file itself as the stream: a controller that prints without pause (a
//! debug loop, a flood of warnings) fills the disk — hundreds of MB in half a second of
//! start-up. Each stream therefore goes through a pipe to a thread that keeps the first
//! half of the cap as it comes and the last half in memory, and at the end writes a
//! marker saying how much was cut, then that tail: the start (what the controller said
//! first) and the end (what it said last, often why it died) survive, the middle does
//! not, and the file never exceeds the cap by more than the marker.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{Read, Write};
use std::sync::mpsc::{Receiver, channel};
use std::thread::JoinHandle;
use std::time::Duration;

/// A stream's default cap, bytes (per stream, per run).
pub const DEFAULT_OUTPUT_LIMIT: u64 = 16 << 20;

/// One stream's copier thread.
#[derive(Debug)]
pub(super) struct Copier {
    done: Receiver<()>,
    thread: Option<JoinHandle<()>>,
}

impl Copier {
    /// Copies `from` (a pipe's read end) into `to` with the cap `limit` on its size.
    pub(super) fn start(mut from: std::io::PipeReader, mut to: File, limit: u64) -> Copier {
        let (tx, done) = channel();
        let thread = std::thread::Builder::new()
            .name("hil-controller-output".into())
            .spawn(move || {
                let head = limit / 2;
                let tail_cap = (limit - head) as usize;
                let mut written = 0u64;
                let mut cut = 0u64;
                let mut tail: VecDeque<u8> = VecDeque::new();
                let mut buf = vec![0u8; 64 << 10];
                loop {
                    let n = match from.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(_) => break,
                    };
                    let mut chunk = &buf[..n];
                    if written < head {
                        let k = chunk.len().min((head - written) as usize);
                        // A full disk loses output, never the run.
                        let _ = to.write_all(&chunk[..k]);
                        written += k as u64;
                        chunk = &chunk[k..];
                    }
                    if !chunk.is_empty() {
                        tail.extend(chunk);
                        let over = tail.len().saturating_sub(tail_cap);
                        tail.drain(..over);
                        cut += over as u64;
                    }
                }
                if cut > 0 {
                    let _ = writeln!(
                        to,
                        "\n[hil: {cut} bytes of this stream cut here: it passed its cap of {limit} bytes; the last {} bytes follow]",
                        tail.len()
                    );
                }
                let (a, b) = tail.as_slices();
                let _ = to.write_all(a);
                let _ = to.write_all(b);
                let _ = to.flush();
                let _ = tx.send(());
            })
            .expect("a thread for the controller's output");
        Copier {
            done,
            thread: Some(thread),
        }
    }

    /// Waits up to `wait` for the stream to end and its file to be complete (a process
    /// outside the controller's group that kept the pipe open would keep it going: it
    /// is then left to finish by itself).
    pub(super) fn finish(&mut self, wait: Duration) {
        if self.done.recv_timeout(wait).is_ok()
            && let Some(t) = self.thread.take()
        {
            let _ = t.join();
        }
    }
}
