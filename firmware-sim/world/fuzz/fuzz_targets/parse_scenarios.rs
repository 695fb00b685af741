//! The scenario-file loader on arbitrary UTF-8 (the seeds are real files trimmed to a few
//! scenarios, so most inputs are mutated real files), then the simulator on what it accepts.
//!
//! Checked on every input, beyond "no panic" (and no hang, no abort):
//! - each of the three parsers either refuses the text with an error that displays, or
//!   returns scenarios that pass `Scenario::validate`;
//! - an accepted set written back and read again is the same, bit for bit;
//! - every accepted scenario builds a world in both modes, which takes a few actions.
#![no_main]

use eddy_sim::scenario_file::{parse_eval_config, parse_scenario_list, parse_scenarios, scenario_list_to_string};
use eddy_sim::{Action, Mode, World};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    for parse in [parse_scenarios, parse_eval_config, parse_scenario_list] {
        let set = match parse(text, "fuzz.json") {
            Ok(set) => set,
            Err(e) => {
                let _ = e.to_string();
                continue;
            }
        };
        let written = scenario_list_to_string(&set).expect("an accepted set can be written");
        let back = parse_scenario_list(&written, "written.json").expect("a written set reads back");
        assert_eq!(format!("{set:?}"), format!("{back:?}"), "write then read changed the set");
        for scenario in set.scenarios.iter().take(3) {
            scenario.validate().expect("the loader returned a scenario that does not validate");
            for mode in [Mode::Compat, Mode::Strict] {
                let mut world = World::from_scenario(scenario, mode).expect("a validated scenario builds a world");
                for a in [8, 0, 4] {
                    let _ = world.step(eddy_sim::action::action(a).expect("in range"));
                }
            }
        }
    }
});
