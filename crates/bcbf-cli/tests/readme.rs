//! The README speaks of the files that are there: every shipped scenario and sweep is named in it,
//! and every `scenarios/…` or `sweeps/…` file it names exists.

use std::collections::BTreeSet;
use std::path::Path;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn shipped(dir: &str) -> BTreeSet<String> {
    std::fs::read_dir(root().join(dir))
        .unwrap()
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.ends_with(".toml").then(|| format!("{dir}/{name}"))
        })
        .collect()
}

/// Every `DIR/NAME.toml` written in `text`.
fn named(text: &str, dir: &str) -> BTreeSet<String> {
    let prefix = format!("{dir}/");
    let mut out = BTreeSet::new();
    let mut rest = text;
    while let Some(i) = rest.find(&prefix) {
        let tail = &rest[i + prefix.len()..];
        let end = tail
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
            .unwrap_or(tail.len());
        let name = &tail[..end];
        if let Some(stem) = name.strip_suffix(".toml") {
            if !stem.is_empty() {
                out.insert(format!("{prefix}{name}"));
            }
        }
        rest = &tail[end..];
    }
    out
}

#[test]
fn the_readme_lists_every_shipped_scenario_and_names_no_missing_file() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let scenarios = shipped("scenarios");
    assert!(scenarios.len() >= 8, "{scenarios:?}");
    let listed = named(&readme, "scenarios");
    let missing: Vec<_> = scenarios.difference(&listed).collect();
    assert!(
        missing.is_empty(),
        "scenarios the README does not name: {missing:?}"
    );
    let stale: Vec<_> = listed.difference(&scenarios).collect();
    assert!(
        stale.is_empty(),
        "files the README names that do not exist: {stale:?}"
    );
    let sweeps = shipped("sweeps");
    let named_sweeps = named(&readme, "sweeps");
    let stale: Vec<_> = named_sweeps.difference(&sweeps).collect();
    assert!(
        stale.is_empty(),
        "sweeps the README names that do not exist: {stale:?}"
    );
    let doc = std::fs::read_to_string(root().join("docs/sweep.md")).unwrap();
    for s in &sweeps {
        let name = s.trim_start_matches("sweeps/");
        assert!(doc.contains(name), "docs/sweep.md does not list {s}");
    }
}
