//! `slp bench ipc` runs every case to completion and reports ordered percentiles. No figure is
//! asserted (figures belong in benchmark reports); `figures` (ignored) prints the full run.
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

/// The full run: `cargo test --release -p slp --test ipc_bench figures -- --ignored --nocapture`
/// (`SLP_BENCH_SAMPLES` sets the samples).
#[test]
#[ignore = "a benchmark, not a test"]
fn figures() {
    if peer_args_from_env().is_some() {
        return;
    }
    let samples = std::env::var("SLP_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    let args = IpcArgs {
        samples,
        warmup: 2_000,
        json: true,
        only: std::env::var("SLP_BENCH_ONLY").ok(),
        pin: std::env::var("SLP_BENCH_PIN").as_deref() == Ok("1"),
    };
    let r = run_ipc(&args, &launcher()).unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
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

/// `slp bench loop` figures: `SLP_LOOP_SECONDS`, `SLP_LOOP_STRESS=1`.
#[test]
#[ignore = "a benchmark, not a test"]
fn loop_figures() {
    if peer_args_from_env().is_some() {
        return;
    }
    let seconds = std::env::var("SLP_LOOP_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let r = slp::cli::bench::run_loop(&slp::cli::bench::LoopArgs {
        seconds,
        stress: std::env::var("SLP_LOOP_STRESS").as_deref() == Ok("1"),
        no_rt: false,
        spin_us: 200,
        scenario: "three-boxes".into(),
        json: true,
    })
    .unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
