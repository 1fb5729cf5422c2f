//! The MCAP side of a recording: the schemas and channels of the topics, the writer thread,
//! the integrity check of a whole file, and the copy of a recording with edited messages.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::taps::{Pending, Tap, set_channel};
use super::wire;
use super::wire::Wire as _;
use super::{JSON_SUFFIX, MESSAGE_ENCODING, RUN_TOPIC, RecordError, SCHEMA_ENCODING, now_ns};
use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::{Names, TopicKind};

/// The recorder's MCAP file.
pub(super) type McapWriter = mcap::Writer<BufWriter<File>>;

/// The writer thread: its result is the first write error, if any.
pub(super) type WriterThread = std::thread::JoinHandle<Result<(), RecordError>>;

/// Encodes a payload's bytes as JSON.
pub(super) type JsonFn = fn(&[u8]) -> Option<String>;

/// The JSON encoder of a topic that also gets a JSON channel (for Foxglove and other viewers):
/// the planner's and perception's decisions and answers, a few hundred messages a run. The
/// high-rate topics (joint states, tool poses, statuses, scenes: millions) and the frames have
/// their raw channel only.
fn json_twin(topic: TopicKind) -> Option<JsonFn> {
    use crate::runtime::ipc::messages as m;
    Some(match topic {
        TopicKind::Trajectory => wire::json_of::<m::TrajectoryMsg>,
        TopicKind::PerceptionRequest => wire::json_of::<m::PerceptionRequestMsg>,
        TopicKind::ControlCommand => wire::json_of::<m::ControlCommandMsg>,
        TopicKind::TrajectoryAck => wire::json_of::<TrajectoryAckMsg>,
        TopicKind::Objects => wire::json_of::<m::ObjectListMsg>,
        TopicKind::PerceptionAck => wire::json_of::<m::PerceptionAckMsg>,
        _ => return None,
    })
}

/// The schema text of a topic's payload.
#[must_use]
pub fn schema_of(topic: TopicKind) -> (&'static str, String) {
    use crate::runtime::ipc::messages as m;
    match topic {
        TopicKind::Trajectory => (
            m::TrajectoryMsg::TYPE,
            wire::schema_text::<m::TrajectoryMsg>("Only the first `len` waypoints count."),
        ),
        TopicKind::PerceptionRequest => (
            m::PerceptionRequestMsg::TYPE,
            wire::schema_text::<m::PerceptionRequestMsg>("kind: 1 observe, 2 marker, 3 calibrate."),
        ),
        TopicKind::ControlCommand => (
            m::ControlCommandMsg::TYPE,
            wire::schema_text::<m::ControlCommandMsg>("kind: 1 stop, 2 stop when idle."),
        ),
        TopicKind::TrajectoryAck => (
            TrajectoryAckMsg::TYPE,
            wire::schema_text::<TrajectoryAckMsg>("accepted: 1 yes, 0 refused."),
        ),
        TopicKind::JointState => (
            m::JointStateMsg::TYPE,
            wire::schema_text::<m::JointStateMsg>("Stamps: the arm's clock, ns."),
        ),
        TopicKind::ToolPose => (
            m::ToolPoseMsg::TYPE,
            wire::schema_text::<m::ToolPoseMsg>("rotation_ijkw: unit quaternion."),
        ),
        TopicKind::ControlStatus => (
            m::ControlStatusMsg::TYPE,
            wire::schema_text::<m::ControlStatusMsg>(
                "mode: 0 holding, 1 tracking, 2 stopped, 3 faulted; event: 0 none, 1 started, 2 done, 3 rejected, 4 fault, 5 settled.",
            ),
        ),
        TopicKind::SimScene => (
            m::SimSceneMsg::TYPE,
            wire::schema_text::<m::SimSceneMsg>(
                "boxes[i] = [x_m, y_m, theta_rad, base_z_m]; only the first `count`.",
            ),
        ),
        TopicKind::Objects => (
            m::ObjectListMsg::TYPE,
            wire::schema_text::<m::ObjectListMsg>(
                "Only the first `count` objects count; pose = [x_m, y_m, theta_rad].",
            ),
        ),
        TopicKind::PerceptionAck => (
            m::PerceptionAckMsg::TYPE,
            wire::schema_text::<m::PerceptionAckMsg>("ok: 1 succeeded, 0 failed (code)."),
        ),
        TopicKind::CameraFrame => (
            m::FrameHeaderMsg::TYPE,
            wire::schema_text::<m::FrameHeaderMsg>(
                "A message is this 24-byte header followed by width_px * height_px grey pixels (u8, row-major).",
            ),
        ),
        TopicKind::BenchPing | TopicKind::BenchPong => ("slp::BenchMsg", String::new()),
    }
}

/// The file error of an MCAP failure on `path`.
pub(super) fn file_err(path: &Path) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |e| RecordError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The channel of [`RUN_TOPIC`], and for each raw channel with a JSON twin, the twin and
/// its encoder.
pub(super) struct Channels {
    pub(super) run: u16,
    pub(super) twins: BTreeMap<u16, (u16, JsonFn)>,
}

/// Adds the schemas and channels of a recording to `writer`: the run channel, then for each
/// tap its raw channel (set on the tap) and, for a low-rate topic, its JSON twin.
pub(super) fn add_channels(
    writer: &mut McapWriter,
    taps: &mut [Box<dyn Tap>],
    names: &Names,
    path: &Path,
) -> Result<Channels, RecordError> {
    let fe = file_err(path);
    let json_schema = writer
        .add_schema("slp.Recording", "jsonschema", br#"{"type":"object"}"#)
        .map_err(&fe)?;
    let run = writer
        .add_channel(json_schema, RUN_TOPIC, "json", &BTreeMap::new())
        .map_err(&fe)?;
    let mut twins: BTreeMap<u16, (u16, JsonFn)> = BTreeMap::new();
    for tap in taps.iter_mut() {
        let (type_name, text) = schema_of(tap.topic());
        let schema = writer
            .add_schema(type_name, SCHEMA_ENCODING, text.as_bytes())
            .map_err(&fe)?;
        let mut md = BTreeMap::new();
        md.insert("type".to_owned(), tap.type_name().to_owned());
        let ch = writer
            .add_channel(schema, &names.path(tap.topic()), MESSAGE_ENCODING, &md)
            .map_err(&fe)?;
        set_channel(tap.as_mut(), ch);
        if let Some(encode) = json_twin(tap.topic()) {
            let js = writer
                .add_schema(
                    &format!("{type_name}.json"),
                    "jsonschema",
                    format!(r#"{{"type":"object","title":"{type_name}"}}"#).as_bytes(),
                )
                .map_err(&fe)?;
            let twin = writer
                .add_channel(
                    js,
                    &format!("{}{JSON_SUFFIX}", names.path(tap.topic())),
                    "json",
                    &md,
                )
                .map_err(&fe)?;
            twins.insert(ch, (twin, encode));
        }
    }
    Ok(Channels { run, twins })
}

/// The header of message `seq` on the run channel `channel`, stamped now.
pub(super) fn run_header(channel: u16, seq: u32) -> mcap::records::MessageHeader {
    let t = now_ns();
    mcap::records::MessageHeader {
        channel_id: channel,
        sequence: seq,
        log_time: t,
        publish_time: t,
    }
}

/// The writer thread: compresses and writes what arrives on the returned sender (each raw
/// message and its JSON twin) until the sender is dropped, then closes the file.
pub(super) fn spawn_writer(
    mut writer: McapWriter,
    twins: BTreeMap<u16, (u16, JsonFn)>,
    path: &Path,
) -> Result<(crossbeam_channel::Sender<Pending>, WriterThread), RecordError> {
    let (tx, rx) = crossbeam_channel::unbounded::<Pending>();
    let wpath = path.to_path_buf();
    let thread = std::thread::Builder::new()
        .name("slp-recorder-writer".into())
        .spawn(move || -> Result<(), RecordError> {
            let fe = file_err(&wpath);
            for p in rx {
                writer
                    .write_to_known_channel(&p.header, &p.data)
                    .map_err(&fe)?;
                if let Some((twin, encode)) = twins.get(&p.header.channel_id)
                    && let Some(text) = encode(&p.data)
                {
                    let mut h = p.header;
                    h.channel_id = *twin;
                    writer
                        .write_to_known_channel(&h, text.as_bytes())
                        .map_err(&fe)?;
                }
            }
            writer.finish().map_err(&fe)?;
            Ok(())
        })
        .map_err(|e| RecordError::Thread {
            message: e.to_string(),
        })?;
    Ok((tx, thread))
}

/// Checks a whole MCAP file's checksums before anything reads its messages: the data section's
/// CRC (every record up to the data end, chunks as written, so no corrupted chunk is ever
/// decompressed), the summary section's, and that no record claims to be longer than the
/// file. The mcap crate's message stream checks none of these by default: without them a
/// zeroed message index (a record the stream skips) replays as if nothing were wrong, and a
/// zeroed stretch of a chunk asks for an allocation of exabytes, which aborts the process.
///
/// # Errors
/// The reader's message (a CRC mismatch with both values, a record too large, an unexpected
/// end, bad magic) for the first problem found.
pub fn check_integrity(bytes: &[u8]) -> Result<(), String> {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(bytes.len()),
    );
    let mut at = 0usize;
    let mut data_crc = false;
    let mut summary_crc = false;
    while let Some(event) = reader.next_event() {
        let want = match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(n) => n.min(bytes.len() - at),
            LinearReadEvent::Record { data, opcode } => {
                // A zero CRC means "not computed": this slp always writes both, so a zero is
                // a corrupted field, not an old file.
                let crc_at = |off: usize| {
                    data.get(off..off + 4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                };
                if opcode == mcap::records::op::DATA_END {
                    data_crc = crc_at(0).is_some_and(|c| c != 0);
                } else if opcode == mcap::records::op::FOOTER {
                    summary_crc = crc_at(16).is_some_and(|c| c != 0);
                }
                continue;
            }
        };
        reader.insert(want).copy_from_slice(&bytes[at..at + want]);
        reader.notify_read(want);
        at += want;
    }
    if !data_crc {
        return Err("the data end record has no data section CRC".into());
    }
    if !summary_crc {
        return Err("the footer has no summary section CRC".into());
    }
    Ok(())
}

/// Copies the recording `src` to `dst`, letting `edit` change each message's bytes (given its
/// index in the file and its topic): for tests that tamper with a recording, and for trimming.
///
/// # Errors
/// [`RecordError::File`] when `src` is not readable MCAP or `dst` cannot be written.
pub fn rewrite(
    src: &Path,
    dst: &Path,
    mut edit: impl FnMut(usize, &str, &mut Vec<u8>),
) -> Result<u64, RecordError> {
    let bytes = std::fs::read(src).map_err(|e| RecordError::File {
        path: src.to_path_buf(),
        message: e.to_string(),
    })?;
    let rerr = |e: mcap::McapError| RecordError::File {
        path: src.to_path_buf(),
        message: e.to_string(),
    };
    check_integrity(&bytes).map_err(|message| RecordError::File {
        path: src.to_path_buf(),
        message,
    })?;
    let werr = file_err(dst);
    let file = File::create(dst).map_err(|e| RecordError::File {
        path: dst.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .create(BufWriter::new(file))
        .map_err(&werr)?;
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut n = 0u64;
    for (i, m) in mcap::MessageStream::new(&bytes).map_err(rerr)?.enumerate() {
        let m = m.map_err(rerr)?;
        let ch = match channels.get(&m.channel.id) {
            Some(c) => *c,
            None => {
                let schema = match &m.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(&werr)?,
                    None => 0,
                };
                let c = w
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(&werr)?;
                channels.insert(m.channel.id, c);
                c
            }
        };
        let mut data = m.data.into_owned();
        edit(i, &m.channel.topic, &mut data);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &data,
        )
        .map_err(&werr)?;
        n += 1;
    }
    w.finish().map_err(&werr)?;
    Ok(n)
}
