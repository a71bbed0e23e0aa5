//! Scenario files (TOML): the plant, the task, input bounds, the reference input, the initial
//! state and the controller settings, loaded and validated in one place. The format is documented
//! in `docs/scenario.md`; `scenarios/paper.toml` is the built-in default ([`PAPER_TOML`]).
//!
//! Loading goes: text → [`ScenarioFile`] (unknown keys rejected) → a complete TOML table with every
//! default filled in → `--set KEY=VALUE` overrides by dotted path (`input.upper`, `task.1.interval`),
//! each of which must name an existing key → [`ScenarioFile`] again → [`Scenario`], validated with
//! messages that name the field.
//!
//! The loader is split by job: [`file`](mod@file) (the schema), `overrides` (`--set`), [`models`] (the
//! model registry, where `kind = "expression"` and the built-in models register alike),
//! [`reference`](mod@reference) (reference inputs) and `task` (the task, from text or tables).

pub mod file;
mod messages;
pub mod models;
mod overrides;
mod params;
pub mod reference;
mod task;

pub use file::{
    ControllerFile, InitialFile, InputFile, ModelFile, PartFile, PerturbationFile, PredicateFile,
    ReferenceFile, ScenarioFile, SimFile, SolverFile, StateEntry, TaskFile,
};
pub use models::{ModelKind, MODEL_KINDS};
pub use reference::{reference_variables, ExpressionReference, ReferenceInput};
pub use task::model_variables;

use crate::dynamics::Plant;
use crate::settings::{AlwaysRows, Construction, InputBounds, Settings, SolverSettings};
use crate::spec::Task;
use nalgebra::DMatrix;
use overrides::{apply_override, collect_keys};

/// The paper's Section V scenario, the built-in default.
pub const PAPER_TOML: &str = include_str!("../../../../scenarios/paper.toml");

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
    /// The scenario's parameters (`[params]`).
    pub params: Vec<(String, crate::lang::Constant)>,
    /// The simulated plant where `[sim.plant]` makes it differ from the model (mismatch).
    pub sim_plant: Option<Box<dyn Plant>>,
    /// The disturbance on `ẋ` (`[sim.disturbance]`).
    pub disturbance: Option<crate::sim::Perturbation>,
    /// The measurement noise (`[sim.noise]`).
    pub noise: Option<crate::sim::Perturbation>,
    /// The seed of the disturbance and the noise (`sim.seed`).
    pub seed: u64,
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
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| parse_err(messages::file_error(text, &e)))?;
        let file = if overrides.is_empty() {
            file
        } else {
            let table = toml::Table::try_from(&file).map_err(|e| parse_err(e.to_string()))?;
            Self::file_with(table, overrides)?
        };
        build(file, source_name)
    }

    /// The scenario file's complete table: every default filled in, as [`Scenario::from_table`]
    /// takes it and `--set` keys address it.
    pub fn complete_table(text: &str, source_name: &str) -> Result<toml::Table, ScenarioError> {
        let parse_err = |message: String| ScenarioError::Parse {
            source_name: source_name.to_string(),
            message,
        };
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| parse_err(messages::file_error(text, &e)))?;
        toml::Table::try_from(&file).map_err(|e| parse_err(e.to_string()))
    }

    /// Loads a scenario from its complete table ([`Scenario::complete_table`], possibly changed
    /// with [`set_key`]), then `overrides` as for [`Scenario::from_toml`].
    pub fn from_table<S: AsRef<str>>(
        table: toml::Table,
        source_name: &str,
        overrides: &[S],
    ) -> Result<Scenario, ScenarioError> {
        let file = if overrides.is_empty() {
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| ScenarioError::Parse {
                    source_name: source_name.to_string(),
                    message: e.message().trim().to_string(),
                })?
        } else {
            Self::file_with(table, overrides)?
        };
        build(file, source_name)
    }

    fn file_with<S: AsRef<str>>(
        mut table: toml::Table,
        overrides: &[S],
    ) -> Result<ScenarioFile, ScenarioError> {
        for assignment in overrides {
            apply_override(&mut table, assignment.as_ref())?;
        }
        table.try_into().map_err(|e: toml::de::Error| {
            let (assignment, message) = messages::override_error(overrides, &e);
            ScenarioError::Override {
                assignment,
                message,
            }
        })
    }

    /// A safety filter for this scenario's plant, task, settings and input bounds.
    pub fn filter(&self) -> Result<crate::filter::SafetyFilter, crate::filter::FilterError> {
        let mut filter = crate::filter::SafetyFilter::new(
            self.plant.as_ref(),
            self.task.clone(),
            self.settings.clone(),
            self.bounds.clone(),
        )?;
        filter.set_run_duration(self.duration);
        Ok(filter)
    }

    /// This scenario's closed loop with `filter` (from [`Scenario::filter`]): its reference, from
    /// its initial state, for its duration.
    pub fn simulate(
        &self,
        filter: &mut crate::filter::SafetyFilter,
    ) -> Result<crate::sim::Run, crate::sim::SimError> {
        crate::sim::simulate_under(
            self.plant.as_ref(),
            filter,
            &self.reference,
            &self.initial_state,
            self.duration,
            &self.uncertainty(),
        )
    }

    /// This scenario's closed loop with `filter`, streamed to `sink` ([`crate::sim::simulate_uncertain`]).
    pub fn simulate_with(
        &self,
        filter: &mut crate::filter::SafetyFilter,
        sink: &mut dyn crate::sim::RunSink,
    ) -> Result<crate::sim::RunEnd, crate::sim::SimError> {
        crate::sim::simulate_uncertain(
            self.plant.as_ref(),
            filter,
            &self.reference,
            &self.initial_state,
            self.duration,
            &self.uncertainty(),
            sink,
        )
    }

    /// What makes a run of this scenario differ from the filter's model: `[sim.plant]`,
    /// `[sim.disturbance]`, `[sim.noise]` and `sim.seed`.
    pub fn uncertainty(&self) -> crate::sim::Uncertainty<'_> {
        crate::sim::Uncertainty {
            plant: self.sim_plant.as_deref(),
            disturbance: self.disturbance.as_ref(),
            noise: self.noise.as_ref(),
            seed: self.seed,
        }
    }

    /// The complete scenario as TOML: every default filled in, every override applied, so that
    /// loading it gives this scenario again.
    pub fn to_toml(&self) -> Result<String, ScenarioError> {
        toml::to_string(&self.file).map_err(|e| ScenarioError::Parse {
            source_name: self.name.clone(),
            message: e.to_string(),
        })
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

/// Sets the dotted `key` of a complete scenario table ([`Scenario::complete_table`]) to `value`,
/// as `--set KEY=VALUE` does; the error names the key and lists the valid ones.
pub fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    overrides::set_value(table, key, value)
}

/// The value at the dotted `key` of a scenario table, if it is there.
pub fn get_key<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    overrides::get_value(table, key)
}

/// A TOML parse error of `text` as the scenario loader words it: line, column and the source
/// line.
pub fn describe_toml_error(text: &str, error: &toml::de::Error) -> String {
    messages::file_error(text, error)
}

/// Builds and validates a scenario from its file structure.
fn build(file: ScenarioFile, source_name: &str) -> Result<Scenario, ScenarioError> {
    let invalid = |field: &str, message: String| ScenarioError::Invalid {
        source_name: source_name.to_string(),
        field: field.to_string(),
        message,
    };
    let params = params::params_from(&file.params).map_err(|(f, msg)| invalid(&f, msg))?;
    let given_state = match &file.initial.state {
        Some(entries) => {
            Some(params::resolve_state(entries, &params).map_err(|(f, msg)| invalid(&f, msg))?)
        }
        None => None,
    };
    let context = models::BuildContext {
        initial_state: given_state.as_deref(),
        params: &params,
    };
    let plant = models::model_from(&file.model, &context)
        .map_err(|e| invalid(&format!("model.{}", e.field), e.message))?;
    params::check_clashes(
        &params,
        &task::model_variables(plant.as_ref()),
        plant.input_names(),
    )
    .map_err(|(f, msg)| invalid(&f, msg))?;
    let sim_plant = sim_plant_from(&file, &context).map_err(|(f, msg)| invalid(&f, msg))?;
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let settings = settings_from(&file, m).map_err(|e| invalid(&e.field, e.message))?;
    let bounds = InputBounds {
        lower: file.input.lower.clone().unwrap_or_else(|| vec![-5.0; m]),
        upper: file.input.upper.clone().unwrap_or_else(|| vec![5.0; m]),
    };
    bounds
        .validate(m)
        .map_err(|e| invalid(&e.field, e.message))?;
    let initial_state = given_state.unwrap_or_else(|| vec![0.0; n]);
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
    let reference = reference::reference_from(&file.reference, plant.as_ref(), &params)
        .map_err(|(f, msg)| invalid(&f, msg))?;
    let task =
        task::task_from(&file, plant.as_ref(), &params).map_err(|(f, msg)| invalid(&f, msg))?;
    let disturbance = perturbation_from(
        file.sim.disturbance.as_ref(),
        "sim.disturbance",
        plant.as_ref(),
    )
    .map_err(|(f, msg)| invalid(&f, msg))?;
    let noise = perturbation_from(file.sim.noise.as_ref(), "sim.noise", plant.as_ref())
        .map_err(|(f, msg)| invalid(&f, msg))?;
    if plant.braking().is_none() {
        if let Some(i) = task.always_indices().next() {
            return Err(invalid(
                "model.brake",
                format!(
                    "the task has an Always part (part {}), so the model needs a braking policy for its safety backup: one expression per input ({})",
                    i + 1,
                    plant.input_names().join(", ")
                ),
            ));
        }
    }
    crate::backup::validate_feedback_parts(plant.as_ref(), &task, &settings)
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
    check_run_size(duration, &settings).map_err(|message| invalid("duration", message))?;
    Ok(Scenario {
        name: file.name.clone(),
        plant,
        task,
        settings,
        bounds,
        reference,
        initial_state,
        duration,
        params,
        sim_plant,
        disturbance,
        noise,
        seed: file.sim.seed,
        file,
    })
}

/// The simulated plant of `[sim.plant]`: the model with `"model.KEY" = VALUE` assignments applied;
/// `None` without any.
fn sim_plant_from(
    file: &ScenarioFile,
    context: &models::BuildContext<'_>,
) -> Result<Option<Box<dyn Plant>>, (String, String)> {
    if file.sim.plant.is_empty() {
        return Ok(None);
    }
    let mut model =
        toml::Table::try_from(&file.model).map_err(|e| ("model".to_string(), e.to_string()))?;
    let mut root = toml::Table::new();
    for (key, value) in &file.sim.plant {
        let field = format!("sim.plant.\"{key}\"");
        let Some(model_key) = key.strip_prefix("model.") else {
            return Err((
                field,
                "must name a model key, `model.KEY` (the simulated plant differs from the model only in its parameters)".into(),
            ));
        };
        if model_key == "kind" {
            return Err((
                field,
                "the simulated plant is of the model's kind; change its parameters only".into(),
            ));
        }
        root.insert(
            "model".into(),
            toml::Value::Table(std::mem::take(&mut model)),
        );
        let result = overrides::set_value(&mut root, key, value.clone());
        if let Some(toml::Value::Table(t)) = root.remove("model") {
            model = t;
        }
        result.map_err(|message| (field.clone(), message))?;
    }
    let model: ModelFile = toml::Value::Table(model)
        .try_into()
        .map_err(|e: toml::de::Error| ("sim.plant".to_string(), e.message().to_string()))?;
    let plant = models::model_from(&model, context)
        .map_err(|e| (format!("sim.plant: model.{}", e.field), e.message))?;
    Ok(Some(plant))
}

/// `[sim.disturbance]` or `[sim.noise]`, checked against the model's states.
fn perturbation_from(
    file: Option<&PerturbationFile>,
    table: &str,
    plant: &dyn Plant,
) -> Result<Option<crate::sim::Perturbation>, (String, String)> {
    use crate::sim::Perturbation;
    let Some(f) = file else { return Ok(None) };
    let n = plant.state_dim();
    let (key, values, other) = match f.kind.as_str() {
        "uniform" => ("bound", &f.bound, ("std", &f.std)),
        "gaussian" => ("std", &f.std, ("bound", &f.bound)),
        kind => {
            return Err((
                format!("{table}.kind"),
                format!(
                    "must be `uniform` (with `bound`) or `gaussian` (with `std`), got `{kind}`"
                ),
            ))
        }
    };
    if other.1.is_some() {
        return Err((
            format!("{table}.{}", other.0),
            format!("does not apply to kind = \"{}\"; give `{key}`", f.kind),
        ));
    }
    let field = format!("{table}.{key}");
    let Some(values) = values else {
        return Err((
            field,
            format!(
                "kind = \"{}\" needs `{key}`, one number ≥ 0 per state ({})",
                f.kind,
                plant.state_names().join(", ")
            ),
        ));
    };
    if values.len() != n {
        return Err((
            field,
            format!(
                "has {} entries, the model has {n} states ({})",
                values.len(),
                plant.state_names().join(", ")
            ),
        ));
    }
    if values.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err((field, "must be finite and ≥ 0".into()));
    }
    Ok(Some(match f.kind.as_str() {
        "uniform" => Perturbation::Uniform(values.clone()),
        _ => Perturbation::Gaussian(values.clone()),
    }))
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
    let construction = match c.construction.as_str() {
        "task" => Construction::Task,
        "paper" => Construction::Paper,
        other => {
            return Err(crate::settings::SettingsError {
                field: "controller.construction".into(),
                message: format!(
                    "must be `task` (the default) or `paper` (the paper's literal construction), got `{other}`"
                ),
            })
        }
    };
    let supervisor = match (c.supervisor.as_deref(), construction) {
        (None, Construction::Paper) | (Some("none"), _) => crate::settings::SupervisorMode::None,
        (None, Construction::Task) | (Some("plan"), _) => crate::settings::SupervisorMode::Plan,
        (Some(other), _) => {
            return Err(crate::settings::SettingsError {
                field: "controller.supervisor".into(),
                message: format!(
                    "must be `plan` (the remaining-task supervisor) or `none`, got `{other}`"
                ),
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
        construction,
        always_margin: c.always_margin,
        supervisor,
    };
    settings.validate(m)?;
    Ok(settings)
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

/// The run's size within what this build supports: at most [`crate::sim::MAX_STEPS`] control
/// steps and [`crate::sim::MAX_SAMPLES`] monitor samples.
fn check_run_size(duration: f64, settings: &Settings) -> Result<(), String> {
    use crate::sim::{step_count, MAX_SAMPLES, MAX_STEPS};
    let steps = step_count(duration, settings.dt, MAX_STEPS)?;
    if steps.saturating_mul(settings.substeps) >= MAX_SAMPLES {
        return Err(format!(
            "{} s at controller.dt = {} s with sim.substeps = {} is {steps} × {} monitor samples; must be < {MAX_SAMPLES}",
            crate::messages::number(duration),
            crate::messages::number(settings.dt),
            settings.substeps,
            settings.substeps,
        ));
    }
    Ok(())
}
