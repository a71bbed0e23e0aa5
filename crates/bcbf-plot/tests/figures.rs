//! The figures and the report on small hand-made runs: the regions drawn match the task, every
//! model dimension gets its panels, every file is written, the report is self-contained, and a
//! file that cannot be written is reported without stopping the others.

use bcbf::backup::BackupStatus;
use bcbf::fallback::FallbackCounts;
use bcbf::filter::QpStatus;
use bcbf::monitor::{evaluate, Verdict};
use bcbf::settings::InputBounds;
use bcbf::sim::{BackupRecord, Run, StepRecord};
use bcbf::spec::{Predicate, StateFormula, Task};
use bcbf_plot::{render_svg, write_all, Figure, Options, RunData};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::Duration;

/// A run of a double integrator whose position moves along a straight line from the origin to
/// `goal` in `steps` control steps of 0.1 s, with one backup per Eventually part per step (a
/// straight line to the goal) and the filter changing the input during the middle third.
fn straight_run(
    names: &[&str],
    position: &[usize],
    goal: &[f64],
    task: &Task,
    steps: usize,
) -> Run {
    let n = names.len();
    let dt = 0.1;
    let state = |k: usize| {
        let s = k as f64 / steps as f64;
        let mut x = vec![0.0; n];
        for (j, &i) in position.iter().enumerate() {
            x[i] = s * goal[j];
        }
        x
    };
    let m = position.len();
    let mut run = Run {
        state_names: names.iter().map(|s| s.to_string()).collect(),
        input_names: (0..m).map(|j| format!("a{j}")).collect(),
        steps: Vec::new(),
        final_state: state(steps),
        final_time: steps as f64 * dt,
        sample_times: (0..=steps).map(|k| k as f64 * dt).collect(),
        samples: (0..=steps).flat_map(state).collect(),
        backups: Vec::new(),
        fallbacks: FallbackCounts::default(),
        window_start_violations: Vec::new(),
    };
    for k in 0..steps {
        let t = k as f64 * dt;
        let x = state(k);
        let changed = (steps / 3..2 * steps / 3).contains(&k);
        let eventually: Vec<usize> = task.eventually_indices().collect();
        for &p in &eventually {
            run.backups.push(BackupRecord {
                step: k,
                part: Some(p),
                start_time: t,
                stage_dt: 0.1,
                states: x.iter().chain(state(steps).iter()).copied().collect(),
            });
        }
        run.steps.push(StepRecord {
            t,
            x: x.clone(),
            u: vec![if changed { -1.0 } else { 1.0 }; m],
            u_ref: vec![1.0; m],
            active: (0..task.parts().len()).collect(),
            h: task.parts().iter().map(|p| p.formula.value(&x)).collect(),
            terminal_h: eventually.iter().map(|&p| (p, 0.5)).collect(),
            backups: eventually
                .iter()
                .map(|&p| (p, BackupStatus::Solved { iterations: 1 }))
                .collect(),
            brake: false,
            qp: QpStatus::Solved,
            rows: 3,
            backup_time: Duration::from_micros(100),
            filter_time: Duration::from_micros(10),
            step_time: Duration::from_micros(120),
        });
    }
    run
}

struct Fixture {
    task: Task,
    run: Run,
    verdict: Verdict,
    bounds: InputBounds,
    position: Vec<usize>,
}

impl Fixture {
    fn data(&self) -> RunData<'_> {
        RunData {
            name: "fixture",
            task: &self.task,
            run: &self.run,
            verdict: &self.verdict,
            bounds: &self.bounds,
            position: &self.position,
        }
    }
}

fn planar() -> Fixture {
    let names = ["px", "py", "vx", "vy"];
    let p = ["px", "py"];
    let task = Task::builder(&names)
        .always(0.0, 2.0, Predicate::ball_outside(&p, &[2.0, 1.0], 0.5))
        .eventually(0.2, 2.0, Predicate::ball_inside(&p, &[4.0, 3.0], 1.0))
        .always(
            0.0,
            2.0,
            StateFormula::from(Predicate::half_plane(&p, &[0.0, 1.0], 4.5))
                .and(Predicate::box_inside(&p, &[-1.0, -1.0], &[6.0, 5.0])),
        )
        .eventually(
            1.0,
            1.5,
            Predicate::box_inside(&p, &[0.5, 1.5], &[1.5, 2.5]),
        )
        .build()
        .expect("valid task");
    let run = straight_run(&names, &[0, 1], &[4.0, 3.0], &task, 20);
    let verdict = evaluate(&task, &run.sample_times, &run.samples).expect("covered");
    Fixture {
        task,
        run,
        verdict,
        bounds: InputBounds::symmetric(2, 2.0),
        position: vec![0, 1],
    }
}

/// `(data-part, data-predicate, data-label, data-role)` of every element group with `class`.
fn groups(svg: &str, class: &str) -> Vec<(String, String, String, String)> {
    let attr = |g: &str, name: &str| {
        let key = format!("{name}=\"");
        g.find(&key)
            .map(|i| {
                let rest = &g[i + key.len()..];
                rest[..rest.find('"').unwrap_or(0)].to_string()
            })
            .unwrap_or_default()
    };
    svg.lines()
        .filter(|l| l.starts_with(&format!("<g class=\"{class} ")))
        .map(|g| {
            (
                attr(g, "data-part"),
                attr(g, "data-predicate"),
                attr(g, "data-label"),
                attr(g, "data-role"),
            )
        })
        .collect()
}

/// The trajectory SVG has exactly one region and one label per predicate of the task, with the
/// part's window as label and the role the part's operator gives.
#[test]
fn one_labelled_region_per_predicate() {
    let f = planar();
    let svg = render_svg(Figure::Trajectory, &f.data(), &Options::default()).expect("drawn");
    let regions: BTreeSet<_> = groups(&svg, "region").into_iter().collect();
    let expected: BTreeSet<_> = [
        ("1", "1", "G[0, 2]", "obstacle"),
        ("2", "1", "F[0.2, 2]", "target"),
        ("3", "1", "G[0, 2]", "obstacle"),
        ("3", "2", "G[0, 2]", "obstacle"),
        ("4", "1", "F[1, 1.5]", "target"),
    ]
    .into_iter()
    .map(|(a, b, c, d)| (a.into(), b.into(), c.into(), d.into()))
    .collect();
    assert_eq!(regions, expected);
    assert_eq!(groups(&svg, "region").len(), 5, "one group per predicate");
    let labels = groups(&svg, "region-label");
    assert_eq!(labels.len(), 5, "one label per predicate");
    for label in ["G[0, 2]", "F[0.2, 2]", "F[1, 1.5]"] {
        assert!(svg.contains(&format!(">{label}</text>")), "label {label}");
    }
    // The obstacle disc, the half-plane beyond y = 4.5 and the outside of the keep-in box are
    // filled; each region has a filled polygon.
    let polygons = svg.matches("<polygon").count();
    assert!(polygons >= 5, "{polygons} polygons");
    assert!(svg.contains("class=\"path\""));
    assert_eq!(
        svg.matches("class=\"reach\"").count(),
        f.verdict
            .parts
            .iter()
            .filter(|p| p.reach_time.is_some())
            .count()
    );
}

/// A 3-D position gets an x–y and an x–z panel side by side; a ball over all three components is
/// drawn (projected) in both, a half-plane on pz only in the x–z panel (as a band) and skipped in
/// the x–y panel with a note.
#[test]
fn three_dimensional_positions_get_two_projections() {
    let names = ["px", "py", "pz", "vx", "vy", "vz"];
    let p = ["px", "py", "pz"];
    let task = Task::builder(&names)
        .eventually(0.0, 1.0, Predicate::ball_inside(&p, &[2.0, 2.0, 1.0], 0.5))
        .always(0.0, 1.0, Predicate::half_plane(&["pz"], &[1.0], 1.2))
        .build()
        .expect("valid");
    let run = straight_run(&names, &[0, 1, 2], &[2.0, 2.0, 1.0], &task, 10);
    let verdict = evaluate(&task, &run.sample_times, &run.samples).expect("covered");
    let f = Fixture {
        task,
        run,
        verdict,
        bounds: InputBounds::symmetric(3, 2.0),
        position: vec![0, 1, 2],
    };
    let svg = render_svg(Figure::Trajectory, &f.data(), &Options::default()).expect("drawn");
    assert!(svg.contains(">px–py projection</text>"), "x–y panel title");
    assert!(svg.contains(">px–pz projection</text>"), "x–z panel title");
    let panel_of = |part: &str| -> Vec<String> {
        svg.lines()
            .filter(|l| {
                l.starts_with("<g class=\"region ") && l.contains(&format!("data-part=\"{part}\""))
            })
            .filter_map(|l| l.split("data-panel=\"").nth(1).map(|r| r[..1].to_string()))
            .collect()
    };
    assert_eq!(panel_of("1"), ["0", "1"], "the ball in both panels");
    assert_eq!(
        panel_of("2"),
        ["1"],
        "the pz constraint only in the x–z panel"
    );
    assert!(svg.contains("data-method=\"projection\""));
    assert!(svg.contains("not drawn: part 2 predicate 1"));
    // The backups figure has both panels too.
    let backups = render_svg(Figure::Backups, &f.data(), &Options::default()).expect("drawn");
    assert!(backups.contains(">px–pz projection</text>"));
}

/// A 1-D position is plotted against time, each region a band over its part's window.
#[test]
fn one_dimensional_positions_are_plotted_against_time() {
    let names = ["px", "vx"];
    let task = Task::builder(&names)
        .eventually(0.5, 1.0, Predicate::ball_inside(&["px"], &[3.0], 0.5))
        .build()
        .expect("valid");
    let run = straight_run(&names, &[0], &[3.0], &task, 10);
    let verdict = evaluate(&task, &run.sample_times, &run.samples).expect("covered");
    let f = Fixture {
        task,
        run,
        verdict,
        bounds: InputBounds::symmetric(1, 2.0),
        position: vec![0],
    };
    let svg = render_svg(Figure::Trajectory, &f.data(), &Options::default()).expect("drawn");
    assert_eq!(groups(&svg, "region").len(), 1);
    assert!(svg.contains(">t [s]</text>"), "time on the horizontal axis");
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bcbf-plot-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn summary() -> serde_json::Value {
    serde_json::json!({
        "scenario": "fixture", "model": "double_integrator_2d", "task": "…",
        "satisfied": true, "robustness": 0.25, "steps": 20, "dt": 0.1, "duration": 2.0,
        "monitor_samples": 21, "filter_modified_steps": 7,
        "parts": [{"part": 1, "kind": "always", "interval": [0.0, 2.0], "formula": "x",
                   "robustness": 0.5, "satisfied": true, "critical_time": 1.0, "min_h": 0.5}],
        "fallbacks": {"qp_infeasible": 0, "scp_not_converged": 2},
        "timing_us": {"step": {"median": 120.0, "p95": 130.0, "max": 140.0},
                      "backup": {"median": 100.0, "p95": 110.0, "max": 115.0},
                      "filter": {"median": 10.0, "p95": 11.0, "max": 12.0}},
    })
}

/// Every figure is written as SVG and PNG, and the report is one self-contained page with the
/// animation's controls, the summary's numbers and the four figures inlined.
#[test]
fn writes_every_file_and_a_self_contained_report() {
    let f = planar();
    let dir = temp_dir("all");
    let written = write_all(&dir, &f.data(), &summary(), &Options { backup_every: 3 });
    assert!(written.errors.is_empty(), "{:?}", written.errors);
    for figure in Figure::ALL {
        for ext in ["svg", "png"] {
            let path = dir.join(format!("{}.{ext}", figure.name()));
            assert!(written.files.contains(&path), "{}", path.display());
        }
        let png = std::fs::read(dir.join(format!("{}.png", figure.name()))).expect("png");
        assert_eq!(&png[1..4], b"PNG");
    }
    let html = std::fs::read_to_string(dir.join("report.html")).expect("report");
    for id in [
        "id=\"time-slider\"",
        "id=\"play\"",
        "id=\"robot\"",
        "id=\"run-data\"",
    ] {
        assert!(html.contains(id), "{id}");
    }
    assert!(html.contains("<input type=\"range\" id=\"time-slider\" min=\"0\" max=\"20\""));
    // Nothing is fetched: no external scripts, styles, images or fonts.
    for external in ["<link", "src=", "href=", "@import", "url(", "https://"] {
        assert!(!html.contains(external), "report references `{external}`");
    }
    assert!(
        html.match_indices("http://")
            .all(|(i, _)| html[i..].starts_with("http://www.w3.org/2000/svg")),
        "only the SVG namespace is named by address"
    );
    assert_eq!(
        html.matches("<svg ").count(),
        5,
        "four figures and the animation"
    );
    // The summary's numbers.
    assert!(html.contains("robustness 0.2500"));
    assert!(html.contains("<td>scp_not_converged</td><td>2</td>"));
    assert!(html.contains("<td>step</td><td>120</td><td>130</td><td>140</td>"));
    // Backups every 3rd step.
    let backups = std::fs::read_to_string(dir.join("backups.svg")).expect("svg");
    let steps: BTreeSet<&str> = backups
        .lines()
        .filter(|l| l.starts_with("<g class=\"backup\""))
        .filter_map(|l| l.split("data-step=\"").nth(1)?.split('"').next())
        .collect();
    assert_eq!(
        steps,
        ["0", "12", "15", "18", "3", "6", "9"].into_iter().collect()
    );
}

/// A file that cannot be written (here a directory stands where the PNG goes) is reported, and
/// every other file is still written.
#[test]
fn an_unwritable_file_is_reported_and_the_rest_written() {
    let f = planar();
    let dir = temp_dir("unwritable");
    std::fs::create_dir_all(dir.join("trajectory.png")).expect("blocking dir");
    let written = write_all(&dir, &f.data(), &summary(), &Options::default());
    assert_eq!(written.errors.len(), 1, "{:?}", written.errors);
    assert!(
        written.errors[0].to_string().contains("trajectory.png"),
        "{}",
        written.errors[0]
    );
    assert_eq!(written.files.len(), 8, "7 figure files and the report");
    assert!(dir.join("report.html").is_file());
}

/// A predicate with no known shape (an expression: an ellipse) is drawn by contouring its value:
/// one labelled region whose outline lies on the ellipse.
#[test]
fn expression_predicates_are_contoured() {
    let names = ["px", "py", "vx", "vy"];
    let vars = bcbf::lang::Variables::new(&names, &[]);
    let ellipse = bcbf::lang::parse_predicate("(px - 3)^2 / 4 + (py - 2)^2 <= 1", &vars)
        .expect("an expression predicate");
    let task = Task::builder(&names)
        .eventually(0.5, 2.0, ellipse)
        .build()
        .expect("valid");
    let run = straight_run(&names, &[0, 1], &[3.0, 2.0], &task, 20);
    let verdict = evaluate(&task, &run.sample_times, &run.samples).expect("covered");
    let f = Fixture {
        task,
        run,
        verdict,
        bounds: InputBounds::symmetric(2, 2.0),
        position: vec![0, 1],
    };
    let svg = render_svg(Figure::Trajectory, &f.data(), &Options::default()).expect("drawn");
    assert_eq!(groups(&svg, "region").len(), 1);
    assert!(
        svg.contains("data-method=\"contour\""),
        "drawn by contouring"
    );
    assert!(svg.contains(">F[0.5, 2]</text>"));
    let ws = bcbf_plot::figures::workspace::Workspace::new(&f.data());
    let region = &ws.panels[0].regions[0];
    assert_eq!(region.method, bcbf_plot::regions::Method::Contour);
    assert_eq!(region.outline.len(), 1, "one closed curve");
    for &(x, y) in &region.outline[0] {
        let e = (x - 3.0).powi(2) / 4.0 + (y - 2.0).powi(2);
        assert!((e - 1.0).abs() < 0.02, "({x}, {y}) off the ellipse: {e}");
    }
}
