//! `report.html`: one self-contained page — no network access, no external scripts, styles or
//! fonts — with the run's summary tables (the numbers of `summary.json`), the four figures inlined
//! as SVG, and an animation.
//!
//! The animation draws over a copy of the trajectory figure: a play/pause button (`#play`) and a
//! time slider (`#time-slider`, one position per control step) move the robot (`#robot`) along
//! its path and show the backup trajectories recorded at that step and the parts active then. Its
//! data — the robot's and the backups' positions, already in the figure's pixel coordinates, and
//! the active parts — is embedded as JSON in `<script id="run-data">`; plain JavaScript draws it.

use crate::figures::workspace::{backup_points, Workspace};
use crate::figures::{hex, part_color, PixelMap, BRAKE};
use crate::regions::window_label;
use crate::svg::escape;
use crate::{Figure, RunData};
use serde_json::{json, Value};
use std::fmt::Write;

/// The page's script: the animation.
const SCRIPT: &str = include_str!("report.js");
/// The page's styles.
const STYLE: &str = include_str!("report.css");

/// The report page. `svgs` holds each figure's SVG (or why it failed); `map` is the pixel mapping
/// of the trajectory figure's first panel, without which there is no animation.
pub fn html(
    data: &RunData<'_>,
    workspace: &Workspace,
    summary: &Value,
    svgs: &[(Figure, Result<String, String>)],
    map: Option<PixelMap>,
) -> String {
    let mut page = String::with_capacity(1 << 20);
    let title = format!("bcbf report — {}", data.name);
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>\n{STYLE}</style>\n</head>\n<body>\n",
        escape(&title)
    );
    header(&mut page, data, summary);
    tables(&mut page, summary);
    let trajectory = svgs
        .iter()
        .find(|(f, _)| *f == Figure::Trajectory)
        .and_then(|(_, s)| s.as_ref().ok());
    match (trajectory, map) {
        (Some(svg), Some(map)) => animation(&mut page, data, workspace, svg, map),
        _ => page.push_str(
            "<section id=\"animation\"><h2>Animation</h2>\
             <p class=\"missing\">No animation: the trajectory figure could not be drawn.</p>\
             </section>\n",
        ),
    }
    figures(&mut page, svgs);
    let raw = serde_json::to_string_pretty(summary).unwrap_or_default();
    let _ = write!(
        page,
        "<section id=\"summary-json\"><details><summary>summary.json</summary><pre>{}</pre>\
         </details></section>\n</body>\n</html>\n",
        escape(&raw)
    );
    page
}

fn header(page: &mut String, data: &RunData<'_>, s: &Value) {
    let satisfied = s["satisfied"].as_bool().unwrap_or(false);
    let _ = write!(
        page,
        "<header>\n<h1>bcbf run: {}</h1>\n<p class=\"verdict {}\">{} (robustness {})</p>\n\
         <p class=\"task\">task: {}</p>\n<p class=\"meta\">model {} · {} steps of {} s · \
         duration {} s · monitor on {} samples · filter changed the input at {} steps</p>\n\
         </header>\n",
        escape(data.name),
        if satisfied { "ok" } else { "violated" },
        if satisfied { "satisfied" } else { "VIOLATED" },
        fixed(&s["robustness"], 4),
        escape(s["task"].as_str().unwrap_or("")),
        escape(s["model"].as_str().unwrap_or("")),
        s["steps"],
        s["dt"],
        s["duration"],
        s["monitor_samples"],
        s["filter_modified_steps"],
    );
}

/// A number with `digits` decimals, or `—` for null.
fn fixed(v: &Value, digits: usize) -> String {
    v.as_f64()
        .map_or_else(|| "—".to_string(), |x| format!("{x:.digits$}"))
}

fn tables(page: &mut String, s: &Value) {
    page.push_str(
        "<section id=\"summary\">\n<h2>Summary</h2>\n<table id=\"parts\">\n<thead><tr>\
         <th>part</th><th>kind</th><th>window</th><th>formula</th><th>holds</th>\
         <th>robustness</th><th>reached at / min h</th><th>critical time</th></tr></thead>\n<tbody>\n",
    );
    for p in s["parts"].as_array().into_iter().flatten() {
        let window = p["interval"]
            .as_array()
            .map(|w| {
                let v: Vec<String> = w.iter().map(|x| x.to_string()).collect();
                format!("[{}]", v.join(", "))
            })
            .unwrap_or_default();
        let detail = if p["kind"] == "eventually" {
            p["reach_time"]
                .as_f64()
                .map_or_else(|| "not reached".into(), |t| format!("t = {t:.3} s"))
        } else {
            format!("min h = {}", fixed(&p["min_h"], 4))
        };
        let ok = p["satisfied"].as_bool().unwrap_or(false);
        let _ = writeln!(
            page,
            "<tr data-part=\"{}\"><td>{}</td><td>{}</td><td>{}</td><td class=\"formula\">{}</td>\
             <td class=\"{}\">{}</td><td>{}</td><td>{}</td><td>{} s</td></tr>",
            p["part"],
            p["part"],
            escape(p["kind"].as_str().unwrap_or("")),
            window,
            escape(p["formula"].as_str().unwrap_or("")),
            if ok { "ok" } else { "violated" },
            if ok { "yes" } else { "NO" },
            fixed(&p["robustness"], 4),
            detail,
            fixed(&p["critical_time"], 3),
        );
    }
    page.push_str("</tbody>\n</table>\n<div class=\"side\">\n<table id=\"fallbacks\">\n<thead><tr><th>fallback</th><th>events</th></tr></thead>\n<tbody>\n");
    for (k, v) in s["fallbacks"].as_object().into_iter().flatten() {
        let _ = writeln!(page, "<tr><td>{}</td><td>{v}</td></tr>", escape(k));
    }
    page.push_str("</tbody>\n</table>\n<table id=\"timing\">\n<thead><tr><th>time per step (µs)</th><th>median</th><th>p95</th><th>max</th></tr></thead>\n<tbody>\n");
    for phase in ["step", "backup", "filter"] {
        let t = &s["timing_us"][phase];
        let _ = writeln!(
            page,
            "<tr><td>{phase}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            fixed(&t["median"], 0),
            fixed(&t["p95"], 0),
            fixed(&t["max"], 0)
        );
    }
    page.push_str("</tbody>\n</table>\n</div>\n</section>\n");
}

/// Rounds to a tenth of a pixel for compact JSON.
fn px(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

fn animation(
    page: &mut String,
    data: &RunData<'_>,
    workspace: &Workspace,
    svg: &str,
    map: PixelMap,
) {
    let Some(panel) = workspace.panels.first() else {
        return;
    };
    let (x, y) = (panel.x, panel.y);
    let run = data.run;
    let point = |t: f64, state: &[f64]| {
        let q = map.apply((
            crate::figures::workspace::axis_value(x, t, state),
            crate::figures::workspace::axis_value(y, t, state),
        ));
        [px(q.0), px(q.1)]
    };
    let times: Vec<f64> = run
        .steps
        .iter()
        .map(|s| s.t)
        .chain(std::iter::once(run.final_time))
        .collect();
    let mut robot: Vec<[f64; 2]> = run.steps.iter().map(|s| point(s.t, &s.x)).collect();
    robot.push(point(run.final_time, &run.final_state));
    let mut active: Vec<Vec<usize>> = run
        .steps
        .iter()
        .map(|s| s.active.iter().map(|p| p + 1).collect())
        .collect();
    active.push(vec![]);
    let mut backups: Vec<Vec<Value>> = vec![Vec::new(); times.len()];
    for b in &run.backups {
        let Some(slot) = backups.get_mut(b.step) else {
            continue;
        };
        let flat: Vec<f64> = backup_points(data, b, x, y)
            .into_iter()
            .flat_map(|p| {
                let q = map.apply(p);
                [px(q.0), px(q.1)]
            })
            .collect();
        let color = b.part.map_or(BRAKE, |p| part_color(data, p));
        slot.push(json!({
            "part": b.part.map_or(Value::Null, |p| json!(p + 1)),
            "color": hex(color),
            "points": flat,
        }));
    }
    let parts: Vec<Value> = data
        .task
        .parts()
        .iter()
        .enumerate()
        .map(|(i, p)| {
            json!({
                "part": i + 1,
                "label": window_label(p),
                "kind": p.op.name(),
                "color": hex(part_color(data, i)),
            })
        })
        .collect();
    let payload = json!({
        "times": times,
        "robot": robot,
        "active": active,
        "backups": backups,
        "parts": parts,
    });
    let last = times.len().saturating_sub(1);
    let _ = write!(
        page,
        "<section id=\"animation\">\n<h2>Animation</h2>\n<div class=\"controls\">\
         <button id=\"play\" type=\"button\">Play</button>\
         <input type=\"range\" id=\"time-slider\" min=\"0\" max=\"{last}\" step=\"1\" value=\"0\" \
         aria-label=\"time\">\
         <span id=\"time-label\">t = 0.000 s</span></div>\n<div id=\"active-parts\">active parts: "
    );
    for (i, p) in data.task.parts().iter().enumerate() {
        let _ = write!(
            page,
            "<span class=\"chip\" data-part=\"{}\" style=\"--c:{}\">part {} {}</span>",
            i + 1,
            hex(part_color(data, i)),
            i + 1,
            escape(&window_label(p))
        );
    }
    page.push_str(
        "<span id=\"no-active\">none</span></div>\n<p class=\"hint\">Backup trajectories of the \
         step shown are drawn in their part's colour (grey: the braking backup).</p>\n\
         <div class=\"figure\" id=\"animation-figure\">\n",
    );
    let overlay = format!(
        "<g id=\"anim-overlay\"><g id=\"anim-backups\"></g>\
         <circle id=\"robot\" cx=\"{}\" cy=\"{}\" r=\"9\" fill=\"#1f77b4\" stroke=\"#111\" \
         stroke-width=\"2.5\"/></g>\n</svg>",
        robot[0][0], robot[0][1]
    );
    page.push_str(&with_overlay(svg, &overlay));
    let json_text = payload.to_string().replace("</", "<\\/");
    let _ = write!(
        page,
        "</div>\n</section>\n<script type=\"application/json\" id=\"run-data\">{json_text}</script>\n\
         <script>\n{SCRIPT}</script>\n"
    );
}

/// The SVG with `overlay` in place of its closing tag.
fn with_overlay(svg: &str, overlay: &str) -> String {
    match svg.rfind("</svg>") {
        Some(i) => format!("{}{overlay}{}", &svg[..i], &svg[i + "</svg>".len()..]),
        None => svg.to_string(),
    }
}

fn figures(page: &mut String, svgs: &[(Figure, Result<String, String>)]) {
    page.push_str("<section id=\"figures\">\n<h2>Figures</h2>\n");
    for (figure, svg) in svgs {
        let caption = match figure {
            Figure::Trajectory => {
                "Trajectory: targets (Eventually parts, where they hold) in green, the forbidden \
                 sets of Always parts in red, each labelled with its window; the markers show \
                 the monitor's reach times."
            }
            Figure::Backups => "Backup trajectories every k-th control step, coloured by part.",
            Figure::Inputs => {
                "Inputs against the reference; shading where the filter changed the input; \
                 dashed red: input bounds."
            }
            Figure::Barriers => {
                "Each part's h along the trajectory and each backup's terminal h; windows shaded."
            }
        };
        let body = match svg {
            Ok(svg) => svg.clone(),
            Err(e) => format!("<p class=\"missing\">not drawn: {}</p>", escape(e)),
        };
        let _ = writeln!(
            page,
            "<figure class=\"figure\" id=\"figure-{}\">\n{body}<figcaption>{caption}</figcaption>\n</figure>",
            figure.name()
        );
    }
    page.push_str("</section>\n");
}
