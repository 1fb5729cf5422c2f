//! Criterion benches of the iceoryx2 payloads: encoding and decoding the library types, and one
//! publish + receive in one thread (no peer wake-up: the cost of the calls themselves).
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp::runtime::ipc::messages::{
    AfterTrajectory, ControlStatusMsg, JointStateMsg, TrajectoryMsg,
};
use slp::runtime::ipc::ports::Preloaned;
use slp::runtime::ipc::send_now;
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{Names, create_node, open_topic};
use slp_control::Trajectory;
use slp_control::controller::StepOutput;
use slp_control::interpolator::MAX_WAYPOINTS;
use slp_control::runner::{RunnerEvent, RunnerStatus};
use slp_hal::{ArmState, CartesianWaypoint, JointVec};

fn state() -> ArmState {
    ArmState {
        stamp_ns: 1,
        q_rad: JointVec::from_fn(|i, _| 0.1 * i as f64),
        ..ArmState::default()
    }
}

fn trajectory() -> Trajectory {
    let wps: Vec<CartesianWaypoint> = (0..MAX_WAYPOINTS)
        .map(|i| CartesianWaypoint {
            x_m: 0.4,
            y_m: 0.001 * i as f64,
            z_m: 0.1,
            yaw_rad: 0.0,
            t_s: 0.1 * i as f64,
        })
        .collect();
    Trajectory::new(1, &wps).unwrap()
}

fn encoding(c: &mut Criterion) {
    let s = state();
    c.bench_function("joint_state encode", |b| {
        b.iter(|| JointStateMsg::from_state(std::hint::black_box(&s), 7));
    });
    let m = JointStateMsg::from_state(&s, 7);
    c.bench_function("joint_state decode", |b| {
        b.iter(|| std::hint::black_box(&m).to_state());
    });
    let t = trajectory();
    c.bench_function("trajectory encode (64 waypoints)", |b| {
        b.iter(|| TrajectoryMsg::from_trajectory(std::hint::black_box(&t), AfterTrajectory::Hold));
    });
    let tm = TrajectoryMsg::from_trajectory(&t, AfterTrajectory::Hold);
    c.bench_function("trajectory decode + validate (64 waypoints)", |b| {
        b.iter(|| std::hint::black_box(&tm).to_trajectory().unwrap());
    });
    let rs = RunnerStatus {
        tick: 1,
        state: s,
        output: StepOutput::default(),
        overruns: 0,
        event: Some(RunnerEvent::Done { seq: 1 }),
    };
    let mut st = ControlStatusMsg::default();
    c.bench_function("control status update", |b| {
        b.iter(|| st.update(std::hint::black_box(&rs)));
    });
}

fn publish_receive(c: &mut Criterion) {
    let names = Names::new(&format!("crit{}", std::process::id())).unwrap();
    let node = create_node(&names, "bench").unwrap();
    let svc = open_topic::<JointStateMsg>(&node, &names, topics::JOINT_STATE).unwrap();
    let publ = svc.publisher_builder().create().unwrap();
    let sub = svc.subscriber_builder().create().unwrap();
    let m = JointStateMsg::from_state(&state(), 1);
    c.bench_function("joint_state loan+send+receive (ipc_threadsafe)", |b| {
        b.iter(|| {
            assert!(send_now(&publ, m));
            std::hint::black_box(sub.receive().unwrap().map(|s| s.payload().tick));
        });
    });
    let mut pre = Preloaned::new(publ);
    c.bench_function("joint_state preloaned send+receive (ipc_threadsafe)", |b| {
        b.iter(|| {
            assert!(pre.send(m));
            std::hint::black_box(sub.receive().unwrap().map(|s| s.payload().tick));
        });
    });
}

criterion_group!(benches, encoding, publish_receive);
criterion_main!(benches);
