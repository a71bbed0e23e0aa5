//! The loader's deserialization errors in the user's terms.
//!
//! serde and toml describe a wrong value by Rust types (`invalid type: string "abc", expected
//! usize`, then `in `controller.stages`` on a line of its own); these functions say what the key
//! must be, in one line: `` `controller.stages` must be a whole number ≥ 1, got `abc` ``. A value
//! is shown as the user wrote it: from the file at the error's position, or the `--set` value.
//! Messages that are not serde's (TOML syntax, the loader's own) pass through unchanged.

use super::file::ScenarioFile;

/// A scenario file that does not deserialize: `line L, column C: message`, then the source line
/// and a caret under the column (as the task language's errors).
pub(super) fn file_error(text: &str, error: &toml::de::Error) -> String {
    // toml names the key only for a value deserialized without its source: deserialize the
    // parsed table again to learn it, if the same error comes back.
    let field = text
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| t.try_into::<ScenarioFile>().err())
        .filter(|again| again.message() == error.message())
        .and_then(|again| key_path(&again));
    let span = error
        .span()
        .filter(|_| !error.message().starts_with("missing field"));
    let Some(span) = span else {
        // A missing key has no place of its own (toml points at the table's start).
        return plain(field.as_deref(), None, error.message());
    };
    let spanned = text.get(span.clone()).map(str::trim).unwrap_or_default();
    if spanned.starts_with("[[") {
        // An error in a `[[task]]` table: toml points at the first table; the key says which.
        return plain(field.as_deref(), None, error.message());
    }
    // The value as written, when it is short enough to quote.
    let written = Some(spanned).filter(|w| !w.is_empty() && w.len() <= 60 && !w.contains('\n'));
    let message = plain(field.as_deref(), written, error.message());
    let mut start = span.start.min(text.len());
    while !text.is_char_boundary(start) {
        start -= 1;
    }
    let line_start = text[..start].rfind('\n').map_or(0, |k| k + 1);
    let line_end = text[start..].find('\n').map_or(text.len(), |k| start + k);
    let line = text[..start].matches('\n').count() + 1;
    let column = text[line_start..start].chars().count() + 1;
    let source = text[line_start..line_end].trim_end_matches('\r');
    let pad = " ".repeat(column - 1);
    format!("line {line}, column {column}: {message}\n  {source}\n  {pad}^")
}

/// The complete table after `--set` overrides that does not deserialize: the assignment that set
/// the failing key (or all of them, joined, when none did) and the message.
pub(super) fn override_error<S: AsRef<str>>(
    overrides: &[S],
    error: &toml::de::Error,
) -> (String, String) {
    let field = key_path(error);
    let assignment = field.as_deref().and_then(|f| {
        overrides.iter().map(AsRef::as_ref).rev().find(|a| {
            let key = a.split_once('=').map_or(*a, |(k, _)| k).trim();
            f == key || f.starts_with(&format!("{key}.")) || key.starts_with(&format!("{f}."))
        })
    });
    let written = assignment
        .filter(|a| {
            a.split_once('=')
                .is_some_and(|(k, _)| Some(k.trim()) == field.as_deref())
        })
        .and_then(|a| a.split_once('=').map(|(_, v)| v.trim()));
    let assignment = assignment.map_or_else(
        || {
            let all: Vec<&str> = overrides.iter().map(AsRef::as_ref).collect();
            all.join(" ")
        },
        str::to_string,
    );
    (
        assignment,
        plain(field.as_deref(), written, error.message()),
    )
}

/// The `[[task]]` tables (`tables`, the array under `task`) that do not deserialize: the first
/// failing table's message, with its full key (`task.0.op`, `task.1.predicates.0.center`).
/// Tables deserialized from a value carry no list indices in their errors, so each table (and
/// each predicate of a failing table) is tried on its own to find them.
pub(super) fn task_tables_error(tables: &toml::Value) -> String {
    use super::file::{PartFile, PredicateFile};
    let items = tables.as_array().map_or(&[][..], Vec::as_slice);
    for (k, part) in items.iter().enumerate() {
        let Err(error) = part.clone().try_into::<PartFile>() else {
            continue;
        };
        let key = key_path(&error);
        if key
            .as_deref()
            .is_some_and(|key| key.starts_with("predicates."))
        {
            let predicates = part.get("predicates").and_then(toml::Value::as_array);
            for (j, predicate) in predicates.into_iter().flatten().enumerate() {
                if let Err(e) = predicate.clone().try_into::<PredicateFile>() {
                    let field = match key_path(&e) {
                        Some(key) => format!("task.{k}.predicates.{j}.{key}"),
                        None => format!("task.{k}.predicates.{j}"),
                    };
                    return plain(Some(&field), None, e.message());
                }
            }
        }
        let field = match key {
            Some(key) => format!("task.{k}.{key}"),
            None => format!("task.{k}"),
        };
        return plain(Some(&field), None, error.message());
    }
    match tables.clone().try_into::<Vec<PartFile>>() {
        Err(e) => plain(Some("task"), None, e.message()),
        Ok(_) => "`task` must be a list of [[task]] tables".into(),
    }
}

/// The dotted key a value error is about, from the `in `a.b`` line toml adds when the error has
/// no source text.
fn key_path(error: &toml::de::Error) -> Option<String> {
    let shown = error.to_string();
    let line = shown.lines().rev().find_map(|l| l.strip_prefix("in `"))?;
    Some(line.strip_suffix('`')?.to_string())
}

/// serde's message about `field` in the user's terms; `written` is the value as the user wrote it.
fn plain(field: Option<&str>, written: Option<&str>, message: &str) -> String {
    let subject = field.map_or_else(|| "the value".to_string(), |f| format!("`{f}`"));
    if let Some(rest) = message
        .strip_prefix("invalid type: ")
        .or_else(|| message.strip_prefix("invalid value: "))
    {
        if let Some((unexpected, expected)) = rest.rsplit_once(", expected ") {
            let got = written.map_or_else(|| shown(unexpected), |w| format!("`{w}`"));
            return format!("{subject} must be {}, got {got}", what(field, expected));
        }
    }
    if let Some(rest) = message.strip_prefix("unknown field `") {
        let (name, valid) = rest.split_once('`').unwrap_or((rest, ""));
        let key = field.map_or_else(|| name.to_string(), |f| format!("{f}.{name}"));
        let valid = valid
            .strip_prefix(", expected one of ")
            .or_else(|| valid.strip_prefix(", expected "))
            .map(|v| v.replace('`', ""));
        return match valid {
            Some(v) => format!("unknown key `{key}`; valid keys here: {v}"),
            None => format!("unknown key `{key}`: this table takes no keys"),
        };
    }
    if let Some(rest) = message.strip_prefix("missing field `") {
        let name = rest.trim_end_matches('`');
        let key = field.map_or_else(|| name.to_string(), |f| format!("{f}.{name}"));
        if key == "task" {
            return "`task` is missing: give the task as text (task = \"G[0,6] ...\") or as \
                    [[task]] tables"
                .into();
        }
        return format!("`{key}` is missing");
    }
    message.trim_end().to_string()
}

/// serde's description of an unexpected value (`string "abc"`, `integer `3``, `sequence`) as the
/// value itself or what it is.
fn shown(unexpected: &str) -> String {
    if let Some(s) = unexpected.strip_prefix("string \"") {
        let s = s.strip_suffix('"').unwrap_or(s);
        return format!("`{}`", s.replace("\\\"", "\"").replace("\\\\", "\\"));
    }
    for kind in ["integer ", "floating point ", "boolean ", "character "] {
        if let Some(v) = unexpected.strip_prefix(kind) {
            return v.to_string();
        }
    }
    match unexpected {
        "sequence" => "a list".into(),
        "map" => "a table".into(),
        other => other.into(),
    }
}

/// What `field` must be, given serde's `expected` (a Rust type or a description).
fn what(field: Option<&str>, expected: &str) -> String {
    let pattern = field.map(pattern);
    if let Some((entries, example)) = pattern.as_deref().and_then(list_of) {
        return format!("a list of {entries}, e.g. `{example}`");
    }
    match expected {
        "usize" | "u8" | "u16" | "u32" | "u64" => {
            let counts = [
                "controller.stages",
                "controller.brake_stages",
                "controller.scp_iterations",
                "controller.solver.max_iterations",
                "sim.substeps",
            ];
            if pattern.as_deref().is_some_and(|p| counts.contains(&p)) {
                "a whole number ≥ 1".into()
            } else {
                "a whole number ≥ 0".into()
            }
        }
        "i8" | "i16" | "i32" | "i64" => "a whole number".into(),
        "f32" | "f64" => "a number".into(),
        "a boolean" => "`true` or `false`".into(),
        "a string" => "text in quotes".into(),
        "a sequence" => "a list, e.g. `[1, 2]`".into(),
        other if other.starts_with("struct ") || other == "a map" => "a table".into(),
        other => other.into(),
    }
}

/// The lists of the schema: what their entries are and an example.
fn list_of(pattern: &str) -> Option<(&'static str, &'static str)> {
    Some(match pattern {
        "initial.state" => ("numbers, one per state", "[0, 0, 0, 0]"),
        "input.lower" => ("numbers, one per input", "[-5, -5]"),
        "input.upper" => ("numbers, one per input", "[5, 5]"),
        "reference.offset"
        | "reference.amplitude"
        | "reference.frequency"
        | "reference.phase"
        | "reference.value" => ("numbers, one per input", "[1, 1]"),
        "reference.u" => ("expressions in quotes, one per input", "[\"-px\", \"-py\"]"),
        "task.N.interval" => ("two numbers", "[0, 6]"),
        "task.N.predicates.N.components" => ("state names in quotes", "[\"px\", \"py\"]"),
        "task.N.predicates.N.center"
        | "task.N.predicates.N.lower"
        | "task.N.predicates.N.upper"
        | "task.N.predicates.N.normal" => ("numbers, one per component", "[5, 2]"),
        "controller.q" => ("rows of numbers, one per input", "[[1, 0], [0, 1]]"),
        "controller.feedback_parts" => ("part numbers", "[2, 3]"),
        _ => return None,
    })
}

/// `task.1.predicates.0.center` → `task.N.predicates.N.center`.
fn pattern(field: &str) -> String {
    field
        .split('.')
        .map(|s| if s.parse::<usize>().is_ok() { "N" } else { s })
        .collect::<Vec<_>>()
        .join(".")
}

#[cfg(test)]
mod tests {
    use super::plain;

    #[test]
    fn type_errors_say_what_the_key_must_be() {
        let cases = [
            (
                "controller.stages",
                r#"invalid type: string "abc", expected usize"#,
                "`controller.stages` must be a whole number ≥ 1, got `abc`",
            ),
            (
                "controller.stages",
                "invalid value: integer `-3`, expected usize",
                "`controller.stages` must be a whole number ≥ 1, got `-3`",
            ),
            (
                "controller.dt",
                "invalid type: boolean `true`, expected f64",
                "`controller.dt` must be a number, got `true`",
            ),
            (
                "controller.brake_always",
                "invalid type: integer `3`, expected a boolean",
                "`controller.brake_always` must be `true` or `false`, got `3`",
            ),
            (
                "name",
                "invalid type: sequence, expected a string",
                "`name` must be text in quotes, got a list",
            ),
            (
                "input.upper",
                "invalid type: integer `5`, expected a sequence",
                "`input.upper` must be a list of numbers, one per input, e.g. `[5, 5]`, got `5`",
            ),
        ];
        for (field, serde, expected) in cases {
            assert_eq!(plain(Some(field), None, serde), expected);
        }
    }

    #[test]
    fn unknown_and_missing_keys_are_named_in_full() {
        assert_eq!(
            plain(
                Some("controller"),
                None,
                "unknown field `stage`, expected one of `dt`, `horizon`"
            ),
            "unknown key `controller.stage`; valid keys here: dt, horizon"
        );
        assert_eq!(
            plain(Some("task.0"), None, "missing field `op`"),
            "`task.0.op` is missing"
        );
        assert!(plain(None, None, "missing field `task`").starts_with("`task` is missing: "));
        assert_eq!(
            plain(None, None, "invalid basic string, expected `\"`\n"),
            "invalid basic string, expected `\"`"
        );
    }
}
