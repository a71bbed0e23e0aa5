//! The scenario loader on arbitrary text (`checks::scenario_loader`).
#![no_main]

#[path = "checks.rs"]
mod checks;

libfuzzer_sys::fuzz_target!(|data: &[u8]| checks::scenario_loader(data));
