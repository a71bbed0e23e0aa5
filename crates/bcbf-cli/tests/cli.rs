//! The `bcbf` binary as a user runs it: exit statuses, output files, and the messages for bad input.

mod common;

use common::bcbf;
use common::stderr;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("cli-test", name)
}

fn paper_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper.toml")
}

/// The paper scenario with the task as `[[task]]` tables and the reference as a sinusoid.
fn tables_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/paper_tables.toml")
}

/// Writes the paper scenario with one line replaced, returning the file's path.
fn edited_paper(dir: &Path, from: &str, to: &str) -> PathBuf {
    edited(&paper_file(), dir, from, to)
}

/// Writes the paper scenario in table form with one line replaced.
fn edited_tables(dir: &Path, from: &str, to: &str) -> PathBuf {
    edited(&tables_file(), dir, from, to)
}

fn edited(source: &Path, dir: &Path, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(source).unwrap();
    assert!(
        text.contains(from),
        "fixture line `{from}` not in {}",
        source.display()
    );
    let path = dir.join("edited.toml");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// The default run is the paper scenario: satisfied (exit 0), with the files and fields the docs promise.
#[test]
fn default_run_is_the_satisfied_paper_scenario() {
    let out = temp_dir("default");
    let o = bcbf(&["run", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(&o));
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = traj.lines();
    assert_eq!(lines.next(), Some("t,px,py,vx,vy,ax,ay,ax_ref,ay_ref"));
    assert_eq!(lines.count(), 601, "600 control steps plus the final state");
    let backups = std::fs::read_to_string(out.join("backups.csv")).unwrap();
    assert!(backups.starts_with("step,t,part,stage,px,py,vx,vy\n"));
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let mut step_lines = steps.lines();
    assert_eq!(
        step_lines.next(),
        Some("step,t,active,h_1,h_2,h_3,backup_2,iterations_2,terminal_h_2,backup_3,iterations_3,terminal_h_3,brake,qp,rows,backup_us,filter_us,step_us")
    );
    assert_eq!(step_lines.count(), 600);
    let s = summary(&out);
    assert_eq!(s["satisfied"], true);
    assert!(s["robustness"].as_f64().unwrap() > 0.0);
    let parts = s["parts"].as_array().unwrap();
    assert_eq!(parts.len(), 3);
    assert_eq!(parts[0]["kind"], "always");
    assert!(parts[0]["min_h"].as_f64().unwrap() > 0.0);
    for (p, (a, b)) in parts[1..].iter().zip([(0.2, 3.0), (3.2, 6.0)]) {
        let t = p["reach_time"].as_f64().expect("reached");
        assert!((a..=b).contains(&t), "reach time {t} outside [{a}, {b}]");
    }
    for phase in ["step", "backup", "filter"] {
        for stat in ["median", "p95", "max"] {
            assert!(
                s["timing_us"][phase][stat].as_f64().unwrap() > 0.0,
                "{phase}.{stat}"
            );
        }
    }
    for key in [
        "qp_infeasible",
        "backup_infeasible",
        "backup_start_infeasible",
        "scp_not_converged",
    ] {
        assert!(s["fallbacks"][key].is_u64(), "{key}");
    }
    // The solver's counters, per MPC backup (parts 2 and 3): every step after a backup's first
    // is a warm start, and the counters hold together.
    let solver = s["solver"].as_array().unwrap();
    assert_eq!(solver.len(), 2, "{solver:?}");
    for (b, part) in solver.iter().zip([2, 3]) {
        let n = |k: &str| b[k].as_u64().unwrap_or_else(|| panic!("{k} in {b}"));
        assert_eq!(n("part"), part);
        assert!(n("warm_starts") >= 250, "{b}");
        assert!(
            n("hot_starts") <= n("warm_starts") && n("polished") <= n("polishes"),
            "{b}"
        );
        assert!(n("factorizations") >= n("hot_starts"), "{b}");
        assert!(n("prediction_misses") <= n("predicted_rows"), "{b}");
    }
    let printed = String::from_utf8_lossy(&o.stdout);
    assert!(printed.contains("satisfied"), "{printed}");
    assert!(printed.contains("reached at t ="), "{printed}");
    for figure in ["trajectory", "backups", "inputs", "barriers"] {
        for ext in ["svg", "png"] {
            let f = out.join(format!("{figure}.{ext}"));
            assert!(f.is_file(), "{} not written", f.display());
        }
    }
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(report.contains("id=\"time-slider\""));
    assert!(printed.contains("report.html"), "{printed}");
    assert!(stderr(&o).is_empty(), "stderr: {}", stderr(&o));
}

/// `--no-plots` writes the data files and nothing else; a plotting failure (a directory where a
/// figure file should go) is a warning on stderr, the run's data files and the other figures are
/// still written, and the exit status is the run's own.
#[test]
fn plots_are_optional_and_never_fail_a_run() {
    let plain = temp_dir("no-plots");
    let o = bcbf(&["run", "--out", plain.to_str().unwrap(), "--no-plots"]);
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(&plain)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "backups.csv",
            "samples.csv",
            "steps.csv",
            "summary.json",
            "trajectory.csv"
        ]
    );

    let blocked = temp_dir("blocked");
    std::fs::create_dir_all(blocked.join("trajectory.png")).unwrap();
    std::fs::create_dir_all(blocked.join("report.html")).unwrap();
    let o = bcbf(&[
        "run",
        "--out",
        blocked.to_str().unwrap(),
        "--quiet",
        "--backup-every",
        "20",
    ]);
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("bcbf: warning:")
            && err.contains("trajectory.png")
            && err.contains("report.html"),
        "{err}"
    );
    for f in [
        "trajectory.csv",
        "backups.csv",
        "steps.csv",
        "summary.json",
        "trajectory.svg",
        "inputs.png",
    ] {
        assert!(blocked.join(f).is_file(), "{f} not written");
    }
    let backups = std::fs::read_to_string(blocked.join("backups.svg")).unwrap();
    assert!(backups.contains("data-step=\"20\"") && !backups.contains("data-step=\"5\""));

    let o = bcbf(&["run", "--backup-every", "0"]);
    assert_eq!(o.status.code(), Some(2));
}

/// The scenario file on disk gives the same run as the built-in default.
#[test]
fn paper_file_equals_built_in_default() {
    let (a, b) = (temp_dir("file-a"), temp_dir("file-b"));
    assert_eq!(
        bcbf(&["run", "--out", a.to_str().unwrap(), "--quiet"])
            .status
            .code(),
        Some(0)
    );
    let o = bcbf(&[
        "run",
        paper_file().to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0));
    let read = |d: &Path| std::fs::read_to_string(d.join("trajectory.csv")).unwrap();
    assert_eq!(read(&a), read(&b));
}

/// The structured form (`[[task]]` tables, a sinusoid reference) gives exactly the run of the text
/// form in `scenarios/paper.toml`.
#[test]
fn tables_equal_text() {
    let (a, b) = (temp_dir("tables-a"), temp_dir("tables-b"));
    for (file, out) in [(paper_file(), &a), (tables_file(), &b)] {
        let o = bcbf(&[
            "run",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--no-plots",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let read = |d: &Path| std::fs::read_to_string(d.join("trajectory.csv")).unwrap();
    assert_eq!(read(&a), read(&b));
}

/// With doubled input bounds the default all-stages mode still keeps the obstacle's h positive.
#[test]
fn wider_bounds_keep_the_obstacle_clear() {
    let out = temp_dir("wide");
    let o = bcbf(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "input.upper=[10,10]",
        "--set",
        "input.lower=[-10,-10]",
    ]);
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "stderr: {}",
        stderr(&o)
    );
    let s = summary(&out);
    assert!(s["parts"][0]["min_h"].as_f64().unwrap() > 0.0);
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let max_u = traj
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(5).and_then(|v| v.parse::<f64>().ok()))
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    assert!(
        max_u > 5.0 && max_u <= 10.0 + 1e-9,
        "the override took effect: max |ax| = {max_u}"
    );
}

/// An unreachable target makes the run complete with exit status 1.
#[test]
fn violated_task_exits_1() {
    let dir = temp_dir("violated");
    let file = edited_tables(
        &dir,
        "center = [6.0, 5.0], radius = 1.0",
        "center = [60.0, 50.0], radius = 1.0",
    );
    let o = bcbf(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(&o));
    assert_eq!(summary(&dir.join("out"))["satisfied"], false);
    assert!(String::from_utf8_lossy(&o.stdout).contains("VIOLATED"));
}

/// Each bad input exits 2 with a message naming what and where.
#[test]
fn bad_inputs_exit_2_with_a_message_naming_the_field() {
    let dir = temp_dir("bad");
    // Lines of the table form (tests/fixtures/paper_tables.toml).
    let table_cases: &[(&str, &str, &[&str])] = &[
        (
            "radius = 1.5",
            "radius = -1.5",
            &["task.0.predicates.0.radius", "positive"],
        ),
        ("dt = 0.01", "dt = 0.0", &["controller.dt", "positive"]),
        (
            "dt = 0.01",
            "dtt = 0.01",
            &["unknown key `controller.dtt`", "horizon"],
        ),
        (
            "lower = [-5.0, -5.0]",
            "lower = [-5.0]",
            &["input.lower", "2 inputs"],
        ),
        (
            "state = [0.0, 0.0, 0.0, 0.0]",
            "state = [0.0, 0.0]",
            &["initial.state", "4 states"],
        ),
        (
            "horizon = 2.0",
            "horizon = 4.0",
            &["controller.horizon = 4", "a − t₀ ≤ T ≤ b − t₀", "task.1"],
        ),
        (
            "op = \"always\"",
            "op = \"until\"",
            &["task.0.op", "`always` or `eventually`"],
        ),
        (
            "interval = [0.2, 3.0]",
            "interval = [3.0, 0.2]",
            &["task.1.interval", "0 ≤ a ≤ b"],
        ),
        (
            "kind = \"double_integrator_2d\"",
            "kind = \"hovercraft\"",
            &["model.kind", "unknown model `hovercraft`; known: single_integrator_2d"],
        ),
        (
            "always_rows = \"all\"",
            "always_rows = \"some\"",
            &["controller.always_rows", "stage0"],
        ),
        (
            "shape = \"ball\", side = \"outside\"",
            "shape = \"ball\", side = \"outsid\"",
            &["task.0.predicates.0.side"],
        ),
        (
            "stages = 20",
            "stages = 0",
            &["controller.stages", "between 1 and"],
        ),
        (
            "name = \"paper\"",
            "name = \"paper",
            &["edited.toml", "line"],
        ),
        (
            "kind = \"double_integrator_2d\"",
            "kind = \"double_integrator_2d\"\nmass = 2.0",
            &["model.mass: is not a parameter of model `double_integrator_2d`; its parameters are brake_gain, goal_kd, goal_kp"],
        ),
        (
            "kind = \"sinusoid\"",
            "kind = \"sine\"",
            &["reference.kind", "`expression`, `sinusoid` or `constant`"],
        ),
        (
            "phase = [0.0, 1.5707963267948966]",
            "phase = [0.0]",
            &[
                "reference.phase",
                "1 entries, the model has 2 inputs (ax, ay)",
            ],
        ),
    ];
    // Lines of the text form (scenarios/paper.toml).
    let text_cases: &[(&str, &str, &[&str])] = &[
        (
            "F[target1_start, target1_end] target1",
            "F[target1_end, target1_start] target1",
            &["task: \nline 4, column 45: the interval `[3, 0.2]` has its start after its end (a > b)"],
        ),
        (
            "let obstacle = norm(p - obstacle_center)^2",
            "let obstacle = norm(q - obstacle_center)^2",
            &["task: \nline 1, column 21: unknown variable `q`"],
        ),
        (
            "G[obstacle_start, obstacle_end] obstacle",
            "G[obstacle_start, obstacle_end] obstacle | target1",
            &["task: \nline 4, column 42: disjunction (`|`, `or`) is not in the timed reach-avoid fragment"],
        ),
        (
            "kind = \"expression\"",
            "kind = \"expresion\"",
            &["reference.kind", "must be `expression`, `sinusoid` or `constant`, got `expresion`"],
        ),
        (
            "u = [\"2.5 + sin(pi * t)\", ",
            "u = [",
            &["reference.u", "has 1 expressions, the model has 2 inputs (ax, ay)"],
        ),
        (
            "sin(pi * t)",
            "sin(pi * tt)",
            &[
                "reference.u.0: \nline 1, column 16: unknown variable `tt`",
                "px, py, vx, vy, t",
            ],
        ),
        (
            "kind = \"expression\"",
            "kind = \"constant\"",
            &["reference.u", "does not apply to kind = \"constant\""],
        ),
    ];
    let cases = table_cases
        .iter()
        .map(|c| (tables_file(), c))
        .chain(text_cases.iter().map(|c| (paper_file(), c)));
    for (source, (from, to, expected)) in cases {
        let file = edited(&source, &dir, from, to);
        let o = bcbf(&[
            "run",
            file.to_str().unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert_eq!(
            o.status.code(),
            Some(2),
            "`{to}` should be rejected; stderr: {err}"
        );
        for e in *expected {
            assert!(err.contains(e), "`{to}`: expected `{e}` in: {err}");
        }
    }
}

/// A `--set` with an unknown key names the valid keys; a missing file is reported by path.
#[test]
fn bad_overrides_and_missing_files_exit_2() {
    let o = bcbf(&[
        "run",
        "--out",
        temp_dir("set").to_str().unwrap(),
        "--set",
        "input.uper=[1,1]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("unknown key `input.uper`")
            && err.contains("input.upper")
            && err.contains("input.lower"),
        "{err}"
    );

    let o = bcbf(&[
        "run",
        "--out",
        temp_dir("set2").to_str().unwrap(),
        "--set",
        "controller.dt",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("expected KEY=VALUE"));

    let o = bcbf(&[
        "run",
        tables_file().to_str().unwrap(),
        "--out",
        temp_dir("set3").to_str().unwrap(),
        "--set",
        "task.7.interval=[0,1]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("`task` is a list of 3"),
        "{}",
        stderr(&o)
    );

    // Optional keys the file leaves out can still be set; a misspelt one lists them.
    let dir = temp_dir("optional");
    let file = edited_tables(&dir, "duration = 6.0", "");
    let o = bcbf(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
        "--quiet",
        "--set",
        "duration=6.5",
        "--set",
        "task.1.lead=0.3",
        "--set",
        "task.0.predicates.0.components=[\"px\",\"py\"]",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    assert_eq!(summary(&dir.join("o"))["duration"], 6.5);
    let o = bcbf(&[
        "run",
        tables_file().to_str().unwrap(),
        "--set",
        "task.1.leed=0.3",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("unknown key `task.1.leed`; valid keys here: task.1.interval, task.1.lead, task.1.op, task.1.predicates"), "{}", stderr(&o));

    let o = bcbf(&["run", "/nonexistent/scenario.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot read scenario /nonexistent/scenario.toml"));
}

/// `bcbf monitor` on the run's own samples reproduces the run's verdict and robustness (within
/// 1e-9), and on the control-rate trajectory gives the same satisfaction.
#[test]
fn monitor_reproduces_the_run_summary() {
    let out = temp_dir("monitor-run");
    let o = bcbf(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--no-plots",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = summary(&out);
    let samples = out.join("samples.csv");
    let o = bcbf(&[
        "monitor",
        samples.to_str().unwrap(),
        "--scenario",
        paper_file().to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["satisfied"], s["satisfied"]);
    let (a, b) = (
        v["robustness"].as_f64().unwrap(),
        s["robustness"].as_f64().unwrap(),
    );
    assert!((a - b).abs() <= 1e-9, "{a} vs {b}");
    for (p, q) in v["parts"]
        .as_array()
        .unwrap()
        .iter()
        .zip(s["parts"].as_array().unwrap())
    {
        let (a, b) = (
            p["robustness"].as_f64().unwrap(),
            q["robustness"].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= 1e-9, "part {}: {a} vs {b}", p["part"]);
    }
    let task = "G[0,6] (norm(p - [5,2])^2 >= 1.5^2) & F[0.2,3] (norm(p - [2,4])^2 <= 1) & F[3.2,6] (norm(p - [6,5])^2 <= 1)";
    let traj = out.join("trajectory.csv");
    let o = bcbf(&["monitor", traj.to_str().unwrap(), "--task", task]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// A trace from elsewhere: extra columns, another column order and uneven sampling. Written by
/// hand: px runs 0, 1, 3, 4 at t = 0, 0.5, 2, 2.1, so F[1,3] (px >= 2) is first met at t = 2 with
/// robustness max(3, 4) − 2 = 2, and G[0,3] (py <= 1) has its worst sample h = 1 − 0.5 at t = 2.1.
#[test]
fn monitor_reads_foreign_traces() {
    let dir = temp_dir("monitor-foreign");
    let trace = dir.join("trace.csv");
    std::fs::write(
        &trace,
        "py,extra,t,px\n0,a,0,0\n0.25,b,0.5,1\n0.25,c,2,3\n0.5,,2.1,4\n0.5,,3,4\n",
    )
    .unwrap();
    let o = bcbf(&[
        "monitor",
        trace.to_str().unwrap(),
        "--task",
        "F[1,3] px >= 2 & G[0,3] py <= 1",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["parts"][0]["reach_time"], 2.0);
    assert_eq!(v["parts"][0]["robustness"], 2.0);
    assert_eq!(v["parts"][1]["min_h"], 0.5);
    assert_eq!(v["parts"][1]["critical_time"], 2.1);
    assert_eq!(v["robustness"], 0.5);
    // The same trace violates a stricter task: exit 1.
    let o = bcbf(&[
        "monitor",
        trace.to_str().unwrap(),
        "--task",
        "G[0,3] py <= 0.4",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("VIOLATED"));
}

/// Bad traces and tasks exit 2 with a message that says what and where.
#[test]
fn monitor_rejects_bad_input() {
    let dir = temp_dir("monitor-bad");
    let cases: &[(&str, &str, &[&str])] = &[
        ("x,px\n0,1\n", "G[0,1] px >= 0", &["no column `t`"]),
        (
            "t,px\n0,1\n1,oops\n",
            "G[0,1] px >= 0",
            &["row 3, column `px`", "`oops` is not a number"],
        ),
        (
            "t,px\n0,1\n1,2\n",
            "G[0,1] py >= 0",
            &["--task: line 1, column 8: unknown variable `py`"],
        ),
        (
            "t,px\n0,1\n0.5,2\n",
            "G[0,1] px >= 0",
            &["part 1 has window [0, 1] but the trace covers [0, 0.5]"],
        ),
        ("t,px\n1,1\n0,2\n", "G[0,1] px >= 0", &["goes backwards"]),
        ("t,px\n", "G[0,1] px >= 0", &["no samples"]),
        (
            "t,px\n0,1\n1,2\n",
            "G[0,1] px >= 0 | px <= 3",
            &["--task: line 1"],
        ),
    ];
    for (k, (csv, task, expected)) in cases.iter().enumerate() {
        let trace = dir.join(format!("bad{k}.csv"));
        std::fs::write(&trace, csv).unwrap();
        let o = bcbf(&["monitor", trace.to_str().unwrap(), "--task", task]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "case {k}: {err}");
        for e in *expected {
            assert!(err.contains(e), "case {k}: expected `{e}` in {err}");
        }
    }
    let o = bcbf(&[
        "monitor",
        "/nonexistent/trace.csv",
        "--task",
        "G[0,1] px >= 0",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot read trace /nonexistent/trace.csv"));
}

/// A scenario whose task is text in the task language runs exactly like the same task in tables,
/// and a mistake in the text is reported with its line and column inside the task.
#[test]
fn task_as_text_equals_task_as_tables() {
    let dir = temp_dir("text-task");
    let text = std::fs::read_to_string(tables_file()).unwrap();
    let start = text.find("# phi_G").unwrap();
    let end = text.find("[controller]").unwrap();
    let task = "task = \"\"\"\nlet obstacle = norm(p - [5, 2])^2 >= 1.5^2;\nG[0, 6] obstacle & F[0.2, 3] (norm(p - [2, 4])^2 <= 1) & F[3.2, 6] (norm(p - [6, 5])^2 <= 1)\n\"\"\"\n\n";
    // The text must come before the first table of the file.
    let body = format!("{task}{}{}", &text[..start], &text[end..]);
    let file = dir.join("text.toml");
    std::fs::write(&file, &body).unwrap();
    let (a, b) = (dir.join("a"), dir.join("b"));
    let o = bcbf(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
        "--no-plots",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = bcbf(&["run", "--out", b.to_str().unwrap(), "--no-plots", "--quiet"]);
    assert_eq!(o.status.code(), Some(0));
    let read = |d: &Path| std::fs::read_to_string(d.join("trajectory.csv")).unwrap();
    assert_eq!(read(&a), read(&b));

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, body.replace("norm(p - [2, 4])", "norm(q - [2, 4])")).unwrap();
    let o = bcbf(&["run", bad.to_str().unwrap(), "--out", a.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("task: \nline 2, column 36: unknown variable `q`"),
        "{err}"
    );
    assert!(
        err.contains("named vectors are p = [px, py], v = [vx, vy]"),
        "{err}"
    );
}

/// `bcbf check` validates without simulating and prints the task (as text that parses back to the
/// same task), its parts and each Eventually part's backup schedule; a bad scenario exits 2.
#[test]
fn check_prints_the_task_and_its_schedule() {
    let o = bcbf(&["check", paper_file().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("scenario paper (double_integrator_2d): valid"),
        "{out}"
    );
    assert!(out.contains("backup from t0 = 0 s (lead 0.2 s), horizon contracts from b - T = 1 s, deadline b = 3 s"), "{out}");
    assert!(out.contains("deadline b = 6 s"), "{out}");
    // The printed task, written back into a scenario as text, checks to the same output.
    let task = out
        .lines()
        .find_map(|l| l.strip_prefix("task: "))
        .expect("a task line");
    let dir = temp_dir("check");
    let text = std::fs::read_to_string(tables_file()).unwrap();
    let start = text.find("# phi_G").unwrap();
    let end = text.find("[controller]").unwrap();
    let file = dir.join("text.toml");
    std::fs::write(
        &file,
        format!("task = \"{task}\"\n{}{}", &text[..start], &text[end..]),
    )
    .unwrap();
    let again = bcbf(&["check", file.to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    assert_eq!(String::from_utf8_lossy(&again.stdout), out);

    let o = bcbf(&["check", "--set", "controller.horizon=4"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("a − t₀ ≤ T ≤ b − t₀"));
}

/// Assumption 1: a start inside the obstacle is a warning with the violating value, from `check`
/// (on stdout) and from `run` (on stderr and in summary.json), and the run reports the violation.
#[test]
fn a_start_inside_the_obstacle_is_warned_about() {
    let dir = temp_dir("assumption");
    let file = edited_paper(
        &dir,
        "state = [0.0, 0.0, 0.0, 0.0]",
        "state = [5.0, 2.5, 0.0, 0.0]",
    );
    let expected = "part 1 G[0, 6] is violated at its window's start: h = -2.000000 < 0 at t = 0";
    let o = bcbf(&["check", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains(&format!("warning: {expected}")), "{out}");
    let o = bcbf(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
        "--quiet",
        "--no-plots",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("bcbf: warning: {expected}")),
        "{}",
        stderr(&o)
    );
    let s = summary(&dir.join("o"));
    assert_eq!(s["warnings"][0]["kind"], "window_start_violation");
    assert_eq!(s["warnings"][0]["value"], -2.0);
    assert_eq!(s["parts"][0]["satisfied"], false);
    // The paper scenario itself has no warning.
    let o = bcbf(&["check"]);
    assert!(!String::from_utf8_lossy(&o.stdout).contains("warning"));
}

/// `controller.feedback_parts = [2, 3]` puts both Eventually parts of the paper scenario on feedback
/// backups: `check` says which backup each part uses, and the run satisfies the task without a
/// fallback.
#[test]
fn feedback_backups_run_the_paper_scenario() {
    let o = bcbf(&["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(out.matches("MPC backup from t0").count(), 2, "{out}");
    let o = bcbf(&["check", "--set", "controller.feedback_parts=[3]"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("MPC backup from t0 = 0 s"), "{out}");
    assert!(
        out.contains("feedback backup (go-to-goal towards [6, 5]) from t0 = 3 s"),
        "{out}"
    );

    let dir = temp_dir("feedback");
    let o = bcbf(&[
        "run",
        "--out",
        dir.to_str().unwrap(),
        "--no-plots",
        "--set",
        "controller.feedback_parts=[2,3]",
    ]);
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(&o));
    let s = summary(&dir);
    assert_eq!(s["satisfied"], true);
    // The filter's own events (the supervisor may still steer towards its plan).
    let fallbacks = s["fallbacks"].as_object().unwrap();
    assert!(
        fallbacks
            .iter()
            .all(|(k, v)| k.starts_with("supervisor_") || v.as_u64() == Some(0)),
        "{fallbacks:?}"
    );
    let steps = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    assert!(
        steps.contains(",solved,"),
        "the feedback backups report their status"
    );
}

/// Bad `controller.feedback_parts` exit 2 with a message naming the key and the part.
#[test]
fn bad_feedback_parts_are_rejected() {
    let cases = [
        (
            "[1]",
            "controller.feedback_parts: part 1 is an Always part; only Eventually parts have a backup to choose",
        ),
        (
            "[4]",
            "controller.feedback_parts: part 4 does not exist: the task has parts 1 to 3 (as `bcbf check` numbers them)",
        ),
        ("[2,2]", "controller.feedback_parts: part 2 is listed twice"),
        (
            "2",
            "`controller.feedback_parts` must be a list of part numbers, e.g. `[2, 3]`, got `2`",
        ),
    ];
    for (value, message) in cases {
        let assignment = format!("controller.feedback_parts={value}");
        let o = bcbf(&["check", "--set", &assignment]);
        assert_eq!(o.status.code(), Some(2), "{value}");
        assert!(stderr(&o).contains(message), "{value}: {}", stderr(&o));
    }
    // A target without a centre: part 3 as a half-plane.
    let dir = temp_dir("feedback-half-plane");
    let file = edited_paper(
        &dir,
        "let target2  = norm(p - target2_center)^2 <= target2_radius^2;",
        "let target2  = px >= 6;",
    );
    let o = bcbf(&[
        "check",
        file.to_str().unwrap(),
        "--set",
        "controller.feedback_parts=[3]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains(
            "controller.feedback_parts: part 3: its target is a half-plane, which has no centre"
        ),
        "{}",
        stderr(&o)
    );
}
