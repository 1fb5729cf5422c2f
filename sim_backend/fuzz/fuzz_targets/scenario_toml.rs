//! Scenario files come from users: any bytes must give `Ok` or an `Err` whose message renders,
//! never a panic, and a reported line must lie inside the text.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_sim::scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Scenario::from_toml_str(text, "fuzz") {
        Ok(s) => {
            // A scenario that loads also validates, and serializes to a file that loads again.
            assert!(s.validate().is_ok());
            if let Ok(again) = toml::to_string(&s) {
                let back = Scenario::from_toml_str(&again, "fuzz");
                assert!(back.is_ok(), "{again}");
            }
        }
        Err(e) => {
            let _ = e.to_string();
            if let Some(line) = e.line() {
                assert!(line >= 1 && line <= text.lines().count() + 1);
            }
        }
    }
});
