//! Hostile input, as the hardening issue's probes found it: values that only need to be large,
//! malformed traces and huge inputs. Each reproducer is pinned here: it is an error with exit
//! status 2 and a message that names the key, the value and the rule (`check` says the same as
//! `run`), or a run whose memory does not grow with its length.

mod common;

use common::bcbf;
use common::stderr;
use std::path::PathBuf;
use std::process::Command;

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("hostile", name)
}

/// Sizes that overflowed, aborted or ate memory are refused when the scenario is loaded, by
/// `check` and `run` alike, with the rule.
#[test]
fn oversized_runs_are_refused_at_load_time() {
    let out = temp_dir("sizes");
    let out = out.to_str().unwrap();
    let cases = [
        (
            "duration=1e308",
            "duration: 1e308 s at controller.dt = 0.01 s is inf control steps; must be ≤ 100000000",
        ),
        (
            "duration=1e9",
            "duration: 1e9 s at controller.dt = 0.01 s is 1e11 control steps; must be ≤ 100000000",
        ),
        (
            "controller.dt=1e-12",
            "duration: 6 s at controller.dt = 1e-12 s is 6e12 control steps; must be ≤ 100000000",
        ),
        (
            "duration=2e6",
            "duration: 2e6 s at controller.dt = 0.01 s is 2e8 control steps; must be ≤ 100000000",
        ),
    ];
    for (set, want) in cases {
        for command in ["check", "run"] {
            let mut args = vec![command, "--set", set];
            if command == "run" {
                args.extend(["--out", out, "--no-plots"]);
            }
            let o = bcbf(&args);
            assert_eq!(
                o.status.code(),
                Some(2),
                "{command} --set {set}: {}",
                stderr(&o)
            );
            let e = stderr(&o);
            assert_eq!(
                e.trim_end(),
                format!("bcbf: error: <built-in paper scenario>: {want}"),
                "{command} --set {set}"
            );
        }
    }
}

/// A long run streams: the files hold every step and sample while the run's memory stays that of
/// a short one (a minute of the paper task here, 6,000 steps and 60,001 samples).
#[test]
fn a_long_run_streams_every_row() {
    let out = temp_dir("long");
    let o = bcbf(&[
        "run",
        "--set",
        "duration=60",
        "--no-plots",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines = |f: &str| {
        std::fs::read_to_string(out.join(f))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!(lines("trajectory.csv"), 1 + 6000 + 1);
    assert_eq!(lines("steps.csv"), 1 + 6000);
    assert_eq!(lines("samples.csv"), 1 + 60_001);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 6000);
    assert_eq!(summary["monitor_samples"], 60_001);
    assert_eq!(summary["satisfied"], true);
    // The streamed monitor's verdict is the monitor's on the written samples.
    let again = bcbf(&[
        "monitor",
        out.join("samples.csv").to_str().unwrap(),
        "--scenario",
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/paper.toml"),
        "--json",
    ]);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    let verdict: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(verdict["robustness"], summary["robustness"]);
}

/// Malformed traces: a duplicate column, a header that is not UTF-8, and a 5 MB cell, whose
/// message shows its ends and its length rather than the whole cell.
#[test]
fn malformed_traces_get_short_located_messages() {
    let dir = temp_dir("traces");
    let task = "F[0, 0] (px >= 0)";
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let dup = write("dup.csv", b"t,px,py,vx,vy,px\n0,1,1,1,1,1\n");
    let o = bcbf(&["monitor", dup.to_str().unwrap(), "--task", task]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains(
            "column `px` appears twice in the header (columns 2 and 6); each column must be named once"
        ),
        "{}",
        stderr(&o)
    );
    let latin = write("latin.csv", b"t,p\xe9x\n0,1\n");
    let o = bcbf(&["monitor", latin.to_str().unwrap(), "--task", task]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("the header is not UTF-8 text; save the trace as UTF-8"),
        "{}",
        stderr(&o)
    );
    let mut big = b"t,px\n0,".to_vec();
    big.extend(std::iter::repeat_n(b'9', 5_000_000));
    big.extend(b"x\n");
    let big = write("big.csv", &big);
    let o = bcbf(&["monitor", big.to_str().unwrap(), "--task", task]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.len() < 400, "a {}-byte message", e.len());
    assert!(e.contains("(5000001 bytes)` is not a number"), "{e}");
}

/// A task of 100,000 `let` lines is checked in linear time, and a syntax error on a 1 MB line
/// shows only the line's neighbourhood of the column.
#[test]
fn huge_tasks_are_checked_in_linear_time_and_shown_short() {
    let dir = temp_dir("tasks");
    let lets = |count: usize| {
        let mut t = String::from("task = \"\"\"\n");
        for i in 0..count {
            t.push_str(&format!("let l{i} = px >= {i};\n"));
        }
        t.push_str(&format!(
            "G[0, 6] (l0 & l{}) & F[0.2, 3] (norm(p - [2, 4])^2 <= 1)\n\"\"\"\n",
            count - 1
        ));
        let p = dir.join(format!("lets{count}.toml"));
        std::fs::write(&p, t).unwrap();
        p
    };
    let time = |p: &PathBuf| {
        let start = std::time::Instant::now();
        let o = bcbf(&["check", p.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        start.elapsed().as_secs_f64()
    };
    let (small, large) = (lets(25_000), lets(100_000));
    // The best of three of each: four times the lines must take well under sixteen times as long
    // (a linear search per `let` took 14.5 s for 40,000 lines).
    let best = |p: &PathBuf| (0..3).map(|_| time(p)).fold(f64::INFINITY, f64::min);
    let (t_small, t_large) = (best(&small), best(&large));
    assert!(
        t_large < 8.0 * t_small.max(0.05),
        "25,000 lets: {t_small:.2} s, 100,000: {t_large:.2} s"
    );
    let long = dir.join("long.toml");
    let body = "+ px ".repeat(200_000);
    std::fs::write(&long, format!("task = \"G[0,1] (px >= 0 {body}+ q)\"\n")).unwrap();
    let o = bcbf(&["check", long.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).len() < 1000, "{}", stderr(&o).len());
}

/// A closed standard output (`bcbf check | head -1`) ends the command without a panic.
#[test]
fn a_closed_stdout_is_not_a_panic() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .arg("check")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    assert_eq!(o.status.code(), Some(0));
}

/// A scenario file larger than 64 MiB is refused before it is read.
#[test]
fn a_huge_scenario_file_is_refused_unread() {
    let dir = temp_dir("huge");
    let path = dir.join("huge.toml");
    let file = std::fs::File::create(&path).unwrap();
    file.set_len((64 << 20) + 1).unwrap();
    let o = bcbf(&["check", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o)
            .contains("the file has 67108865 bytes; a scenario file must be ≤ 67108864 bytes"),
        "{}",
        stderr(&o)
    );
}
