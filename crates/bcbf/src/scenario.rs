//! Scenario files (TOML): the plant, the task, input bounds, the reference input, the initial
//! state and the controller settings, loaded and validated in one place. The format is documented
//! in `docs/scenario.md`; `scenarios/paper.toml` is the built-in default ([`PAPER_TOML`]).
//!
//! Loading goes: text → [`ScenarioFile`] (unknown keys rejected) → a complete TOML table with every
//! default filled in → `--set KEY=VALUE` overrides by dotted path (`input.upper`, `task.1.interval`),
//! each of which must name an existing key → [`ScenarioFile`] again → [`Scenario`], validated with
//! messages that name the field.

use crate::dynamics::{DoubleIntegrator, Plant};
use crate::settings::{AlwaysRows, InputBounds, Settings, SolverSettings};
use crate::sim::{Reference, Sinusoid};
use crate::spec::{Predicate, Shape, Side, StateFormula, Task, Temporal};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The paper's Section V scenario, the built-in default.
pub const PAPER_TOML: &str = include_str!("../../../scenarios/paper.toml");

/// Errors in loading a scenario. Each names the file or field it concerns.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The file is not valid TOML or does not match the format (with line and column).
    #[error("{source_name}: {message}")]
    Parse {
        /// File name or `<built-in>`.
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// A field has an invalid value.
    #[error("{source_name}: {field}: {message}")]
    Invalid {
        /// File name.
        source_name: String,
        /// Dotted field path.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A `--set` override is malformed or names a key that does not exist.
    #[error("--set {assignment}: {message}")]
    Override {
        /// The `KEY=VALUE` text.
        assignment: String,
        /// What is wrong, with the valid keys.
        message: String,
    },
}

/// The file's structure; every field but the task has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// A name for reports.
    #[serde(default = "default_name")]
    pub name: String,
    /// Simulated time in seconds; default the task's latest window end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// The plant.
    #[serde(default)]
    pub model: ModelFile,
    /// The initial state.
    #[serde(default)]
    pub initial: InitialFile,
    /// Input bounds.
    #[serde(default)]
    pub input: InputFile,
    /// The reference input.
    #[serde(default)]
    pub reference: ReferenceFile,
    /// The task: text in the task language, or a list of `[[task]]` tables.
    pub task: TaskFile,
    /// Controller settings.
    #[serde(default)]
    pub controller: ControllerFile,
    /// Simulation settings.
    #[serde(default)]
    pub sim: SimFile,
}

fn default_name() -> String {
    "scenario".into()
}

/// `[model]`: the kind and its parameters (`docs/models.md`). Which parameter keys are valid
/// depends on the kind, so they are collected here and checked when the plant is built.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// One of [`MODEL_KINDS`]; default `double_integrator_2d`.
    #[serde(default = "default_model")]
    pub kind: String,
    /// The kind's parameters (`mass = 0.5`, `brake_gain = 5`, ...); absent ones take the model's
    /// defaults.
    #[serde(flatten)]
    pub params: toml::Table,
}

/// The model kinds a scenario can name.
pub const MODEL_KINDS: [&str; 7] = [
    "single_integrator_2d",
    "double_integrator_1d",
    "double_integrator_2d",
    "double_integrator_3d",
    "unicycle",
    "dynamic_unicycle",
    "planar_quadrotor",
];

/// Every parameter key of some model kind (for `--set model.KEY=...` on a key the file leaves out).
const MODEL_KEYS: [&str; 15] = [
    "arm",
    "attitude_kd",
    "attitude_kp",
    "brake_gain",
    "gravity",
    "goal_accel_gain",
    "goal_kd",
    "goal_kp",
    "goal_radius",
    "goal_speed_gain",
    "goal_turn_gain",
    "inertia",
    "mass",
    "max_tilt",
    "substeps",
];

fn default_model() -> String {
    "double_integrator_2d".into()
}

impl Default for ModelFile {
    fn default() -> Self {
        ModelFile {
            kind: default_model(),
            params: toml::Table::new(),
        }
    }
}

/// Reads a model's parameters from `[model]`, remembering which keys the kind has, so that a key
/// of another kind (or a misspelt one) is rejected with the kind's keys.
struct ModelParams<'a> {
    kind: &'a str,
    table: &'a toml::Table,
    known: Vec<&'static str>,
}

impl<'a> ModelParams<'a> {
    fn number(&mut self, key: &'static str, out: &mut f64) -> Result<(), (String, String)> {
        self.known.push(key);
        match self.table.get(key) {
            None => Ok(()),
            Some(toml::Value::Float(v)) => {
                *out = *v;
                Ok(())
            }
            Some(toml::Value::Integer(v)) => {
                *out = *v as f64;
                Ok(())
            }
            Some(other) => Err((
                format!("model.{key}"),
                format!("must be a number, got `{other}`"),
            )),
        }
    }

    fn count(&mut self, key: &'static str, out: &mut usize) -> Result<(), (String, String)> {
        self.known.push(key);
        match self.table.get(key) {
            None => Ok(()),
            Some(toml::Value::Integer(v)) if *v >= 0 => {
                *out = *v as usize;
                Ok(())
            }
            Some(other) => Err((
                format!("model.{key}"),
                format!("must be a whole number, got `{other}`"),
            )),
        }
    }

    /// Rejects keys the kind does not have, then runs the model's own range checks.
    fn finish(
        self,
        validate: Result<(), crate::dynamics::ParamError>,
    ) -> Result<(), (String, String)> {
        if let Some(key) = self
            .table
            .keys()
            .find(|k| !self.known.contains(&k.as_str()))
        {
            let mut known = self.known.clone();
            known.sort_unstable();
            let valid = if known.is_empty() {
                "it has no parameters".to_string()
            } else {
                format!("its parameters are {}", known.join(", "))
            };
            return Err((
                format!("model.{key}"),
                format!("is not a parameter of model `{}`; {valid}", self.kind),
            ));
        }
        validate.map_err(|e| (format!("model.{}", e.field), e.message))
    }
}

/// Builds the plant of `[model]`.
fn model_from(file: &ModelFile) -> Result<Box<dyn Plant>, (String, String)> {
    use crate::dynamics::{
        DynamicUnicycle, DynamicUnicycleParams, PlanarQuadrotor, PlanarQuadrotorParams,
        SingleIntegrator, Unicycle, UnicycleParams,
    };
    let kind = file.kind.as_str();
    let mut p = ModelParams {
        kind,
        table: &file.params,
        known: Vec::new(),
    };
    Ok(match kind {
        "single_integrator_2d" => {
            let mut m = SingleIntegrator::new();
            p.number("goal_kp", &mut m.goal_kp)?;
            p.finish(m.validate())?;
            Box::new(m)
        }
        "double_integrator_1d" | "double_integrator_2d" | "double_integrator_3d" => {
            let dim = (kind.as_bytes()[18] - b'0') as usize;
            let mut m = DoubleIntegrator::new(dim);
            p.number("brake_gain", &mut m.brake_gain)?;
            p.number("goal_kp", &mut m.goal_kp)?;
            p.number("goal_kd", &mut m.goal_kd)?;
            p.finish(m.validate())?;
            Box::new(m)
        }
        "unicycle" => {
            let mut q = UnicycleParams::default();
            p.count("substeps", &mut q.substeps)?;
            p.number("goal_speed_gain", &mut q.goal_speed_gain)?;
            p.number("goal_turn_gain", &mut q.goal_turn_gain)?;
            p.number("goal_radius", &mut q.goal_radius)?;
            p.finish(q.validate())?;
            Box::new(Unicycle::new(q))
        }
        "dynamic_unicycle" => {
            let mut q = DynamicUnicycleParams::default();
            p.count("substeps", &mut q.substeps)?;
            p.number("brake_gain", &mut q.brake_gain)?;
            p.number("goal_speed_gain", &mut q.goal_speed_gain)?;
            p.number("goal_accel_gain", &mut q.goal_accel_gain)?;
            p.number("goal_turn_gain", &mut q.goal_turn_gain)?;
            p.number("goal_radius", &mut q.goal_radius)?;
            p.finish(q.validate())?;
            Box::new(DynamicUnicycle::new(q))
        }
        "planar_quadrotor" => {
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
            Box::new(PlanarQuadrotor::new(q))
        }
        other => {
            return Err((
                "model.kind".into(),
                format!("unknown model `{other}`; known: {}", MODEL_KINDS.join(", ")),
            ))
        }
    })
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialFile {
    /// The initial state; default all zeros (at the origin, at rest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<Vec<f64>>,
}

/// `[input]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputFile {
    /// Lower bounds; default −5 for every input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<Vec<f64>>,
    /// Upper bounds; default 5 for every input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<Vec<f64>>,
}

/// `[reference]`: `kind = "expression"` (one expression of `t` and the state per input, in the
/// task language), `kind = "sinusoid"` (default, the paper's) or `kind = "constant"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceFile {
    /// `expression`, `sinusoid` or `constant`.
    #[serde(default = "default_reference_kind")]
    pub kind: String,
    /// Expressions of `t` and the state, one per input (`kind = "expression"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<Vec<String>>,
    /// Sinusoid offsets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<Vec<f64>>,
    /// Sinusoid amplitudes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<Vec<f64>>,
    /// Sinusoid angular frequencies (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency: Option<Vec<f64>>,
    /// Sinusoid phases (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase: Option<Vec<f64>>,
    /// Constant value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<Vec<f64>>,
}

fn default_reference_kind() -> String {
    "sinusoid".into()
}

/// Without a `[reference]` table the reference is zero for every input (whatever the model), so
/// the filter keeps the input as small as the task allows.
impl Default for ReferenceFile {
    fn default() -> Self {
        ReferenceFile {
            kind: "constant".into(),
            u: None,
            offset: None,
            amplitude: None,
            frequency: None,
            phase: None,
            value: None,
        }
    }
}

/// The task as written in the file: `task = "G[0,6] (...) & F[...] (...)"` in the task language
/// ([`crate::lang`]), or `[[task]]` tables, one per part.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum TaskFile {
    /// The task in the task language.
    Text(String),
    /// One table per part.
    Parts(Vec<PartFile>),
}

impl<'de> Deserialize<'de> for TaskFile {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        // Decide by the value's type, then deserialize the tables with their own (precise) errors.
        match toml::Value::deserialize(deserializer)? {
            toml::Value::String(text) => Ok(TaskFile::Text(text)),
            value @ toml::Value::Array(_) => value.try_into().map(TaskFile::Parts).map_err(|e| D::Error::custom(format!("in `task`: {}", e.message()))),
            other => Err(D::Error::custom(format!(
                "`task` must be the task as text (task = \"G[0,6] ...\") or [[task]] tables, got `{other}`"
            ))),
        }
    }
}

/// One `[[task]]` part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartFile {
    /// `always` (or `G`) or `eventually` (or `F`).
    pub op: String,
    /// `[a, b]` in seconds.
    pub interval: Vec<f64>,
    /// Eventually parts: how long before `a` the backup starts (default `controller.lead`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lead: Option<f64>,
    /// The conjoined predicates (none: `True`).
    #[serde(default)]
    pub predicates: Vec<PredicateFile>,
}

/// One predicate of a part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredicateFile {
    /// `ball`, `box` or `half_plane`.
    pub shape: String,
    /// `inside` (default) or `outside`.
    #[serde(default = "default_side")]
    pub side: String,
    /// State components; default the model's position vector.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub components: Option<Vec<String>>,
    /// Ball centre.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<Vec<f64>>,
    /// Ball radius.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Box lower corner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<Vec<f64>>,
    /// Box upper corner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<Vec<f64>>,
    /// Half-plane normal `n` (`n · q ≤ offset` inside).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<Vec<f64>>,
    /// Half-plane offset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
}

fn default_side() -> String {
    "inside".into()
}

/// `[controller]`, mirroring [`Settings`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerFile {
    /// Control period (s).
    pub dt: f64,
    /// Backup horizon `T` (s).
    pub horizon: f64,
    /// MPC stages `K`.
    pub stages: usize,
    /// `β_K`.
    pub beta_terminal: f64,
    /// `β_k`.
    pub beta_stage: f64,
    /// `γ_F`.
    pub gamma_eventually: f64,
    /// `γ_G`.
    pub gamma_always: f64,
    /// `κ`.
    pub kappa: f64,
    /// `Q`, rows; default identity.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<Vec<f64>>>,
    /// Default lead (s).
    pub lead: f64,
    /// `all` or `stage0` (Remark 4).
    pub always_rows: String,
    /// SCP iterations.
    pub scp_iterations: usize,
    /// SCP tolerance.
    pub scp_tolerance: f64,
    /// Braking backup horizon (s).
    pub brake_horizon: f64,
    /// Braking backup stages.
    pub brake_stages: usize,
    /// Braking backup rows at every step.
    pub brake_always: bool,
    /// Eventually parts (1-based) whose backup is the feedback backup; default none (all MPC).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub feedback_parts: Vec<usize>,
    /// `[controller.solver]`.
    pub solver: SolverFile,
}

/// `[controller.solver]`, mirroring [`SolverSettings`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverFile {
    /// The MPC's conic solver: `ipm` or `clarabel`.
    pub conic: String,
    /// The filter QP's solver: `active_set` or `clarabel`.
    pub qp: String,
    /// The structured solver's polish.
    pub polish: bool,
    /// The structured solver's warm start.
    pub warm_start: bool,
    /// The MPC's conic tolerance.
    pub tolerance: f64,
    /// The MPC's conic iteration limit.
    pub max_iterations: u32,
    /// The filter QP's tolerance with Clarabel.
    pub qp_tolerance: f64,
}

impl Default for SolverFile {
    fn default() -> Self {
        let s = SolverSettings::default();
        SolverFile {
            conic: s.conic.name().into(),
            qp: s.qp.name().into(),
            polish: s.polish,
            warm_start: s.warm_start,
            tolerance: s.tolerance,
            max_iterations: s.max_iterations,
            qp_tolerance: s.qp_tolerance,
        }
    }
}

/// The solver settings of `[controller.solver]`.
fn solver_settings_from(f: &SolverFile) -> Result<SolverSettings, crate::settings::SettingsError> {
    use crate::solver::{ConicSolver, QpSolver};
    let unknown = |key: &str, expected: &str, got: &str| crate::settings::SettingsError {
        field: format!("controller.solver.{key}"),
        message: format!("must be {expected}, got `{got}`"),
    };
    let conic = match f.conic.as_str() {
        "ipm" => ConicSolver::Ipm,
        "clarabel" => ConicSolver::Clarabel,
        other => return Err(unknown("conic", "`ipm` or `clarabel`", other)),
    };
    let qp = match f.qp.as_str() {
        "active_set" => QpSolver::ActiveSet,
        "clarabel" => QpSolver::Clarabel,
        other => return Err(unknown("qp", "`active_set` or `clarabel`", other)),
    };
    Ok(SolverSettings {
        conic,
        qp,
        polish: f.polish,
        warm_start: f.warm_start,
        tolerance: f.tolerance,
        max_iterations: f.max_iterations,
        qp_tolerance: f.qp_tolerance,
    })
}

impl Default for ControllerFile {
    fn default() -> Self {
        let s = Settings::defaults(1);
        ControllerFile {
            dt: s.dt,
            horizon: s.horizon,
            stages: s.stages,
            beta_terminal: s.beta_terminal,
            beta_stage: s.beta_stage,
            gamma_eventually: s.gamma_eventually,
            gamma_always: s.gamma_always,
            kappa: s.kappa,
            q: None,
            lead: s.lead,
            always_rows: "all".into(),
            scp_iterations: s.scp_iterations,
            scp_tolerance: s.scp_tolerance,
            brake_horizon: s.brake_horizon,
            brake_stages: s.brake_stages,
            brake_always: s.brake_always,
            feedback_parts: Vec::new(),
            solver: SolverFile::default(),
        }
    }
}

/// `[sim]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimFile {
    /// Plant integration substeps per control period (also the monitor's sampling).
    pub substeps: usize,
}

impl Default for SimFile {
    fn default() -> Self {
        SimFile {
            substeps: Settings::defaults(1).substeps,
        }
    }
}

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

/// A loaded, validated scenario.
pub struct Scenario {
    /// Name.
    pub name: String,
    /// The plant.
    pub plant: Box<dyn Plant>,
    /// The task.
    pub task: Task,
    /// Controller settings.
    pub settings: Settings,
    /// Input bounds.
    pub bounds: InputBounds,
    /// Reference input.
    pub reference: ReferenceInput,
    /// Initial state.
    pub initial_state: Vec<f64>,
    /// Simulated time.
    pub duration: f64,
    /// The complete file, defaults filled in and overrides applied.
    pub file: ScenarioFile,
}

impl std::fmt::Debug for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scenario")
            .field("name", &self.name)
            .field("task", &self.task)
            .finish()
    }
}

impl Scenario {
    /// The built-in paper scenario.
    pub fn paper() -> Result<Scenario, ScenarioError> {
        Self::from_toml::<&str>(PAPER_TOML, "<built-in paper scenario>", &[])
    }

    /// Loads a scenario from TOML text; `overrides` are `KEY=VALUE` assignments applied in order.
    pub fn from_toml<S: AsRef<str>>(
        text: &str,
        source_name: &str,
        overrides: &[S],
    ) -> Result<Scenario, ScenarioError> {
        let parse_err = |message: String| ScenarioError::Parse {
            source_name: source_name.to_string(),
            message,
        };
        let file: ScenarioFile = toml::from_str(text).map_err(|e| parse_err(e.to_string()))?;
        let file = if overrides.is_empty() {
            file
        } else {
            let mut table = toml::Table::try_from(&file).map_err(|e| parse_err(e.to_string()))?;
            for assignment in overrides {
                apply_override(&mut table, assignment.as_ref())?;
            }
            table
                .try_into()
                .map_err(|e: toml::de::Error| ScenarioError::Override {
                    assignment: overrides
                        .iter()
                        .map(|s| s.as_ref())
                        .collect::<Vec<_>>()
                        .join(" "),
                    message: e.to_string(),
                })?
        };
        build(file, source_name)
    }

    /// A safety filter for this scenario's plant, task, settings and input bounds.
    pub fn filter(&self) -> Result<crate::filter::SafetyFilter, crate::filter::FilterError> {
        crate::filter::SafetyFilter::new(
            self.plant.as_ref(),
            self.task.clone(),
            self.settings.clone(),
            self.bounds.clone(),
        )
    }

    /// This scenario's closed loop with `filter` (from [`Scenario::filter`]): its reference, from
    /// its initial state, for its duration.
    pub fn simulate(
        &self,
        filter: &mut crate::filter::SafetyFilter,
    ) -> Result<crate::sim::Run, crate::sim::SimError> {
        crate::sim::simulate(
            self.plant.as_ref(),
            filter,
            &self.reference,
            &self.initial_state,
            self.duration,
        )
    }

    /// Always parts violated by the initial state at a window opening at `t = 0` (Assumption 1);
    /// windows opening later are judged at their start during the run
    /// ([`crate::sim::Run::window_start_violations`]).
    pub fn initial_violations(&self) -> Vec<crate::monitor::WindowStartViolation> {
        crate::monitor::window_start_violations(&self.task, &[0.0], &self.initial_state)
    }

    /// Every settable key of this scenario, as dotted paths.
    pub fn keys(&self) -> Vec<String> {
        let table = toml::Table::try_from(&self.file).unwrap_or_default();
        let mut keys = Vec::new();
        collect_keys(&toml::Value::Table(table), "", &mut keys);
        keys
    }
}

fn collect_keys(value: &toml::Value, prefix: &str, out: &mut Vec<String>) {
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
fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<(), ScenarioError> {
    let fail = |message: String| ScenarioError::Override {
        assignment: assignment.to_string(),
        message,
    };
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| fail("expected KEY=VALUE".into()))?;
    let path: Vec<&str> = key.trim().split('.').collect();
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = set_path(&mut root, &path, "", parse_value(raw.trim()));
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result.map_err(fail)
}

/// Keys a table may hold that are absent when unset (their default depends on other fields), by
/// the table's path with list indices written `N`.
fn optional_keys(table_path: &str) -> &'static [&'static str] {
    match table_path {
        "" => &["duration"],
        "model" => &MODEL_KEYS,
        "initial" => &["state"],
        "input" => &["lower", "upper"],
        "reference" => &["u", "offset", "amplitude", "frequency", "phase", "value"],
        "controller" => &["q", "feedback_parts"],
        "task.N" => &["lead"],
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

fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

/// Builds and validates a scenario from its file structure.
fn build(file: ScenarioFile, source_name: &str) -> Result<Scenario, ScenarioError> {
    let invalid = |field: &str, message: String| ScenarioError::Invalid {
        source_name: source_name.to_string(),
        field: field.to_string(),
        message,
    };
    let plant = model_from(&file.model).map_err(|(f, msg)| invalid(&f, msg))?;
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let settings = settings_from(&file, m).map_err(|e| invalid(&e.field, e.message))?;
    let bounds = InputBounds {
        lower: file.input.lower.clone().unwrap_or_else(|| vec![-5.0; m]),
        upper: file.input.upper.clone().unwrap_or_else(|| vec![5.0; m]),
    };
    bounds
        .validate(m)
        .map_err(|e| invalid(&e.field, e.message))?;
    let initial_state = file.initial.state.clone().unwrap_or_else(|| vec![0.0; n]);
    if initial_state.len() != n {
        return Err(invalid(
            "initial.state",
            format!(
                "has {} entries, the model has {n} states ({})",
                initial_state.len(),
                plant.state_names().join(", ")
            ),
        ));
    }
    if initial_state.iter().any(|v| !v.is_finite()) {
        return Err(invalid("initial.state", "must be finite".into()));
    }
    let reference =
        reference_from(&file.reference, plant.as_ref()).map_err(|(f, msg)| invalid(&f, msg))?;
    let task = task_from(&file, plant.as_ref()).map_err(|(f, msg)| invalid(&f, msg))?;
    crate::backup::validate_feedback_parts(plant.as_ref(), &task, &settings, &bounds)
        .map_err(|e| invalid(&e.field, e.message))?;
    let duration = file.duration.unwrap_or_else(|| task.horizon());
    if !(duration.is_finite() && duration > 0.0) {
        return Err(invalid(
            "duration",
            format!("must be positive and finite, got {duration}"),
        ));
    }
    if duration < task.horizon() {
        return Err(invalid(
            "duration",
            format!(
                "{duration} s is shorter than the task, whose last window ends at {} s: the monitor could not judge every part",
                task.horizon()
            ),
        ));
    }
    Ok(Scenario {
        name: file.name.clone(),
        plant,
        task,
        settings,
        bounds,
        reference,
        initial_state,
        duration,
        file,
    })
}

fn settings_from(
    file: &ScenarioFile,
    m: usize,
) -> Result<Settings, crate::settings::SettingsError> {
    let c = &file.controller;
    let q = match &c.q {
        None => DMatrix::identity(m, m),
        Some(rows) => {
            if rows.len() != m || rows.iter().any(|r| r.len() != m) {
                return Err(crate::settings::SettingsError {
                    field: "controller.q".into(),
                    message: format!("must be {m} rows of {m} numbers"),
                });
            }
            DMatrix::from_fn(m, m, |i, j| rows[i][j])
        }
    };
    let always_rows = match c.always_rows.as_str() {
        "all" => AlwaysRows::AllStages,
        "stage0" => AlwaysRows::StageZero,
        other => {
            return Err(crate::settings::SettingsError {
                field: "controller.always_rows".into(),
                message: format!("must be `all` or `stage0` (the paper's Remark 4), got `{other}`"),
            })
        }
    };
    let settings = Settings {
        dt: c.dt,
        horizon: c.horizon,
        stages: c.stages,
        beta_terminal: c.beta_terminal,
        beta_stage: c.beta_stage,
        gamma_eventually: c.gamma_eventually,
        gamma_always: c.gamma_always,
        kappa: c.kappa,
        q,
        lead: c.lead,
        always_rows,
        scp_iterations: c.scp_iterations,
        scp_tolerance: c.scp_tolerance,
        brake_horizon: c.brake_horizon,
        brake_stages: c.brake_stages,
        brake_always: c.brake_always,
        substeps: file.sim.substeps,
        feedback_parts: c.feedback_parts.clone(),
        solver: solver_settings_from(&c.solver)?,
    };
    settings.validate(m)?;
    Ok(settings)
}

fn reference_from(
    r: &ReferenceFile,
    plant: &dyn Plant,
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
            ExpressionReference::parse(text, &reference_variables(plant))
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

fn task_from(file: &ScenarioFile, plant: &dyn Plant) -> Result<Task, (String, String)> {
    let parts = match &file.task {
        TaskFile::Text(text) => return task_from_text(text, plant),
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
fn variables_over(names: &[String], plant: &dyn Plant) -> crate::lang::Variables {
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

fn task_from_text(text: &str, plant: &dyn Plant) -> Result<Task, (String, String)> {
    crate::lang::parse_task(text, &model_variables(plant))
        .map_err(|e| ("task".to_string(), format!("\n{e}")))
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
