//! Recording while the run runs: one logging thread and one bounded queue per sink.
//!
//! The control loop only appends to a batch and, when the caller cuts it (about every
//! [`crate::BATCH_TICKS`] ticks, [`LiveRecorder::cut`]), hands it to each sink's queue. A
//! viewer that is slow or not there fills its own queue, never the loop: a full queue drops
//! the batch for that sink and counts it ([`SinkReport::batches_dropped`]). Where losing
//! data would be worse than waiting (a file, in lockstep where nothing is real time) the
//! caller asks for [`Backpressure::Wait`].

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::blueprint::default_blueprint;
use crate::{Batch, Event, FrameBits, Layout, Logger, RunEnd, SinkSpec, TimingRow};

/// The file a `save` without a name writes, in the run directory.
pub const DEFAULT_FILE: &str = "recording.rrd";
/// Batches a sink's queue holds (at 500 Hz, 32 s of run).
pub const QUEUE_BATCHES: usize = 64;
/// How long the end of the run waits for a sink to take its last batches and flush.
const FINISH_TIMEOUT: Duration = Duration::from_secs(5);

/// What a full queue does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backpressure {
    /// Drop the batch for that sink and count it (real time; viewers).
    Drop,
    /// Wait for room (files in lockstep: complete, and the run only gets slower).
    Wait,
}

/// A sink's recording could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("cannot write the recording {}: {source}", path.display())]
pub struct OpenError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub source: rerun::RecordingStreamError,
}

/// How one sink did.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SinkReport {
    /// `spawn`, `connect URL`, `save FILE`.
    pub sink: String,
    /// Batches handed to the sink's thread.
    pub batches_sent: u64,
    /// Batches dropped because its queue was full.
    pub batches_dropped: u64,
    /// Ticks in the dropped batches.
    pub ticks_dropped: u64,
    /// Whether everything handed over was logged and flushed before the deadline.
    pub complete: bool,
    /// What went wrong, if anything (a viewer that could not be started or reached, a
    /// flush that timed out).
    pub error: Option<String>,
}

/// How every sink did.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LiveReport {
    /// Per sink, in the order given.
    pub sinks: Vec<SinkReport>,
}

enum Msg {
    Batch(Arc<Batch>),
    End(RunEnd),
}

struct Worker {
    report: SinkReport,
    policy: Backpressure,
    tx: Option<SyncSender<Msg>>,
    done: Option<Receiver<Result<(), String>>>,
    _thread: Option<JoinHandle<()>>,
}

/// Records a run as it runs, to every sink at once.
pub struct LiveRecorder {
    stride: usize,
    pending: Batch,
    workers: Vec<Worker>,
}

impl std::fmt::Debug for LiveRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveRecorder")
            .field("sinks", &self.workers.len())
            .finish()
    }
}

impl LiveRecorder {
    /// Opens every sink and starts its thread. A file that cannot be created is an error
    /// (before anything runs); a viewer that cannot be spawned is reported in
    /// [`LiveRecorder::finish`]'s report and the run goes on without it. `policy` gives each
    /// sink's [`Backpressure`]. `recording_id` names the recording (the same id for the same
    /// run, so that `hil view` reproduces it).
    pub fn start(
        specs: &[SinkSpec],
        run_dir: &Path,
        layout: &Layout,
        recording_id: &str,
        policy: impl Fn(&SinkSpec) -> Backpressure,
    ) -> Result<LiveRecorder, OpenError> {
        let mut workers = Vec::new();
        for spec in specs {
            let builder = || {
                rerun::RecordingStreamBuilder::new("hil")
                    .recording_id(recording_id)
                    .recording_name(layout.run_name.clone())
                    .with_default_blueprint(default_blueprint(layout))
            };
            let report = SinkReport {
                sink: spec.describe(run_dir),
                ..SinkReport::default()
            };
            let stream = match spec {
                SinkSpec::Save(_) => {
                    let path = spec.save_path(run_dir).unwrap_or_default();
                    Ok(builder()
                        .save(&path)
                        .map_err(|source| OpenError { path, source })?)
                }
                SinkSpec::Connect(url) => builder().connect_grpc_opts(
                    url.clone()
                        .unwrap_or_else(|| rerun::DEFAULT_CONNECT_URL.to_owned()),
                ),
                SinkSpec::Spawn => builder().spawn(),
            };
            workers.push(match stream {
                Ok(rec) => Worker::start(rec, layout.clone(), report, policy(spec)),
                Err(e) => Worker {
                    report: SinkReport {
                        error: Some(e.to_string()),
                        ..report
                    },
                    policy: Backpressure::Drop,
                    tx: None,
                    done: None,
                    _thread: None,
                },
            });
        }
        Ok(LiveRecorder {
            stride: 2 + layout.columns.len(),
            pending: Batch::default(),
            workers,
        })
    }

    /// Appends one `signals.csv` row (`t_s, safe_state, columns...`). The caller cuts the
    /// batches ([`LiveRecorder::cut`], about every [`crate::BATCH_TICKS`] ticks) where a
    /// reader of the run's files can cut them again, so that both give the same recording.
    pub fn tick(&mut self, row: &[f64]) {
        debug_assert_eq!(row.len(), self.stride);
        self.pending.ticks.extend_from_slice(row);
    }

    /// Ticks in the batch being filled.
    pub fn pending_ticks(&self) -> usize {
        self.pending.tick_count(self.stride)
    }

    /// Appends one `timing.csv` row.
    pub fn timing(&mut self, row: TimingRow) {
        self.pending.timing.push(row);
    }

    /// Appends one frame.
    pub fn frame(&mut self, frame: FrameBits) {
        self.pending.frames.push(frame);
    }

    /// Appends one event.
    pub fn event(&mut self, event: Event) {
        self.pending.events.push(event);
    }

    /// Hands the batch filled so far to every sink.
    pub fn cut(&mut self) {
        if self.pending.is_empty() {
            return;
        }
        let ticks = self.pending_ticks() as u64;
        let batch = Arc::new(std::mem::take(&mut self.pending));
        for w in &mut self.workers {
            let Some(tx) = &w.tx else { continue };
            let msg = Msg::Batch(batch.clone());
            let sent = match w.policy {
                Backpressure::Wait => tx.send(msg).is_ok(),
                Backpressure::Drop => match tx.try_send(msg) {
                    Ok(()) => true,
                    Err(TrySendError::Full(_)) => false,
                    Err(TrySendError::Disconnected(_)) => false,
                },
            };
            if sent {
                w.report.batches_sent += 1;
            } else {
                w.report.batches_dropped += 1;
                w.report.ticks_dropped += ticks;
            }
        }
    }

    /// Hands over the rest and the end, waits (bounded) for every sink to log and flush it,
    /// and says how each did.
    pub fn finish(mut self, end: &RunEnd) -> LiveReport {
        self.cut();
        let deadline = Instant::now() + FINISH_TIMEOUT;
        for w in &mut self.workers {
            if let Some(tx) = w.tx.take() {
                let mut msg = Msg::End(end.clone());
                // Bounded wait for room, even for a sink that may wait: the run is over.
                loop {
                    match tx.try_send(msg) {
                        Ok(()) => break,
                        Err(TrySendError::Full(m)) if Instant::now() < deadline => {
                            msg = m;
                            std::thread::sleep(Duration::from_millis(5));
                        }
                        Err(_) => {
                            w.report.error.get_or_insert_with(|| {
                                "the sink did not take the end of the run in time".into()
                            });
                            break;
                        }
                    }
                }
            }
        }
        for w in &mut self.workers {
            let Some(done) = w.done.take() else { continue };
            let wait = deadline.saturating_duration_since(Instant::now());
            match done.recv_timeout(wait) {
                Ok(Ok(())) => {
                    w.report.complete = w.report.batches_dropped == 0 && w.report.error.is_none()
                }
                Ok(Err(e)) => {
                    w.report.error.get_or_insert(e);
                }
                Err(_) => {
                    w.report.error.get_or_insert_with(|| {
                        format!("not flushed within {FINISH_TIMEOUT:?} (viewer not reachable?)")
                    });
                }
            }
        }
        LiveReport {
            sinks: self.workers.drain(..).map(|w| w.report).collect(),
        }
    }
}

impl Worker {
    fn start(
        rec: rerun::RecordingStream,
        layout: Layout,
        report: SinkReport,
        policy: Backpressure,
    ) -> Worker {
        let (tx, rx) = mpsc::sync_channel::<Msg>(QUEUE_BATCHES);
        let (done_tx, done) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("hil-rerun".into())
            .spawn(move || {
                let result = (|| -> Result<(), String> {
                    let mut logger = Logger::new(&rec, layout).map_err(|e| e.to_string())?;
                    for msg in rx {
                        match msg {
                            Msg::Batch(b) => logger.log_batch(&b).map_err(|e| e.to_string())?,
                            Msg::End(end) => {
                                logger.finish(&end).map_err(|e| e.to_string())?;
                                break;
                            }
                        }
                    }
                    rec.flush_with_timeout(FINISH_TIMEOUT)
                        .map_err(|e| format!("flush: {e}"))
                })();
                // Dropped before saying done: a file gets its footer (the RRD manifest) when
                // its stream is dropped, and the process may exit right after `done`.
                drop(rec);
                let _ = done_tx.send(result);
            })
            .ok();
        Worker {
            report,
            policy,
            tx: thread.is_some().then_some(tx),
            done: Some(done),
            _thread: thread,
        }
    }
}
