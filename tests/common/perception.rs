//! A requester's side of a perception node under test: its request publisher and its answer
//! and object subscribers, on the typed topics.
#![allow(clippy::unwrap_used)]

use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use slp::runtime::ipc::messages::{ObjectListMsg, PerceptionAckMsg, PerceptionRequestMsg};
use slp::runtime::ipc::{Names, Svc, open_topic, topics};

/// The requester's ports: requests out, answers and object lists in.
pub struct Requester {
    /// Requests to the node.
    pub requests: Publisher<Svc, PerceptionRequestMsg, ()>,
    /// Its answers.
    pub acks: Subscriber<Svc, PerceptionAckMsg, ()>,
    /// Its object lists.
    pub objects: Subscriber<Svc, ObjectListMsg, ()>,
}

impl Requester {
    /// The ports on `node` under `names`. Panics when one cannot be opened.
    pub fn open(node: &Node<Svc>, names: &Names) -> Self {
        let requests = open_topic(node, names, topics::PERCEPTION_REQUEST)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let acks = open_topic(node, names, topics::PERCEPTION_ACK)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let objects = open_topic(node, names, topics::OBJECTS)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        Self {
            requests,
            acks,
            objects,
        }
    }
}
