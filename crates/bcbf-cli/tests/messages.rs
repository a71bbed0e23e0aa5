//! The messages a user reads when a command is given wrongly: in the user's terms, one line where
//! one line says it, and about the thing the user gave (a trace has columns, not a model).

use std::path::PathBuf;
use std::process::{Command, Output};

fn bcbf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small trace over [0, 6] s with columns `t, px, py`.
fn trace(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bcbf-messages-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("trace.csv");
    std::fs::write(&path, "t,px,py\n0,0,0\n3,1,1\n6,2,2\n").unwrap();
    path
}

/// `bcbf monitor TRACE` alone says that a task is needed, with an example of each way to give one.
#[test]
fn monitor_without_a_task_shows_both_ways_to_give_one() {
    let path = trace("no-task");
    let trace = path.to_str().unwrap();
    let o = bcbf(&["monitor", trace]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.starts_with("bcbf: error: monitor needs a task: give it as text with --task or take a scenario's with --scenario, e.g.\n"),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "\n  bcbf monitor {trace} --task 'G[0,6] (norm(p - [5,2])^2 >= 1.5^2)'\n"
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "\n  bcbf monitor {trace} --scenario scenarios/paper.toml"
        )),
        "{err}"
    );
    // The example task is one the trace's columns can take.
    let o = bcbf(&[
        "monitor",
        trace,
        "--task",
        "G[0,6] (norm(p - [5,2])^2 >= 1.5^2)",
    ]);
    assert_ne!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// `monitor --task` names the trace's columns where a name is unknown or taken.
#[test]
fn monitor_task_messages_speak_of_the_traces_columns() {
    let path = trace("columns");
    let trace = path.to_str().unwrap();
    let cases = [
        (
            "G[0,1] (q >= 0)",
            "--task: line 1, column 9: unknown variable `q`; the trace's columns are px, py and its named vectors are p = [px, py]",
        ),
        (
            "let px = 1; G[0,1] (py >= 0)",
            "--task: line 1, column 5: `px` is a column of the trace; give the `let` another name",
        ),
        (
            "let p = 1; G[0,1] (py >= 0)",
            "--task: line 1, column 5: `p` is a named vector of the trace's columns; give the `let` another name",
        ),
    ];
    for (task, expected) in cases {
        let o = bcbf(&["monitor", trace, "--task", task]);
        assert_eq!(o.status.code(), Some(2), "{task}");
        let err = stderr(&o);
        assert!(err.contains(expected), "{task}: {err}");
        assert!(!err.contains("model"), "{task}: {err}");
    }
}
