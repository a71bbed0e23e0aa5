//! `bcbf run` says which fallback events are expected start-up behaviour (an Eventually backup's
//! steps before its first solved plan) and which are not, and the two lists add up to the counts.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// The run's printed summary.
fn run(scenario: &str) -> String {
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{scenario}.toml"));
    let out =
        std::env::temp_dir().join(format!("bcbf-fallbacks-{}-{scenario}", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args([
            "run",
            file.to_str().unwrap(),
            // The filter's own fallbacks (the supervisor's events are counted the same way).
            "--set",
            "controller.supervisor=\"none\"",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("the binary runs");
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&out);
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `name count` pairs of a list such as `a 2, b 3 (what b does)`.
fn counts(list: &str) -> BTreeMap<String, usize> {
    let mut bare = String::new();
    let mut depth = 0usize;
    for c in list.chars() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            c if depth == 0 => bare.push(c),
            _ => {}
        }
    }
    bare.split(',')
        .map(|item| {
            let mut words = item.split_whitespace();
            let name = words.next().expect("a name").to_string();
            let count = words.next().expect("a count").parse().expect("a number");
            (name, count)
        })
        .collect()
}

/// The `fallbacks:` line and the split lines after it: (all, start-up, not start-up).
fn split(summary: &str) -> (String, Option<String>, Option<String>) {
    let mut lines = summary
        .lines()
        .skip_while(|l| !l.starts_with("fallbacks: "));
    let all = lines.next().expect("a fallbacks line")["fallbacks: ".len()..].to_string();
    let mut start_up = None;
    let mut rest = None;
    for line in lines.take(2) {
        if let Some(l) = line
            .strip_prefix("  start-up, expected (a backup's steps before its first solved plan): ")
        {
            start_up = Some(l.to_string());
        } else if let Some(l) = line.strip_prefix("  not start-up: ") {
            rest = Some(l.to_string());
        }
    }
    (all, start_up, rest)
}

#[test]
fn start_up_and_other_fallbacks_add_up_to_the_counts() {
    let summary = run("planar_quadrotor");
    let (all, start_up, rest) = split(&summary);
    assert_eq!(
        all,
        "qp_infeasible 60, backup_infeasible 143, backup_recovery 12, backup_start_infeasible 131, scp_not_converged 1, uncontrollable_row 50, reach_relaxed 5, safety_reduced 55"
    );
    assert_eq!(
        start_up.as_deref(),
        Some("backup_infeasible 143, backup_recovery 12, backup_start_infeasible 131"),
        "{summary}"
    );
    let rest = rest.expect("events after the start-up");
    assert!(
        rest.starts_with("qp_infeasible 60 (filter QP infeasible: solved again by priority (below), or the backup's first input (paper construction)), scp_not_converged 1 (SCP at its iteration limit: its feasible last iterate used), uncontrollable_row 50 ("),
        "{rest}"
    );
    let mut sum = counts(start_up.as_deref().unwrap());
    for (name, n) in counts(&rest) {
        *sum.entry(name).or_default() += n;
    }
    assert_eq!(sum, counts(&all));
}

#[test]
fn a_run_without_start_up_events_says_so_by_omission_and_none_is_one_line() {
    let (all, start_up, rest) = split(&run("three_obstacles"));
    assert_eq!(
        all,
        "qp_infeasible 28, backup_infeasible 10, uncontrollable_row 39, brake_input 28"
    );
    assert_eq!(start_up, None);
    assert!(rest
        .expect("the events")
        .starts_with("qp_infeasible 28 (filter QP infeasible"));

    let summary = run("paper");
    let (all, start_up, rest) = split(&summary);
    assert_eq!(
        (all.as_str(), start_up, rest),
        ("none", None, None),
        "{summary}"
    );
}
