//! `[params]`: named numbers and vectors a scenario uses by name in its task text, its reference
//! expressions, its initial state and an expression model's expressions, so that `--set
//! params.NAME=VALUE` (and a sweep) can move a target, an obstacle or a window.

use super::file::StateEntry;
use crate::lang::{Constant, Variables};

/// The most entries a vector parameter may have (the task language's vectors hold up to 8).
const MAX_ENTRIES: usize = 8;

/// The parameters of `[params]`, checked: each a finite number or a list of 1 to 8 finite
/// numbers, named as the task language names things. Errors are `(field, message)`.
pub(super) fn params_from(
    table: &toml::Table,
) -> Result<Vec<(String, Constant)>, (String, String)> {
    let mut out = Vec::with_capacity(table.len());
    for (name, value) in table {
        let field = format!("params.{name}");
        if !crate::lang::is_name(name) {
            return Err((
                field,
                "a parameter's name must be a letter or `_` followed by letters, digits or `_`, and not a reserved word of the task language".into(),
            ));
        }
        if name == "pi" || name == "t" || crate::spec::expr::Func::from_name(name).is_some() {
            return Err((
                field,
                format!("`{name}` already means something in expressions (the constant π, the time, or a function); choose another name"),
            ));
        }
        let number = |v: &toml::Value| match v {
            toml::Value::Float(x) => Some(*x),
            // A TOML integer is the number it writes.
            toml::Value::Integer(x) => Some(*x as f64),
            _ => None,
        };
        let constant = match value {
            toml::Value::Array(items) => {
                let values: Option<Vec<f64>> = items.iter().map(number).collect();
                match values {
                    Some(v) if (1..=MAX_ENTRIES).contains(&v.len()) => Constant::Vector(v),
                    _ => {
                        return Err((
                            field,
                            format!("must be a number or a list of 1 to {MAX_ENTRIES} numbers, got `{value}`"),
                        ))
                    }
                }
            }
            other => match number(other) {
                Some(x) => Constant::Number(x),
                None => {
                    return Err((
                        field,
                        format!(
                        "must be a number or a list of 1 to {MAX_ENTRIES} numbers, got `{other}`"
                    ),
                    ))
                }
            },
        };
        let finite = match &constant {
            Constant::Number(x) => x.is_finite(),
            Constant::Vector(v) => v.iter().all(|x| x.is_finite()),
        };
        if !finite {
            return Err((field, "must be finite".into()));
        }
        out.push((name.clone(), constant));
    }
    Ok(out)
}

/// The task language's variables `vars` with the parameters added.
pub(super) fn with_params(mut vars: Variables, params: &[(String, Constant)]) -> Variables {
    for (name, value) in params {
        vars = vars.with_constant(name, value.clone());
    }
    vars
}

/// A parameter named like one of the model's variables is refused: the task would read one
/// where the other was meant.
pub(super) fn check_clashes(
    params: &[(String, Constant)],
    vars: &Variables,
    inputs: &[String],
) -> Result<(), (String, String)> {
    for (name, _) in params {
        let clash = vars.state_names().contains(name)
            || vars.vectors().iter().any(|(n, _)| n == name)
            || inputs.contains(name);
        if clash {
            return Err((
                format!("params.{name}"),
                "is also the name of one of the model's variables or inputs; choose another name"
                    .into(),
            ));
        }
    }
    Ok(())
}

/// `initial.state` with its parameter expressions evaluated.
pub(super) fn resolve_state(
    entries: &[StateEntry],
    params: &[(String, Constant)],
) -> Result<Vec<f64>, (String, String)> {
    let vars = with_params(Variables::states::<&str>(&[]), params);
    entries
        .iter()
        .enumerate()
        .map(|(i, e)| match e {
            StateEntry::Number(v) => Ok(*v),
            StateEntry::Expression(text) => {
                let field = format!("initial.state.{i}");
                let expr = crate::lang::parse_expression(text, &vars)
                    .map_err(|e| (field.clone(), format!("\n{e}")))?;
                match expr.check() {
                    Ok(crate::spec::expr::Type::Scalar) => {}
                    _ => {
                        return Err((
                            field,
                            format!(
                                "`{text}` is not a number: an initial state entry is one number"
                            ),
                        ))
                    }
                }
                Ok(expr.value(&|_| 0.0).scalar())
            }
        })
        .collect()
}
