//! Reference inputs `u_ref(t, x)` from a scenario's `[reference]` table: the paper's sinusoid, a
//! constant, or one expression of `t` and the state per input.

use super::file::ReferenceFile;
use super::task::variables_over;
use crate::dynamics::Plant;
use crate::sim::{Reference, Sinusoid};

/// A reference input from a scenario file.
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceInput {
    /// `offset + amplitude · sin(ω t + phase)`.
    Sinusoid(Sinusoid),
    /// A constant input.
    Constant(Vec<f64>),
    /// One expression of `t` and the state per input.
    Expression(ExpressionReference),
}

/// `u_ref(t, x)` given as one expression per input in the task language, over the model's
/// variables and `t` (see `docs/scenario.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct ExpressionReference {
    exprs: Vec<crate::spec::expr::Expr>,
    text: Vec<String>,
    n: usize,
}

impl ExpressionReference {
    /// Compiles one scalar expression per input over `vars` (the model's variables followed by
    /// `t`, as [`reference_variables`] builds them). Returns the index of the failing expression
    /// with the error.
    pub fn parse<S: AsRef<str>>(
        text: &[S],
        vars: &crate::lang::Variables,
    ) -> Result<Self, (usize, crate::lang::LangError)> {
        let n = vars.state_names().len() - 1;
        let exprs = text
            .iter()
            .enumerate()
            .map(|(i, e)| crate::lang::parse_expression(e.as_ref(), vars).map_err(|err| (i, err)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(ExpressionReference {
            exprs,
            text: text.iter().map(|s| s.as_ref().to_string()).collect(),
            n,
        })
    }

    /// The expressions as written.
    pub fn text(&self) -> &[String] {
        &self.text
    }
}

impl Reference for ExpressionReference {
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        let n = self.n;
        let read = |k: usize| if k < n { x[k] } else { t };
        for (o, e) in out.iter_mut().zip(&self.exprs) {
            *o = e.value(&read).scalar();
        }
    }
}

/// The variables a reference expression may use: the model's (as in tasks) and the time `t`,
/// which takes the slot after the last state.
pub fn reference_variables(plant: &dyn Plant) -> crate::lang::Variables {
    let mut names = plant.state_names().to_vec();
    names.push("t".into());
    variables_over(&names, plant)
}

impl Reference for ReferenceInput {
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        match self {
            ReferenceInput::Sinusoid(s) => s.eval(t, x, out),
            ReferenceInput::Constant(v) => out.copy_from_slice(v),
            ReferenceInput::Expression(e) => e.eval(t, x, out),
        }
    }
}

pub(super) fn reference_from(
    r: &ReferenceFile,
    plant: &dyn Plant,
    params: &[(String, crate::lang::Constant)],
) -> Result<ReferenceInput, (String, String)> {
    let m = plant.input_dim();
    let inputs = plant.input_names().join(", ");
    let unused = |allowed: &[&str]| -> Result<(), (String, String)> {
        let present = [
            ("u", r.u.is_some()),
            ("offset", r.offset.is_some()),
            ("amplitude", r.amplitude.is_some()),
            ("frequency", r.frequency.is_some()),
            ("phase", r.phase.is_some()),
            ("value", r.value.is_some()),
        ];
        match present.iter().find(|(k, p)| *p && !allowed.contains(k)) {
            Some((k, _)) => Err((
                format!("reference.{k}"),
                format!("does not apply to kind = \"{}\"", r.kind),
            )),
            None => Ok(()),
        }
    };
    let vector =
        |name: &str, v: &Option<Vec<f64>>, default: f64| -> Result<Vec<f64>, (String, String)> {
            let v = v.clone().unwrap_or_else(|| vec![default; m]);
            if v.len() != m {
                return Err((
                    format!("reference.{name}"),
                    format!(
                        "has {} entries, the model has {m} inputs ({inputs})",
                        v.len()
                    ),
                ));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err((format!("reference.{name}"), "must be finite".into()));
            }
            Ok(v)
        };
    match r.kind.as_str() {
        "expression" => {
            unused(&["u"])?;
            let Some(text) = &r.u else {
                return Err((
                    "reference.u".into(),
                    format!("kind = \"expression\" needs `u`, one expression of t and the state per input ({inputs}), e.g. u = [\"2.5 + sin(pi * t)\", \"-vy\"]"),
                ));
            };
            if text.len() != m {
                return Err((
                    "reference.u".into(),
                    format!(
                        "has {} expressions, the model has {m} inputs ({inputs})",
                        text.len()
                    ),
                ));
            }
            let vars = super::params::with_params(reference_variables(plant), params);
            ExpressionReference::parse(text, &vars)
                .map(ReferenceInput::Expression)
                .map_err(|(i, e)| (format!("reference.u.{i}"), format!("\n{e}")))
        }
        "sinusoid" => {
            unused(&["offset", "amplitude", "frequency", "phase"])?;
            Ok(ReferenceInput::Sinusoid(Sinusoid {
                offset: vector("offset", &r.offset, 0.0)?,
                amplitude: vector("amplitude", &r.amplitude, 0.0)?,
                frequency: vector("frequency", &r.frequency, 0.0)?,
                phase: vector("phase", &r.phase, 0.0)?,
            }))
        }
        "constant" => {
            unused(&["value"])?;
            Ok(ReferenceInput::Constant(vector("value", &r.value, 0.0)?))
        }
        other => Err((
            "reference.kind".into(),
            format!("must be `expression`, `sinusoid` or `constant`, got `{other}`"),
        )),
    }
}
