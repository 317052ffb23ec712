//! Any text into the scenario parser: it returns a scenario or an error, never panics.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match agents::scenario::parse("fuzz.toml", text) {
        Ok(s) => {
            assert!(
                s.plan.agents() >= 2,
                "a valid scenario has a leader and a follower"
            );
            assert_eq!(s.initial.len(), s.plan.agents());
        }
        Err(e) => {
            // The message is what the user reads: formatting it must not panic either.
            assert!(!e.to_string().is_empty());
        }
    }
});
