//! Models written as expressions of the task language (a scenario's `kind = "expression"`):
//! the drift `f`, the input matrix `g`, and the braking and go-to-goal laws, each entry an
//! expression over the states and the model's named constants.
//!
//! The vector field `ẋ = f(x) + g(x) u` is an [`ExpressionField`] behind the [`Rk4`] adapter like
//! every nonlinear model: the expression evaluator is generic over dual numbers, so the step's
//! Jacobians are exact (no finite differences). The laws are unsaturated inputs, clamped to the
//! input box with their exact Jacobians ([`clamped_policy`]); the goal law reads the goal position
//! as `gx, gy(, gz)`.

use super::{clamped_policy, BrakingPolicy, GoalPolicy, Model, ParamError, Rk4, StateSpace};
use super::{VectorField, MAX_DIM};
use crate::lang::Variables;
use crate::spec::expr::{Expr, Type};
use nalgebra::DMatrix;
use num_dual::{Dual64, DualNum};

/// The names the goal law reads the goal position from, one per position component.
const GOAL_NAMES: [&str; 3] = ["gx", "gy", "gz"];

/// The text of an expression model, as a scenario's `[model]` table gives it (docs/models.md).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExpressionModelSpec {
    /// The model's name (for messages and files).
    pub name: String,
    /// State names.
    pub states: Vec<String>,
    /// Input names.
    pub inputs: Vec<String>,
    /// The states of the task's position vector `p`.
    pub position: Vec<String>,
    /// The states of the task's velocity vector `v` (empty: none).
    pub velocity: Vec<String>,
    /// The drift, one expression per state.
    pub f: Vec<String>,
    /// The input matrix, one row per state of one expression per input.
    pub g: Vec<Vec<String>>,
    /// The braking law, one expression per input (clamped to the input bounds).
    pub brake: Option<Vec<String>>,
    /// The go-to-goal law, one expression per input, over the states and the goal `gx, gy(, gz)`.
    pub goal: Option<Vec<String>>,
    /// Named constants, usable in every expression (`[model.constants]`).
    pub constants: Vec<(String, f64)>,
    /// The scenario's parameters (`[params]`), usable in every expression where no state,
    /// constant or goal component has the same name.
    pub params: Vec<(String, crate::lang::Constant)>,
    /// RK4 substeps per control step.
    pub substeps: usize,
}

/// An expression model's error: the key (`f.2`, `g.1.0`, `brake.0`, as `--set model.KEY` spells
/// it, counting from 0) and what is wrong there.
pub type ExpressionError = ParamError;

impl ExpressionModelSpec {
    /// Compiles the expressions into a model. Each error names its key and element (`f.2`, the
    /// drift of the third state) and, for an expression, the line and column inside it.
    pub fn build(&self) -> Result<Model<Rk4<ExpressionField>>, ParamError> {
        let compiled = self.compile()?;
        let mut model = Model::new(
            self.name.clone(),
            compiled.space,
            Rk4::new(compiled.field, self.substeps)?,
        )?;
        if let Some(brake) = compiled.brake {
            model = model.with_braking(brake);
        }
        if let Some(goal) = compiled.goal {
            model = model.with_goal(goal);
        }
        Ok(model)
    }

    /// Checks that `f`, `g` and the unclamped braking law are finite at the state `x` (the error
    /// names the first entry that is not, e.g. `f.2`).
    pub fn check_finite_at(&self, x: &[f64]) -> Result<(), ParamError> {
        let compiled = self.compile()?;
        compiled.field.check_finite_at(x)?;
        if let Some(brake) = &compiled.brake {
            if let Some((j, v)) = brake
                .value_at(x, &[])
                .into_iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite())
            {
                return Err(ParamError::new(
                    format!("brake.{j}"),
                    format!("is {v} at the initial state"),
                ));
            }
        }
        Ok(())
    }

    fn compile(&self) -> Result<Compiled, ParamError> {
        let space = StateSpace::new(&self.states, &self.inputs)?
            .with_position(&self.position)?
            .with_velocity(&self.velocity)?;
        let (n, m) = (space.state_dim(), space.input_dim());
        self.check_constants(&space)?;
        let constants: Vec<f64> = self.constants.iter().map(|(_, v)| *v).collect();
        let vars = self.variables(&space, &[]);
        if self.f.len() != n {
            return Err(ParamError::new(
                "f",
                format!(
                    "has {} expressions, the model has {n} states ({})",
                    self.f.len(),
                    self.states.join(", ")
                ),
            ));
        }
        let f = self
            .f
            .iter()
            .enumerate()
            .map(|(i, e)| {
                compile(
                    e,
                    &vars,
                    &format!("f.{i}"),
                    &format!("the drift of `{}`", self.states[i]),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let g = self.input_matrix(&vars, n, m)?;
        let field = ExpressionField {
            n,
            m,
            f,
            g,
            constants: constants.clone(),
        };
        let brake = match &self.brake {
            Some(text) => {
                let exprs = self.law("brake", text, &vars, m)?;
                Some(ExpressionLaw::new(exprs, n, constants.clone()))
            }
            None => None,
        };
        let mut goal_law = None;
        if let Some(goal) = &self.goal {
            let goal_names = &GOAL_NAMES[..space.position().len().min(3)];
            if space.position().len() > 3 {
                return Err(ParamError::new(
                    "goal",
                    "a go-to-goal law needs a position of at most 3 states (its goal is gx, gy, gz)",
                ));
            }
            let vars = self.variables(&space, goal_names);
            let exprs = self.law("goal", goal, &vars, m)?;
            goal_law = Some(ExpressionLaw::new(exprs, n, constants));
        }
        Ok(Compiled {
            space,
            field,
            brake,
            goal: goal_law,
        })
    }

    /// Constants must be finite and named apart from the states and inputs.
    fn check_constants(&self, space: &StateSpace) -> Result<(), ParamError> {
        for (i, (name, value)) in self.constants.iter().enumerate() {
            let key = format!("constants.{name}");
            if space.state_index(name).is_some() || space.input_names().contains(name) {
                return Err(ParamError::new(
                    key,
                    "is also the name of a state or an input",
                ));
            }
            if GOAL_NAMES.contains(&name.as_str()) {
                return Err(ParamError::new(
                    key,
                    "is the name of a goal component (gx, gy, gz)",
                ));
            }
            if self.constants[..i].iter().any(|(n, _)| n == name) {
                return Err(ParamError::new(key, "is named twice"));
            }
            if !value.is_finite() {
                return Err(ParamError::new(key, format!("must be finite, got {value}")));
            }
        }
        Ok(())
    }

    /// The expressions' variables: the states, then the constants, then `extra` (the goal), with
    /// `p` and `v` stacking the position and velocity where no state is so named.
    fn variables(&self, space: &StateSpace, extra: &[&str]) -> Variables {
        let names: Vec<String> = self
            .states
            .iter()
            .cloned()
            .chain(self.constants.iter().map(|(n, _)| n.clone()))
            .chain(extra.iter().map(|s| s.to_string()))
            .collect();
        let pick = |idx: &[usize]| {
            idx.iter()
                .map(|&i| self.states[i].clone())
                .collect::<Vec<_>>()
        };
        let free = |name: &str| !names.iter().any(|s| s == name);
        let mut vars = Variables::states(&names);
        if free("p") {
            vars = vars.with_vector("p", &pick(space.position()));
        }
        if let (Some(v), true) = (space.velocity(), free("v")) {
            vars = vars.with_vector("v", &pick(v));
        }
        for (name, value) in &self.params {
            if free(name) {
                vars = vars.with_constant(name, value.clone());
            }
        }
        vars
    }

    fn input_matrix(
        &self,
        vars: &Variables,
        n: usize,
        m: usize,
    ) -> Result<Vec<Option<Expr>>, ParamError> {
        if self.g.len() != n {
            return Err(ParamError::new(
                "g",
                format!(
                    "has {} rows, the model has {n} states ({}): one row per state",
                    self.g.len(),
                    self.states.join(", ")
                ),
            ));
        }
        let mut g = Vec::with_capacity(n * m);
        for (i, row) in self.g.iter().enumerate() {
            if row.len() != m {
                return Err(ParamError::new(
                    format!("g.{i}"),
                    format!(
                        "has {} entries, the model has {m} inputs ({}): one per input",
                        row.len(),
                        self.inputs.join(", ")
                    ),
                ));
            }
            for (j, e) in row.iter().enumerate() {
                let what = format!("the effect of `{}` on `{}`", self.inputs[j], self.states[i]);
                let expr = compile(e, vars, &format!("g.{i}.{j}"), &what)?;
                g.push((expr != Expr::Num(0.0)).then_some(expr));
            }
        }
        Ok(g)
    }

    fn law(
        &self,
        key: &str,
        text: &[String],
        vars: &Variables,
        m: usize,
    ) -> Result<Vec<Expr>, ParamError> {
        if text.len() != m {
            return Err(ParamError::new(
                key,
                format!(
                    "has {} expressions, the model has {m} inputs ({}): one per input",
                    text.len(),
                    self.inputs.join(", ")
                ),
            ));
        }
        text.iter()
            .enumerate()
            .map(|(j, e)| {
                compile(
                    e,
                    vars,
                    &format!("{key}.{j}"),
                    &format!("input `{}`", self.inputs[j]),
                )
            })
            .collect()
    }
}

/// An expression model's parts, compiled.
struct Compiled {
    space: StateSpace,
    field: ExpressionField,
    brake: Option<ExpressionLaw>,
    goal: Option<ExpressionLaw>,
}

/// Parses one scalar expression; the error names `key` and `what` it is, with the line and column.
fn compile(text: &str, vars: &Variables, key: &str, what: &str) -> Result<Expr, ParamError> {
    let expr = crate::lang::parse_expression(text, vars)
        .map_err(|e| ParamError::new(key, format!("({what}) {e}")))?;
    match expr.check() {
        Ok(Type::Scalar) => Ok(expr),
        Ok(other) => Err(ParamError::new(
            key,
            format!("({what}) must be a number, got {other}"),
        )),
        Err(e) => Err(ParamError::new(key, format!("({what}) {e}"))),
    }
}

/// The vector field `ẋ = f(x) + g(x) u` of an expression model, evaluated on any dual number type.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpressionField {
    n: usize,
    m: usize,
    f: Vec<Expr>,
    /// Row-major `n × m`; `None` where the entry is the literal 0.
    g: Vec<Option<Expr>>,
    constants: Vec<f64>,
}

impl ExpressionField {
    /// The first entry of `f` or `g` that is not finite at `x`, as an error naming it (`f.2`,
    /// `g.1.0`).
    pub fn check_finite_at(&self, x: &[f64]) -> Result<(), ParamError> {
        let read = |k: usize| slot(x, &self.constants, &[], k);
        for (i, e) in self.f.iter().enumerate() {
            let v = e.value(&read).scalar();
            if !v.is_finite() {
                return Err(ParamError::new(
                    format!("f.{i}"),
                    format!("is {v} at the initial state"),
                ));
            }
        }
        for (k, e) in self.g.iter().enumerate() {
            let v = e.as_ref().map_or(0.0, |e| e.value(&read).scalar());
            if !v.is_finite() {
                let (i, j) = (k / self.m, k % self.m);
                return Err(ParamError::new(
                    format!("g.{i}.{j}"),
                    format!("is {v} at the initial state"),
                ));
            }
        }
        Ok(())
    }
}

/// Variable slot `k`: a state, then a constant, then an extra value (the goal).
fn slot<D: DualNum<Primitive = f64> + Copy>(
    x: &[D],
    constants: &[f64],
    extra: &[f64],
    k: usize,
) -> D {
    let n = x.len();
    if k < n {
        x[k]
    } else if k < n + constants.len() {
        D::from(constants[k - n])
    } else {
        D::from(extra[k - n - constants.len()])
    }
}

/// The degree of `e` in the states (slots below `n`): `Some(0)` constant, `Some(1)` affine, `None`
/// anything else (or not known to be affine).
fn degree(e: &Expr, n: usize) -> Option<u8> {
    use crate::spec::expr::BinOp;
    let affine = |d: u8| (d <= 1).then_some(d);
    match e {
        Expr::Num(_) => Some(0),
        Expr::Var(k) => Some(u8::from(*k < n)),
        Expr::Neg(a) => degree(a, n),
        Expr::Vector(items) => items
            .iter()
            .try_fold(0, |d, item| Some(d.max(degree(item, n)?))),
        Expr::Bin(op, a, b) => {
            let (da, db) = (degree(a, n)?, degree(b, n)?);
            match op {
                BinOp::Add | BinOp::Sub => Some(da.max(db)),
                BinOp::Mul => affine(da + db),
                BinOp::Div => (db == 0).then_some(da),
                BinOp::Pow => (da == 0 && db == 0).then_some(0),
            }
        }
        Expr::Call(_, args) => args.iter().all(|a| degree(a, n) == Some(0)).then_some(0),
    }
}

impl VectorField for ExpressionField {
    fn is_linear(&self) -> bool {
        self.f.iter().all(|e| degree(e, self.n).is_some())
            && self
                .g
                .iter()
                .flatten()
                .all(|e| degree(e, self.n) == Some(0))
    }
    fn state_dim(&self) -> usize {
        self.n
    }
    fn input_dim(&self) -> usize {
        self.m
    }
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let read = |k: usize| slot(x, &self.constants, &[], k);
        for (i, o) in out.iter_mut().enumerate() {
            let mut value = self.f[i].eval(&read).scalar();
            for (j, &uj) in u.iter().enumerate() {
                if let Some(e) = &self.g[i * self.m + j] {
                    value += e.eval(&read).scalar() * uj;
                }
            }
            *o = value;
        }
    }
}

/// A braking or go-to-goal law written as expressions, one per input, clamped to the input box.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpressionLaw {
    exprs: Vec<Expr>,
    n: usize,
    constants: Vec<f64>,
}

impl ExpressionLaw {
    fn new(exprs: Vec<Expr>, n: usize, constants: Vec<f64>) -> Self {
        ExpressionLaw {
            exprs,
            n,
            constants,
        }
    }

    /// The unclamped law at `x` on dual numbers, with `goal` in the slots after the constants.
    fn raw(&self, x: &[Dual64], goal: &[f64], out: &mut [Dual64]) {
        debug_assert_eq!(x.len(), self.n);
        let read = |k: usize| slot(x, &self.constants, goal, k);
        for (o, e) in out.iter_mut().zip(&self.exprs) {
            *o = e.eval(&read).scalar();
        }
    }

    /// The unclamped law's value at `x` (for checks at load time).
    pub fn value_at(&self, x: &[f64], goal: &[f64]) -> Vec<f64> {
        let xd: Vec<Dual64> = x.iter().map(|&v| Dual64::from_re(v)).collect();
        let mut out = vec![Dual64::from_re(0.0); self.exprs.len().min(MAX_DIM)];
        self.raw(&xd, goal, &mut out);
        out.iter().map(|d| d.re).collect()
    }
}

impl BrakingPolicy for ExpressionLaw {
    fn braking_input(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        clamped_policy(x, lower, upper, u, jac, |xd, out| self.raw(xd, &[], out));
    }
}

impl GoalPolicy for ExpressionLaw {
    fn goal_input(
        &self,
        x: &[f64],
        goal: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        clamped_policy(x, lower, upper, u, jac, |xd, out| self.raw(xd, goal, out));
    }
}
