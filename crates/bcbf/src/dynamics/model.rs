//! What a model is ([`StateSpace`]), its backup policies ([`BrakingPolicy`], [`GoalPolicy`]) and
//! [`Model`], which puts a state space, [`Dynamics`] and policies together into a [`Plant`].

use super::{Dynamics, ParamError, Plant, MAX_DIM};
use nalgebra::DMatrix;
use std::sync::Arc;

/// What a model is: the names of its states and inputs, and which states are the task's position
/// vector `p` and velocity vector `v`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    states: Vec<String>,
    inputs: Vec<String>,
    position: Vec<usize>,
    velocity: Option<Vec<usize>>,
}

impl StateSpace {
    /// A state space with these state and input names, no position and no velocity vector yet.
    ///
    /// Names must be non-empty, distinct (states and inputs together) and at most [`MAX_DIM`] of
    /// each; the error names `states` or `inputs`.
    pub fn new<S: AsRef<str>, T: AsRef<str>>(
        states: &[S],
        inputs: &[T],
    ) -> Result<StateSpace, ParamError> {
        let states: Vec<String> = states.iter().map(|s| s.as_ref().to_string()).collect();
        let inputs: Vec<String> = inputs.iter().map(|s| s.as_ref().to_string()).collect();
        for (key, names) in [("states", &states), ("inputs", &inputs)] {
            if names.is_empty() || names.len() > MAX_DIM {
                return Err(ParamError::new(
                    key,
                    format!("must name 1 to {MAX_DIM} {key}, got {}", names.len()),
                ));
            }
            if let Some(bad) = names.iter().find(|n| !is_identifier(n)) {
                return Err(ParamError::new(
                    key,
                    format!("`{bad}` is not a name (letters, digits and `_`, not starting with a digit)"),
                ));
            }
        }
        let all: Vec<&String> = states.iter().chain(&inputs).collect();
        if let Some((i, name)) = all.iter().enumerate().find(|(i, n)| all[..*i].contains(n)) {
            let key = if i < states.len() { "states" } else { "inputs" };
            return Err(ParamError::new(key, format!("`{name}` is named twice")));
        }
        Ok(StateSpace {
            states,
            inputs,
            position: Vec::new(),
            velocity: None,
        })
    }

    /// Sets the position vector `p` to these states (the error names `position`).
    pub fn with_position<S: AsRef<str>>(mut self, names: &[S]) -> Result<StateSpace, ParamError> {
        self.position = self.indices("position", names)?;
        Ok(self)
    }

    /// Sets the velocity vector `v` to these states (the error names `velocity`); an empty list
    /// means the model has none.
    pub fn with_velocity<S: AsRef<str>>(mut self, names: &[S]) -> Result<StateSpace, ParamError> {
        let velocity = self.indices("velocity", names)?;
        self.velocity = (!velocity.is_empty()).then_some(velocity);
        Ok(self)
    }

    fn indices<S: AsRef<str>>(&self, key: &str, names: &[S]) -> Result<Vec<usize>, ParamError> {
        let mut out = Vec::with_capacity(names.len());
        for name in names {
            let name = name.as_ref();
            let Some(i) = self.state_index(name) else {
                return Err(ParamError::new(
                    key,
                    format!(
                        "`{name}` is not a state; the states are {}",
                        self.states.join(", ")
                    ),
                ));
            };
            if out.contains(&i) {
                return Err(ParamError::new(key, format!("`{name}` is named twice")));
            }
            out.push(i);
        }
        Ok(out)
    }

    /// The index of the state called `name`.
    pub fn state_index(&self, name: &str) -> Option<usize> {
        self.states.iter().position(|s| s == name)
    }
    /// State component names.
    pub fn state_names(&self) -> &[String] {
        &self.states
    }
    /// Input component names.
    pub fn input_names(&self) -> &[String] {
        &self.inputs
    }
    /// Indices of the position vector `p` in the state (empty if none was set).
    pub fn position(&self) -> &[usize] {
        &self.position
    }
    /// Indices of the velocity vector `v`, where the model has one.
    pub fn velocity(&self) -> Option<&[usize]> {
        self.velocity.as_deref()
    }
    /// State dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.states.len()
    }
    /// Input dimension `m`.
    pub fn input_dim(&self) -> usize {
        self.inputs.len()
    }
}

/// Whether `name` is a name in the task language's sense: a letter or `_`, then letters, digits
/// and `_`.
fn is_identifier(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some(c) if c.is_alphabetic() || c == '_')
        && chars.all(|c| c.is_alphanumeric() || c == '_')
}

/// The braking policy `π_brake(x)` of the safety backup: drives the model to a state from which it
/// stays safe without input (typically to rest) inside the input box `[lower, upper]`.
pub trait BrakingPolicy: Send + Sync {
    /// Writes the input into `u` (length `m`) and `∂π/∂x` (`m × n`) into `jac`.
    fn braking_input(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    );
}

/// A go-to-goal feedback policy `π_goal(x)`: drives the position `p` to `goal` (same length) and
/// comes to rest there, inside the input box `[lower, upper]`.
pub trait GoalPolicy: Send + Sync {
    /// Writes the input into `u` (length `m`) and `∂π/∂x` (`m × n`) into `jac`.
    fn goal_input(
        &self,
        x: &[f64],
        goal: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    );
}

/// A model put together from its parts: a name, a [`StateSpace`], [`Dynamics`] and the policies
/// it has.
///
/// ```
/// use bcbf::dynamics::{braking_law, Model, Rk4, StateSpace, VectorField};
/// use bcbf::dynamics::DualNum;
///
/// /// A cart with drag: `ṗ = v`, `v̇ = u − c v`.
/// struct Cart { drag: f64 }
/// impl VectorField for Cart {
///     fn state_dim(&self) -> usize { 2 }
///     fn input_dim(&self) -> usize { 1 }
///     fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
///         out[0] = x[1];
///         out[1] = u[0] - x[1] * self.drag;
///     }
/// }
///
/// let space = StateSpace::new(&["p", "v"], &["u"])?.with_position(&["p"])?.with_velocity(&["v"])?;
/// let cart = Model::new("cart", space, Rk4::new(Cart { drag: 0.1 }, 2)?)?
///     .with_braking(braking_law(|x, u| u[0] = -x[1] * 3.0));
/// # Ok::<(), bcbf::dynamics::ParamError>(())
/// ```
#[derive(Clone)]
pub struct Model<D> {
    name: String,
    space: StateSpace,
    dynamics: D,
    braking: Option<Arc<dyn BrakingPolicy>>,
    goal: Option<Arc<dyn GoalPolicy>>,
}

impl<D: Dynamics> Model<D> {
    /// A model called `name` with these states and dynamics, and no policies yet. The error names
    /// `position` if the state space has no position vector (every task predicate on `p` needs one;
    /// set it with [`StateSpace::with_position`]).
    pub fn new(
        name: impl Into<String>,
        space: StateSpace,
        dynamics: D,
    ) -> Result<Model<D>, ParamError> {
        if let Some((n, m)) = dynamics.dims() {
            if (n, m) != (space.state_dim(), space.input_dim()) {
                return Err(ParamError::new(
                    "states",
                    format!(
                        "the dynamics have {n} states and {m} inputs, the state space names {} states and {} inputs",
                        space.state_dim(),
                        space.input_dim()
                    ),
                ));
            }
        }
        if space.position().is_empty() {
            return Err(ParamError::new(
                "position",
                "the model needs a position vector: at least one state",
            ));
        }
        Ok(Model {
            name: name.into(),
            space,
            dynamics,
            braking: None,
            goal: None,
        })
    }

    /// The model with this braking policy.
    #[must_use]
    pub fn with_braking(mut self, policy: impl BrakingPolicy + 'static) -> Self {
        self.braking = Some(Arc::new(policy));
        self
    }

    /// The model with this go-to-goal policy.
    #[must_use]
    pub fn with_goal(mut self, policy: impl GoalPolicy + 'static) -> Self {
        self.goal = Some(Arc::new(policy));
        self
    }

    /// The model's dynamics.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }
}

impl<D> std::fmt::Debug for Model<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("name", &self.name)
            .field("space", &self.space)
            .field("braking", &self.braking.is_some())
            .field("goal", &self.goal.is_some())
            .finish_non_exhaustive()
    }
}

impl<D: Dynamics> Dynamics for Model<D> {
    fn drift(&self, x: &[f64], out: &mut [f64]) {
        self.dynamics.drift(x, out)
    }
    fn input_matrix(&self, x: &[f64], out: &mut DMatrix<f64>) {
        self.dynamics.input_matrix(x, out)
    }
    fn vector_field(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        self.dynamics.vector_field(x, u, out)
    }
    fn step(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        self.dynamics.step(x, u, dt, out)
    }
    fn step_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) {
        self.dynamics.step_jacobians(x, u, dt, a, b)
    }
    fn step_length_derivative(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        self.dynamics.step_length_derivative(x, u, dt, out)
    }
    fn is_linear(&self) -> bool {
        self.dynamics.is_linear()
    }
    fn dims(&self) -> Option<(usize, usize)> {
        self.dynamics.dims()
    }
    fn vector_field_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) -> bool {
        self.dynamics.vector_field_jacobians(x, u, a, b)
    }
}

impl<D: Dynamics> Plant for Model<D> {
    fn name(&self) -> &str {
        &self.name
    }
    fn space(&self) -> &StateSpace {
        &self.space
    }
    fn braking(&self) -> Option<&dyn BrakingPolicy> {
        self.braking.as_deref()
    }
    fn goal(&self) -> Option<&dyn GoalPolicy> {
        self.goal.as_deref()
    }
}
