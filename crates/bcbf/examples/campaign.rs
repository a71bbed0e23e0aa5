//! A randomized campaign of timed reach-avoid tasks, variants of the paper's Section-V task, each
//! run through the filter and judged by the monitor.
//!
//! Run with `cargo run --release -p bcbf --example campaign -- --runs 300 --seed 1` (options:
//! `--runs N`, `--seed S`, `--set KEY=VALUE` (repeatable, applied to every scenario, e.g.
//! `--set controller.construction=paper`), `--dump DIR` (writes every failing scenario's TOML
//! there), `--verbose` (one line per run)).
//!
//! Each task: a 2-D double integrator starting near the origin (at rest or moving), `|a| ≤ L` with
//! `L` in 4…8, two or three targets (balls of radius 0.7…1.1) to be visited in order within windows
//! of 1.6…3 s, one to three ball obstacles, some active only part of the time, a control period of
//! 0.01 or 0.02 s, the lead and `T` drawn within `a − t₀ ≤ T ≤ b − t₀`. The reference is the paper's
//! sinusoid with a random constant offset, or (harsher, a third of the runs) one that pushes away
//! from the first target or steers into an obstacle.
//!
//! Every task is feasible in an obvious way: a nominal trajectory of straight rest-to-rest moves
//! between the target centres at 40 % of the input bound (after braking the initial velocity at
//! that rate) reaches every target inside its window with at least 0.3 s to spare, and keeps at
//! least 0.25 m from every obstacle at all times; no target touches an obstacle and the start is
//! outside every obstacle.
//!
//! The first failure of each run is classified by its mechanism, read off the run's records (the
//! backup statuses and QP statuses of each step), as the task-level guarantees issue tabulates
//! them.
//!
//! Measured (`--runs 300 --seed 1`, BENCHMARKS.md has every remedy's row): the paper's construction
//! (`--set controller.construction=paper`) satisfies 72 of 300 (24.0 %) and enters an obstacle in
//! 77 (25.7 %); the task-level construction without the supervisor
//! (`--set controller.supervisor=none`) satisfies 135 (45.0 %) and enters an obstacle in 38
//! (12.7 %); the default (with the remaining-task supervisor) satisfies all 300 and enters no
//! obstacle.

use bcbf::backup::BackupStatus;
use bcbf::filter::QpStatus;
use bcbf::monitor;
use bcbf::scenario::Scenario;
use bcbf::sim::Run;
use bcbf::spec::Temporal;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// SplitMix64: a small deterministic generator.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }
    fn chance(&mut self, p: f64) -> bool {
        self.uniform(0.0, 1.0) < p
    }
    fn pick(&mut self, n: usize) -> usize {
        ((self.uniform(0.0, 1.0) * n as f64) as usize).min(n - 1)
    }
}

/// Rounds to two decimals (scenario files stay readable; times land on the control grid).
fn r2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum ReferenceKind {
    Sinusoid,
    Away,
    IntoObstacle,
}

#[derive(Debug, Clone)]
struct Ball {
    c: [f64; 2],
    r: f64,
}

#[derive(Debug, Clone)]
struct Obstacle {
    ball: Ball,
    window: (f64, f64),
}

#[derive(Debug, Clone)]
struct Target {
    ball: Ball,
    window: (f64, f64),
}

#[derive(Debug, Clone)]
struct Variant {
    x0: [f64; 4],
    limit: f64,
    targets: Vec<Target>,
    obstacles: Vec<Obstacle>,
    reference: ReferenceKind,
    u_ref: [String; 2],
    dt: f64,
    lead: f64,
    horizon: f64,
    duration: f64,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Distance from `p` to the segment `[a, b]`.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let s = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + s * d[0], a[1] + s * d[1]])
}

/// One random variant (`None` when the draw could not place its obstacles; the caller draws again).
fn variant(rng: &mut Rng) -> Option<Variant> {
    let p0 = [r2(rng.uniform(-0.5, 0.5)), r2(rng.uniform(-0.5, 0.5))];
    let v0 = if rng.chance(0.5) {
        [0.0, 0.0]
    } else {
        let (a, s) = (
            rng.uniform(0.0, std::f64::consts::TAU),
            rng.uniform(0.3, 1.5),
        );
        [r2(s * a.cos()), r2(s * a.sin())]
    };
    let limit = r2(rng.uniform(4.0, 8.0));
    // The nominal trajectory's acceleration: rest-to-rest moves per axis at most this.
    let nominal = 0.4 * limit;
    let speed0 = (v0[0] * v0[0] + v0[1] * v0[1]).sqrt();
    let brake_time = speed0 / nominal;
    let stop = [
        p0[0] + v0[0] * brake_time / 2.0,
        p0[1] + v0[1] * brake_time / 2.0,
    ];
    let mut path = vec![p0, stop];
    let n_targets = 2 + rng.pick(2);
    let mut targets: Vec<Target> = Vec::new();
    let mut heading = rng.uniform(0.0, std::f64::consts::FRAC_PI_2);
    let mut time = brake_time;
    let mut at = stop;
    for i in 0..n_targets {
        if i > 0 {
            heading += rng.uniform(-1.75, 1.75);
        }
        let d = rng.uniform(2.5, 5.0);
        let r = r2(rng.uniform(0.7, 1.1));
        let c = [r2(at[0] + d * heading.cos()), r2(at[1] + d * heading.sin())];
        if targets
            .iter()
            .any(|t| dist(t.ball.c, c) < t.ball.r + r + 0.5)
        {
            return None;
        }
        // Rest-to-rest along the segment, each axis within `nominal` (the longer axis decides).
        let axis = (c[0] - at[0]).abs().max((c[1] - at[1]).abs());
        let earliest = time + 2.0 * (axis / nominal).sqrt();
        let length = rng.uniform(1.6, 3.0);
        let spare = rng.uniform(0.3, 1.5);
        let b = r2(earliest + spare);
        let a = r2((b - length).max(0.1));
        let b = r2(b.max(a + 1.6));
        targets.push(Target {
            ball: Ball { c, r },
            window: (a, b),
        });
        // The nominal waits inside the target until its window opens (plus a little).
        time = earliest.max(a + 0.05);
        at = c;
        path.push(c);
    }
    let duration = r2(targets.last().map_or(6.0, |t| t.window.1));
    let mut obstacles = Vec::new();
    let n_obstacles = 1 + rng.pick(3);
    for _ in 0..n_obstacles {
        let mut placed = None;
        for _ in 0..30 {
            let seg = 1 + rng.pick(path.len() - 1);
            let (a, b) = (path[seg - 1], path[seg]);
            let len = dist(a, b);
            if len < 1e-6 {
                continue;
            }
            let s = rng.uniform(0.25, 0.75);
            let r = r2(rng.uniform(0.5, 1.5));
            let clearance = rng.uniform(0.3, 0.8);
            let side = if rng.chance(0.5) { 1.0 } else { -1.0 };
            let normal = [-(b[1] - a[1]) / len * side, (b[0] - a[0]) / len * side];
            let c = [
                r2(a[0] + s * (b[0] - a[0]) + normal[0] * (r + clearance)),
                r2(a[1] + s * (b[1] - a[1]) + normal[1] * (r + clearance)),
            ];
            let keeps_path = path
                .windows(2)
                .all(|w| segment_distance(c, w[0], w[1]) >= r + 0.25);
            let clear_of_targets = targets
                .iter()
                .all(|t| dist(t.ball.c, c) >= r + t.ball.r + 0.1);
            let clear_of_others = obstacles
                .iter()
                .all(|o: &Obstacle| dist(o.ball.c, c) >= r + o.ball.r);
            if keeps_path && clear_of_targets && clear_of_others && dist(p0, c) >= r + 0.3 {
                placed = Some(Ball { c, r });
                break;
            }
        }
        let ball = placed?;
        let window = if rng.chance(0.5) {
            (0.0, duration)
        } else {
            let from = r2(rng.uniform(0.0, duration - 1.0));
            (from, r2(rng.uniform(from + 1.0, duration)))
        };
        obstacles.push(Obstacle { ball, window });
    }
    let reference = match rng.pick(6) {
        0..=3 => ReferenceKind::Sinusoid,
        4 => ReferenceKind::Away,
        _ => ReferenceKind::IntoObstacle,
    };
    let u_ref = match reference {
        ReferenceKind::Sinusoid => {
            let (ang, mag) = (
                rng.uniform(0.0, std::f64::consts::TAU),
                rng.uniform(0.0, 3.5),
            );
            [
                format!("{} + sin(pi * t)", r2(mag * ang.cos())),
                format!("{} + cos(pi * t)", r2(mag * ang.sin())),
            ]
        }
        ReferenceKind::Away => {
            let c = targets[0].ball.c;
            let d = dist(c, p0).max(1e-6);
            let mag = rng.uniform(2.0, 3.5);
            [
                format!("{} + sin(pi * t)", r2(-mag * (c[0] - p0[0]) / d)),
                format!("{} + cos(pi * t)", r2(-mag * (c[1] - p0[1]) / d)),
            ]
        }
        ReferenceKind::IntoObstacle => {
            let o = &obstacles[rng.pick(obstacles.len())].ball;
            let k = r2(rng.uniform(2.0, 4.0));
            [
                format!("{k} * ({} - px) - 2 * vx", o.c[0]),
                format!("{k} * ({} - py) - 2 * vy", o.c[1]),
            ]
        }
    };
    let dt = if rng.chance(0.5) { 0.01 } else { 0.02 };
    let lead = r2(rng.uniform(0.1, 0.5));
    // a − t₀ ≤ T ≤ b − t₀ for every target, with t₀ = max(a − lead, 0).
    let lo = targets
        .iter()
        .map(|t| t.window.0.min(lead))
        .fold(0.5_f64, f64::max);
    let hi = targets
        .iter()
        .map(|t| t.window.1 - (t.window.0 - lead).max(0.0))
        .fold(3.0_f64, f64::min);
    if hi < lo + 0.05 {
        return None;
    }
    let horizon = (rng.uniform(lo, hi) * 10.0).round() / 10.0;
    let horizon = if horizon < lo - 1e-9 || horizon > hi + 1e-9 {
        r2(lo)
    } else {
        horizon
    };
    Some(Variant {
        x0: [p0[0], p0[1], v0[0], v0[1]],
        limit,
        targets,
        obstacles,
        reference,
        u_ref,
        dt,
        lead,
        horizon,
        duration,
    })
}

/// The scenario file of a variant.
fn toml_text(v: &Variant, name: &str) -> String {
    let mut parts = Vec::new();
    for o in &v.obstacles {
        parts.push(format!(
            "G[{}, {}] norm(p - [{}, {}])^2 >= {}^2",
            o.window.0, o.window.1, o.ball.c[0], o.ball.c[1], o.ball.r
        ));
    }
    for t in &v.targets {
        parts.push(format!(
            "F[{}, {}] norm(p - [{}, {}])^2 <= {}^2",
            t.window.0, t.window.1, t.ball.c[0], t.ball.c[1], t.ball.r
        ));
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# A campaign variant of the paper's task (reference: {:?}).",
        v.reference
    );
    let _ = writeln!(s, "name = \"{name}\"");
    let _ = writeln!(s, "duration = {}", v.duration);
    let _ = writeln!(s, "task = \"\"\"\n{}\n\"\"\"", parts.join(" &\n"));
    let _ = writeln!(s, "\n[model]\nkind = \"double_integrator_2d\"");
    let _ = writeln!(s, "\n[initial]\nstate = {:?}", v.x0);
    let _ = writeln!(
        s,
        "\n[input]\nlower = [{}, {}]\nupper = [{}, {}]",
        -v.limit, -v.limit, v.limit, v.limit
    );
    let _ = writeln!(
        s,
        "\n[reference]\nkind = \"expression\"\nu = [\"{}\", \"{}\"]",
        v.u_ref[0], v.u_ref[1]
    );
    let _ = writeln!(
        s,
        "\n[controller]\ndt = {}\nhorizon = {}\nlead = {}",
        v.dt, v.horizon, v.lead
    );
    s
}

/// What a run came to.
#[derive(Debug, Default)]
struct Outcome {
    satisfied: bool,
    always_violated: bool,
    worst_h: f64,
    missed: usize,
    mechanism: Option<&'static str>,
}

/// The mechanism of a run's first failure, read off its records.
fn classify(scenario: &Scenario, run: &Run, verdict: &monitor::Verdict) -> Option<&'static str> {
    let parts = scenario.task.parts();
    let dt = scenario.settings.dt;
    // The first Always violation, if any: its time and part.
    let mut first_violation: Option<(f64, usize)> = None;
    for (s, t) in run.sample_times.iter().enumerate() {
        let x = &run.samples[s * 4..s * 4 + 4];
        for (j, part) in parts.iter().enumerate() {
            if part.op == Temporal::Always
                && *t >= part.a - 1e-9
                && *t <= part.b + 1e-9
                && part.formula.value(x) < 0.0
            {
                first_violation = Some((*t, j));
                break;
            }
        }
        if first_violation.is_some() {
            break;
        }
    }
    // The first missed Eventually part (earliest deadline).
    let missed = verdict
        .parts
        .iter()
        .filter(|p| p.op == Temporal::Eventually && !p.satisfied)
        .min_by(|a, b| a.interval.1.total_cmp(&b.interval.1));
    let miss_time = missed.map_or(f64::INFINITY, |p| p.interval.1);
    if let Some((t, j)) = first_violation {
        if t <= miss_time {
            if (t - parts[j].a).abs() <= dt + 1e-9 && parts[j].a > 0.0 {
                return Some("obstacle: inside when its window opened");
            }
            let recent = run
                .steps
                .iter()
                .filter(|s| s.t <= t && s.t >= t - 0.5)
                .any(|s| s.qp != QpStatus::Solved);
            return Some(if recent {
                "obstacle: after an infeasible filter QP"
            } else {
                "obstacle: with the QP solved"
            });
        }
    }
    let missed = missed?;
    let i = missed.part;
    let statuses: Vec<(f64, BackupStatus)> = run
        .steps
        .iter()
        .filter_map(|s| {
            s.backups
                .iter()
                .find(|(p, _)| *p == i)
                .map(|(_, st)| (s.t, *st))
        })
        .collect();
    let Some(&(start, first)) = statuses.first() else {
        return Some("missed: backup never ran");
    };
    let solved = |st: &BackupStatus| {
        matches!(
            st,
            BackupStatus::Solved { .. } | BackupStatus::NotConverged { .. }
        )
    };
    if !solved(&first) {
        // Was the previous target reached early (before this backup's start)?
        let early = verdict.parts.iter().any(|p| {
            p.op == Temporal::Eventually
                && p.interval.1 < missed.interval.1
                && p.reach_time.is_some_and(|r| r < start - dt)
        });
        return Some(if early {
            "missed: next backup starts infeasible after an early reach"
        } else {
            "missed: backup starts infeasible"
        });
    }
    let lost = statuses
        .windows(2)
        .find(|w| solved(&w[0].1) && !solved(&w[1].1))
        .map(|w| w[1].0);
    let Some(lost) = lost else {
        return Some("missed: plan kept, target missed (fallback input)");
    };
    let contraction = parts[i].b - scenario.settings.horizon;
    if (lost - contraction).abs() <= 1.5 * dt {
        return Some("missed: plan lost at the first contracted step");
    }
    let other_running = run.steps.iter().any(|s| {
        (s.t - lost).abs() < dt / 2.0 && s.backups.iter().any(|(p, st)| *p != i && st.has_plan())
    });
    let infeasible_qp = run
        .steps
        .iter()
        .filter(|s| s.t <= lost && s.t >= lost - 0.3)
        .any(|s| s.qp != QpStatus::Solved);
    Some(match (other_running, infeasible_qp) {
        (true, true) => "missed: plan lost while another backup runs (QP infeasible)",
        (true, false) => "missed: plan lost while another backup runs",
        (false, true) => "missed: plan lost after an infeasible QP",
        (false, false) => "missed: plan lost (other)",
    })
}

fn run_one(text: &str, name: &str, overrides: &[String]) -> Result<(Outcome, Run), String> {
    let scenario = Scenario::from_toml(text, name, overrides).map_err(|e| e.to_string())?;
    let mut filter = scenario.filter().map_err(|e| e.to_string())?;
    let run = scenario.simulate(&mut filter).map_err(|e| e.to_string())?;
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples)
        .map_err(|e| e.to_string())?;
    let mut outcome = Outcome {
        satisfied: verdict.satisfied,
        worst_h: f64::INFINITY,
        ..Outcome::default()
    };
    for part in &verdict.parts {
        match part.op {
            Temporal::Always if !part.satisfied => {
                outcome.always_violated = true;
                outcome.worst_h = outcome.worst_h.min(part.robustness);
            }
            Temporal::Eventually if !part.satisfied => outcome.missed += 1,
            _ => {}
        }
    }
    if !outcome.satisfied {
        outcome.mechanism = classify(&scenario, &run, &verdict);
    }
    Ok((outcome, run))
}

#[derive(Default)]
struct Tally {
    runs: usize,
    satisfied: usize,
    always_violated: usize,
    worst_h: f64,
    missed_runs: usize,
    missed_parts: usize,
}

impl Tally {
    fn add(&mut self, o: &Outcome) {
        self.runs += 1;
        self.satisfied += o.satisfied as usize;
        if o.always_violated {
            self.always_violated += 1;
            self.worst_h = self.worst_h.min(o.worst_h);
        }
        self.missed_runs += (o.missed > 0) as usize;
        self.missed_parts += o.missed;
    }
    fn line(&self) -> String {
        let pct = |k: usize| 100.0 * k as f64 / self.runs.max(1) as f64;
        format!(
            "{} runs: satisfied {} ({:.1} %), Always violated {} ({:.1} %, worst h {:.3}), Eventually missed in {} runs ({} parts)",
            self.runs,
            self.satisfied,
            pct(self.satisfied),
            self.always_violated,
            pct(self.always_violated),
            if self.always_violated > 0 { self.worst_h } else { 0.0 },
            self.missed_runs,
            self.missed_parts
        )
    }
}

fn main() {
    let mut runs = 300usize;
    let mut seed = 1u64;
    let mut overrides: Vec<String> = Vec::new();
    let mut dump: Option<String> = None;
    let mut verbose = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--runs" => runs = args.next().and_then(|v| v.parse().ok()).unwrap_or(runs),
            "--seed" => seed = args.next().and_then(|v| v.parse().ok()).unwrap_or(seed),
            "--set" => overrides.extend(args.next()),
            "--dump" => dump = args.next(),
            "--verbose" => verbose = true,
            other => {
                eprintln!("unknown argument `{other}`");
                std::process::exit(2);
            }
        }
    }
    if let Some(dir) = &dump {
        let _ = std::fs::create_dir_all(dir);
    }
    let mut rng = Rng(seed);
    let mut all = Tally::default();
    let mut by_reference: BTreeMap<ReferenceKind, Tally> = BTreeMap::new();
    let mut mechanisms: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut fallbacks: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut step_us: Vec<f64> = Vec::new();
    let mut errors = 0usize;
    let started = std::time::Instant::now();
    for k in 0..runs {
        let v = loop {
            if let Some(v) = variant(&mut rng) {
                break v;
            }
        };
        let name = format!("campaign-{seed}-{k}");
        let text = toml_text(&v, &name);
        match run_one(&text, &name, &overrides) {
            Ok((outcome, run)) => {
                all.add(&outcome);
                by_reference.entry(v.reference).or_default().add(&outcome);
                if let Some(m) = outcome.mechanism {
                    *mechanisms.entry(m).or_default() += 1;
                }
                for (name, count) in run.fallbacks.entries() {
                    *fallbacks.entry(name).or_default() += count;
                }
                step_us.extend(run.steps.iter().map(|s| s.step_time.as_secs_f64() * 1e6));
                if verbose {
                    println!(
                        "{name}: {} {}",
                        if outcome.satisfied {
                            "satisfied"
                        } else {
                            "FAILED"
                        },
                        outcome.mechanism.unwrap_or("")
                    );
                }
                if !outcome.satisfied {
                    if let Some(dir) = &dump {
                        let _ = std::fs::write(format!("{dir}/{name}.toml"), &text);
                    }
                }
            }
            Err(e) => {
                errors += 1;
                eprintln!("{name}: {e}");
            }
        }
    }
    step_us.sort_by(f64::total_cmp);
    println!("campaign seed {seed}, {} overrides {:?}", runs, overrides);
    println!("all: {}", all.line());
    for (kind, tally) in &by_reference {
        println!("  reference {kind:?}: {}", tally.line());
    }
    println!("errors: {errors}");
    println!("first failure by mechanism:");
    for (m, count) in &mechanisms {
        println!("  {count:4}  {m}");
    }
    let events: Vec<String> = fallbacks.iter().map(|(n, c)| format!("{n} {c}")).collect();
    println!("fallbacks: {}", events.join(", "));
    if !step_us.is_empty() {
        println!(
            "step: median {:.1} µs, p99 {:.1} µs, max {:.1} µs over {} steps; wall {:.1} s",
            step_us[step_us.len() / 2],
            step_us[step_us.len() * 99 / 100],
            step_us[step_us.len() - 1],
            step_us.len(),
            started.elapsed().as_secs_f64()
        );
    }
}
