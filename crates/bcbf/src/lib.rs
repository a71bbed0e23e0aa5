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
//! The modules follow the method: [`spec`] (predicates, formulas, tasks), [`dynamics`] (plants),
//! [`barrier`] (`h_G`), [`backup`] (MPC and braking backups), [`sensitivity`] (`S_k`), [`filter`]
//! (the QP and the per-step controller), [`solver`] (the filter QP's and the MPC's solvers), [`fallback`] (what happens when a problem is infeasible),
//! [`sim`] (the closed loop), [`monitor`] (independent verification), [`scenario`] (TOML files)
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
#![deny(missing_docs)]

pub mod backup;
pub mod barrier;
pub mod dynamics;
pub mod fallback;
pub mod filter;
pub mod lang;
pub mod monitor;
pub mod scenario;
pub mod sensitivity;
pub mod settings;
pub mod sim;
pub mod solver;
pub mod spec;
