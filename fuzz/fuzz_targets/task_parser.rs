//! The task parser on arbitrary text: it must never panic, every error must carry a position inside
//! the text, and every accepted task must print to text that parses back to the same task.
#![no_main]

use bcbf::lang::{parse_task, print_task, Variables};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let vars = Variables::states(&["px", "py", "vx", "vy"])
        .with_vector("p", &["px", "py"])
        .with_vector("v", &["vx", "vy"]);
    match parse_task(text, &vars) {
        Ok(task) => {
            let printed = print_task(&task);
            let again = parse_task(&printed, &vars)
                .unwrap_or_else(|e| panic!("printed task does not parse: {printed}\n{e}"));
            assert_eq!(print_task(&again), printed, "round trip changed the task");
        }
        Err(e) => {
            let lines = text.split('\n').count().max(1);
            assert!(e.line >= 1 && e.line <= lines, "line {} of {lines}", e.line);
            assert!(e.column >= 1, "column {}", e.column);
            let _ = e.to_string();
        }
    }
});
