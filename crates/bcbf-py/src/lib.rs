//! `bcbf._bcbf`: the Python package's extension module, a thin layer over the `bcbf` library and
//! the jobs of the `bcbf` command (`bcbf_cli`). It converts between Python and Rust values and
//! raises Python exceptions; what is computed, and every file and summary, comes from those
//! crates, so that Python and the command give the same answers.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use bcbf::filter::StepReport;
use bcbf::scenario::ScenarioError as RustScenarioError;

pyo3::create_exception!(
    bcbf,
    TaskError,
    PyValueError,
    "An error in task-language text, with the 1-based `line` and `column` (in characters) where it is."
);
pyo3::create_exception!(
    bcbf,
    ScenarioError,
    PyValueError,
    "An invalid scenario or sweep file: its TOML, a field's value, or an override; the message names the file and the key."
);

/// The `bcbf` library's version.
const VERSION: &str = env!("CARGO_PKG_VERSION");

/// A [`TaskError`] carrying `line` and `column`.
fn task_error(py: Python<'_>, e: &bcbf::lang::LangError, prefix: &str) -> PyErr {
    let err = TaskError::new_err(format!("{prefix}{e}"));
    let value = err.value(py);
    // Setting attributes on a fresh exception instance cannot fail in practice; if it did, the
    // message still carries the line and column.
    let _ = value.setattr("line", e.line);
    let _ = value.setattr("column", e.column);
    err
}

/// A [`ScenarioError`] from the loader's error; an override's message names the `overrides` key.
fn scenario_error(e: &RustScenarioError) -> PyErr {
    match e {
        RustScenarioError::Override {
            assignment,
            message,
        } => {
            let key = assignment
                .split_once('=')
                .map_or(assignment.as_str(), |s| s.0);
            ScenarioError::new_err(format!("overrides[{key:?}]: {message}"))
        }
        other => ScenarioError::new_err(other.to_string()),
    }
}

/// A Python value as a TOML value, for an override (`what` names it in errors).
fn toml_value(value: &Bound<'_, PyAny>, what: &str) -> PyResult<toml::Value> {
    if let Ok(b) = value.cast::<pyo3::types::PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if let Ok(s) = value.cast::<PyString>() {
        return Ok(toml::Value::String(s.extract::<String>()?));
    }
    if value.hasattr("tolist")? && !value.is_instance_of::<PyList>() {
        // numpy arrays and numpy scalars
        return toml_value(&value.call_method0("tolist")?, what);
    }
    if let Ok(d) = value.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, v) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!("{what}: a table's keys must be str, got {k:?}"))
            })?;
            let v = toml_value(&v, &format!("{what}.{k}"))?;
            table.insert(k, v);
        }
        return Ok(toml::Value::Table(table));
    }
    if value.is_instance_of::<pyo3::types::PyInt>() {
        let i: i64 = value.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "{what}: the integer {value} does not fit in 64 bits"
            ))
        })?;
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = value.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<pyo3::types::PyTuple>() {
        let items = value
            .try_iter()?
            .enumerate()
            .map(|(i, v)| toml_value(&v?, &format!("{what}[{i}]")))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    Err(PyTypeError::new_err(format!(
        "{what}: expected a number, bool, str, list or dict, got {}",
        value.get_type().name()?
    )))
}

/// `overrides` (a dict of dotted keys to values) as `KEY=VALUE` assignments.
fn assignments(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<String>> {
    let Some(overrides) = overrides else {
        return Ok(Vec::new());
    };
    overrides
        .iter()
        .map(|(k, v)| {
            let key: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "overrides: keys must be dotted keys as str (e.g. \"input.upper\"), got {k:?}"
                ))
            })?;
            let value = toml_value(&v, &format!("overrides[{key:?}]"))?;
            Ok(format!("{key}={value}"))
        })
        .collect()
}

/// A JSON value as Python objects (through the standard library's `json`).
fn to_python(py: Python<'_>, value: &serde_json::Value) -> PyResult<Py<PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| PyRuntimeError::new_err(format!("serializing a result: {e}")))?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// A 1-D float64 array from `value` (any array-like), or a `ValueError`/`TypeError` that names
/// the argument and the expected length.
fn vector(
    value: &Bound<'_, PyAny>,
    what: &str,
    len: Option<usize>,
    out: &mut Vec<f64>,
) -> PyResult<()> {
    let shape_error = |got: String| {
        let want = len.map_or("a 1-D array".to_string(), |n| {
            format!("a 1-D array of {n} numbers")
        });
        PyValueError::new_err(format!("{what} must be {want}, got {got}"))
    };
    if let Ok(array) = value.cast::<PyArray1<f64>>() {
        // SAFETY: the slice is copied out at once, with the GIL held, so no Python code (nor a
        // Rust borrow made through numpy's borrow checking, which needs the GIL) can change the
        // array while it is read. This skips the borrow bookkeeping on the common path.
        if let Ok(slice) = unsafe { array.as_slice() } {
            if len.is_some_and(|n| n != slice.len()) {
                return Err(shape_error(format!("{} numbers", slice.len())));
            }
            out.clear();
            out.extend_from_slice(slice);
            return Ok(());
        }
    }
    let array: PyReadonlyArray1<'_, f64> = match value.extract() {
        Ok(a) => a,
        Err(_) => {
            let np = value.py().import("numpy")?;
            let converted = np
                .call_method1("asarray", (value, np.getattr("float64")?))
                .map_err(|e| {
                    PyTypeError::new_err(format!(
                        "{what} must be numbers convertible to float64: {}",
                        e.value(value.py())
                    ))
                })?;
            let ndim: usize = converted.getattr("ndim")?.extract()?;
            if ndim != 1 {
                let shape = converted.getattr("shape")?;
                return Err(shape_error(format!("shape {shape}")));
            }
            converted.extract()?
        }
    };
    if let Some(n) = len {
        if array.len() != n {
            return Err(shape_error(format!("{} numbers", array.len())));
        }
    }
    out.clear();
    match array.as_slice() {
        Ok(s) => out.extend_from_slice(s),
        Err(_) => out.extend(array.as_array().iter().copied()),
    }
    Ok(())
}

/// A loaded, validated scenario (a TOML file as `bcbf run` reads it).
#[pyclass(module = "bcbf", frozen)]
struct Scenario {
    inner: Arc<bcbf::scenario::Scenario>,
    source: String,
}

impl Scenario {
    /// Loads and validates (building the filter checks every backup schedule, as `bcbf check`).
    fn load(text: &str, source: &str, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let set = assignments(overrides)?;
        let scenario = bcbf::scenario::Scenario::from_toml(text, source, &set)
            .map_err(|e| scenario_error(&e))?;
        scenario
            .filter()
            .map_err(|e| ScenarioError::new_err(format!("{source}: {e}")))?;
        Ok(Scenario {
            inner: Arc::new(scenario),
            source: source.to_string(),
        })
    }
}

#[pymethods]
impl Scenario {
    /// Loads a scenario file (TOML, docs/scenario.md). `overrides` maps dotted keys, as
    /// `bcbf run --set` takes them, to values: `{"input.upper": [10, 10]}`.
    #[staticmethod]
    #[pyo3(signature = (path, overrides=None))]
    fn from_file(path: PathBuf, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        std::fs::metadata(&path)?;
        let text = bcbf_cli::read_limited(&path, "scenario")
            .map_err(|e| ScenarioError::new_err(format!("{e:#}")))?;
        Self::load(&text, &path.display().to_string(), overrides)
    }

    /// Loads a scenario from TOML text, with `overrides` as for `from_file`.
    #[staticmethod]
    #[pyo3(signature = (text, overrides=None))]
    fn from_toml(text: &str, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Self::load(text, "<toml>", overrides)
    }

    /// The built-in paper scenario (what `bcbf run` runs without a file).
    #[staticmethod]
    #[pyo3(signature = (overrides=None))]
    fn paper(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Self::load(
            bcbf::scenario::PAPER_TOML,
            "<built-in paper scenario>",
            overrides,
        )
    }

    /// What `bcbf check` prints, as a dict: scenario, model, states, inputs, task, horizon,
    /// stages, parts (kind, interval, formula; for Eventually parts the backup and its schedule)
    /// and warnings.
    fn check(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, &bcbf_cli::summary::check_json(&self.inner))
    }

    /// The complete scenario as TOML (defaults filled in, overrides applied); loading it gives
    /// this scenario again.
    fn to_toml(&self) -> PyResult<String> {
        self.inner.to_toml().map_err(|e| scenario_error(&e))
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// The task in the task language's canonical form.
    #[getter]
    fn task(&self) -> String {
        bcbf::lang::print_task(&self.inner.task)
    }

    /// The model's state names, in state order.
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.inner.plant.state_names().to_vec()
    }

    /// The model's input names.
    #[getter]
    fn input_names(&self) -> Vec<String> {
        self.inner.plant.input_names().to_vec()
    }

    /// The control period (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.settings.dt
    }

    /// The simulated time (s).
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration
    }

    /// Plant integration steps per control period (`sim.substeps`), which are also the monitor's
    /// samples per period.
    #[getter]
    fn substeps(&self) -> usize {
        self.inner.settings.substeps
    }

    /// The initial state.
    #[getter]
    fn initial_state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.initial_state)
    }

    /// The input bounds: (lower, upper).
    #[getter]
    fn input_bounds<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let b = &self.inner.bounds;
        (
            PyArray1::from_slice(py, &b.lower),
            PyArray1::from_slice(py, &b.upper),
        )
    }

    /// The scenario's reference input `u_ref(t, x)`.
    fn reference<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        use bcbf::sim::Reference;
        let mut state = Vec::new();
        vector(x, "x", Some(self.inner.plant.state_dim()), &mut state)?;
        let mut u = vec![0.0; self.inner.plant.input_dim()];
        self.inner.reference.eval(t, &state, &mut u);
        Ok(PyArray1::from_vec(py, u))
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario(name={:?}, model={:?}, source={:?})",
            self.inner.name,
            self.inner.plant.name(),
            self.source
        )
    }
}

/// A CSV table's columns as a dict of 1-D numpy arrays (numbers as float64 with NaN for an empty
/// cell, text as str arrays).
fn table_dict(py: Python<'_>, csv_text: &str) -> PyResult<Py<PyAny>> {
    let columns = bcbf_cli::tables::columns(csv_text)
        .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
    let dict = PyDict::new(py);
    let np = py.import("numpy")?;
    for (name, column) in columns {
        match column {
            bcbf_cli::tables::Column::Numbers(v) => {
                dict.set_item(name, PyArray1::from_vec(py, v))?;
            }
            bcbf_cli::tables::Column::Text(v) => {
                dict.set_item(name, np.call_method1("array", (v, "str"))?)?;
            }
        }
    }
    Ok(dict.into_any().unbind())
}

/// What `bcbf.run` returns.
#[pyclass(module = "bcbf", frozen, get_all)]
struct RunResult {
    /// Whether the monitor says the task holds on the closed-loop samples.
    satisfied: bool,
    /// The task's robustness (None when it is not finite).
    robustness: Option<f64>,
    /// The content of `summary.json`, as a dict.
    summary: Py<PyAny>,
    /// `trajectory.csv`: a dict of 1-D arrays keyed by column (`t`, states, inputs, `*_ref`).
    trajectory: Py<PyAny>,
    /// `samples.csv`: the monitor's samples.
    samples: Py<PyAny>,
    /// `steps.csv`: per control step, the filter's report.
    steps: Py<PyAny>,
    /// `backups.csv`: the backup trajectories of every step.
    backups: Py<PyAny>,
}

#[pymethods]
impl RunResult {
    fn __repr__(&self) -> String {
        format!(
            "RunResult(satisfied={}, robustness={})",
            if self.satisfied { "True" } else { "False" },
            self.robustness
                .map_or("None".to_string(), |r| format!("{r:.6}"))
        )
    }
}

/// Simulates `scenario` under the safety filter and verifies it with the monitor, as `bcbf run`
/// does. With `out`, writes the same files as `bcbf run --out OUT` (figures and `report.html`
/// too with `plots=True`); without it the run stays in memory.
#[pyfunction]
#[pyo3(signature = (scenario, out=None, plots=false))]
fn run(
    py: Python<'_>,
    scenario: &Bound<'_, Scenario>,
    out: Option<PathBuf>,
    plots: bool,
) -> PyResult<RunResult> {
    if plots && out.is_none() {
        return Err(PyValueError::new_err(
            "plots=True needs out: the figures are files written into the output directory",
        ));
    }
    let this = scenario.get();
    let (inner, source) = (this.inner.clone(), this.source.clone());
    let plot = plots.then_some(bcbf_cli::Plots { backup_every: 5 });
    let result = py.detach(move || -> anyhow::Result<_> {
        let options = bcbf_cli::RunOptions {
            plots: plot,
            repeat: 1,
            quiet: true,
        };
        let files = match &out {
            Some(dir) => bcbf_cli::RunFiles::Dir(dir),
            None => bcbf_cli::RunFiles::Memory,
        };
        let outcome = bcbf_cli::run_scenario(&inner, &source, files, &options)?;
        let tables = match (&out, &outcome.tables) {
            (_, Some(t)) => t.clone(),
            (Some(dir), None) => {
                let read = |name: &str| {
                    std::fs::read_to_string(dir.join(name)).map_err(|e| {
                        anyhow::anyhow!("cannot read {}: {e}", dir.join(name).display())
                    })
                };
                bcbf_cli::output::RunTables {
                    trajectory: read("trajectory.csv")?,
                    backups: read("backups.csv")?,
                    steps: read("steps.csv")?,
                    samples: read("samples.csv")?,
                }
            }
            (None, None) => anyhow::bail!("a run in memory left no tables"),
        };
        if let (Some(dir), Some(p)) = (&out, plot) {
            bcbf_cli::write_figures(&inner, dir, &outcome, p, true);
        }
        Ok((outcome, tables))
    });
    let (outcome, tables) = result.map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
    let robustness = Some(outcome.verdict.robustness).filter(|r| r.is_finite());
    Ok(RunResult {
        satisfied: outcome.verdict.satisfied,
        robustness,
        summary: to_python(py, &outcome.summary)?,
        trajectory: table_dict(py, &tables.trajectory)?,
        samples: table_dict(py, &tables.samples)?,
        steps: table_dict(py, &tables.steps)?,
        backups: table_dict(py, &tables.backups)?,
    })
}

/// What `bcbf.sweep` returns.
#[pyclass(module = "bcbf", frozen, get_all)]
struct SweepResult {
    /// Whether every judged run is satisfied (no run violated, none stopped with an error).
    all_satisfied: bool,
    /// The content of the sweep's `summary.json`, as a dict.
    summary: Py<PyAny>,
    /// `runs.csv`: a dict of 1-D arrays keyed by column, one entry per run.
    runs: Py<PyAny>,
}

#[pymethods]
impl SweepResult {
    fn __repr__(&self, py: Python<'_>) -> String {
        let n = self
            .summary
            .bind(py)
            .get_item("runs")
            .map_or_else(|_| "?".to_string(), |v| v.to_string());
        format!(
            "SweepResult(runs={n}, all_satisfied={})",
            if self.all_satisfied { "True" } else { "False" }
        )
    }
}

/// Runs a sweep file as `bcbf sweep FILE --out OUT` does (docs/sweep.md), writing the same
/// `runs.csv`, `summary.json`, `sweep.html` and figures into `out`. `runs`, `seed`, `jobs`,
/// `shard` (`(index, count)`, index counted from 0), `keep_trajectories` and `certify` are the
/// command's options. Ctrl-C is not caught during the sweep: it takes effect when it returns.
#[pyfunction]
#[pyo3(signature = (file, out, runs=None, seed=None, jobs=None, shard=None, keep_trajectories=false, certify=false))]
#[allow(clippy::too_many_arguments)]
fn sweep(
    py: Python<'_>,
    file: PathBuf,
    out: PathBuf,
    runs: Option<usize>,
    seed: Option<u64>,
    jobs: Option<usize>,
    shard: Option<(usize, usize)>,
    keep_trajectories: bool,
    certify: bool,
) -> PyResult<SweepResult> {
    let shard = match shard {
        None => bcbf_cli::sweep::Shard { index: 0, count: 1 },
        Some((index, count)) => format!("{index}/{count}")
            .parse()
            .map_err(|e: String| PyValueError::new_err(format!("shard: {e}")))?,
    };
    if runs == Some(0) || jobs == Some(0) {
        return Err(PyValueError::new_err("runs and jobs must be at least 1"));
    }
    std::fs::metadata(&file)?;
    let options = bcbf_cli::sweep::SweepOptions {
        file,
        runs,
        seed,
        jobs,
        shard,
        out: out.clone(),
        keep_trajectories,
        quiet: true,
        certify,
        handle_ctrl_c: false,
    };
    let all_satisfied = py
        .detach(|| bcbf_cli::sweep::sweep(&options))
        .map_err(|e| ScenarioError::new_err(format!("{e:#}")))?;
    let read = |name: &str| {
        std::fs::read_to_string(out.join(name)).map_err(|e| {
            PyRuntimeError::new_err(format!("cannot read {}: {e}", out.join(name).display()))
        })
    };
    let summary: serde_json::Value = serde_json::from_str(&read("summary.json")?)
        .map_err(|e| PyRuntimeError::new_err(format!("reading the sweep's summary.json: {e}")))?;
    Ok(SweepResult {
        all_satisfied,
        summary: to_python(py, &summary)?,
        runs: table_dict(py, &read("runs.csv")?)?,
    })
}

/// What the filter keeps between calls: the Rust filter and reused buffers.
struct FilterState {
    filter: bcbf::filter::SafetyFilter,
    prepared: bool,
    x: Vec<f64>,
    u_ref: Vec<f64>,
    u: Vec<f64>,
    report: StepReport,
    t: f64,
    stepped: bool,
    step_us: f64,
}

/// The safety filter of a scenario, for a control loop the user owns: call `step(t, x, u_ref)`
/// every control period `scenario.dt` with the measured state and the reference input.
#[pyclass(module = "bcbf", frozen)]
struct SafetyFilter {
    scenario: Arc<bcbf::scenario::Scenario>,
    state: Mutex<FilterState>,
}

impl SafetyFilter {
    fn fresh(scenario: &bcbf::scenario::Scenario) -> PyResult<FilterState> {
        let filter = scenario
            .filter()
            .map_err(|e| ScenarioError::new_err(e.to_string()))?;
        Ok(FilterState {
            filter,
            prepared: false,
            x: Vec::new(),
            u_ref: Vec::new(),
            u: vec![0.0; scenario.plant.input_dim()],
            report: StepReport::new(),
            t: 0.0,
            stepped: false,
            step_us: 0.0,
        })
    }

    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, FilterState>> {
        self.state
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the filter was poisoned by an earlier failure"))
    }
}

#[pymethods]
impl SafetyFilter {
    #[new]
    fn new(scenario: &Bound<'_, Scenario>) -> PyResult<Self> {
        let inner = scenario.get().inner.clone();
        let state = Self::fresh(&inner)?;
        Ok(SafetyFilter {
            scenario: inner,
            state: Mutex::new(state),
        })
    }

    /// One control step at time `t` with the measured state `x` and the reference input
    /// `u_ref`: returns the filtered input, in `out` when given (a writable contiguous float64
    /// array of the input's length, which saves making a new array each step). The first step
    /// after creation or `reset()` makes the remaining-task supervisor's first plan, as
    /// `bcbf run` does before its loop. Releases the GIL while the filter computes.
    #[pyo3(signature = (t, x, u_ref, out=None))]
    fn step<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        x: &Bound<'py, PyAny>,
        u_ref: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        if !t.is_finite() {
            return Err(PyValueError::new_err(format!(
                "t must be a finite number, got {t}"
            )));
        }
        let plant = self.scenario.plant.as_ref();
        let mut guard = self.lock()?;
        let s = &mut *guard;
        vector(x, "x", Some(plant.state_dim()), &mut s.x)?;
        vector(u_ref, "u_ref", Some(plant.input_dim()), &mut s.u_ref)?;
        for (what, v) in [("x", &s.x), ("u_ref", &s.u_ref)] {
            if let Some(i) = v.iter().position(|c| !c.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "{what}[{i}] is {}: every entry must be a finite number",
                    v[i]
                )));
            }
        }
        // `out` is checked before the step, so that a refused call leaves the filter as it was.
        let out = match out {
            None => None,
            Some(o) => {
                let m = s.u.len();
                let array = o.cast::<PyArray1<f64>>().map_err(|_| out_error(m))?;
                let fits = array
                    .try_readwrite()
                    .is_ok_and(|mut w| w.as_slice_mut().is_ok_and(|slice| slice.len() == m));
                if !fits {
                    return Err(out_error(m));
                }
                Some(array)
            }
        };
        py.detach(|| {
            if !s.prepared {
                s.filter.prepare(plant, t, &s.x);
                s.prepared = true;
            }
            let started = Instant::now();
            s.filter
                .step_into(plant, t, &s.x, &s.u_ref, &mut s.u, &mut s.report);
            s.step_us = started.elapsed().as_secs_f64() * 1e6;
            s.t = t;
            s.stepped = true;
        });
        match out {
            None => Ok(PyArray1::from_slice(py, &s.u)),
            Some(array) => {
                let mut target = array.try_readwrite().map_err(|_| out_error(s.u.len()))?;
                let slice = target.as_slice_mut().map_err(|_| out_error(s.u.len()))?;
                slice.copy_from_slice(&s.u);
                Ok(array.clone())
            }
        }
    }

    /// What the last step did, as a dict: `t`, `active` parts (1-based), each Eventually backup's
    /// status and iterations, `brake`, the QP's status and rows, the step's fallback events, the
    /// supervisor's action, and timings in µs (`backup_us`, `filter_us`, `step_us`); None before
    /// the first step.
    #[getter]
    fn last_report(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let s = self.lock()?;
        if !s.stepped {
            return Ok(py.None());
        }
        let r = &s.report;
        let active: Vec<usize> = bcbf::sim::active_parts(&s.filter, s.t)
            .iter()
            .map(|p| p + 1)
            .collect();
        let backups: Vec<serde_json::Value> = r
            .backups
            .iter()
            .map(|(part, status)| {
                let terminal_h = r
                    .terminal_h
                    .iter()
                    .find(|(q, _)| q == part)
                    .map(|(_, h)| *h)
                    .filter(|h| h.is_finite());
                serde_json::json!({
                    "part": part + 1,
                    "status": status.name(),
                    "iterations": status.iterations(),
                    "terminal_h": terminal_h,
                })
            })
            .collect();
        let events: serde_json::Map<String, serde_json::Value> = (r.events.entries().iter())
            .filter(|(_, n)| *n > 0)
            .map(|(k, n)| (k.to_string(), serde_json::json!(n)))
            .collect();
        let supervisor = r.supervisor.map(|a| match a {
            bcbf::supervisor::Action::Idle => serde_json::json!({"action": "idle"}),
            bcbf::supervisor::Action::Kept => serde_json::json!({"action": "kept"}),
            bcbf::supervisor::Action::Replanned => serde_json::json!({"action": "replanned"}),
            bcbf::supervisor::Action::Blended(l) => {
                serde_json::json!({"action": "blended", "lambda": l})
            }
            bcbf::supervisor::Action::PlanInput => serde_json::json!({"action": "plan_input"}),
            bcbf::supervisor::Action::NoPlan => serde_json::json!({"action": "no_plan"}),
        });
        let report = serde_json::json!({
            "t": s.t,
            "active": active,
            "backups": backups,
            "brake": r.brake,
            "qp": r.qp.name(),
            "rows": r.rows,
            "fallbacks": events,
            "supervisor": supervisor,
            "backup_us": r.backup_time.as_secs_f64() * 1e6,
            "filter_us": r.filter_time.as_secs_f64() * 1e6,
            "step_us": s.step_us,
        });
        to_python(py, &report)
    }

    /// Starts again as a new filter (the supervisor plans again on the next step).
    fn reset(&self) -> PyResult<()> {
        let fresh = Self::fresh(&self.scenario)?;
        *self.lock()? = fresh;
        Ok(())
    }

    /// The scenario's state names (what `x` holds, in order).
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.scenario.plant.state_names().to_vec()
    }

    /// The scenario's input names (what `u_ref` and the result hold, in order).
    #[getter]
    fn input_names(&self) -> Vec<String> {
        self.scenario.plant.input_names().to_vec()
    }
}

/// The error of a `SafetyFilter.step` `out` that cannot take the input.
fn out_error(m: usize) -> PyErr {
    PyValueError::new_err(format!(
        "out must be a writable contiguous float64 array of {m} numbers"
    ))
}

/// The variables a task text may use: `names`, with `p` / `v` stacking `px, py[, pz]` /
/// `vx, vy[, vz]` where present.
fn variables(names: Option<Vec<String>>) -> bcbf::lang::Variables {
    let names = names.unwrap_or_else(|| {
        ["px", "py", "vx", "vy"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    });
    bcbf_cli::stacked_variables(&names)
}

/// Parses task-language text (docs/task-language.md) and returns its canonical printed form,
/// the one every command prints and that parses back to the same task. `variables` are the
/// state names the task may use (default the 2-D double integrator's `px, py, vx, vy`); `p` and
/// `v` stack `px, py[, pz]` and `vx, vy[, vz]` where present.
#[pyfunction]
#[pyo3(signature = (text, variables=None))]
fn parse_task(py: Python<'_>, text: &str, variables: Option<Vec<String>>) -> PyResult<String> {
    let task = bcbf::lang::parse_task(text, &self::variables(variables))
        .map_err(|e| task_error(py, &e, ""))?;
    Ok(bcbf::lang::print_task(&task))
}

/// Judges `task` (task-language text) on `trace`, a mapping of column names to equal-length
/// 1-D arrays that includes `t` (a dict of numpy arrays, or a pandas DataFrame), as
/// `bcbf monitor --json` does: returns its verdict as a dict (task, satisfied, robustness,
/// parts, samples). The task's names are the columns, with `p` / `v` stacking `px, py[, pz]` /
/// `vx, vy[, vz]` where present; columns the task does not use are not read.
#[pyfunction]
fn monitor(py: Python<'_>, task: &str, trace: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    let keys = trace.call_method0("keys").map_err(|_| {
        PyTypeError::new_err(format!(
            "trace must be a mapping of column names to 1-D arrays (a dict or a pandas DataFrame), got {}",
            trace.get_type().name().map_or_else(|_| "?".to_string(), |n| n.to_string())
        ))
    })?;
    let mut names = Vec::new();
    for key in keys.try_iter()? {
        let key = key?;
        let name: String = key.extract().map_err(|_| {
            PyTypeError::new_err(format!("trace: column names must be str, got {key}"))
        })?;
        names.push(name);
    }
    if !names.iter().any(|n| n == "t") {
        return Err(PyValueError::new_err(format!(
            "trace has no column `t` (columns: {})",
            names.join(", ")
        )));
    }
    let columns: Vec<String> = names.iter().filter(|n| *n != "t").cloned().collect();
    let vars = bcbf_cli::trace_variables(&columns);
    let task = bcbf::lang::parse_task(task, &vars).map_err(|e| task_error(py, &e, "task: "))?;
    let used = bcbf_cli::used_columns(&task);
    let mut read_names = vec!["t".to_string()];
    read_names.extend(used.iter().filter(|n| names.contains(n)).cloned());
    let mut values = Vec::with_capacity(read_names.len());
    for name in &read_names {
        let mut v = Vec::new();
        vector(
            &trace.get_item(name)?,
            &format!("trace[{name:?}]"),
            None,
            &mut v,
        )?;
        values.push(v);
    }
    let trace = bcbf_cli::trace::Trace::from_columns("trace", read_names, values)
        .map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    let (_, verdict) = py
        .detach(|| bcbf_cli::judge_trace(&task, &trace))
        .map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    to_python(py, &verdict)
}

/// bcbf's extension module.
#[pymodule]
fn _bcbf(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", VERSION)?;
    m.add("TaskError", m.py().get_type::<TaskError>())?;
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add_class::<Scenario>()?;
    m.add_class::<SafetyFilter>()?;
    m.add_class::<RunResult>()?;
    m.add_class::<SweepResult>()?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(monitor, m)?)?;
    m.add_function(wrap_pyfunction!(parse_task, m)?)?;
    Ok(())
}
