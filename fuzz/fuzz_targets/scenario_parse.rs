//! Scenario files come from users: any text must parse to a scenario or a `ScenarioError` whose
//! message renders, never a panic, and a line it names lies inside the text. What parses is
//! valid (`validate` agrees), and it writes back (`toml::to_string`) to a file that parses to the
//! same scenario.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_sim::scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    // The loader reads files as UTF-8 (`read_to_string`): other bytes never reach the parser.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Scenario::from_toml_str(text, "fuzz") {
        Ok(s) => {
            if let Err(e) = s.validate() {
                panic!("a parsed scenario fails validation: {e}");
            }
            let written = toml::to_string(&s).expect("a scenario serialises");
            match Scenario::from_toml_str(&written, "other-name") {
                Ok(back) => assert_eq!(back, s, "written back as\n{written}"),
                Err(e) => panic!("a scenario written back does not parse: {e}\n{written}"),
            }
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.is_empty());
            let _ = e.field();
            // A reported line lies inside the text (or just after it, for a missing key at the end).
            if let Some(line) = e.line() {
                assert!(line >= 1 && line <= text.lines().count() + 1, "line {line}: {msg}");
            }
        }
    }
});
