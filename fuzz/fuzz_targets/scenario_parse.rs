//! Scenario files come from users: any text must parse to a scenario or a `ScenarioError` whose
//! message renders, never a panic, and a line it names lies inside the text. What parses is
//! valid (`validate` agrees), and it writes back (`toml::to_string`) to a file that parses to the
//! same scenario. The same text read as a lab file (`LabScenario`): a lab file or an error with a
//! line inside the text; a scenario is always a lab file; a lab file writes back to itself.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_sim::scenario::{LabScenario, ScenarioError, Scenario};

fuzz_target!(|data: &[u8]| {
    // The loader reads files as UTF-8 (`read_to_string`): other bytes never reach the parser.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let lab = LabScenario::from_toml_str(text, "fuzz");
    match &lab {
        Ok(l) => {
            let written = l.to_toml().expect("a lab file serialises");
            match LabScenario::from_toml_str(&written, "fuzz") {
                Ok(back) => assert_eq!(&back, l, "written back as\n{written}"),
                Err(e) => panic!("a lab file written back does not parse: {e}\n{written}"),
            }
        }
        Err(e) => check_error(text, e),
    }
    match Scenario::from_toml_str(text, "fuzz") {
        Ok(s) => {
            assert_eq!(lab.as_ref().ok(), Some(&s.lab()), "a scenario is a lab file");
            if let Err(e) = s.validate() {
                panic!("a parsed scenario fails validation: {e}");
            }
            let written = toml::to_string(&s).expect("a scenario serialises");
            match Scenario::from_toml_str(&written, "other-name") {
                Ok(back) => assert_eq!(back, s, "written back as\n{written}"),
                Err(e) => panic!("a scenario written back does not parse: {e}\n{written}"),
            }
        }
        Err(e) => check_error(text, &e),
    }
});

/// An error's message renders, and a line it names lies inside the text (or just after it, for
/// a missing key at the end).
fn check_error(text: &str, e: &ScenarioError) {
    let msg = e.to_string();
    assert!(!msg.is_empty());
    let _ = e.field();
    if let Some(line) = e.line() {
        assert!(line >= 1 && line <= text.lines().count() + 1, "line {line}: {msg}");
    }
}
