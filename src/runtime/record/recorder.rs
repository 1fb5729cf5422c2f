//! The recorder's threads: one drains every subscription in turn and hands the messages to a
//! second that compresses and writes them, until the run stops; then the summary.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::node::Node;

use super::mcap_file::{McapWriter, add_channels, file_err, run_header, spawn_writer};
use super::taps::{Pending, Sink, Tap, taps};
use super::{RecordError, RecordSpec, RecordSummary, RunMeta, TopicSummary};
use crate::runtime::ipc::{Names, Svc, TopicKind, create_node};

/// How long the recorder sleeps when every queue is empty.
const IDLE: Duration = Duration::from_micros(200);

/// A running recorder.
///
/// Dropping it without [`Recorder::finish`] (a run that failed to start) stops the thread too;
/// the file is then closed as far as it got.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<RecordSummary, RecordError>>>,
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Recorder {
    /// Stops after draining what is queued, closes the file and returns the summary (with the
    /// file's size).
    ///
    /// # Errors
    /// [`RecordError`] when writing failed at any point.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.stop.store(true, Ordering::Release);
        let thread = self.thread.take().ok_or_else(|| RecordError::Thread {
            message: "the recorder was already finished".into(),
        })?;
        let mut s = thread.join().map_err(|_| RecordError::Thread {
            message: "the recorder thread panicked".into(),
        })??;
        s.file_bytes = std::fs::metadata(&s.path).map_or(0, |m| m.len());
        Ok(s)
    }
}

/// Starts recording every service of `names` to `spec.path`: creates the file and subscribes
/// to every topic before returning, so a node started afterwards loses nothing to it.
///
/// # Errors
/// [`RecordError`] when the file or a subscriber cannot be created.
pub fn start(names: &Names, spec: &RecordSpec, meta: RunMeta) -> Result<Recorder, RecordError> {
    let path = spec.path.clone();
    let file = File::create(&path).map_err(|e| RecordError::File {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), RecordError>>(1);
    let stop = Arc::new(AtomicBool::new(false));
    let names = names.clone();
    let stop_t = stop.clone();
    let thread = std::thread::Builder::new()
        .name("slp-recorder".into())
        .spawn(move || {
            let setup = (|| -> Result<_, RecordError> {
                let node = create_node(&names, "recorder")?;
                let taps = taps(&node, &names)?;
                let writer = mcap::WriteOptions::new()
                    .compression(Some(mcap::Compression::Zstd))
                    .profile("")
                    .create(BufWriter::new(file))
                    .map_err(file_err(&path))?;
                Ok((node, taps, writer))
            })();
            let (node, mut taps, writer) = match setup {
                Ok(v) => {
                    let _ = ready_tx.send(Ok(()));
                    v
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return Err(RecordError::Thread {
                        message: "setup failed".into(),
                    });
                }
            };
            record_loop(&node, &mut taps, writer, &path, &meta, &stop_t)
        })
        .map_err(|e| RecordError::Thread {
            message: e.to_string(),
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(Recorder {
            stop,
            thread: Some(thread),
        }),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e)
        }
        Err(_) => Err(match thread.join() {
            Ok(Err(e)) => e,
            _ => RecordError::Thread {
                message: "the recorder thread ended during setup".into(),
            },
        }),
    }
}

/// Records until `stop`: the channels and the run's description first, then every message
/// of the taps, then the summary.
fn record_loop(
    _node: &Node<Svc>,
    taps: &mut [Box<dyn Tap>],
    mut writer: McapWriter,
    path: &Path,
    meta: &RunMeta,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    let started = Instant::now();
    let fe = file_err(path);
    let names = Names::new(&meta.instance)?;
    let channels = add_channels(&mut writer, taps, &names, path)?;
    let meta_json = serde_json::to_vec(meta).map_err(|e| RecordError::Thread {
        message: e.to_string(),
    })?;
    writer
        .write_to_known_channel(&run_header(channels.run, 1), &meta_json)
        .map_err(&fe)?;
    // The writer thread compresses and writes while this one keeps draining.
    let (tx, writer_thread) = spawn_writer(writer, channels.twins, path)?;
    let mut sink = Sink {
        tx,
        buf: Vec::with_capacity(1 << 20),
    };
    let drained = drain_until(taps, &mut sink, stop);
    let finish = |sink: Sink| -> Result<(), RecordError> {
        drop(sink);
        writer_thread.join().map_err(|_| RecordError::Thread {
            message: "the writer thread panicked".into(),
        })?
    };
    if let Err(e) = drained {
        // The writer's own error says more than "it stopped".
        finish(sink)?;
        return Err(e);
    }
    let summary = summarize(taps, &names, path, started);
    let json = serde_json::to_vec(&summary).map_err(|e| RecordError::Thread {
        message: e.to_string(),
    })?;
    let sent = sink.tx.send(Pending {
        header: run_header(channels.run, 2),
        data: json,
    });
    finish(sink)?;
    sent.map_err(|_| RecordError::Thread {
        message: "the writer thread stopped".into(),
    })?;
    Ok(summary)
}

/// Drains every tap in turn, sleeping [`IDLE`] when all were empty, until `stop` is set and a
/// whole pass after it found nothing.
fn drain_until(
    taps: &mut [Box<dyn Tap>],
    sink: &mut Sink,
    stop: &AtomicBool,
) -> Result<(), RecordError> {
    loop {
        // Read the flag before the pass: the last pass after a stop drains what is left.
        let stopping = stop.load(Ordering::Acquire);
        let mut n = 0;
        for tap in taps.iter_mut() {
            n += tap.drain(sink)?;
        }
        if stopping && n == 0 {
            return Ok(());
        }
        if n == 0 {
            std::thread::sleep(IDLE);
        }
    }
}

/// What the taps counted, with the losses they can tell.
fn summarize(taps: &[Box<dyn Tap>], names: &Names, path: &Path, started: Instant) -> RecordSummary {
    let topics: Vec<TopicSummary> = taps
        .iter()
        .map(|t| {
            let c = t.counters();
            TopicSummary {
                topic: names.path(t.topic()),
                type_name: t.type_name().to_owned(),
                messages: c.messages,
                bytes: c.bytes,
                gaps: c.gaps.gaps,
                receive_errors: c.receive_errors,
            }
        })
        .collect();
    let count = |k: TopicKind| {
        taps.iter()
            .find(|t| t.topic() == k)
            .map_or(0, |t| t.counters().messages)
    };
    let pose_missing = count(TopicKind::JointState).abs_diff(count(TopicKind::ToolPose));
    let lost = topics
        .iter()
        .map(|t| t.gaps + t.receive_errors)
        .sum::<u64>()
        + pose_missing;
    RecordSummary {
        path: path.to_path_buf(),
        messages: topics.iter().map(|t| t.messages).sum(),
        topics,
        lost,
        wall_s: started.elapsed().as_secs_f64(),
        file_bytes: 0,
    }
}
