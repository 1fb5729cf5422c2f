//! Recordings come from other runs and other machines (`slp replay FILE.mcap`): any bytes must
//! read to a recording or a `BadFile` error that names the file and renders, never a panic, a
//! hang or an allocation of what a corrupted length asks for. The first byte picks the input:
//! - even: the rest is the file, as `slp replay` reads it (`recording_from_bytes`: magic, every
//!   CRC and record length, then the messages);
//! - odd: the rest is a list of messages, each `[topic] [length, u16 le] [bytes]`, written into
//!   a well-formed MCAP file (chunked, both CRCs; uncompressed, which is faster to fuzz: the
//!   even inputs have the recorder's zstd chunks) on the run topic
//!   (topic 0), the recorded instance `fuzz`'s topics (1..=11, in `RUN_TOPICS` order) or a
//!   foreign one (others), so the decoding behind the CRCs is fuzzed too.
//!
//! What reads is consistent: a run description of this format first, message counts per topic
//! that add up to the messages, each decoded message's index inside the file and in file order,
//! camera frames with exactly their pixels, and every payload writes back (`Wire::to_bytes`) to
//! bytes that decode to the same bytes. The recorded scenario is then rebuilt and checked as
//! the replay does (`scenario_of`): a scenario or an error, never a panic.
//!
//! Seeds: the first messages of each topic of a one-box `slp run --record` (with the run's
//! summary), in both forms.
#![no_main]

use std::collections::BTreeMap;
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use slp::runtime::record::wire::Wire;
use slp::runtime::record::{FORMAT, RUN_TOPIC, RUN_TOPICS};
use slp::runtime::replay::{Rec, ReplayError, recording_from_bytes, scenario_of};

/// The messages of an odd input in a well-formed MCAP file.
fn well_formed(mut rest: &[u8]) -> Option<Vec<u8>> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .chunk_size(Some(4096))
        .create(std::io::Cursor::new(Vec::new()))
        .ok()?;
    let mut channels = vec![w.add_channel(0, RUN_TOPIC, "json", &BTreeMap::new()).ok()?];
    for t in RUN_TOPICS {
        let topic = format!("slp/fuzz/{}", t.path());
        channels.push(
            w.add_channel(0, &topic, "x-slp-repr-c-le", &BTreeMap::new())
                .ok()?,
        );
    }
    channels.push(w.add_channel(0, "/other", "json", &BTreeMap::new()).ok()?);
    let mut seq = 0u32;
    while let [t, l0, l1, tail @ ..] = rest {
        let n = usize::from(u16::from_le_bytes([*l0, *l1])).min(tail.len());
        let (data, next) = tail.split_at(n);
        rest = next;
        seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channels[usize::from(*t).min(channels.len() - 1)],
            sequence: seq,
            log_time: u64::from(seq),
            publish_time: u64::from(seq),
        };
        w.write_to_known_channel(&header, data).ok()?;
    }
    w.finish().ok()?;
    Some(w.into_inner().into_inner())
}

fn consistent<T: Wire>(recs: &[Rec<T>], messages: usize) {
    let mut last = None;
    for r in recs {
        assert!(r.index < messages, "index {} of {messages}", r.index);
        assert!(last.is_none_or(|l| l < r.index), "out of file order");
        last = Some(r.index);
        let bytes = r.msg.to_bytes();
        assert_eq!(bytes.len(), T::SIZE);
        let back = T::from_bytes(&bytes).expect("written bytes decode");
        assert_eq!(back.to_bytes(), bytes, "a {} does not write back", T::TYPE);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let file;
    let bytes = if mode % 2 == 0 {
        rest
    } else {
        match well_formed(rest) {
            Some(f) => {
                file = f;
                &file
            }
            None => return,
        }
    };
    let path = Path::new("fuzz.mcap");
    let rec = match recording_from_bytes(bytes, path) {
        Ok(rec) => rec,
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with("fuzz.mcap: "), "{msg}");
            assert!(matches!(e, ReplayError::BadFile { .. }), "{e:?}");
            return;
        }
    };
    assert_eq!(rec.meta.format, FORMAT);
    assert_eq!(rec.counts.values().sum::<u64>(), rec.messages as u64);
    consistent(&rec.trajectories, rec.messages);
    consistent(&rec.requests, rec.messages);
    consistent(&rec.traj_acks, rec.messages);
    consistent(&rec.joints, rec.messages);
    consistent(&rec.statuses, rec.messages);
    consistent(&rec.objects, rec.messages);
    consistent(&rec.perception_acks, rec.messages);
    consistent(&rec.scenes, rec.messages);
    for f in &rec.frames {
        assert!(f.index < rec.messages);
        assert_eq!(f.msg.1.len(), f.msg.0.byte_len());
    }
    if let Err(e) = scenario_of(path, &rec.meta, None) {
        assert!(!e.to_string().is_empty());
    }
});
