//! The task parser on arbitrary text (`checks::task_parser`).
#![no_main]

#[path = "checks.rs"]
mod checks;

libfuzzer_sys::fuzz_target!(|data: &[u8]| checks::task_parser(data));
