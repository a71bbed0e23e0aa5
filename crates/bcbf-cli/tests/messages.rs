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

/// The paper scenario with `from` replaced by `to`, in a file of its own.
fn edited_paper(name: &str, from: &str, to: &str) -> PathBuf {
    let source =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper.toml");
    let text = std::fs::read_to_string(source).unwrap();
    assert!(
        text.contains(from),
        "`{from}` is not in scenarios/paper.toml"
    );
    let dir = std::env::temp_dir().join(format!("bcbf-messages-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("edited.toml");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}

/// A wrong value given with `--set` is one line in the user's terms: what the key must be and
/// the value as typed, never serde's Rust types (`expected usize`) nor a blank line.
#[test]
fn set_values_of_the_wrong_kind_say_what_the_key_must_be() {
    let cases = [
        (
            "controller.stages=abc",
            "`controller.stages` must be a whole number ≥ 1, got `abc`",
        ),
        (
            "controller.stages=-3",
            "`controller.stages` must be a whole number ≥ 1, got `-3`",
        ),
        ("controller.dt=fast", "`controller.dt` must be a number, got `fast`"),
        (
            "controller.brake_always=3",
            "`controller.brake_always` must be `true` or `false`, got `3`",
        ),
        ("name=3", "`name` must be text in quotes, got `3`"),
        (
            "input.upper=5",
            "`input.upper` must be a list of numbers, one per input, e.g. `[5, 5]`, got `5`",
        ),
        (
            "input.upper=[1,\"a\"]",
            "`input.upper` must be a list of numbers, one per input, e.g. `[5, 5]`, got `[1,\"a\"]`",
        ),
        (
            "controller.q=[1]",
            "`controller.q` must be a list of rows of numbers, one per input, e.g. `[[1, 0], [0, 1]]`, got `[1]`",
        ),
        (
            "reference.u=[1]",
            "`reference.u` must be a list of expressions in quotes, one per input, e.g. `[\"-px\", \"-py\"]`, got `[1]`",
        ),
        ("sim.substeps=x", "`sim.substeps` must be a whole number ≥ 1, got `x`"),
    ];
    for (assignment, message) in cases {
        let o = bcbf(&["check", "--set", assignment]);
        assert_eq!(o.status.code(), Some(2), "{assignment}");
        assert_eq!(
            stderr(&o),
            format!("bcbf: error: --set {assignment}: {message}\n"),
            "{assignment}"
        );
    }
    // With several overrides, the message names the one that set the key.
    let o = bcbf(&[
        "check",
        "--set",
        "controller.dt=0.02",
        "--set",
        "controller.stages=abc",
    ]);
    assert_eq!(
        stderr(&o),
        "bcbf: error: --set controller.stages=abc: `controller.stages` must be a whole number ≥ 1, got `abc`\n"
    );
}

/// The same in a scenario file: the line and column, what the key must be and the value as
/// written, then the line with a caret; unknown and missing keys are named in full.
#[test]
fn file_values_of_the_wrong_kind_say_what_the_key_must_be() {
    let file = edited_paper("stages", "stages = 20", "stages = \"abc\"");
    let o = bcbf(&["check", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    let first = err.lines().next().unwrap();
    assert!(
        first.ends_with("column 10: `controller.stages` must be a whole number ≥ 1, got `\"abc\"`"),
        "{err}"
    );
    let rest: Vec<&str> = err.lines().skip(1).collect();
    assert!(rest[0].starts_with("  stages = \"abc\""), "{err}");
    assert_eq!(rest[1], "           ^", "{err}");
    assert_eq!(rest.len(), 2, "{err}");

    let file = edited_paper("unknown", "stages = 20", "stage = 20");
    let err = stderr(&bcbf(&["check", file.to_str().unwrap()]));
    assert!(
        err.contains(": unknown key `controller.stage`; valid keys here: dt, horizon, stages,"),
        "{err}"
    );

    let dir = std::env::temp_dir().join(format!("bcbf-messages-{}-missing", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("no-task.toml");
    std::fs::write(&file, "name = \"no task\"\n").unwrap();
    let err = stderr(&bcbf(&["check", file.to_str().unwrap()]));
    assert_eq!(
        err,
        format!(
            "bcbf: error: {}: `task` is missing: give the task as text (task = \"G[0,6] ...\") or as [[task]] tables\n",
            file.display()
        )
    );
}

/// Errors inside `[[task]]` tables name the table and predicate by number, as `--set` does.
#[test]
fn task_table_errors_name_the_part_and_predicate() {
    let tables =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/paper_tables.toml");
    let tables = tables.to_str().unwrap();
    let cases = [
        ("task.0.op=3", "`task.0.op` must be text in quotes, got `3`"),
        (
            "task.1.interval=x",
            "`task.1.interval` must be a list of two numbers, e.g. `[0, 6]`, got `x`",
        ),
        (
            "task.2.predicates.0.radius=r",
            "`task.2.predicates.0.radius` must be a number, got `r`",
        ),
    ];
    for (assignment, message) in cases {
        let o = bcbf(&["check", tables, "--set", assignment]);
        assert_eq!(o.status.code(), Some(2), "{assignment}");
        assert_eq!(
            stderr(&o),
            format!("bcbf: error: --set {assignment}: {message}\n"),
            "{assignment}"
        );
    }
}
