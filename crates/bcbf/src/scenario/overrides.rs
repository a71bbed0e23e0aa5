//! `--set KEY=VALUE` overrides on a scenario's complete TOML table, and the list of settable keys.
//! A key must name an existing key of the table, or one of the keys that are absent while unset
//! ([`optional_keys`]).

use super::ScenarioError;

pub(super) fn collect_keys(value: &toml::Value, prefix: &str, out: &mut Vec<String>) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match value {
        toml::Value::Table(t) => t.iter().for_each(|(k, v)| collect_keys(v, &join(k), out)),
        toml::Value::Array(a) if a.iter().all(|v| v.is_table()) && !a.is_empty() => a
            .iter()
            .enumerate()
            .for_each(|(i, v)| collect_keys(v, &join(&i.to_string()), out)),
        _ => out.push(prefix.to_string()),
    }
}

/// Applies `KEY=VALUE` to a complete scenario table. VALUE is a TOML value (`[10, 10]`, `0.02`,
/// `"stage0"`); a bare word is taken as a string. Lists are indexed by number (`task.1.interval`).
pub(super) fn apply_override(
    table: &mut toml::Table,
    assignment: &str,
) -> Result<(), ScenarioError> {
    let fail = |message: String| ScenarioError::Override {
        assignment: assignment.to_string(),
        message,
    };
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| fail("expected KEY=VALUE".into()))?;
    set_value(table, key.trim(), parse_value(raw.trim())).map_err(fail)
}

/// Sets the dotted `key` of a complete scenario table to `value`, as `--set` does; the error
/// names the key and lists the valid ones.
pub(crate) fn set_value(
    table: &mut toml::Table,
    key: &str,
    value: toml::Value,
) -> Result<(), String> {
    let path: Vec<&str> = key.split('.').collect();
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = set_path(&mut root, &path, "", value);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result
}

/// The value at the dotted `key` of a table, if there is one.
pub(crate) fn get_value<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = match value {
            toml::Value::Table(t) => t.get(part)?,
            toml::Value::Array(a) => a.get(part.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(value)
}

/// Keys a table may hold that are absent when unset (their default depends on other fields), by
/// the table's path with list indices written `N`.
fn optional_keys(table_path: &str) -> &'static [&'static str] {
    static MODEL_KEYS: std::sync::OnceLock<Vec<&'static str>> = std::sync::OnceLock::new();
    match table_path {
        "" => &["duration"],
        "model" => MODEL_KEYS.get_or_init(super::models::model_keys),
        "initial" => &["state"],
        "input" => &["lower", "upper"],
        "reference" => &["u", "offset", "amplitude", "frequency", "phase", "value"],
        "controller" => &["q", "feedback_parts", "supervisor"],
        "task.N" => &["lead"],
        "sim" => &["disturbance", "noise", "plant"],
        "sim.disturbance" | "sim.noise" => &["bound", "std"],
        "task.N.predicates.N" => &[
            "components",
            "center",
            "radius",
            "lower",
            "upper",
            "normal",
            "offset",
        ],
        _ => &[],
    }
}

/// `task.1.predicates.0` → `task.N.predicates.N`.
fn path_pattern(path: &str) -> String {
    path.split('.')
        .map(|s| if s.parse::<usize>().is_ok() { "N" } else { s })
        .collect::<Vec<_>>()
        .join(".")
}

fn set_path(
    value: &mut toml::Value,
    path: &[&str],
    walked: &str,
    new: toml::Value,
) -> Result<(), String> {
    let Some((head, rest)) = path.split_first() else {
        *value = new;
        return Ok(());
    };
    let here = join_key(walked, head);
    match value {
        toml::Value::Table(t) => {
            let optional = optional_keys(&path_pattern(walked));
            if !t.contains_key(*head) && optional.contains(head) && rest.is_empty() {
                t.insert(head.to_string(), new);
                return Ok(());
            }
            let mut keys: Vec<&str> = t
                .keys()
                .map(String::as_str)
                .chain(optional.iter().copied())
                .collect();
            keys.sort_unstable();
            keys.dedup();
            let valid = keys
                .iter()
                .map(|k| join_key(walked, k))
                .collect::<Vec<_>>()
                .join(", ");
            let Some(child) = t.get_mut(*head) else {
                return Err(format!("unknown key `{here}`; valid keys here: {valid}"));
            };
            set_path(child, rest, &here, new)
        }
        toml::Value::Array(items) => {
            let len = items.len();
            let Some(item) = head.parse::<usize>().ok().and_then(|i| items.get_mut(i)) else {
                return Err(format!(
                    "`{walked}` is a list of {len}: index it with 0..{}, e.g. `{walked}.0`",
                    len.max(1) - 1
                ));
            };
            set_path(item, rest, &here, new)
        }
        _ => Err(format!(
            "`{walked}` is a value, not a table: set `{walked}` itself"
        )),
    }
}

fn join_key(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// A `--set` VALUE: a TOML value, or a bare word taken as a string.
pub(crate) fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}
