//! Fallbacks and the events that trigger them, docs/method.md. Nothing here panics or errors: an
//! infeasible problem takes its documented fallback and is counted.
//!
//! | event | what happens |
//! |---|---|
//! | `qp_infeasible` | the filter QP is infeasible or its solver fails. The task-level construction (the default) then solves it again by priority, and counts which level held (the three rows below); the paper's construction (`controller.construction = "paper"`) applies the first input `π_0` of the most urgent backup (the active Eventually part with the earliest deadline, else the braking backup), clamped to `U` |
//! | `reach_relaxed` | after `qp_infeasible`: every Always row (21b) kept hard, the Eventually rows (21a) relaxed with the least violation (a quadratic penalty far above the reference's weight), the reference given up first |
//! | `safety_reduced` | after `qp_infeasible`, when even the Always rows of all backups together conflict: the Always rows of one backup kept hard (the running Eventually backups' by deadline, then the braking backup's), the Eventually rows relaxed as above |
//! | `brake_input` | after `qp_infeasible`, when no backup's Always rows can be kept: the braking policy's input, the last safety net |
//! | `backup_infeasible` | an MPC backup's convex subproblem is infeasible: keep its previous plan shifted by one step |
//! | `backup_recovery` | no plan of an MPC backup reaches its target and there is no previous plan to keep (typically from the backup's first step): a recovery plan that keeps the Always constraints and minimizes the terminal violation is used; its row (21a) has `h < 0` and drives the state back towards the set the backup certifies |
//! | `backup_start_infeasible` | not even a recovery plan exists: the part gets no rows this step; the braking backup protects the Always set if no other Eventually backup has a plan |
//! | `scp_not_converged` | the sequential convex scheme hit its iteration limit: its last iterate is used, which satisfies the true constraints (see `backup::conic`) |
//! | `uncontrollable_row` | a filter row has no input authority at this instant (e.g. (21b) at `k = 0` for a position constraint on a double integrator) and is violated: the row is dropped, since no input can satisfy it |

/// Counts of every fallback event over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FallbackCounts {
    /// Filter QP infeasible (or solver failure); `π_0` of a backup applied.
    pub qp_infeasible: usize,
    /// Backup infeasible; previous plan shifted.
    pub backup_infeasible: usize,
    /// Backup unable to reach its target with no previous plan: recovery plan used.
    pub backup_recovery: usize,
    /// Backup infeasible with no previous plan and no recovery plan.
    pub backup_start_infeasible: usize,
    /// SCP iteration limit reached.
    pub scp_not_converged: usize,
    /// Violated row without input authority dropped.
    pub uncontrollable_row: usize,
    /// After `qp_infeasible`: solved with the Always rows hard and the Eventually rows relaxed.
    pub reach_relaxed: usize,
    /// After `qp_infeasible`: solved with one backup's Always rows hard, the Eventually rows relaxed.
    pub safety_reduced: usize,
    /// After `qp_infeasible`: no backup's Always rows could be kept; the braking input applied.
    pub brake_input: usize,
    /// Remaining-task supervisor ([`crate::supervisor`]): the filter's input kept after a new
    /// certified plan was found for it.
    pub supervisor_replanned: usize,
    /// Supervisor: the filter's input moved part of the way towards the committed plan's input.
    pub supervisor_blended: usize,
    /// Supervisor: the committed plan's input applied in place of the filter's.
    pub supervisor_plan_input: usize,
    /// Supervisor: no certified plan of the remaining task; the filter's input applied
    /// unsupervised.
    pub supervisor_no_plan: usize,
}

impl FallbackCounts {
    /// `(name, count)` pairs in a fixed order.
    pub fn entries(&self) -> [(&'static str, usize); 13] {
        [
            ("qp_infeasible", self.qp_infeasible),
            ("backup_infeasible", self.backup_infeasible),
            ("backup_recovery", self.backup_recovery),
            ("backup_start_infeasible", self.backup_start_infeasible),
            ("scp_not_converged", self.scp_not_converged),
            ("uncontrollable_row", self.uncontrollable_row),
            ("reach_relaxed", self.reach_relaxed),
            ("safety_reduced", self.safety_reduced),
            ("brake_input", self.brake_input),
            ("supervisor_replanned", self.supervisor_replanned),
            ("supervisor_blended", self.supervisor_blended),
            ("supervisor_plan_input", self.supervisor_plan_input),
            ("supervisor_no_plan", self.supervisor_no_plan),
        ]
    }

    /// Total of all events.
    pub fn total(&self) -> usize {
        self.entries().iter().map(|e| e.1).sum()
    }

    /// Adds another set of counts.
    pub fn add(&mut self, other: &FallbackCounts) {
        self.qp_infeasible += other.qp_infeasible;
        self.backup_infeasible += other.backup_infeasible;
        self.backup_recovery += other.backup_recovery;
        self.backup_start_infeasible += other.backup_start_infeasible;
        self.scp_not_converged += other.scp_not_converged;
        self.uncontrollable_row += other.uncontrollable_row;
        self.reach_relaxed += other.reach_relaxed;
        self.safety_reduced += other.safety_reduced;
        self.brake_input += other.brake_input;
        self.supervisor_replanned += other.supervisor_replanned;
        self.supervisor_blended += other.supervisor_blended;
        self.supervisor_plan_input += other.supervisor_plan_input;
        self.supervisor_no_plan += other.supervisor_no_plan;
    }
}
