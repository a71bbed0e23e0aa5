//! The scenario loader on arbitrary text: it must never panic. Accepted scenarios must also build a
//! safety filter (or return its error) without panicking.
#![no_main]

use bcbf::filter::SafetyFilter;
use bcbf::scenario::Scenario;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(scenario) = Scenario::from_toml::<&str>(text, "fuzz.toml", &[]) {
        let _ = scenario.initial_violations();
        let _ = SafetyFilter::new(
            scenario.plant.as_ref(),
            scenario.task.clone(),
            scenario.settings.clone(),
            scenario.bounds.clone(),
        );
    }
});
