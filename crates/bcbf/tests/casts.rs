//! No float becomes a `usize` unchecked anywhere in the project's sources (`crates/*/src`): a
//! count or an index computed from a float (a step count from a duration, a stage from a time)
//! must be checked finite and in range first, and the line before the cast says so with a
//! `// Float checked:` comment. Integer casts (`u32 as usize`) need no comment.

use std::path::Path;

/// Whether the line looks like it casts a float: it names `f64` or a float method, or a float
/// literal, before `as usize`.
fn casts_a_float(line: &str) -> bool {
    let Some(at) = line.find("as usize") else {
        return false;
    };
    let before = &line[..at];
    [
        "f64", ".ceil()", ".floor()", ".round()", ".trunc()", ".clamp(", ".max(", ".min(", ".0)",
        "e-",
    ]
    .iter()
    .any(|p| before.contains(p))
}

fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn no_float_is_cast_to_usize_unchecked() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = Vec::new();
    for krate in std::fs::read_dir(&crates).unwrap() {
        let src = krate.unwrap().path().join("src");
        if src.is_dir() {
            sources(&src, &mut files);
        }
    }
    assert!(
        files.len() > 20,
        "found the sources ({} files)",
        files.len()
    );
    let mut unchecked = Vec::new();
    let mut checked = 0;
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            if line.contains("// Float checked:") {
                let cast = lines[i + 1..(i + 3).min(lines.len())]
                    .iter()
                    .any(|l| l.contains("as usize"));
                assert!(
                    cast,
                    "{}:{}: a marker without a cast",
                    file.display(),
                    i + 1
                );
                checked += 1;
            }
            if !casts_a_float(line) {
                continue;
            }
            let marked = (i.saturating_sub(2)..i).any(|j| lines[j].contains("// Float checked:"));
            if !marked {
                unchecked.push(format!("{}:{}: {}", file.display(), i + 1, line.trim()));
            }
        }
    }
    assert!(
        unchecked.is_empty(),
        "float-to-usize casts without a check:\n{}",
        unchecked.join("\n")
    );
    // `cargo clippy -- -W clippy::cast_possible_truncation` finds exactly these three f64 → usize
    // casts today: the step count, the plan's stage index and the timing histogram's bin.
    assert!(checked >= 3, "the checked casts are found ({checked})");
}
