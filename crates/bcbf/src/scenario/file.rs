//! The scenario file's schema: what a TOML file may hold, with every default (`docs/scenario.md`).
//! Unknown keys are rejected; a model's parameters are checked by the model registry
//! ([`super::models`]), since which keys are valid depends on the kind.

use crate::settings::{Settings, SolverSettings};
use serde::{Deserialize, Serialize};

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
    /// Named parameters (`[params]`): numbers or lists of numbers, usable by name in the task
    /// text, the reference expressions, the initial state and an expression model's expressions;
    /// `--set params.NAME=VALUE` changes one.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub params: toml::Table,
}

fn default_name() -> String {
    "scenario".into()
}

/// `[model]`: the kind and its parameters (`docs/models.md`). Which parameter keys are valid
/// depends on the kind, so they are collected here and checked when the plant is built.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// One of [`MODEL_KINDS`](super::MODEL_KINDS); default `double_integrator_2d`.
    #[serde(default = "default_model")]
    pub kind: String,
    /// The kind's parameters (`mass = 0.5`, `brake_gain = 5`, ...); absent ones take the model's
    /// defaults.
    #[serde(flatten)]
    pub params: toml::Table,
}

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

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialFile {
    /// The initial state; default all zeros (at the origin, at rest). Each entry is a number or
    /// an expression of the scenario's parameters (`"start_x"`, `"2 * offset"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<Vec<StateEntry>>,
}

/// One entry of `initial.state`: a number, or a text expression of the scenario's parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum StateEntry {
    /// A number.
    Number(f64),
    /// An expression of the parameters, evaluated when the scenario is built.
    Expression(String),
}

impl From<f64> for StateEntry {
    fn from(v: f64) -> Self {
        StateEntry::Number(v)
    }
}

impl<'de> Deserialize<'de> for StateEntry {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        match toml::Value::deserialize(deserializer)? {
            toml::Value::Float(v) => Ok(StateEntry::Number(v)),
            // A TOML integer is the number it writes.
            toml::Value::Integer(v) => Ok(StateEntry::Number(v as f64)),
            toml::Value::String(text) => Ok(StateEntry::Expression(text)),
            other => Err(D::Error::custom(format!(
                "an initial state entry must be a number or a parameter expression in quotes (\"start_x\"), got `{other}`"
            ))),
        }
    }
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
            value @ toml::Value::Array(_) => value.clone().try_into().map(TaskFile::Parts).map_err(|_| D::Error::custom(super::messages::task_tables_error(&value))),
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
    /// `task` (the default) or `paper` (the paper's literal construction).
    pub construction: String,
    /// Margin on the Always set (task-level construction).
    pub always_margin: f64,
    /// `plan` (the remaining-task supervisor) or `none`; unset: `plan` under the task-level
    /// construction, `none` under the paper's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supervisor: Option<String>,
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
            construction: s.construction.name().into(),
            always_margin: s.always_margin,
            supervisor: None,
        }
    }
}

/// `[sim]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimFile {
    /// Plant integration substeps per control period (also the monitor's sampling).
    pub substeps: usize,
    /// Seed of the disturbance and the measurement noise.
    pub seed: u64,
    /// `[sim.disturbance]`: added to `ẋ`, per state component; off unless given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<PerturbationFile>,
    /// `[sim.noise]`: added to the state the filter sees, per state component; off unless given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<PerturbationFile>,
    /// `[sim.plant]`: `"model.KEY" = VALUE` assignments that make the simulated plant differ
    /// from the controller's model (model mismatch); empty: the plant is the model.
    #[serde(skip_serializing_if = "toml::Table::is_empty")]
    pub plant: toml::Table,
}

impl Default for SimFile {
    fn default() -> Self {
        SimFile {
            substeps: Settings::defaults(1).substeps,
            seed: 0,
            disturbance: None,
            noise: None,
            plant: toml::Table::new(),
        }
    }
}

/// `[sim.disturbance]` and `[sim.noise]`: `kind = "uniform"` with `bound` (each component drawn
/// from `[-bound, bound]`) or `kind = "gaussian"` with `std` (zero mean).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationFile {
    /// `uniform` or `gaussian`.
    pub kind: String,
    /// Half-widths, one per state (`uniform`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound: Option<Vec<f64>>,
    /// Standard deviations, one per state (`gaussian`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<Vec<f64>>,
}
