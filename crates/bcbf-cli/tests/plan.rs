//! `bcbf plan` as a user runs it: a certified plan's `plan.csv` passes `bcbf monitor` (the monitor
//! run by the test on the written file, not the planner's belief); `infeasible` and `not_found`
//! exit 1 with their JSON; bad input exits 2 with the same located message as `bcbf run`.

mod common;

use common::bcbf;
use common::stderr;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("plan-test", name)
}

fn scenario_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"))
}

fn plan_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap()
}

/// `bcbf monitor PLAN.csv --scenario FILE --json`: the monitor's verdict on the written file.
fn monitor(csv: &Path, scenario: &Path) -> (Option<i32>, serde_json::Value) {
    let o = bcbf(&[
        "monitor",
        csv.to_str().unwrap(),
        "--scenario",
        scenario.to_str().unwrap(),
        "--json",
    ]);
    let verdict = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.code(), verdict)
}

/// Every shipped scenario: `bcbf plan` exits 0 with status `certified`, and `bcbf monitor` on the
/// written `plan.csv` (every monitor sample of the rollout) says satisfied, with the robustness
/// `plan.json` reports.
#[test]
fn every_shipped_plan_csv_passes_bcbf_monitor() {
    let mut names: Vec<String> = std::fs::read_dir(scenario_file("paper").parent().unwrap())
        .unwrap()
        .filter_map(|e| {
            let path = e.ok()?.path();
            (path.extension()? == "toml").then(|| path.file_stem()?.to_str().map(String::from))?
        })
        .collect();
    names.sort();
    assert!(names.len() >= 8, "{names:?}");
    for name in &names {
        let dir = temp_dir(name);
        let file = scenario_file(name);
        let o = bcbf(&[
            "plan",
            file.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--no-plots",
        ]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
        let json = plan_json(&dir);
        assert_eq!(json["status"], "certified", "{name}");
        let samples = json["sampling"]["samples"].as_u64().unwrap();
        let (code, verdict) = monitor(&dir.join("plan.csv"), &file);
        assert_eq!(code, Some(0), "{name}: {verdict}");
        assert_eq!(verdict["satisfied"], true, "{name}");
        assert_eq!(verdict["samples"].as_u64(), Some(samples), "{name}");
        let (a, b) = (
            verdict["robustness"].as_f64().unwrap(),
            json["robustness"].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
            "{name}: {a} against {b}"
        );
    }
}

/// The default: the paper scenario's plan with its files (the figure included) and `--json` on
/// standard output; `--safety-only` plans the Always part alone.
#[test]
fn paper_plan_writes_its_files() {
    let dir = temp_dir("default-paper");
    let o = bcbf(&["plan", "--out", dir.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(printed, plan_json(&dir));
    for file in ["plan.csv", "plan.json", "plan.svg", "plan.png"] {
        assert!(dir.join(file).is_file(), "{file}");
    }
    let header = std::fs::read_to_string(dir.join("plan.csv")).unwrap();
    assert!(header.starts_with("t,px,py,vx,vy,ax,ay,ax_ref,ay_ref\n"));
    assert_eq!(printed["parts"].as_array().unwrap().len(), 3);
    assert_eq!(printed["reach_times"].as_array().unwrap().len(), 2);
    assert!(printed["planner"]["time_ms"].as_f64().unwrap() > 0.0);
    let o = bcbf(&["plan", "--out", dir.to_str().unwrap(), "--safety-only"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let json = plan_json(&dir);
    assert_eq!(json["safety_only"], true);
    assert_eq!(json["parts"].as_array().unwrap().len(), 1);
}

/// Designed-infeasible variants exit 1 and are never certified: a target out of reach of the input
/// bounds (`infeasible`, the bound named), a start inside the obstacle (`infeasible`), a target
/// inside the obstacle for its whole window (`not_found`). No `plan.csv` is left behind.
#[test]
fn infeasible_variants_exit_1_and_are_never_certified() {
    let dir = temp_dir("infeasible");
    let out = dir.to_str().unwrap();
    assert_eq!(bcbf(&["plan", "--out", out]).status.code(), Some(0));
    let cases: [(&[&str], &str, Option<&str>); 3] = [
        (
            &[
                "--set",
                "input.lower=[-0.5,-0.5]",
                "--set",
                "input.upper=[0.5,0.5]",
            ],
            "infeasible",
            Some("reachability"),
        ),
        (
            &["--set", "initial.state=[5,2.5,0,0]"],
            "infeasible",
            Some("initial_state"),
        ),
        (
            &[
                "--set",
                "task=\"G[0,6] (norm(p - [2,4])^2 >= 1.5^2) & F[0.2,3] (norm(p - [2,4])^2 <= 1)\"",
            ],
            "not_found",
            None,
        ),
    ];
    for (set, status, kind) in cases {
        let mut args = vec!["plan", "--out", out];
        args.extend_from_slice(set);
        let o = bcbf(&args);
        assert_eq!(o.status.code(), Some(1), "{set:?}: {}", stderr(&o));
        let json = plan_json(&dir);
        assert_eq!(json["status"], status, "{set:?}");
        assert_eq!(json["satisfied"], false);
        assert!(!dir.join("plan.csv").exists(), "{set:?}");
        match kind {
            Some(kind) => {
                assert_eq!(json["infeasibility"]["kind"], kind);
                let stdout = String::from_utf8_lossy(&o.stdout);
                assert!(stdout.contains("infeasible: part"), "{stdout}");
            }
            None => {
                assert!(json["infeasibility"].is_null());
                let stdout = String::from_utf8_lossy(&o.stdout);
                assert!(
                    stdout.contains("no certified plan found; the task may still be feasible"),
                    "{stdout}"
                );
            }
        }
    }
    let mut args = vec!["plan", "--out", out, "--json"];
    args.extend_from_slice(&[
        "--set",
        "input.lower=[-0.5,-0.5]",
        "--set",
        "input.upper=[0.5,0.5]",
    ]);
    let json: serde_json::Value = serde_json::from_slice(&bcbf(&args).stdout).unwrap();
    let text = json["infeasibility"]["bound"].as_str().unwrap();
    assert!(
        text.contains(
            "reachability bound (p_i(t) - p_i(0) - v_i(0) t lies in [lo_i t^2/2, up_i t^2/2]"
        ),
        "{text}"
    );
}

/// Bad input exits 2 with exactly the message `bcbf run` gives for it (the same loader), which
/// names the file, line or field.
#[test]
fn bad_input_exits_2_with_run_s_message() {
    let dir = temp_dir("bad");
    let broken = dir.join("broken.toml");
    std::fs::write(&broken, "name = \"x\"\n[model]\nkind = \"no_such_model\"\n").unwrap();
    let syntax = dir.join("syntax.toml");
    std::fs::write(&syntax, "name = \"x\n").unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["--set", "input.upper=[1]"],
        vec!["--set", "no.such.key=1"],
        vec!["--set", "initial.state=[0,0]"],
        vec!["--set", "task=\"F[0,3] (norm(q - [1,1]) <= 1)\""],
        vec![broken.to_str().unwrap()],
        vec![syntax.to_str().unwrap()],
        vec!["/no/such/scenario.toml"],
    ];
    for case in cases {
        let mut plan = vec!["plan", "--out", out];
        plan.extend_from_slice(&case);
        let mut run = vec!["run", "--no-plots", "--out", out];
        run.extend_from_slice(&case);
        let (p, r) = (bcbf(&plan), bcbf(&run));
        assert_eq!(p.status.code(), Some(2), "{case:?}");
        assert_eq!(r.status.code(), Some(2), "{case:?}");
        assert_eq!(stderr(&p), stderr(&r), "{case:?}");
        assert!(stderr(&p).starts_with("bcbf: error: "), "{case:?}");
    }
    let o = bcbf(&["plan", "--out", out, "--set", "input.upper=[1]"]);
    assert!(stderr(&o).contains("input.upper"), "{}", stderr(&o));
}
