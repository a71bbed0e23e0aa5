//! # bcbf — backup control barrier functions for timed reach-avoid tasks
//!
//! A safety filter that changes a reference input as little as possible while guaranteeing a timed
//! reach-avoid task `φ = ⋀ G[a_j,b_j] ψ_j ∧ ⋀ F[a_i,b_i] ψ_i` (a fragment of Signal Temporal Logic),
//! using backup control barrier functions with contractive implicit sets.
//!
//! At every control instant the filter solves, for each running Eventually part, an MPC backup whose
//! horizon `H_i(t) = min(T, b_i − t)` contracts to zero at the deadline, and then the QP
//!
//! ```text
//! min_u (u − u_ref)ᵀ Q (u − u_ref)
//! s.t.  ∇h_ψi(x_K)ᵀ (S_K ẋ − ε_i f_cl(x_K)) ≥ −γ_F h_ψi(x_K)     (21a)
//!       ∇h_G(x_k)ᵀ S_k ẋ ≥ −γ_G h_G(x_k, t + kΔ),  k = 0..K        (21b)
//!       u ∈ U
//! ```
//!
//! The modules follow the method: [`spec`] (predicates, formulas, tasks), [`dynamics`] (models:
//! what they are, what they do, their backup policies),
//! [`barrier`] (`h_G`), [`backup`] (MPC and braking backups), [`sensitivity`] (`S_k`), [`filter`]
//! (the QP and the per-step controller), [`solver`] (the filter QP's and the MPC's solvers), [`fallback`] (what happens when a problem is infeasible),
//! [`sim`] (the closed loop), [`monitor`] (independent verification), [`plan`] (whole-horizon
//! plans certified by the monitor), [`scenario`] (TOML files)
//! and [`lang`] (the task language: parser, compiler and printer).
//!
//! ```
//! use bcbf::dynamics::DoubleIntegrator;
//! use bcbf::filter::SafetyFilter;
//! use bcbf::settings::{InputBounds, Settings};
//! use bcbf::sim::{simulate, Sinusoid};
//! use bcbf::spec::{Predicate, Task};
//! use bcbf::dynamics::Plant;
//!
//! let plant = DoubleIntegrator::planar();
//! let p = ["px", "py"];
//! let task = Task::builder(plant.state_names())
//!     .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
//!     .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
//!     .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
//!     .build()?;
//! let mut filter = SafetyFilter::new(&plant, task.clone(), Settings::defaults(2), InputBounds::symmetric(2, 5.0))?;
//! let run = simulate(&plant, &mut filter, &Sinusoid::paper(), &[0.0; 4], 6.0)?;
//! let verdict = bcbf::monitor::evaluate(&task, &run.sample_times, &run.samples)?;
//! assert!(verdict.satisfied);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Your own robot
//!
//! A model is a vector field written once, generic over the scalar, behind the [`Rk4`] adapter
//! (which gives its discretization and exact Jacobians), with names for its states and inputs, and
//! a braking policy for the safety backup where the task has an Always part. Here a unicycle whose
//! speed and turn rate are states (`crates/bcbf/examples/custom_robot.rs` is the whole program):
//!
//! ```
//! use bcbf::dynamics::{braking_law, DualNum, Model, Rk4, StateSpace, VectorField};
//! use bcbf::{filter::SafetyFilter, settings::{InputBounds, Settings}};
//!
//! struct Rover;
//! impl VectorField for Rover {
//!     fn state_dim(&self) -> usize { 5 } // px, py, theta, v, omega
//!     fn input_dim(&self) -> usize { 2 } // a, alpha
//!     fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
//!         out[0] = x[3] * x[2].cos();
//!         out[1] = x[3] * x[2].sin();
//!         out[2] = x[4];
//!         out[3] = u[0];
//!         out[4] = u[1];
//!     }
//! }
//!
//! let space = StateSpace::new(&["px", "py", "theta", "v", "omega"], &["a", "alpha"])?
//!     .with_position(&["px", "py"])?;
//! let plant = Model::new("rover", space, Rk4::new(Rover, 1)?)?
//!     .with_braking(braking_law(|x, u| { u[0] = x[3] * -2.0; u[1] = x[4] * -4.0; }));
//! let task = bcbf::lang::parse_task(
//!     "G[0, 6] (norm(p - [5, 2])^2 >= 1.5^2) & F[0.2, 3] (norm(p - [2, 4])^2 <= 1)",
//!     &bcbf::scenario::model_variables(&plant),
//! )?;
//! let bounds = InputBounds { lower: vec![-4.0, -6.0], upper: vec![4.0, 6.0] };
//! let mut filter = SafetyFilter::new(&plant, task, Settings::defaults(2), bounds)?;
//! let mut u = [0.0; 2];
//! filter.step(&plant, 0.0, &[0.0; 5], &[1.0, 0.0], &mut u); // one control step: u is filtered
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! [`Rk4`]: dynamics::Rk4
#![deny(missing_docs)]

pub mod backup;
pub mod barrier;
pub mod dynamics;
pub mod fallback;
pub mod filter;
pub mod lang;
pub mod messages;
pub mod monitor;
pub mod plan;
pub mod scenario;
pub mod sensitivity;
pub mod settings;
pub mod sim;
pub mod solver;
pub mod spec;
pub mod supervisor;
pub mod sweep;
