//! Real-time discipline of the iceoryx2 ports: the control thread's `CommandSource::poll` and
//! `StatusSink::publish` over iceoryx2 allocate nothing once connected. A counting global
//! allocator counts the allocations made by the calling thread while armed.
#![allow(clippy::unwrap_used)]

use slp_hal::alloc_count::CountingAlloc;

use slp::runtime::ipc::events::{CONTROL_RELAY_EVENT, RelayWake, listener, wait_on};
use slp::runtime::ipc::messages::{
    ControlCommandKind, ControlCommandMsg, ControlStatusMsg, JointStateMsg,
};
use slp::runtime::ipc::ports::{IpcCommands, IpcStatus, status_relay};
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{Names, Shutdown, create_node, open_topic};
use slp_control::RobotModel;
use slp_control::controller::StepOutput;
use slp_control::kinematics::Kinematics;
use slp_control::runner::{CommandSource, RunnerCommand, RunnerEvent, RunnerStatus, StatusSink};
use slp_hal::{ArmState, JointVec};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn armed<R>(f: impl FnOnce() -> R) -> (R, u64) {
    slp_hal::alloc_count::counting(f)
}

#[test]
fn control_ports_allocate_nothing() {
    let names = Names::new(&format!("t{}-rtalloc", std::process::id())).unwrap();
    let node = create_node(&names, "control").unwrap();
    let kin = Kinematics::new(&RobotModel::lwa3().unwrap());
    let (tx, rx) = crossbeam_channel::bounded(8);
    let mut commands = IpcCommands::new(&node, &names, rx, Shutdown::new()).unwrap();
    let (sink, mut relay) = status_relay(IpcStatus::new(&node, &names, kin).unwrap(), 4096);
    // The control thread wakes the io thread after a status: that notifier must not allocate
    // either.
    let relay_listener = listener(&node, &names, CONTROL_RELAY_EVENT).unwrap();
    let mut sink = sink.with_wake(RelayWake::new(&node, &names).unwrap());

    // Peers on every topic, so the ports really deliver.
    let peer = create_node(&names, "peer").unwrap();
    let cmd_pub = open_topic::<ControlCommandMsg>(&peer, &names, topics::CONTROL_COMMAND)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let js_sub = open_topic::<JointStateMsg>(&peer, &names, topics::JOINT_STATE)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let st_sub = open_topic::<ControlStatusMsg>(&peer, &names, topics::CONTROL_STATUS)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();

    let mut status = RunnerStatus {
        tick: 0,
        state: ArmState {
            q_rad: JointVec::from_fn(|i, _| 0.2 * i as f64),
            ..ArmState::default()
        },
        output: StepOutput::default(),
        overruns: 0,
        event: None,
    };
    // Warm up: the first sends and receives set up the connections.
    for _ in 0..10 {
        assert!(sink.publish(&status));
        let _ = commands.poll();
    }
    assert!(relay.drain());
    cmd_pub
        .send_copy(ControlCommandMsg::new(1, ControlCommandKind::StopWhenIdle))
        .unwrap();
    tx.send(RunnerCommand::StopWhenIdle).unwrap();

    // The notification reaches the listener (the io thread's wake-up works).
    assert!(wait_on(&relay_listener, std::time::Duration::from_secs(5)));
    // The io thread's half, as in the control node: drain, then sleep on the listener. It
    // runs on its own thread, so its allocations (iceoryx2's loans) are not counted.
    let io = std::thread::spawn(move || {
        let mut wakeups = 0u64;
        while relay.drain() {
            if wait_on(&relay_listener, std::time::Duration::from_millis(50)) {
                wakeups += 1;
            }
        }
        (relay, wakeups)
    });
    let ((published, polled), allocations) = armed(|| {
        let mut published = 0;
        let mut polled = 0;
        for tick in 1..=2_000u64 {
            status.tick = tick;
            status.event = (tick % 500 == 0).then_some(RunnerEvent::Done { seq: tick });
            published += u64::from(sink.publish(&status));
            while commands.poll().is_some() {
                polled += 1;
            }
            // A tick's worth of rest now and then, so the io thread drains and sleeps and the
            // next status's notification goes out again.
            if tick % 8 == 0 {
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
        }
        (published, polled)
    });
    drop(sink);
    let (mut relay, wakeups) = io.join().unwrap();
    assert_eq!(allocations, 0, "the control ports allocated");
    assert!(wakeups > 0, "the control thread never woke the io thread");
    assert_eq!(published, 2_000);
    assert_eq!(polled, 2, "the channel's and the subscriber's command");
    assert!(!relay.drain(), "the sink is gone");
    assert!(js_sub.receive().unwrap().is_some());
    let mut last = None;
    while let Some(s) = st_sub.receive().unwrap() {
        last = Some(*s.payload());
    }
    assert_eq!(last.unwrap().last_done_seq, 2_000);
}

/// A canary: iceoryx2 0.10 allocates per loaned sample, which is why the control thread's
/// statuses go through a relay. If this fails, a newer iceoryx2 stopped allocating and the relay
/// can go.
#[test]
fn iceoryx2_publish_allocates_so_statuses_are_relayed() {
    let names = Names::new(&format!("t{}-canary", std::process::id())).unwrap();
    let node = create_node(&names, "canary").unwrap();
    let svc = open_topic::<JointStateMsg>(&node, &names, topics::JOINT_STATE).unwrap();
    let p = svc.publisher_builder().create().unwrap();
    let s = svc.subscriber_builder().create().unwrap();
    for _ in 0..10 {
        assert!(slp::runtime::ipc::send_now(&p, JointStateMsg::default()));
        while s.receive().unwrap().is_some() {}
    }
    let (_, sent) = armed(|| slp::runtime::ipc::send_now(&p, JointStateMsg::default()));
    let (_, received) = armed(|| s.receive().unwrap().map(|x| x.payload().tick));
    assert_eq!(
        received, 0,
        "receiving allocates: commands would need a relay too"
    );
    assert!(
        sent > 0,
        "iceoryx2 no longer allocates per sample: publish from the control thread"
    );
}
