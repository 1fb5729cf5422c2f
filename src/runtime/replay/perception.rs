//! The perception node's replay: for each recorded request, the scene its answer was rendered
//! from and the request in; the frames, the object list and the answer it publishes compared
//! with the recorded ones.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use slp_sim::scenario::Scenario;

use super::ReplayError;
use super::peers::{Out, fresh_names, subscriber, wait_for};
use super::recording::{Frame, Rec, Recording, peer_timeout, recorded_faults};
use super::report::{Divergence, PartReport, Tally, diverge};
use crate::runtime::ipc::messages::{
    FrameHeaderMsg, ObjectListMsg, PerceptionAckMsg, PerceptionRequestMsg, SimSceneMsg,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Shutdown, Svc, TopicKind, create_node};

/// The replayed planner and simulator as perception sees them.
struct Peer {
    requests: Out<PerceptionRequestMsg>,
    scenes: Out<SimSceneMsg>,
    objects: Subscriber<Svc, ObjectListMsg, ()>,
    acks: Subscriber<Svc, PerceptionAckMsg, ()>,
    frames: Subscriber<Svc, [u8], FrameHeaderMsg>,
}

/// What perception published after a request: its object lists and frames, and its answer
/// (none within the timeout).
struct Answer {
    objects: Vec<ObjectListMsg>,
    frames: Vec<Frame>,
    ack: Option<PerceptionAckMsg>,
}

impl Peer {
    fn open(
        node: &iceoryx2::node::Node<Svc>,
        names: &crate::runtime::ipc::Names,
    ) -> Result<Self, ReplayError> {
        Ok(Self {
            requests: Out::new(node, names, topics::PERCEPTION_REQUEST, 0)?,
            scenes: Out::new(node, names, topics::SIM_SCENE, 0)?,
            objects: subscriber(node, names, topics::OBJECTS)?,
            acks: subscriber(node, names, topics::PERCEPTION_ACK)?,
            frames: crate::runtime::record::open_frames(node, names)?
                .subscriber_builder()
                .create()
                .map_err(|e| ReplayError::Failed {
                    message: format!("frame subscriber: {e}"),
                })?,
        })
    }

    /// Takes the object lists and frames queued so far.
    fn drain_into(&self, a: &mut Answer) {
        while let Ok(Some(s)) = self.objects.receive() {
            a.objects.push(*s.payload());
        }
        while let Ok(Some(s)) = self.frames.receive() {
            a.frames.push((*s.user_header(), s.payload().to_vec()));
        }
    }

    /// Waits for the answer to request `seq` (the object list and the frame come before it).
    fn answer(&self, seq: u64, timeout: Duration) -> Answer {
        let asked = Instant::now();
        let mut a = Answer {
            objects: Vec::new(),
            frames: Vec::new(),
            ack: None,
        };
        let ack = loop {
            self.drain_into(&mut a);
            let mut found = None;
            while let Ok(Some(s)) = self.acks.receive() {
                if s.payload().seq == seq {
                    found = Some(*s.payload());
                }
            }
            if let Some(ack) = found {
                break Some(ack);
            }
            if asked.elapsed() > timeout {
                break None;
            }
            std::thread::sleep(Duration::from_micros(200));
        };
        a.ack = ack;
        self.drain_into(&mut a);
        a
    }
}

/// Replays the perception node: the recorded scenes and requests in, its object lists,
/// answers and frames compared.
///
/// # Errors
/// [`ReplayError::Failed`] when the services or the node cannot run.
pub fn replay_perception(rec: &Recording, scenario: &Scenario) -> Result<PartReport, ReplayError> {
    let start = Instant::now();
    let timeout = peer_timeout(&rec.meta);
    let names = fresh_names("perception")?;
    let node = create_node(&names, "replayer")?;
    let peer = Peer::open(&node, &names)?;
    let stop = Shutdown::new();
    let thread = {
        let names = names.clone();
        let stop = stop.clone();
        let s = scenario.clone();
        let faults = recorded_faults(&rec.meta)?;
        let seed = rec.meta.seed;
        let seeing = crate::runtime::nodes::perception::Seeing::of(
            &rec.meta.config.clone().unwrap_or_default(),
            timeout,
        );
        std::thread::Builder::new()
            .name("slp-replay-perception".into())
            .spawn(move || {
                crate::runtime::nodes::perception::run_sim_perception_with_faults(
                    &names, &stop, &s, None, seeing, &faults, seed,
                )
            })
            .map_err(|e| ReplayError::Failed {
                message: e.to_string(),
            })?
    };
    let mut tally = Tally::default();
    let result = compare_all(rec, &peer, timeout, &mut tally);
    stop.request();
    let outcome = thread.join();
    let divergence = result?;
    let result = match outcome {
        Ok(Ok(o)) => format!(
            "{} requests ({} observe, {} marker, {} calibrate), {} failed, {} frames",
            o.requests, o.observe, o.marker, o.calibrate, o.failures, o.frames
        ),
        Ok(Err(e)) => format!("the perception node failed: {e}"),
        Err(_) => "the perception thread panicked".to_owned(),
    };
    Ok(PartReport {
        part: "perception",
        compared: tally.compared,
        published: tally.published,
        divergence,
        result,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Every recorded request in turn, its scene first; the first divergence.
fn compare_all(
    rec: &Recording,
    peer: &Peer,
    timeout: Duration,
    tally: &mut Tally,
) -> Result<Option<Divergence>, ReplayError> {
    wait_for(timeout, "the perception node's subscribers", || {
        peer.requests.subscribed() && peer.scenes.subscribed()
    })?;
    let mut last_scene: Option<SimSceneMsg> = None;
    for r in &rec.requests {
        let seq = r.msg.seq;
        let recorded_ack = rec.perception_acks.iter().find(|a| a.msg.seq == seq);
        if let Some(s) = scene_for(rec, r, recorded_ack)
            && last_scene != Some(s.msg)
        {
            peer.scenes.send(s.msg)?;
            last_scene = Some(s.msg);
            tally.published += 1;
        }
        peer.requests.send(r.msg)?;
        tally.published += 1;
        let got = peer.answer(seq, timeout);
        let divergence = compare_frames(rec, seq, &got.frames, tally)
            .or_else(|| compare_list(rec, r, &got.objects, tally))
            .or_else(|| compare_ack(rec, r, recorded_ack, got.ack, timeout, tally));
        if divergence.is_some() {
            return Ok(divergence);
        }
    }
    Ok(None)
}

/// The scene snapshot the recorded answer was rendered from (the `sim/scene` message whose
/// stamp is the answer's frame stamp); otherwise the newest recorded before the request.
fn scene_for<'a>(
    rec: &'a Recording,
    r: &Rec<PerceptionRequestMsg>,
    recorded_ack: Option<&Rec<PerceptionAckMsg>>,
) -> Option<&'a Rec<SimSceneMsg>> {
    recorded_ack
        .filter(|a| a.msg.frame_stamp_ns != 0)
        .and_then(|a| {
            rec.scenes
                .iter()
                .find(|s| s.msg.stamp_ns == a.msg.frame_stamp_ns)
        })
        .or_else(|| rec.scenes.iter().rev().find(|s| s.index < r.index))
}

/// The frames published after request `seq`, each against the recorded frame of its number.
fn compare_frames(
    rec: &Recording,
    seq: u64,
    got: &[Frame],
    tally: &mut Tally,
) -> Option<Divergence> {
    let topic = rec.topic(TopicKind::CameraFrame);
    for (h, px) in got {
        tally.compared += 1;
        let Some(f) = rec.frames.iter().find(|f| f.msg.0.seq == h.seq) else {
            return Some(Divergence::at(
                None,
                topic,
                format!(
                    "request {seq}: perception published frame {} which the recording does not have",
                    h.seq
                ),
            ));
        };
        if f.msg.0 != *h {
            return Some(diverge(
                Some(f.index),
                topic,
                format!("request {seq}: frame {} header", h.seq),
                &f.msg.0,
                h,
            ));
        }
        let differing = f.msg.1.iter().zip(px).filter(|(a, b)| a != b).count();
        if differing > 0 || f.msg.1.len() != px.len() {
            return Some(Divergence::at(
                Some(f.index),
                topic,
                format!(
                    "request {seq}: frame {}: {differing} of {} pixels differ",
                    h.seq,
                    px.len()
                ),
            ));
        }
    }
    None
}

/// The object list answering request `r`, recorded and replayed.
fn compare_list(
    rec: &Recording,
    r: &Rec<PerceptionRequestMsg>,
    got: &[ObjectListMsg],
    tally: &mut Tally,
) -> Option<Divergence> {
    let seq = r.msg.seq;
    let topic = rec.topic(TopicKind::Objects);
    let recorded_list = rec.objects.iter().find(|o| o.msg.request_seq == seq);
    let got_list = got.iter().find(|o| o.request_seq == seq);
    match (recorded_list, got_list) {
        (Some(a), Some(b)) => {
            tally.compared += 1;
            (a.msg != *b).then(|| {
                diverge(
                    Some(a.index),
                    topic,
                    format!("the object list answering request {seq}"),
                    &a.msg,
                    b,
                )
            })
        }
        (Some(a), None) => Some(Divergence::at(
            Some(a.index),
            topic,
            format!("request {seq}: the recording has an object list, the replay none"),
        )),
        (None, Some(_)) => Some(Divergence::at(
            Some(r.index),
            topic,
            format!("request {seq}: the replay published an object list, the recording has none"),
        )),
        (None, None) => None,
    }
}

/// The answer to request `r`, recorded and replayed.
fn compare_ack(
    rec: &Recording,
    r: &Rec<PerceptionRequestMsg>,
    recorded: Option<&Rec<PerceptionAckMsg>>,
    got: Option<PerceptionAckMsg>,
    timeout: Duration,
    tally: &mut Tally,
) -> Option<Divergence> {
    let seq = r.msg.seq;
    let topic = rec.topic(TopicKind::PerceptionAck);
    match (recorded, got) {
        (Some(a), Some(b)) => {
            tally.compared += 1;
            (a.msg != b).then(|| {
                diverge(
                    Some(a.index),
                    topic,
                    format!("the answer to request {seq}"),
                    &a.msg,
                    &b,
                )
            })
        }
        (Some(a), None) => Some(Divergence::at(
            Some(a.index),
            topic,
            format!(
                "request {seq}: perception did not answer within {:.0} s",
                timeout.as_secs_f64()
            ),
        )),
        (None, Some(_)) => Some(Divergence::at(
            Some(r.index),
            topic,
            format!("request {seq}: the replay answered, the recording has no answer"),
        )),
        (None, None) => None,
    }
}
