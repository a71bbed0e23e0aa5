//! `bcbf plan`: search an open-loop input trajectory for the whole task and certify it with the
//! monitor (`bcbf::plan`, docs/plan.md), writing `plan.json`, `plan.csv` and the trajectory figure
//! (`plan.svg`, `plan.png`).

use anyhow::{Context, Result};
use bcbf::plan::{PlanOptions, PlanOutcome, PlanStatus};
use bcbf::scenario::Scenario;
use bcbf::sim::Reference;
use serde_json::{json, Value};
use std::path::Path;

/// What `bcbf plan` was asked.
pub struct PlanArgs<'a> {
    /// Output directory.
    pub out: &'a Path,
    /// Print `plan.json` instead of the human summary.
    pub json: bool,
    /// Plan for the Always parts only.
    pub safety_only: bool,
    /// Skip the figure.
    pub no_plots: bool,
}

/// Plans the scenario and writes the files; `Ok(status)` when the planner ran.
pub fn plan(scenario: &Scenario, args: &PlanArgs<'_>) -> Result<PlanStatus> {
    let options = PlanOptions::default().with_safety_only(args.safety_only);
    let outcome = bcbf::plan::plan(scenario, &options).context("planning")?;
    std::fs::create_dir_all(args.out)
        .with_context(|| format!("cannot create output directory {}", args.out.display()))?;
    let certified = outcome.status == PlanStatus::Certified;
    for stale in ["plan.csv", "plan.svg", "plan.png"] {
        let path = args.out.join(stale);
        if !certified && path.exists() {
            std::fs::remove_file(&path)
                .with_context(|| format!("cannot remove the stale {}", path.display()))?;
        }
    }
    if let (true, Some(plan)) = (certified, &outcome.plan) {
        write_csv(&args.out.join("plan.csv"), scenario, plan)?;
    }
    let summary = plan_json(scenario, &outcome, args.safety_only);
    let text = serde_json::to_string_pretty(&summary).context("serializing the plan")?;
    let path = args.out.join("plan.json");
    std::fs::write(&path, text.clone() + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    if args.json {
        println!("{text}");
    } else {
        print!("{}", human(scenario, &outcome, args));
    }
    if let (true, false, Some(plan), Some(verdict)) =
        (certified, args.no_plots, &outcome.plan, &outcome.verdict)
    {
        let run = as_run(scenario, &outcome.task, plan);
        let data = bcbf_plot::RunData {
            name: &scenario.name,
            task: &outcome.task,
            run: &run,
            verdict,
            bounds: &scenario.bounds,
            position: scenario.plant.position(),
        };
        let written = bcbf_plot::write_figure(
            args.out,
            "plan",
            bcbf_plot::Figure::Trajectory,
            &data,
            &Default::default(),
        );
        for e in &written.errors {
            eprintln!("bcbf: warning: {e}");
        }
    }
    Ok(outcome.status)
}

/// `plan.csv`: the columns of `trajectory.csv` (`t`, the states, the inputs, the reference
/// inputs), one row per monitor sample of the certified rollout, the input held from that sample
/// on (the last row's input columns empty).
fn write_csv(path: &Path, scenario: &Scenario, plan: &bcbf::plan::Plan) -> Result<()> {
    let plant = scenario.plant.as_ref();
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut header = vec!["t".to_string()];
    header.extend(plant.state_names().iter().cloned());
    header.extend(plant.input_names().iter().cloned());
    header.extend(plant.input_names().iter().map(|n| format!("{n}_ref")));
    w.write_record(&header)?;
    let mut u_ref = vec![0.0; m];
    let last = plan.sample_times.len().saturating_sub(1);
    for (k, (&t, x)) in plan
        .sample_times
        .iter()
        .zip(plan.samples.chunks(n))
        .enumerate()
    {
        let mut row: Vec<String> = std::iter::once(t)
            .chain(x.iter().copied())
            .map(|v| v.to_string())
            .collect();
        match (k < last).then(|| plan.input_at(t)).flatten() {
            Some(u) => {
                scenario.reference.eval(t, x, &mut u_ref);
                row.extend(u.iter().chain(&u_ref).map(|v| v.to_string()));
            }
            None => row.extend(std::iter::repeat_n(String::new(), 2 * m)),
        }
        w.write_record(&row)?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// The content of `plan.json`.
pub fn plan_json(scenario: &Scenario, outcome: &PlanOutcome, safety_only: bool) -> Value {
    let index = |k: usize| outcome.task_parts.get(k).map_or(k, |&i| i) + 1;
    let parts = outcome.verdict.as_ref().map_or(Value::Null, |v| {
        let mut parts = crate::summary::verdict_json(&outcome.task, v, 0)["parts"].clone();
        if let Some(list) = parts.as_array_mut() {
            for (k, p) in list.iter_mut().enumerate() {
                p["part"] = json!(index(k));
            }
        }
        parts
    });
    let certified = outcome.status == PlanStatus::Certified;
    let stats = &outcome.stats;
    json!({
        "scenario": scenario.name,
        "status": outcome.status.name(),
        "message": outcome.message(),
        "safety_only": safety_only,
        "task": outcome.task.to_string(),
        "satisfied": certified,
        "robustness": outcome.robustness().map_or(Value::Null, num),
        "parts": if certified { parts } else { Value::Null },
        "reach_times": outcome.reach_times.iter().map(|(k, t)| json!({"part": k + 1, "t": t})).collect::<Vec<_>>(),
        "infeasibility": outcome.infeasibility.as_ref().map_or(Value::Null, |p| json!({
            "part": p.part + 1,
            "kind": p.kind,
            "bound": p.message,
        })),
        "planner": {
            "solves": stats.solves,
            "initializations": stats.initializations,
            "certificates_tried": stats.certificates_tried,
            "margin": stats.margin,
            "blocks": stats.blocks,
            "steps_per_block": stats.steps_per_block,
            "block_dt": stats.steps_per_block as f64 * scenario.settings.dt,
            "time_ms": stats.elapsed.as_secs_f64() * 1e3,
        },
        "sampling": {
            "dt": scenario.settings.dt,
            "substeps": scenario.settings.substeps,
            "samples": outcome.plan.as_ref().filter(|_| certified).map_or(0, |p| p.sample_times.len()),
        },
    })
}

/// The human summary.
fn human(scenario: &Scenario, outcome: &PlanOutcome, args: &PlanArgs<'_>) -> String {
    let mut s = String::new();
    let what = if args.safety_only {
        "the Always parts"
    } else {
        "the task"
    };
    s += &format!(
        "{}: plan for {what}: {} ({} solves, {} initializations, {:.0} ms)\n",
        scenario.name,
        outcome.status.name(),
        outcome.stats.solves,
        outcome.stats.initializations,
        outcome.stats.elapsed.as_secs_f64() * 1e3
    );
    s += &outcome.message();
    s += "\n";
    if let (PlanStatus::Certified, Some(v)) = (outcome.status, &outcome.verdict) {
        for p in &v.parts {
            let k = outcome.task_parts.get(p.part).map_or(p.part, |&i| i) + 1;
            let part = &outcome.task.parts()[p.part];
            let reach = p
                .reach_time
                .map_or_else(String::new, |t| format!(", reached at {t:.3} s"));
            s += &format!("  part {k} {part}: robustness {:.4}{reach}\n", p.robustness);
        }
        s += &format!(
            "wrote {}/{{plan.json, plan.csv{}}}\n",
            args.out.display(),
            if args.no_plots {
                ""
            } else {
                ", plan.svg, plan.png"
            }
        );
    } else {
        s += &format!("wrote {}/plan.json\n", args.out.display());
    }
    s
}

/// The plan as a [`bcbf::sim::Run`] for the figure code: one step per control instant.
fn as_run(scenario: &Scenario, task: &bcbf::spec::Task, plan: &bcbf::plan::Plan) -> bcbf::sim::Run {
    let plant = scenario.plant.as_ref();
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let substeps = scenario.settings.substeps.max(1);
    let mut u_ref = vec![0.0; m];
    let steps = plan
        .step_times
        .iter()
        .enumerate()
        .map(|(s, &t)| {
            let x = plan.samples[s * substeps * n..(s * substeps + 1) * n].to_vec();
            scenario.reference.eval(t, &x, &mut u_ref);
            bcbf::sim::StepRecord {
                t,
                h: task.parts().iter().map(|p| p.formula.value(&x)).collect(),
                x,
                u: plan.inputs[s * m..(s + 1) * m].to_vec(),
                u_ref: u_ref.clone(),
                active: Vec::new(),
                terminal_h: Vec::new(),
                backups: Vec::new(),
                brake: false,
                qp: bcbf::filter::QpStatus::Solved,
                rows: 0,
                backup_time: Default::default(),
                filter_time: Default::default(),
                step_time: Default::default(),
            }
        })
        .collect();
    let last = plan.sample_times.len().saturating_sub(1);
    bcbf::sim::Run {
        state_names: plant.state_names().to_vec(),
        input_names: plant.input_names().to_vec(),
        steps,
        final_state: plan.samples[last * n..(last + 1) * n].to_vec(),
        final_time: plan.sample_times.last().copied().unwrap_or(0.0),
        sample_times: plan.sample_times.clone(),
        samples: plan.samples.clone(),
        backups: Vec::new(),
        fallbacks: Default::default(),
        window_start_violations: Vec::new(),
    }
}
