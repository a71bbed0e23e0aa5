//! The whole `run` path on small scenarios (`checks::run_path`): load, build the filter, simulate
//! and monitor.
#![no_main]

#[path = "checks.rs"]
mod checks;

libfuzzer_sys::fuzz_target!(|data: &[u8]| checks::run_path(data));
