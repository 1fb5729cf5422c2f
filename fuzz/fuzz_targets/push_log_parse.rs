//! Push logs come from other tools and other machines: any text must parse to pushes or a
//! `PushLogError` whose message renders, never a panic; a line it names lies inside the text.
//! What parses writes back (`to_jsonl`) to a log that parses to the same pushes, and each push
//! becomes the planner's logged push or a `PlannerError`, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_planner::push_log::{PushLogError, parse, to_jsonl};
use slp_planner::{BoxSize, logged_push};

fuzz_target!(|data: &[u8]| {
    // The reader takes files as UTF-8 (`read_to_string`): other bytes never reach the parser.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match parse(text) {
        Ok(pushes) => {
            let written = to_jsonl(&pushes).expect("parsed pushes write back");
            assert_eq!(parse(&written).expect("written back parses"), pushes);
            for p in &pushes {
                let _ = logged_push(
                    p.start.into(),
                    BoxSize::new(p.size.length_m, p.size.breadth_m),
                    p.pusher.radius_m,
                    &p.pusher.path,
                    0.3,
                );
            }
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            let lines = text.lines().count().max(1);
            match e {
                PushLogError::Syntax { line, .. } | PushLogError::Value { line, .. } => {
                    assert!((1..=lines).contains(&line), "line {line} of {lines}");
                }
                _ => {}
            }
        }
    }
});
