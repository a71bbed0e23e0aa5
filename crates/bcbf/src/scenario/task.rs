//! The task of a scenario: text in the task language, or `[[task]]` tables of structured
//! predicates, compiled over the model's variables.

use super::file::{PredicateFile, ScenarioFile, TaskFile};
use crate::dynamics::Plant;
use crate::spec::{Predicate, Shape, Side, StateFormula, Task, Temporal};

pub(super) fn task_from(
    file: &ScenarioFile,
    plant: &dyn Plant,
    params: &[(String, crate::lang::Constant)],
) -> Result<Task, (String, String)> {
    let parts = match &file.task {
        TaskFile::Text(text) => return task_from_text(text, plant, params),
        TaskFile::Parts(parts) => parts,
    };
    if parts.is_empty() {
        return Err((
            "task".into(),
            "the task has no parts: add at least one [[task]]".into(),
        ));
    }
    let mut builder = Task::builder(plant.state_names());
    let position: Vec<String> = plant
        .position()
        .iter()
        .map(|&i| plant.state_names()[i].clone())
        .collect();
    for (k, part) in parts.iter().enumerate() {
        let field = |f: &str| format!("task.{k}.{f}");
        let op = match part.op.as_str() {
            "always" | "G" | "globally" => Temporal::Always,
            "eventually" | "F" | "finally" => Temporal::Eventually,
            other => {
                return Err((
                    field("op"),
                    format!("must be `always` or `eventually`, got `{other}`"),
                ))
            }
        };
        let [a, b] = part.interval[..] else {
            return Err((
                field("interval"),
                format!("must be [a, b], got {} numbers", part.interval.len()),
            ));
        };
        if !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b) {
            return Err((
                field("interval"),
                format!("must satisfy 0 ≤ a ≤ b, finite; got [{a}, {b}]"),
            ));
        }
        if op == Temporal::Always && part.lead.is_some() {
            return Err((field("lead"), "applies to eventually parts only".into()));
        }
        let mut literals = Vec::new();
        for (j, p) in part.predicates.iter().enumerate() {
            let pfield = |f: &str| format!("task.{k}.predicates.{j}.{f}");
            literals.push(predicate_from(p, &position, plant.state_names(), &pfield)?);
        }
        builder = builder.part(op, a, b, StateFormula::all(literals), part.lead);
    }
    builder.build().map_err(|e| ("task".into(), e.to_string()))
}

/// The variables of the model for the task language: its state components, `p` for its position
/// vector and `v` for its velocity vector where it has one.
pub fn model_variables(plant: &dyn Plant) -> crate::lang::Variables {
    variables_over(plant.state_names(), plant)
}

/// Variables named `names` (the plant's states first), with `p` and `v` over the plant's position
/// and velocity components unless a variable already has that name.
pub(super) fn variables_over(names: &[String], plant: &dyn Plant) -> crate::lang::Variables {
    let pick = |idx: &[usize]| idx.iter().map(|&i| names[i].clone()).collect::<Vec<_>>();
    let mut vars = crate::lang::Variables::states(names);
    let takes = |n: &str| !names.iter().any(|s| s == n);
    if takes("p") {
        vars = vars.with_vector("p", &pick(plant.position()));
    }
    if let (Some(v), true) = (plant.velocity(), takes("v")) {
        vars = vars.with_vector("v", &pick(v));
    }
    vars
}

fn task_from_text(
    text: &str,
    plant: &dyn Plant,
    params: &[(String, crate::lang::Constant)],
) -> Result<Task, (String, String)> {
    let vars = super::params::with_params(model_variables(plant), params);
    crate::lang::parse_task(text, &vars).map_err(|e| ("task".to_string(), format!("\n{e}")))
}

fn predicate_from(
    p: &PredicateFile,
    position: &[String],
    state_names: &[String],
    field: &dyn Fn(&str) -> String,
) -> Result<Predicate, (String, String)> {
    let components = p.components.clone().unwrap_or_else(|| position.to_vec());
    let side = match p.side.as_str() {
        "inside" => Side::Inside,
        "outside" => Side::Outside,
        other => {
            return Err((
                field("side"),
                format!("must be `inside` or `outside`, got `{other}`"),
            ))
        }
    };
    let need = |name: &str, v: &Option<Vec<f64>>| {
        v.clone()
            .ok_or_else(|| (field(name), format!("a {} needs `{name}`", p.shape)))
    };
    let need1 = |name: &str, v: Option<f64>| {
        v.ok_or_else(|| (field(name), format!("a {} needs `{name}`", p.shape)))
    };
    let unused = |names: &[(&str, bool)]| -> Result<(), (String, String)> {
        match names.iter().find(|(_, present)| *present) {
            Some((name, _)) => Err((field(name), format!("does not apply to a {}", p.shape))),
            None => Ok(()),
        }
    };
    let shape = match p.shape.as_str() {
        "ball" => {
            unused(&[
                ("lower", p.lower.is_some()),
                ("upper", p.upper.is_some()),
                ("normal", p.normal.is_some()),
                ("offset", p.offset.is_some()),
            ])?;
            Shape::Ball {
                center: need("center", &p.center)?,
                radius: need1("radius", p.radius)?,
            }
        }
        "box" => {
            unused(&[
                ("center", p.center.is_some()),
                ("radius", p.radius.is_some()),
                ("normal", p.normal.is_some()),
                ("offset", p.offset.is_some()),
            ])?;
            Shape::Box {
                lower: need("lower", &p.lower)?,
                upper: need("upper", &p.upper)?,
            }
        }
        "half_plane" => {
            unused(&[
                ("center", p.center.is_some()),
                ("radius", p.radius.is_some()),
                ("lower", p.lower.is_some()),
                ("upper", p.upper.is_some()),
            ])?;
            Shape::HalfPlane {
                normal: need("normal", &p.normal)?,
                offset: need1("offset", p.offset)?,
            }
        }
        other => {
            return Err((
                field("shape"),
                format!("must be `ball`, `box` or `half_plane`, got `{other}`"),
            ))
        }
    };
    let mut predicate = Predicate::new(&components, shape, side);
    predicate.resolve(state_names).map_err(|e| {
        let name = match &e {
            crate::spec::SpecError::UnknownComponent { .. } => "components",
            crate::spec::SpecError::Expression(_) => "expression",
            crate::spec::SpecError::Dimension { what, .. } => what,
            crate::spec::SpecError::Range { what, .. } => {
                what.split_whitespace().next().unwrap_or("shape")
            }
        };
        (field(name), e.to_string())
    })?;
    Ok(predicate)
}
