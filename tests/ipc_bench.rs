//! `slp bench ipc` runs every case to completion and reports ordered percentiles. No figure is
//! asserted: the figures are `slp bench ipc`'s and `slp bench loop`'s (README, Commands).
//! The second process is this test binary re-invoked on the `peer` test.
#![allow(clippy::unwrap_used)]

use slp::cli::bench::{
    IpcArgs, Job, PeerLauncher, Wait, parse_peer_args, peer_args_from_env, run_ipc, run_peer,
};

/// The echo process: runs only when `SLP_BENCH_PEER` is set.
#[test]
fn peer() {
    if let Some(p) = peer_args_from_env() {
        run_peer(&p).unwrap();
    }
}

fn launcher() -> PeerLauncher {
    PeerLauncher {
        program: std::env::current_exe().unwrap(),
        args: ["--exact", "peer", "--nocapture", "--test-threads=1"]
            .map(String::from)
            .to_vec(),
        append_peer_args: false,
    }
}

#[test]
fn every_case_runs_and_reports_ordered_percentiles() {
    if peer_args_from_env().is_some() {
        return;
    }
    let args = IpcArgs {
        samples: 300,
        warmup: 20,
        json: true,
        only: None,
        pin: false,
    };
    let r = run_ipc(&args, &launcher()).unwrap();
    assert_eq!(r.cases.len(), 13);
    // Every figure the issue asks for: threads and processes, busy and WaitSet, crossbeam spin
    // and blocking.
    let has = |transport: &str, between: &str, wait: Wait| {
        r.cases
            .iter()
            .any(|c| c.transport == transport && c.between == between && c.wait == wait)
    };
    for (t, b) in [
        ("iceoryx2", "threads"),
        ("iceoryx2", "processes"),
        ("crossbeam", "threads"),
    ] {
        assert!(has(t, b, Wait::Busy), "{t} {b} busy");
        assert!(has(t, b, Wait::Event), "{t} {b} event");
    }
    assert!(r.cases.iter().any(|c| c.job == Job::Transport));
    assert!(r.cases.iter().any(|c| c.job == Job::Copy));
    for c in &r.cases {
        assert_eq!(c.samples, 300, "{}", c.name);
        assert!(c.min_us <= c.p50_us, "{}", c.name);
        assert!(c.p50_us <= c.p90_us && c.p90_us <= c.p99_us, "{}", c.name);
        assert!(c.p99_us <= c.p999_us && c.p999_us <= c.max_us, "{}", c.name);
    }
    serde_json::to_string(&r).unwrap();
}

#[test]
fn peer_arguments_from_the_environment_are_checked() {
    let p = parse_peer_args("bench1 event trajectory copy").unwrap();
    assert_eq!(p.instance, "bench1");
    assert_eq!(p.wait, Wait::Event);
    assert_eq!(p.job, Job::Copy);
    for bad in [
        "",
        "bench1",
        "bench1 busy",
        "bench1 busy joint-state",
        "bench1 sleepy joint-state copy",
        "bench1 busy pose copy",
        "bench1 busy joint-state teleport",
        "bench1 busy joint-state copy extra",
        "\u{0} \u{1} \u{2} \u{3}",
    ] {
        assert!(parse_peer_args(bad).is_none(), "{bad:?}");
    }
}

#[test]
fn loop_bench_runs() {
    if peer_args_from_env().is_some() {
        return;
    }
    let r = slp::cli::bench::run_loop(&slp::cli::bench::LoopArgs {
        seconds: 0.2,
        stress: true,
        no_rt: true,
        spin_us: 200,
        scenario: "three-boxes".into(),
        json: true,
    })
    .unwrap();
    assert_eq!(r.ticks, 200);
    assert!(r.stress_threads >= 1);
    assert!(r.compute.p50_us <= r.compute.max_us);
    assert!(
        slp::cli::bench::run_loop(&slp::cli::bench::LoopArgs {
            seconds: -1.0,
            stress: false,
            no_rt: true,
            spin_us: 0,
            scenario: "three-boxes".into(),
            json: true,
        })
        .is_err()
    );
}
