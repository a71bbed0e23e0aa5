//! The per-step path allocates nothing after set-up: a counting global allocator (counting only on
//! the thread that asks) around `SafetyFilter::step` / `step_into` after warm-up.
//!
//! Proven here: the filter QP (rows, active-set solve), the braking-backup path, the
//! feedback-backup path (`controller.feedback_parts`) and the MPC-backup path with the structured
//! conic solver (the convex program's rows, the solver's workspace and the plans are reused), the
//! last two with the step report reused through `SafetyFilter::step_into`. Exempt: the steps that
//! set up a backup's convex program, and solves the structured solver hands to Clarabel.

use bcbf::dynamics::{DoubleIntegrator, Dynamics, Plant};
use bcbf::filter::{SafetyFilter, StepReport};
use bcbf::settings::{InputBounds, Settings};
use bcbf::sim::{Reference, Sinusoid};
use bcbf::spec::{Predicate, Task};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    /// Whether this thread counts, and its count (per thread: tests run in parallel).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(Cell::get) - before)
}

/// Runs the closed loop of `task` (paper reference, paper bounds) for `steps` control steps and
/// returns the allocations of the steps after the first `warm_up`.
fn closed_loop_allocations(task: Task, warm_up: usize, steps: usize) -> (usize, usize) {
    let plant = DoubleIntegrator::planar();
    let settings = filter_only();
    let dt = settings.dt;
    let mut filter =
        SafetyFilter::new(&plant, task, settings, InputBounds::symmetric(2, 5.0)).unwrap();
    let reference = Sinusoid::paper();
    let (mut x, mut next) = (vec![0.0; 4], vec![0.0; 4]);
    let (mut u, mut u_ref) = (vec![0.0; 2], vec![0.0; 2]);
    let (mut total, mut mpc_steps) = (0, 0);
    for step in 0..steps {
        let t = step as f64 * dt;
        reference.eval(t, &x, &mut u_ref);
        let (report, n) = count(|| filter.step(&plant, t, &x, &u_ref, &mut u));
        if step >= warm_up {
            total += n;
            mpc_steps += usize::from(!report.backups.is_empty());
        }
        plant.step(&x, &u, dt, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
    (total, mpc_steps)
}

fn obstacle() -> Predicate {
    Predicate::ball_outside(&["px", "py"], &[5.0, 2.0], 1.5)
}

/// With the obstacle only, every step runs the braking backup and the filter QP: after ten
/// warm-up steps, 190 steps allocate nothing.
#[test]
fn braking_and_filter_path_allocates_nothing() {
    let plant = DoubleIntegrator::planar();
    let task = Task::builder(plant.state_names())
        .always(0.0, 6.0, obstacle())
        .build()
        .unwrap();
    let (allocations, mpc_steps) = closed_loop_allocations(task, 10, 200);
    assert_eq!(mpc_steps, 0);
    assert_eq!(allocations, 0, "the braking + filter path allocated");
}

/// The paper's task: the obstacle on `[0, 6]`, target 1 on `[0.2, 3]`, target 2 on `[3.2, 6]`.
fn paper_task() -> Task {
    let p = ["px", "py"];
    Task::builder(DoubleIntegrator::planar().state_names())
        .always(0.0, 6.0, obstacle())
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
        .build()
        .unwrap()
}

/// Runs the paper task's 600 control steps (paper reference and bounds) through `step_into` with
/// one reused report, calling `each(step, allocations, report, filter)` after every step.
fn step_into_loop(
    settings: Settings,
    mut each: impl FnMut(usize, usize, &StepReport, &SafetyFilter),
) {
    let plant = DoubleIntegrator::planar();
    let dt = settings.dt;
    let mut filter = SafetyFilter::new(
        &plant,
        paper_task(),
        settings,
        InputBounds::symmetric(2, 5.0),
    )
    .unwrap();
    let reference = Sinusoid::paper();
    let (mut x, mut next) = (vec![0.0; 4], vec![0.0; 4]);
    let (mut u, mut u_ref) = (vec![0.0; 2], vec![0.0; 2]);
    let mut report = StepReport::new();
    for step in 0..600 {
        let t = step as f64 * dt;
        reference.eval(t, &x, &mut u_ref);
        let ((), n) = count(|| filter.step_into(&plant, t, &x, &u_ref, &mut u, &mut report));
        each(step, n, &report, &filter);
        plant.step(&x, &u, dt, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
}

/// The paper task with feedback backups for both Eventually parts, through `step_into` with one
/// reused report: after ten warm-up steps, the 590 steps of both windows and the hand-off (feedback
/// rollouts, braking backup, filter QP) allocate nothing.
#[test]
fn feedback_backup_path_allocates_nothing() {
    let settings = Settings {
        feedback_parts: vec![2, 3],
        ..filter_only()
    };
    let (mut total, mut backup_steps) = (0, 0);
    step_into_loop(settings, |step, n, report, _| {
        if step >= 10 {
            total += n;
            backup_steps += usize::from(!report.backups.is_empty());
        }
    });
    assert!(
        backup_steps > 400,
        "only {backup_steps} steps ran a feedback backup"
    );
    assert_eq!(total, 0, "the feedback backup path allocated");
}

/// The paper task with MPC backups for both Eventually parts, through `step_into` with one reused
/// report: every step allocates nothing, except the steps that set up a backup's convex program
/// (the first step of each backup) and the rare solves the structured solver hands to Clarabel
/// (which allocates). Measured: 2 such steps of 600, steps 0 and 300, where the backups start (a
/// hand-over made a third before the solver's warm start).
#[test]
fn mpc_backup_path_allocates_nothing_after_set_up() {
    let (mut parts, mut exempt, mut mpc_steps) = (Vec::new(), Vec::new(), 0);
    let mut allocating = Vec::new();
    // Hand-overs happen only inside `step_into`, so the count after the previous step is the one
    // before this step.
    let mut handovers = 0;
    step_into_loop(filter_only(), |step, n, report, filter| {
        let now: Vec<usize> = report.backups.iter().map(|b| b.0).collect();
        let set_up = now.iter().any(|part| !parts.contains(part));
        let handed_over = handovers_of(filter) > handovers;
        handovers = handovers_of(filter);
        if set_up || handed_over {
            exempt.push(step);
        } else if n > 0 {
            allocating.push((step, n));
        }
        mpc_steps += usize::from(!now.is_empty());
        parts = now;
    });
    assert!(mpc_steps > 550, "only {mpc_steps} steps ran an MPC backup");
    println!("exempt steps: {exempt:?}");
    assert!(exempt.len() <= 6, "set-up or hand-over steps: {exempt:?}");
    assert!(
        allocating.is_empty(),
        "steps that allocated (step, count): {allocating:?}"
    );
}

/// With the remaining-task supervisor (the default): its checks (the quick check, the whole
/// rollouts, the blends) allocate nothing; only the steps in which it runs the planner do, besides
/// the filter's own set-up and hand-over steps.
#[test]
fn supervisor_checks_allocate_nothing_between_searches() {
    let (mut parts, mut handovers, mut searches) = (Vec::new(), 0, 0);
    let (mut quiet, mut allocating) = (0, Vec::new());
    step_into_loop(Settings::defaults(2), |step, n, report, filter| {
        let now: Vec<usize> = report.backups.iter().map(|b| b.0).collect();
        let set_up = now.iter().any(|part| !parts.contains(part));
        let handed_over = handovers_of(filter) > handovers;
        handovers = handovers_of(filter);
        let stats = filter.supervisor().expect("the default has one").stats();
        let searched = stats.searches > searches;
        searches = stats.searches;
        if !(set_up || handed_over || searched) {
            quiet += 1;
            if n > 0 {
                allocating.push((step, n));
            }
        }
        parts = now;
    });
    assert!(quiet > 400, "only {quiet} steps without a search");
    assert!(
        allocating.is_empty(),
        "steps that allocated (step, count): {allocating:?}"
    );
}

/// The solves the structured solver has handed to Clarabel so far, over the filter's MPC backups.
fn handovers_of(filter: &SafetyFilter) -> usize {
    (filter.backups().iter())
        .filter_map(|b| b.as_mpc())
        .map(|mpc| mpc.program().counters().handed_over)
        .sum()
}

/// The defaults without the remaining-task supervisor: these tests check the filter's own rows
/// and steps (tests/supervisor.rs checks the supervisor).
fn filter_only() -> Settings {
    Settings {
        supervisor: bcbf::settings::SupervisorMode::None,
        ..Settings::defaults(2)
    }
}
