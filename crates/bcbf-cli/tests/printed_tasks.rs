//! One printer for tasks: wherever `bcbf` shows a task or a part's formula — `run`'s summary,
//! `summary.json`, `report.html`, `check`, `monitor` and `monitor --json` — it is the task
//! language's canonical form, and parsing it back gives the scenario's own task, for every
//! shipped scenario.

use bcbf::lang::{parse_state_formula, parse_task, Variables};
use bcbf::scenario::{model_variables, Scenario};
use bcbf::spec::Task;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bcbf(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args(args)
        .output()
        .expect("the binary runs");
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "bcbf {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn scenario_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("scenarios/")
        .map(|e| e.expect("an entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 8, "scenarios/ holds {files:?}");
    files
}

/// The lines of `text` that start with `prefix`, without it.
fn lines_after<'a>(text: &'a str, prefix: &str) -> Vec<&'a str> {
    text.lines()
        .filter_map(|l| l.strip_prefix(prefix))
        .collect()
}

/// Undoes the report's HTML escaping.
fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&amp;", "&")
}

/// The text between each `open` and the next `close` in `page`.
fn between<'a>(page: &'a str, open: &str, close: &str) -> Vec<&'a str> {
    page.split(open)
        .skip(1)
        .map(|rest| &rest[..rest.find(close).expect("a closing tag")])
        .collect()
}

struct Expected<'a> {
    name: String,
    task: &'a Task,
    vars: &'a Variables,
}

impl Expected<'_> {
    fn task(&self, place: &str, text: &str) {
        let parsed = parse_task(text, self.vars)
            .unwrap_or_else(|e| panic!("{}, {place}: `{text}` does not parse: {e}", self.name));
        assert_eq!(
            &parsed, self.task,
            "{}, {place}: `{text}` parses to another task",
            self.name
        );
    }

    /// Part formulas in part order.
    fn formulas(&self, place: &str, texts: &[String]) {
        assert_eq!(
            texts.len(),
            self.task.parts().len(),
            "{}, {place}",
            self.name
        );
        for (text, part) in texts.iter().zip(self.task.parts()) {
            let parsed = parse_state_formula(text, self.vars)
                .unwrap_or_else(|e| panic!("{}, {place}: `{text}` does not parse: {e}", self.name));
            assert_eq!(
                parsed, part.formula,
                "{}, {place}: `{text}` parses to another formula",
                self.name
            );
        }
    }

    fn json(&self, place: &str, v: &Value) {
        self.task(place, v["task"].as_str().expect("a task string"));
        let formulas: Vec<String> = v["parts"]
            .as_array()
            .expect("parts")
            .iter()
            .map(|p| p["formula"].as_str().expect("a formula").to_string())
            .collect();
        self.formulas(place, &formulas);
    }
}

#[test]
fn every_printed_task_parses_back_to_the_scenarios_task() {
    let root = std::env::temp_dir().join(format!("bcbf-printed-tasks-{}", std::process::id()));
    for file in scenario_files() {
        let text = std::fs::read_to_string(&file).expect("a scenario");
        let scenario = Scenario::from_toml::<&str>(&text, &file.display().to_string(), &[])
            .expect("a valid scenario");
        let vars = model_variables(scenario.plant.as_ref());
        let expected = Expected {
            name: file.file_name().unwrap().to_string_lossy().into_owned(),
            task: &scenario.task,
            vars: &vars,
        };
        let path = file.to_str().unwrap();
        let out = root.join(&expected.name);
        let out_s = out.to_str().unwrap();

        // The printing does not depend on the supervisor; the filter alone keeps the runs short.
        let o = bcbf(&[
            "run",
            path,
            "--out",
            out_s,
            "--set",
            "controller.supervisor=\"none\"",
        ]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert_eq!(lines_after(&stdout, "task: ").len(), 1, "{stdout}");
        expected.task("run", lines_after(&stdout, "task: ")[0]);

        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .expect("summary.json");
        expected.json("summary.json", &summary);

        let page = std::fs::read_to_string(out.join("report.html")).expect("report.html");
        let shown = between(&page, "<p class=\"task\">task: ", "</p>");
        assert_eq!(shown.len(), 1, "report.html shows the task once");
        expected.task("report.html", &unescape(shown[0]));
        let cells: Vec<String> = between(&page, "<td class=\"formula\">", "</td>")
            .into_iter()
            .map(unescape)
            .collect();
        expected.formulas("report.html's table", &cells);

        let o = bcbf(&["check", path]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        expected.task("check", lines_after(&stdout, "task: ")[0]);
        let formulas: Vec<String> = stdout
            .lines()
            .filter(|l| l.starts_with("  part "))
            .map(|l| {
                l.split_once("]  ")
                    .expect("a window, then the formula")
                    .1
                    .to_string()
            })
            .collect();
        expected.formulas("check's parts", &formulas);

        let samples = out.join("samples.csv");
        let samples = samples.to_str().unwrap();
        let o = bcbf(&["monitor", samples, "--scenario", path]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        expected.task("monitor", lines_after(&stdout, "task: ")[0]);
        let o = bcbf(&["monitor", samples, "--scenario", path, "--json"]);
        let verdict: Value = serde_json::from_slice(&o.stdout).expect("monitor --json");
        expected.json("monitor --json", &verdict);
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// The figures name parts by their windows (`part 1 G[0, 6]`), never by a formula of their own.
#[test]
fn the_figures_show_windows_not_another_printing_of_the_task() {
    let dir = std::env::temp_dir().join(format!("bcbf-printed-figures-{}", std::process::id()));
    let paper = scenario_files()
        .into_iter()
        .find(|f| f.ends_with("paper.toml"))
        .expect("scenarios/paper.toml");
    bcbf(&[
        "run",
        paper.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    let barriers = std::fs::read_to_string(dir.join("barriers.svg")).expect("barriers.svg");
    assert!(barriers.contains("part 1 G[0, 6]"), "barriers.svg's legend");
    for figure in ["trajectory", "backups", "inputs", "barriers"] {
        let svg = std::fs::read_to_string(dir.join(format!("{figure}.svg"))).expect("an SVG");
        for old in ["‖", "∧", "]·(", " box ["] {
            assert!(!svg.contains(old), "{figure}.svg prints `{old}`");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
