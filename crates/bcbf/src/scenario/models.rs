//! The model registry: every `kind` a scenario's `[model]` table may name, the built-in models
//! and `kind = "expression"` alike. Each kind reads its own parameters from the table through a
//! [`ParamReader`], which rejects every key the kind does not read (a misspelt key, or a key of
//! another kind) and names the kind's keys in the message.

use super::file::ModelFile;
use crate::dynamics::{
    DoubleIntegrator, DynamicUnicycle, DynamicUnicycleParams, ExpressionModelSpec, ParamError,
    PlanarQuadrotor, PlanarQuadrotorParams, Plant, SingleIntegrator, Unicycle, UnicycleParams,
};

/// The model kinds a scenario can name, in the registry's order.
pub const MODEL_KINDS: [&str; 8] = [
    "single_integrator_2d",
    "double_integrator_1d",
    "double_integrator_2d",
    "double_integrator_3d",
    "unicycle",
    "dynamic_unicycle",
    "planar_quadrotor",
    "expression",
];

/// One kind of model: its name, the `[model]` keys it reads and how it is built from them.
pub struct ModelKind {
    /// The `kind` value.
    pub name: &'static str,
    /// The parameter keys this kind reads (besides `kind`).
    pub keys: &'static [&'static str],
    build: BuildFn,
}

/// How a kind builds its plant from its parameters.
type BuildFn = fn(&mut ParamReader<'_>, &BuildContext<'_>) -> Result<Box<dyn Plant>, ParamError>;

/// What a model may need to know of the rest of the scenario when it is built.
pub(super) struct BuildContext<'a> {
    /// `initial.state`, where the file gives it.
    pub initial_state: Option<&'a [f64]>,
    /// The scenario's parameters, for an expression model's expressions.
    pub params: &'a [(String, crate::lang::Constant)],
}

const EXPRESSION_KEYS: [&str; 10] = [
    "states",
    "inputs",
    "position",
    "velocity",
    "f",
    "g",
    "brake",
    "goal",
    "substeps",
    "constants",
];

/// Every kind, in the order of [`MODEL_KINDS`].
static REGISTRY: [ModelKind; 8] = [
    ModelKind {
        name: "single_integrator_2d",
        keys: &["goal_kp"],
        build: |p, _| {
            let mut m = SingleIntegrator::new();
            p.number("goal_kp", &mut m.goal_kp)?;
            p.finish(m.validate())?;
            Ok(Box::new(m))
        },
    },
    ModelKind {
        name: "double_integrator_1d",
        keys: &DOUBLE_INTEGRATOR_KEYS,
        build: |p, _| double_integrator(p, 1),
    },
    ModelKind {
        name: "double_integrator_2d",
        keys: &DOUBLE_INTEGRATOR_KEYS,
        build: |p, _| double_integrator(p, 2),
    },
    ModelKind {
        name: "double_integrator_3d",
        keys: &DOUBLE_INTEGRATOR_KEYS,
        build: |p, _| double_integrator(p, 3),
    },
    ModelKind {
        name: "unicycle",
        keys: &[
            "substeps",
            "goal_speed_gain",
            "goal_turn_gain",
            "goal_radius",
        ],
        build: |p, _| {
            let mut q = UnicycleParams::default();
            p.count("substeps", &mut q.substeps)?;
            p.number("goal_speed_gain", &mut q.goal_speed_gain)?;
            p.number("goal_turn_gain", &mut q.goal_turn_gain)?;
            p.number("goal_radius", &mut q.goal_radius)?;
            p.finish(q.validate())?;
            Ok(Box::new(Unicycle::model(q)?))
        },
    },
    ModelKind {
        name: "dynamic_unicycle",
        keys: &[
            "substeps",
            "brake_gain",
            "goal_speed_gain",
            "goal_accel_gain",
            "goal_turn_gain",
            "goal_radius",
        ],
        build: |p, _| {
            let mut q = DynamicUnicycleParams::default();
            p.count("substeps", &mut q.substeps)?;
            p.number("brake_gain", &mut q.brake_gain)?;
            p.number("goal_speed_gain", &mut q.goal_speed_gain)?;
            p.number("goal_accel_gain", &mut q.goal_accel_gain)?;
            p.number("goal_turn_gain", &mut q.goal_turn_gain)?;
            p.number("goal_radius", &mut q.goal_radius)?;
            p.finish(q.validate())?;
            Ok(Box::new(DynamicUnicycle::model(q)?))
        },
    },
    ModelKind {
        name: "planar_quadrotor",
        keys: &[
            "mass",
            "inertia",
            "arm",
            "gravity",
            "substeps",
            "brake_gain",
            "attitude_kp",
            "attitude_kd",
            "max_tilt",
            "goal_kp",
            "goal_kd",
        ],
        build: |p, _| {
            let mut q = PlanarQuadrotorParams::default();
            p.number("mass", &mut q.mass)?;
            p.number("inertia", &mut q.inertia)?;
            p.number("arm", &mut q.arm)?;
            p.number("gravity", &mut q.gravity)?;
            p.count("substeps", &mut q.substeps)?;
            p.number("brake_gain", &mut q.brake_gain)?;
            p.number("attitude_kp", &mut q.attitude_kp)?;
            p.number("attitude_kd", &mut q.attitude_kd)?;
            p.number("max_tilt", &mut q.max_tilt)?;
            p.number("goal_kp", &mut q.goal_kp)?;
            p.number("goal_kd", &mut q.goal_kd)?;
            p.finish(q.validate())?;
            Ok(Box::new(PlanarQuadrotor::model(q)?))
        },
    },
    ModelKind {
        name: "expression",
        keys: &EXPRESSION_KEYS,
        build: expression_model,
    },
];

const DOUBLE_INTEGRATOR_KEYS: [&str; 3] = ["brake_gain", "goal_kp", "goal_kd"];

fn double_integrator(p: &mut ParamReader<'_>, dim: usize) -> Result<Box<dyn Plant>, ParamError> {
    let mut m = DoubleIntegrator::new(dim);
    p.number("brake_gain", &mut m.brake_gain)?;
    p.number("goal_kp", &mut m.goal_kp)?;
    p.number("goal_kd", &mut m.goal_kd)?;
    p.finish(m.validate())?;
    Ok(Box::new(m))
}

/// `kind = "expression"`: the model's names, its drift and input matrix, its laws and constants,
/// all from the table (docs/models.md).
fn expression_model(
    p: &mut ParamReader<'_>,
    context: &BuildContext<'_>,
) -> Result<Box<dyn Plant>, ParamError> {
    let mut substeps = 1;
    p.count("substeps", &mut substeps)?;
    let spec = ExpressionModelSpec {
        name: "expression".into(),
        states: p.required(
            ParamReader::strings,
            "states",
            "the state names, e.g. states = [\"px\", \"py\", \"theta\"]",
        )?,
        inputs: p.required(
            ParamReader::strings,
            "inputs",
            "the input names, e.g. inputs = [\"v\", \"omega\"]",
        )?,
        position: p.required(
            ParamReader::strings,
            "position",
            "the states of the task's position p, e.g. position = [\"px\", \"py\"]",
        )?,
        velocity: p.strings("velocity")?.unwrap_or_default(),
        f: p.required(
            ParamReader::strings,
            "f",
            "the drift, one expression per state",
        )?,
        g: p.required(
            ParamReader::string_rows,
            "g",
            "the input matrix, one row of one expression per input for each state",
        )?,
        brake: p.strings("brake")?,
        goal: p.strings("goal")?,
        constants: p.constants("constants")?,
        params: context.params.to_vec(),
        substeps,
    };
    p.finish(Ok(()))?;
    let model = spec.build()?;
    let zeros = vec![0.0; spec.states.len()];
    let x0 = context.initial_state.unwrap_or(&zeros);
    if x0.len() == spec.states.len() {
        spec.check_finite_at(x0)?;
    }
    Ok(Box::new(model))
}

/// Builds the plant of `[model]`; the error's field is the `[model]` key, without the `model.`
/// prefix.
pub(super) fn model_from(
    file: &ModelFile,
    context: &BuildContext<'_>,
) -> Result<Box<dyn Plant>, ParamError> {
    let Some(kind) = REGISTRY.iter().find(|k| k.name == file.kind) else {
        return Err(ParamError::new(
            "kind",
            format!(
                "unknown model `{}`; known: {}",
                file.kind,
                MODEL_KINDS.join(", ")
            ),
        ));
    };
    let mut reader = ParamReader {
        kind: kind.name,
        table: &file.params,
        known: kind.keys,
        read: Vec::new(),
    };
    (kind.build)(&mut reader, context)
}

/// Every parameter key of some model kind (for `--set model.KEY=...` on a key the file leaves out).
pub(super) fn model_keys() -> Vec<&'static str> {
    let mut keys: Vec<&'static str> = REGISTRY
        .iter()
        .flat_map(|k| k.keys.iter().copied())
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys
}

/// Reads one kind's parameters from `[model]`, remembering which keys it read, so that a key of
/// another kind (or a misspelt one) is rejected with the kind's keys.
pub struct ParamReader<'a> {
    kind: &'static str,
    table: &'a toml::Table,
    known: &'static [&'static str],
    read: Vec<&'static str>,
}

impl ParamReader<'_> {
    fn get(&mut self, key: &'static str) -> Option<&toml::Value> {
        debug_assert!(self.known.contains(&key), "`{key}` is declared by its kind");
        self.read.push(key);
        self.table.get(key)
    }

    /// A number, if present, into `out`.
    pub fn number(&mut self, key: &'static str, out: &mut f64) -> Result<(), ParamError> {
        match self.get(key) {
            None => Ok(()),
            Some(toml::Value::Float(v)) => {
                *out = *v;
                Ok(())
            }
            Some(toml::Value::Integer(v)) => {
                *out = *v as f64;
                Ok(())
            }
            Some(other) => Err(ParamError::new(
                key,
                format!("must be a number, got `{other}`"),
            )),
        }
    }

    /// A whole number, if present, into `out`.
    pub fn count(&mut self, key: &'static str, out: &mut usize) -> Result<(), ParamError> {
        match self.get(key) {
            None => Ok(()),
            Some(toml::Value::Integer(v)) if *v >= 0 => {
                *out = usize::try_from(*v).unwrap_or(usize::MAX);
                Ok(())
            }
            Some(other) => Err(ParamError::new(
                key,
                format!("must be a whole number ≥ 1, got `{other}`"),
            )),
        }
    }

    /// A list of strings, if present.
    pub fn strings(&mut self, key: &'static str) -> Result<Option<Vec<String>>, ParamError> {
        let Some(value) = self.get(key) else {
            return Ok(None);
        };
        string_list(value).map(Some).ok_or_else(|| {
            ParamError::new(key, format!("must be a list of strings, got `{value}`"))
        })
    }

    /// A list of lists of strings (a matrix, one list per row), if present.
    pub fn string_rows(
        &mut self,
        key: &'static str,
    ) -> Result<Option<Vec<Vec<String>>>, ParamError> {
        let Some(value) = self.get(key) else {
            return Ok(None);
        };
        let rows = match value {
            toml::Value::Array(rows) => rows.iter().map(string_list).collect::<Option<Vec<_>>>(),
            _ => None,
        };
        rows.map(Some).ok_or_else(|| {
            ParamError::new(
                key,
                format!("must be a list of rows, each a list of strings, e.g. [[\"0\", \"1\"], [\"1\", \"0\"]]; got `{value}`"),
            )
        })
    }

    /// A table of named numbers (`[model.constants]`), in the file's order; empty if absent.
    pub fn constants(&mut self, key: &'static str) -> Result<Vec<(String, f64)>, ParamError> {
        let Some(value) = self.get(key) else {
            return Ok(Vec::new());
        };
        let toml::Value::Table(table) = value else {
            return Err(ParamError::new(
                key,
                format!("must be a table of named numbers, e.g. [model.constants] mass = 0.5; got `{value}`"),
            ));
        };
        table
            .iter()
            .map(|(name, v)| match v {
                toml::Value::Float(x) => Ok((name.clone(), *x)),
                toml::Value::Integer(x) => Ok((name.clone(), *x as f64)),
                other => Err(ParamError::new(
                    format!("{key}.{name}"),
                    format!("must be a number, got `{other}`"),
                )),
            })
            .collect()
    }

    /// `read(self, key)`, or an error saying what `key` must hold.
    pub fn required<T>(
        &mut self,
        read: fn(&mut Self, &'static str) -> Result<Option<T>, ParamError>,
        key: &'static str,
        what: &str,
    ) -> Result<T, ParamError> {
        read(self, key)?.ok_or_else(|| {
            ParamError::new(
                key,
                format!("kind = \"{}\" needs `{key}`: {what}", self.kind),
            )
        })
    }

    /// Rejects keys the kind does not read, then passes on the model's own range checks.
    pub fn finish(&self, validate: Result<(), ParamError>) -> Result<(), ParamError> {
        if let Some(key) = self.table.keys().find(|k| !self.read.contains(&k.as_str())) {
            let mut known = self.known.to_vec();
            known.sort_unstable();
            let valid = if known.is_empty() {
                "it has no parameters".to_string()
            } else {
                format!("its parameters are {}", known.join(", "))
            };
            return Err(ParamError::new(
                key.clone(),
                format!("is not a parameter of model `{}`; {valid}", self.kind),
            ));
        }
        validate
    }
}

fn string_list(value: &toml::Value) -> Option<Vec<String>> {
    match value {
        toml::Value::Array(items) => items
            .iter()
            .map(|v| v.as_str().map(str::to_string))
            .collect(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_registry_lists_every_kind_in_order() {
        let names: Vec<&str> = REGISTRY.iter().map(|k| k.name).collect();
        assert_eq!(names, MODEL_KINDS);
    }
}
