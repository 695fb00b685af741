//! The multi-vessel scenario-file loader (issue 30 part 6) on arbitrary UTF-8 (the seeds are
//! files of eddy's own generator, so most inputs are mutated real files), then the world on
//! what it accepts.
//!
//! Checked on every input, beyond "no panic" (and no hang, no abort):
//! - `parse_multi_scenarios` either refuses the text with an error that names the file, or
//!   returns scenarios that pass `validate` and `check_starts`;
//! - an accepted set written back and read again is the same, bit for bit (Debug-equal);
//! - each of its first 2 scenarios builds a world in both modes, which resets, takes 2 steps
//!   of every active vessel and deactivates the finished ones, every observation finite.
#![no_main]

use eddy_sim::multi::{MultiWorld, parse_multi_scenarios, write_multi_scenarios};
use eddy_sim::{Mode, action};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let entries = match parse_multi_scenarios(text, "fuzz.json") {
        Ok(entries) => entries,
        Err(e) => {
            assert!(e.to_string().starts_with("fuzz.json: "), "the error names the file: {e}");
            return;
        }
    };
    assert!(!entries.is_empty(), "an accepted file has scenarios");
    let written = serde_json::to_string(&write_multi_scenarios(&entries)).expect("an accepted set can be written");
    let back = parse_multi_scenarios(&written, "written.json").expect("a written set reads back");
    assert_eq!(format!("{entries:?}"), format!("{back:?}"), "write then read changed the set");
    for entry in entries.iter().take(2) {
        let s = &entry.scenario;
        s.validate().expect("the loader returned a scenario that does not validate");
        s.check_starts().expect("the loader returned a scenario with overlapping starts");
        for mode in [Mode::Compat, Mode::Strict] {
            let mut world = MultiWorld::from_scenario(s, mode).expect("a validated scenario builds a world");
            for obs in world.reset() {
                assert!(obs.iter().all(|x| x.is_finite()), "a reset observation is not finite");
            }
            world.deactivate_finished();
            for a in [8, 0] {
                let actions = vec![Some(action(a).expect("in range")); s.vessels.len()];
                let steps = world.step(&actions).expect("one action per vessel");
                for step in &steps {
                    if let Some(obs) = &step.observation {
                        assert!(obs.iter().all(|x| x.is_finite()), "an observation is not finite");
                    }
                    assert!(step.reward.is_finite(), "a reward is not finite");
                }
                world.deactivate_finished();
            }
        }
    }
});
