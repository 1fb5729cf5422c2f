//! `slp run --record` and `slp replay`, through the binary: a recorded one-box mission is valid
//! MCAP with every topic of the run and no loss, its replay re-runs perception and the planner
//! and matches; the same recording with one box of one object list moved by 1 cm diverges at
//! that message (and the planner, fed the moved box, publishes a different plan); files that
//! are not recordings (garbage, truncated, empty, MCAP of something else, missing) are refused
//! with exit status 2 and a sentence.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::slp;

use slp::runtime::ipc::messages::ObjectListMsg;
use slp::runtime::record::wire::Wire;

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("slp-record-{}-{name}", std::process::id()))
}

fn replay_json(file: &Path) -> (Option<i32>, serde_json::Value, String) {
    let o = slp(&["replay", "--json", file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    let v = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("replay printed no JSON ({e}): {err}"));
    (o.status.code(), v, err)
}

/// Messages per topic suffix (below `slp/<instance>/`), read with the mcap crate's reader.
fn topic_counts(file: &Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(file).unwrap();
    let mut out = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let t = m.channel.topic.clone();
        let key = t.splitn(3, '/').nth(2).unwrap_or(&t).to_owned();
        *out.entry(key).or_insert(0) += 1;
    }
    out
}

#[test]
fn a_recorded_run_replays_exactly_and_a_moved_box_is_found() {
    let file = tmp("one-box.mcap");
    // With two injected faults, which the recording lists and the replay applies again: occluded
    // frames (perception is asked again) and a bad trajectory instead of the first push.
    let o = slp(&[
        "run",
        "--scenario",
        "one-box",
        "--json",
        "--no-report",
        "--record",
        file.to_str().unwrap(),
        "--fault",
        "camera-occlude:3",
        "--fault",
        "bad-trajectory",
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "slp run failed: {err}");
    let run_json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        run_json["control"]["trajectories_refused"], 1,
        "{run_json:#}"
    );
    let run: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(run["success"], true, "{run:#}");
    assert!(
        err.contains("recorded ") && !err.contains("WARNING"),
        "{err}"
    );

    // Every topic of the run is there, in the numbers the run itself implies.
    let counts = topic_counts(&file);
    let pushes = run["pushes"].as_u64().unwrap();
    for t in [
        "joint_state",
        "tool_pose",
        "control/status",
        "trajectory",
        "trajectory/ack",
        "perception/request",
        "perception/ack",
        "objects",
        "sim/scene",
        "camera/frame",
    ] {
        assert!(
            counts.get(t).copied().unwrap_or(0) > 0,
            "no {t}: {counts:?}"
        );
    }
    assert_eq!(counts["joint_state"], counts["tool_pose"], "{counts:?}");
    // The decisions also in JSON, one for one.
    for t in [
        "trajectory",
        "perception/request",
        "objects",
        "perception/ack",
    ] {
        assert_eq!(counts[t], counts[&format!("{t}.json")], "{t}: {counts:?}");
    }
    assert_eq!(counts["trajectory"], counts["trajectory/ack"], "{counts:?}");
    assert_eq!(
        counts["perception/request"], counts["perception/ack"],
        "{counts:?}"
    );
    // One object list per observe request; a joint state for every control tick, none
    // missing (heartbeats repeat a tick).
    let bytes = std::fs::read(&file).unwrap();
    let mut observes = 0u64;
    let mut ticks = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic.ends_with("/perception/request") {
            let r = slp::runtime::ipc::messages::PerceptionRequestMsg::from_bytes(&m.data).unwrap();
            observes += u64::from(r.kind == 1);
        } else if m.channel.topic.ends_with("/joint_state") {
            ticks.insert(
                slp::runtime::ipc::messages::JointStateMsg::from_bytes(&m.data)
                    .unwrap()
                    .tick,
            );
        }
    }
    assert_eq!(counts["objects"], observes, "{counts:?}");
    let (lo, hi) = (*ticks.first().unwrap(), *ticks.last().unwrap());
    assert_eq!(ticks.len() as u64, hi - lo + 1, "ticks {lo}..={hi}");
    assert!(counts["joint_state"] >= ticks.len() as u64);
    // The run's simulated time in ticks of 1 ms (the loop ticks on a little while it stops).
    let sim_ticks = (run["sim_time_s"].as_f64().unwrap() * 1000.0).round() as u64;
    assert!(
        hi >= sim_ticks && hi < sim_ticks + 1000,
        "last tick {hi}, sim time {sim_ticks} ms"
    );

    // The replay: perception and the planner reproduce every output.
    let (code, rep, err) = replay_json(&file);
    assert_eq!(code, Some(0), "{rep:#}\n{err}");
    assert_eq!(rep["matched"], true);
    assert_eq!(rep["recorded_lost"], 0);
    let perception = &rep["perception"];
    let planner = &rep["planner"];
    assert!(perception["divergence"].is_null(), "{perception:#}");
    assert!(planner["divergence"].is_null(), "{planner:#}");
    assert_eq!(
        planner["compared"].as_u64().unwrap(),
        counts["trajectory"] + counts["perception/request"]
    );
    assert_eq!(
        perception["compared"].as_u64().unwrap(),
        counts["perception/ack"] + counts["objects"] + counts["camera/frame"]
    );
    let result = planner["result"].as_str().unwrap();
    assert!(
        result.contains(&format!("{pushes} pushes")) && result.contains("succeeded"),
        "{result}"
    );

    // Tamper: the first object list after the survey, box 0 moved 1 cm in x.
    let tampered = tmp("one-box-moved.mcap");
    let mut seen = 0;
    let mut moved_index = None;
    let mut moved_x = 0.0;
    slp::runtime::record::rewrite(&file, &tampered, |i, topic, data| {
        if topic.ends_with("/objects") {
            seen += 1;
            if seen == 2 {
                let mut m = ObjectListMsg::from_bytes(data).unwrap();
                m.objects[0].pose[0] += 0.01;
                moved_x = m.objects[0].pose[0];
                *data = m.to_bytes();
                moved_index = Some(i);
            }
        }
    })
    .unwrap();
    let moved_index = moved_index.expect("the recording has a second object list");
    let (code, rep, err) = replay_json(&tampered);
    assert_eq!(code, Some(1), "{rep:#}\n{err}");
    assert_eq!(rep["matched"], false);
    // Perception sees the box where it was: the divergence is that list, that field.
    let d = &rep["perception"]["divergence"];
    assert_eq!(d["index"].as_u64(), Some(moved_index as u64), "{d:#}");
    assert!(d["topic"].as_str().unwrap().ends_with("/objects"), "{d:#}");
    let fields = d["fields"].as_array().unwrap();
    assert_eq!(fields.len(), 1, "{d:#}");
    assert_eq!(fields[0]["field"], "objects[0].pose[0]");
    assert_eq!(fields[0]["recorded"], format!("{moved_x:?}"));
    // The planner, told the box is elsewhere, plans another push than the recorded one.
    let d = &rep["planner"]["divergence"];
    assert!(!d.is_null(), "{:#}", rep["planner"]);
    assert!(
        d["topic"].as_str().unwrap().ends_with("/trajectory"),
        "{d:#}"
    );

    // The text report says the same (perception alone: it is the part that names the list).
    let o = slp(&["replay", "--only", "perception", tampered.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text.contains("DIVERGED") && text.contains("objects[0].pose[0]"),
        "{text}"
    );

    // Cut short: the file ends mid-record.
    let cut = tmp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let o = slp(&["replay", cut.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("truncated or corrupted"), "{err}");
    // Corrupted: 4 KiB zeroed at each of nine places, wherever they fall (a chunk's compressed
    // data, a chunk's length, a message index the stream skips, the summary). A zeroed message
    // index once replayed as a match, and a zeroed chunk length aborted on an allocation of
    // exabytes: every one is now refused by the checksums before a message is read.
    for k in 1..=9 {
        let mut bad = bytes.clone();
        let at = (bad.len() - 4096) * k / 9;
        bad[at..at + 4096].fill(0);
        std::fs::write(&cut, &bad).unwrap();
        let o = slp(&["replay", cut.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "zeroed at {at}: {err}");
        assert!(
            err.contains("truncated or corrupted"),
            "zeroed at {at}: {err}"
        );
    }
    for f in [&file, &tampered, &cut] {
        let _ = std::fs::remove_file(f);
    }
}

#[test]
fn files_that_are_not_recordings_are_refused() {
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let garbage = dir.join("garbage.mcap");
    std::fs::write(
        &garbage,
        b"this is not a log at all, just some text\n".repeat(40),
    )
    .unwrap();
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let magic_only = dir.join("magic.mcap");
    let mut m = b"\x89MCAP0\r\n".to_vec();
    m.extend((0..500u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
    std::fs::write(&magic_only, &m).unwrap();
    // Valid MCAP, but not an slp recording.
    let foreign = dir.join("foreign.mcap");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&foreign).unwrap());
        let mut w = mcap::Writer::new(f).unwrap();
        let ch = w
            .add_channel(0, "/chatter", "json", &BTreeMap::new())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 1,
                log_time: 1,
                publish_time: 1,
            },
            br#"{"data":"hello"}"#,
        )
        .unwrap();
        w.finish().unwrap();
    }
    let missing = dir.join("missing.mcap");
    for (f, says) in [
        (&garbage, "not an MCAP file"),
        (&empty, "not an MCAP file"),
        (&magic_only, "truncated or corrupted"),
        (&foreign, "not an slp recording"),
        (&missing, "cannot read"),
    ] {
        let o = slp(&["replay", f.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", f.display());
        assert!(err.contains(says), "{}: {err}", f.display());
        assert!(o.stdout.is_empty(), "{}", f.display());
    }
    // A recording that cannot be written stops the run before any node starts.
    let nowhere = dir.join("no-such-dir").join("x.mcap");
    let o = slp(&[
        "run",
        "--scenario",
        "one-box",
        "--no-report",
        "--record",
        nowhere.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("recording to") && err.contains("x.mcap"),
        "{err}"
    );
    // The scripted bring-up has no planner to record.
    let o = slp(&["run", "--scripted", "--record", nowhere.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}
