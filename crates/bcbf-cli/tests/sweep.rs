//! `bcbf sweep`: a run's result depends only on the sweep file, the seed and the run number (not
//! on `--jobs` nor `--shard`), merged shards are the whole sweep, a drawn value the loader refuses
//! is an `invalid` row, replays reproduce their run, and bad input is exit 2 with a message
//! naming the file and the key. A kept trajectory (`--keep-trajectories`) is the replay's.

mod common;

use common::bcbf;
use common::stderr;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("sweep", name)
}

fn scenarios() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios").to_string()
}

/// A small sweep of the paper scenario: 3 draws of the start, a 2-point grid on γ_F, and target
/// 1's window end drawn from a choice one of whose values breaks the window rule.
fn small_sweep(dir: &Path) -> PathBuf {
    let path = dir.join("small.toml");
    std::fs::write(
        &path,
        format!(
            r#"scenario = "{}/paper.toml"
runs = 3
seed = 11

[vary]
"initial.state" = {{ uniform = [[-0.3, -0.3, 0, 0], [0.3, 0.3, 0.5, 0.5]] }}
"controller.gamma_eventually" = {{ grid = [1, 2] }}
"params.target1_end" = {{ choice = [3, 3, 0.1] }}
"#,
            scenarios()
        ),
    )
    .unwrap();
    path
}

/// `runs.csv` as run → row, without the timing columns.
fn rows(dir: &Path) -> BTreeMap<String, Vec<String>> {
    let mut r = csv::Reader::from_path(dir.join("runs.csv")).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            let row: Vec<String> = header
                .iter()
                .zip(rec.iter())
                .filter(|(h, _)| !h.starts_with("step_us"))
                .map(|(h, v)| format!("{h}={v}"))
                .collect();
            (rec[0].to_string(), row)
        })
        .collect()
}

#[test]
fn results_do_not_depend_on_jobs_or_shards() {
    let dir = temp_dir("shards");
    let sweep = small_sweep(&dir);
    let sweep = sweep.to_str().unwrap();
    let out = |n: &str| dir.join(n).to_str().unwrap().to_string();
    for (name, extra) in [
        ("one", vec!["--jobs", "1"]),
        ("two", vec!["--jobs", "2"]),
        ("s0", vec!["--shard", "0/2", "--jobs", "2"]),
        ("s1", vec!["--shard", "1/2", "--jobs", "1"]),
    ] {
        let dest = out(name);
        let mut args = vec!["sweep", sweep, "--out", &dest, "--quiet"];
        args.extend(extra);
        let o = bcbf(&args);
        assert!(
            matches!(o.status.code(), Some(0 | 1)),
            "{name}: {}",
            stderr(&o)
        );
    }
    let o = bcbf(&[
        "sweep",
        "merge",
        &out("s0"),
        &out("s1"),
        "--out",
        &out("merged"),
        "--quiet",
    ]);
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "merge: {}",
        stderr(&o)
    );
    let whole = rows(&dir.join("one"));
    assert_eq!(whole.len(), 6, "3 draws × 2 grid points");
    assert_eq!(whole, rows(&dir.join("two")), "--jobs 2");
    assert_eq!(whole, rows(&dir.join("merged")), "shards merged");
    assert_eq!(rows(&dir.join("s0")).len() + rows(&dir.join("s1")).len(), 6);
    // The merged summary counts what the whole sweep counts.
    let summary = |d: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(d).join("summary.json")).unwrap())
            .unwrap()
    };
    let (a, b) = (summary("one"), summary("merged"));
    for key in [
        "runs",
        "satisfied",
        "violated",
        "invalid",
        "error",
        "fallbacks",
        "always_violated",
    ] {
        assert_eq!(a[key], b[key], "{key}");
    }
    assert_eq!(a["runs"], 6);
    // Grid points share their draws: runs 2d and 2d+1 start from the same state.
    let start = |run: &str| -> Vec<String> {
        whole[run]
            .iter()
            .filter(|c| c.starts_with("initial.state."))
            .cloned()
            .collect()
    };
    assert_eq!(start("0").len(), 4);
    assert_eq!(start("0"), start("1"));
    assert_ne!(start("0"), start("2"));
    // A drawn window end of 0.1 breaks the window rule: the run is `invalid` with the loader's
    // message, and the sweep goes on.
    let invalid: Vec<&Vec<String>> = whole
        .values()
        .filter(|r| r.iter().any(|c| c == "status=invalid"))
        .collect();
    for r in &invalid {
        assert!(r.iter().any(|c| c == "params.target1_end=0.1"), "{r:?}");
        assert!(
            r.iter().any(|c| c.starts_with("message=") && c.len() > 20),
            "{r:?}"
        );
    }
    // The page is written, self-contained.
    let html = std::fs::read_to_string(dir.join("merged").join("sweep.html")).unwrap();
    assert!(html.contains("<svg") && !html.contains("src=\"http"));
}

#[test]
fn a_replay_reproduces_its_run() {
    let dir = temp_dir("replay");
    let sweep = small_sweep(&dir);
    let out = dir.join("out");
    let o = bcbf(&[
        "sweep",
        sweep.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--keep-trajectories",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let all = rows(&out);
    let (run, row) = all
        .iter()
        .find(|(_, r)| {
            r.iter()
                .any(|c| c == "status=satisfied" || c == "status=violated")
        })
        .expect("a judged run");
    let replay = dir.join("replay");
    let o = bcbf(&[
        "sweep",
        "replay",
        out.to_str().unwrap(),
        run,
        "--out",
        replay.to_str().unwrap(),
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let scenario = std::fs::read_to_string(replay.join("scenario.toml")).unwrap();
    assert!(
        scenario.contains("[params]") && scenario.contains("seed ="),
        "{scenario}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(replay.join("summary.json")).unwrap())
            .unwrap();
    let robustness = row
        .iter()
        .find_map(|c| c.strip_prefix("robustness="))
        .unwrap()
        .parse::<f64>()
        .unwrap();
    let replayed = summary["robustness"].as_f64().unwrap();
    assert!(
        (robustness - replayed).abs() <= 1e-12 * robustness.abs().max(1.0),
        "{robustness} vs {replayed}"
    );
    assert!(replay.join("trajectory.svg").exists());
    // `--keep-trajectories` kept the run's trajectory: the replay's `trajectory.csv`, exactly.
    let kept = std::fs::read_to_string(out.join("trajectories").join(format!("run-{run}.csv")))
        .expect("the kept trajectory");
    let replayed = std::fs::read_to_string(replay.join("trajectory.csv")).unwrap();
    assert!(kept.lines().count() > 100, "{kept}");
    assert_eq!(kept, replayed);
}

#[test]
fn bad_sweeps_are_exit_2_with_the_file_and_the_key() {
    let dir = temp_dir("bad");
    let write = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!("scenario = \"{}/paper.toml\"\n{body}", scenarios()),
        )
        .unwrap();
        p.to_str().unwrap().to_string()
    };
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let cases = [
        (write("malformed.toml", "runs = [\n"), "malformed.toml: line 2, column 9: unclosed array"),
        (
            write("unknown.toml", "[vary]\n\"controller.gama\" = { grid = [1, 2] }\n"),
            "unknown.toml: vary.\"controller.gama\": unknown key `controller.gama`; valid keys here:",
        ),
        (
            write("shape.toml", "[vary]\n\"initial.state\" = { uniform = [[0, 0, 0], [1, 1, 1]] }\n"),
            "shape.toml: vary.\"initial.state\": uniform: the key holds a list of 4 numbers, so expected [lower, upper] as two lists of 4 numbers",
        ),
        (
            write("dist.toml", "[vary]\n\"controller.kappa\" = { triangular = [1, 2] }\n"),
            "dist.toml: vary.\"controller.kappa\": unknown distribution `triangular`",
        ),
        (
            write("order.toml", "[vary]\n\"controller.kappa\" = { uniform = [3, 2] }\n"),
            "order.toml: vary.\"controller.kappa\": uniform: the lower bound must not exceed the upper",
        ),
        (write("zero.toml", "runs = 0\n"), "zero.toml: runs: must be at least 1"),
        (
            write("sim.toml", "[sim.noise]\nkind = \"gaussian\"\nstd = [1, 1]\n"),
            "sim.toml: scenario: ",
        ),
    ];
    for (file, expected) in &cases {
        let o = bcbf(&["sweep", file, "--out", out, "--quiet"]);
        assert_eq!(o.status.code(), Some(2), "{file}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(expected),
            "{file}: expected `{expected}` in\n{}",
            stderr(&o)
        );
    }
    let ok = write("ok.toml", "runs = 1\n");
    let o = bcbf(&["sweep", &ok, "--shard", "3/2", "--out", out]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("`3/2`: expected I/N with 0 ≤ I < N"),
        "{}",
        stderr(&o)
    );
    // Merging sweeps of different files is refused.
    let other = write("other.toml", "runs = 1\nseed = 5\n");
    let (a, b) = (dir.join("a"), dir.join("b"));
    for (file, d) in [(&ok, &a), (&other, &b)] {
        let o = bcbf(&["sweep", file, "--out", d.to_str().unwrap(), "--quiet"]);
        assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    }
    let o = bcbf(&[
        "sweep",
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("only shards of the same sweep file, scenario, runs and seed merge"),
        "{}",
        stderr(&o)
    );
    // The same shard twice.
    let o = bcbf(&[
        "sweep",
        "merge",
        a.to_str().unwrap(),
        a.to_str().unwrap(),
        "--out",
        out,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("run 0 appears twice"), "{}", stderr(&o));
    // A directory that is not a sweep's.
    let o = bcbf(&["sweep", "replay", dir.to_str().unwrap(), "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("not a sweep output directory"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn ctrl_c_stops_cleanly_and_keeps_the_finished_rows() {
    let dir = temp_dir("sigint");
    let sweep = dir.join("long.toml");
    std::fs::write(
        &sweep,
        format!(
            "scenario = \"{}/paper.toml\"\nruns = 500\n[vary]\n\"initial.state\" = {{ uniform = [[-0.3, -0.3, 0, 0], [0.3, 0.3, 0, 0]] }}\n",
            scenarios()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let child = Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args([
            "sweep",
            sweep.to_str().unwrap(),
            "--jobs",
            "1",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let rows_now = || {
        std::fs::read_to_string(out.join("runs.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    let started = std::time::Instant::now();
    while rows_now() < 2 && started.elapsed() < std::time::Duration::from_secs(120) {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let output = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{err}");
    assert!(err.contains("interrupted after"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["interrupted"], true);
    let kept = rows(&out);
    assert_eq!(summary["runs"].as_u64().unwrap() as usize, kept.len());
    assert!(kept.len() >= 2 && kept.len() < 500, "{}", kept.len());
    assert!(kept.values().all(|r| r
        .iter()
        .any(|c| c == "status=satisfied" || c == "status=violated")));
}

#[test]
fn certify_adds_the_planner_columns_and_the_rates_among_certified_runs() {
    let dir = temp_dir("certify");
    let sweep = small_sweep(&dir);
    let out = dir.join("out");
    let o = bcbf(&[
        "sweep",
        sweep.to_str().unwrap(),
        "--runs",
        "2",
        "--certify",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let all = rows(&out);
    let cell = |r: &Vec<String>, k: &str| {
        r.iter()
            .find_map(|c| c.strip_prefix(&format!("{k}=")).map(String::from))
            .unwrap()
    };
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let c = &summary["certified"];
    let judged = |r: &&Vec<String>| matches!(cell(r, "status").as_str(), "satisfied" | "violated");
    let certified: Vec<&Vec<String>> = all
        .values()
        .filter(|r| cell(r, "plan") == "certified")
        .filter(judged)
        .collect();
    assert_eq!(c["satisfied_among_certified"]["runs"], certified.len());
    assert_eq!(
        c["satisfied_among_certified"]["count"],
        certified
            .iter()
            .filter(|r| cell(r, "status") == "satisfied")
            .count()
    );
    for r in all.values() {
        let status = cell(r, "status");
        let plan = cell(r, "plan");
        if status == "invalid" {
            assert_eq!(plan, "", "an invalid run is not planned");
        } else {
            assert!(
                ["certified", "not_found", "infeasible"].contains(&plan.as_str()),
                "{plan}"
            );
            assert!(!cell(r, "safety_plan").is_empty());
        }
    }
    // These starts are near the paper's: each judged run's task has a certified plan.
    assert!(!certified.is_empty());
}
