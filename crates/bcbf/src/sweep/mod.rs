//! Verification campaigns: a scenario family under uncertainty (`docs/sweep.md`).
//!
//! A sweep file names a scenario, a number of runs and a seed, the keys to vary (any key `--set`
//! accepts) with a distribution each, and `[sim]` keys (disturbance, noise, plant mismatch) merged
//! into the scenario's. [`Sweep::run`] runs one numbered run; its result depends only on the sweep
//! file, the seed and the run number, so runs may be made in any order, on any number of threads
//! or machines, and merged.
//!
//! Runs are numbered `0..runs × G`, where `G` is the number of grid points (the product of the
//! `grid` keys' lengths). Run `r` takes grid point `r mod G` and random draw `d = r div G`; the
//! draws come from a ChaCha8 generator seeded with the sweep's seed on stream `d`, so every grid
//! point sees the same random draws (a paired comparison between grid values).

mod distribution;
mod run;

pub use distribution::Distribution;
pub use run::{RunRow, RunStatus};

use crate::scenario::{Scenario, ScenarioError};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// Errors in a sweep file. Each names the file and the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SweepError {
    /// The file is not valid TOML or does not match the format.
    #[error("{source_name}: {message}")]
    Parse {
        /// File name.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A key has an invalid value.
    #[error("{source_name}: {key}: {message}")]
    Invalid {
        /// File name.
        source_name: String,
        /// The sweep file's key (`vary."initial.state"`, `runs`).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The sweep's scenario does not load.
    #[error("{source_name}: scenario: {error}")]
    Scenario {
        /// File name.
        source_name: String,
        /// The loader's error.
        error: ScenarioError,
    },
}

/// The sweep file's structure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The scenario file, relative to the sweep file; absent: the built-in paper scenario.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// Random draws (each combined with every grid point).
    #[serde(default = "default_runs")]
    pub runs: usize,
    /// The seed of the draws.
    #[serde(default)]
    pub seed: u64,
    /// The keys to vary, each with its distribution.
    #[serde(default)]
    pub vary: toml::Table,
    /// `[sim]` keys merged into the scenario's `[sim]` (disturbance, noise, plant, substeps).
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub sim: toml::Table,
}

fn default_runs() -> usize {
    100
}

/// The most runs a sweep may have.
pub const MAX_RUNS: usize = 100_000_000;

/// A loaded, checked sweep.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The file as read.
    pub file: SweepFile,
    /// The varied keys in the file's order, each with its distribution.
    pub vary: Vec<(String, Distribution)>,
    /// The scenario's complete table, the sweep's `[sim]` merged in.
    base: toml::Table,
    /// Where the scenario came from, for messages.
    scenario_name: String,
    /// The base scenario's task parts, as `(op, interval)`, for the result columns.
    parts: Vec<(crate::spec::Temporal, (f64, f64))>,
}

impl Sweep {
    /// Loads a sweep from its text. `scenario_text` is the scenario file's text (read by the
    /// caller from `file.scenario`, relative to the sweep file) and `scenario_name` its name for
    /// messages; `None` takes the built-in paper scenario.
    pub fn from_toml(
        text: &str,
        source_name: &str,
        scenario: Option<(&str, &str)>,
    ) -> Result<Sweep, SweepError> {
        let file = Self::parse(text, source_name)?;
        Self::new(file, source_name, scenario)
    }

    /// The sweep file's structure, before its scenario is read.
    pub fn parse(text: &str, source_name: &str) -> Result<SweepFile, SweepError> {
        toml::from_str(text).map_err(|e: toml::de::Error| SweepError::Parse {
            source_name: source_name.to_string(),
            message: crate::scenario::describe_toml_error(text, &e),
        })
    }

    /// Checks a parsed sweep file against its scenario.
    pub fn new(
        file: SweepFile,
        source_name: &str,
        scenario: Option<(&str, &str)>,
    ) -> Result<Sweep, SweepError> {
        let invalid = |key: &str, message: String| SweepError::Invalid {
            source_name: source_name.to_string(),
            key: key.to_string(),
            message,
        };
        let (scenario_text, scenario_name) =
            scenario.unwrap_or((crate::scenario::PAPER_TOML, "<built-in paper scenario>"));
        let scenario_err = |error: ScenarioError| SweepError::Scenario {
            source_name: source_name.to_string(),
            error,
        };
        let mut base =
            Scenario::complete_table(scenario_text, scenario_name).map_err(scenario_err)?;
        if !file.sim.is_empty() {
            let sim = base
                .entry("sim")
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if let toml::Value::Table(sim) = sim {
                for (k, v) in &file.sim {
                    sim.insert(k.clone(), v.clone());
                }
            }
        }
        let scenario =
            Scenario::from_table::<&str>(base.clone(), scenario_name, &[]).map_err(scenario_err)?;
        if file.runs == 0 {
            return Err(invalid("runs", "must be at least 1".into()));
        }
        let mut vary = Vec::with_capacity(file.vary.len());
        for (key, spec) in &file.vary {
            let field = format!("vary.\"{key}\"");
            let shape = shape_of(&scenario, &base, key);
            let d = Distribution::parse(spec, shape).map_err(|m| invalid(&field, m))?;
            // The key must be one `--set` accepts: try the first value.
            let mut probe = base.clone();
            crate::scenario::set_key(&mut probe, key, d.example())
                .map_err(|m| invalid(&field, m))?;
            vary.push((key.clone(), d));
        }
        let grid: usize = vary
            .iter()
            .filter_map(|(_, d)| d.grid_len())
            .try_fold(1usize, |acc, g| acc.checked_mul(g))
            .unwrap_or(usize::MAX);
        if file.runs.saturating_mul(grid) > MAX_RUNS {
            return Err(invalid(
                "runs",
                format!(
                    "{} draws × {grid} grid points is more than {MAX_RUNS} runs",
                    file.runs
                ),
            ));
        }
        let parts = scenario
            .task
            .parts()
            .iter()
            .map(|p| (p.op, (p.a, p.b)))
            .collect();
        Ok(Sweep {
            file,
            vary,
            base,
            scenario_name: scenario_name.to_string(),
            parts,
        })
    }

    /// The scenario's complete table with the sweep's `[sim]` merged in, before any draw.
    pub fn base_table(&self) -> &toml::Table {
        &self.base
    }

    /// The number of grid points (1 without `grid` keys).
    pub fn grid_points(&self) -> usize {
        self.vary
            .iter()
            .filter_map(|(_, d)| d.grid_len())
            .product::<usize>()
            .max(1)
    }

    /// The number of runs: `runs × grid points`.
    pub fn run_count(&self) -> usize {
        self.file.runs * self.grid_points()
    }

    /// The base scenario's task parts, in order: kind and window `[a, b]`.
    pub fn parts(&self) -> &[(crate::spec::Temporal, (f64, f64))] {
        &self.parts
    }

    /// Run `run`'s drawn values, one per varied key, and its simulation seed.
    pub fn draw(&self, run: usize) -> (Vec<(String, toml::Value)>, u64) {
        use rand::RngExt;
        let grid = self.grid_points();
        let (mut g, d) = (run % grid, run / grid);
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(self.file.seed);
        rng.set_stream(d as u64);
        // 63 bits, so that the seed is a TOML integer when the run's scenario is written out.
        let sim_seed: u64 = rng.random::<u64>() >> 1;
        let values = self
            .vary
            .iter()
            .map(|(key, dist)| {
                let value = match dist.grid_len() {
                    Some(len) => {
                        let i = g % len;
                        g /= len;
                        dist.grid_value(i)
                    }
                    None => dist.sample(&mut rng),
                };
                (key.clone(), value)
            })
            .collect();
        (values, sim_seed)
    }

    /// The complete scenario table of run `run`: the base with the drawn values and the
    /// simulation seed written in (what `bcbf sweep replay` writes out).
    pub fn run_table(&self, run: usize) -> Result<toml::Table, ScenarioError> {
        let (values, seed) = self.draw(run);
        let mut table = self.base.clone();
        let mut assignments: Vec<(String, toml::Value)> = values;
        assignments.push(("sim.seed".into(), toml::Value::Integer(seed as i64)));
        for (key, value) in &assignments {
            crate::scenario::set_key(&mut table, key, value.clone()).map_err(|message| {
                ScenarioError::Override {
                    assignment: format!("{key}={value}"),
                    message,
                }
            })?;
        }
        if let Some(toml::Value::String(name)) = table.get("name") {
            let name = format!("{name}-run{run}");
            table.insert("name".into(), toml::Value::String(name));
        }
        Ok(table)
    }

    /// Run `run`'s scenario, or the loader's error (a drawn value it refuses).
    pub fn scenario(&self, run: usize) -> Result<Scenario, ScenarioError> {
        let table = self.run_table(run)?;
        Scenario::from_table::<&str>(table, &self.scenario_name, &[])
    }

    /// Runs run `run` and judges it with the monitor.
    pub fn run(&self, run: usize) -> RunRow {
        run::run_one(self, run, None, false)
    }

    /// [`Sweep::run`], handing the run to `sink` as it goes (to keep its trajectory), and with
    /// `certify` asking the planner ([`crate::plan`]) whether the run's task, and its Always
    /// parts alone, have a certified plan from the run's start ([`RunRow::plan`],
    /// [`RunRow::safety_plan`]).
    pub fn run_with(
        &self,
        run: usize,
        sink: Option<&mut dyn crate::sim::RunSink>,
        certify: bool,
    ) -> RunRow {
        run::run_one(self, run, sink, certify)
    }

    /// The names of the drawn value columns: one per scalar key, `KEY.i` per vector element.
    pub fn value_columns(&self) -> Vec<String> {
        self.vary
            .iter()
            .flat_map(|(key, d)| match d.width() {
                None => vec![key.clone()],
                Some(w) => (0..w).map(|i| format!("{key}.{i}")).collect(),
            })
            .collect()
    }
}

/// What shape a varied key's values must have in the base scenario; `None` for a key that holds
/// neither a number nor a list of them (only `choice` and `grid` of whole values apply).
fn shape_of(scenario: &Scenario, base: &toml::Table, key: &str) -> Option<Shape> {
    let n = scenario.plant.state_dim();
    let m = scenario.plant.input_dim();
    let value = crate::scenario::get_key(base, key);
    match (key, value) {
        ("initial.state", None) => Some(Shape::Vector(n)),
        ("input.lower" | "input.upper", None) => Some(Shape::Vector(m)),
        (_, Some(toml::Value::Float(_) | toml::Value::Integer(_))) => Some(Shape::Scalar),
        (_, Some(toml::Value::Array(items)))
            if !items.is_empty()
                && items.iter().all(|v| {
                    matches!(
                        v,
                        toml::Value::Float(_) | toml::Value::Integer(_) | toml::Value::String(_)
                    )
                }) =>
        {
            Some(Shape::Vector(items.len()))
        }
        _ => None,
    }
}

/// The shape of a varied key's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// One number.
    Scalar,
    /// A vector of this many numbers.
    Vector(usize),
}
