//! The figures and the page of a sweep (`bcbf sweep`): the satisfaction rate with its 95 %
//! Wilson interval, a histogram of the runs' robustness, each varied value against robustness,
//! and `sweep.html`, one self-contained file with the summary, the figures and the worst runs
//! with the command that replays each.

use crate::figures::{DrawError, DrawResult, FONT, INK, OBSTACLE, PATH, TARGET};
use crate::svg::{escape, Tag, TaggedSvg};
use plotters::prelude::*;
use serde_json::Value;
use std::path::Path;

/// One run of the figure sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRun {
    /// Run number.
    pub run: usize,
    /// Whether the monitor says satisfied.
    pub satisfied: bool,
    /// Whether the monitor judged it (satisfied or violated).
    pub judged: bool,
    /// The task's robustness (NaN when not judged).
    pub robustness: f64,
    /// The drawn values, one per value column (NaN where not a number).
    pub values: Vec<f64>,
}

/// What the sweep page shows.
pub struct SweepPage<'a> {
    /// The sweep file.
    pub title: &'a str,
    /// The sweep's `summary.json`.
    pub summary: &'a Value,
    /// The drawn values' column names.
    pub columns: &'a [String],
    /// The runs the figures are drawn from.
    pub sample: &'a [SampleRun],
    /// Whether the sample holds every run.
    pub sampled_all: bool,
}

/// Pixel size of each sweep figure.
const SIZE: (u32, u32) = (720, 420);

fn font(size: f64) -> TextStyle<'static> {
    (FONT, size).into_font().color(&INK)
}

fn svg_of(
    draw: impl FnOnce(&DrawingArea<TaggedSvg, plotters::coord::Shift>) -> DrawResult<()>,
) -> Result<String, DrawError> {
    crate::register_font();
    let (backend, text) = TaggedSvg::new(SIZE, Tag::default());
    let root = backend.into_drawing_area();
    root.fill(&WHITE)?;
    draw(&root)?;
    drop(root);
    Ok(text.finish())
}

/// The satisfaction rate: a bar per outcome, and the rate with its Wilson interval.
pub fn rate_svg(summary: &Value) -> Result<String, DrawError> {
    let count = |k: &str| summary[k].as_u64().unwrap_or(0) as f64;
    let bars = [
        ("satisfied", count("satisfied"), TARGET),
        ("violated", count("violated"), OBSTACLE),
        ("invalid", count("invalid"), RGBColor(150, 150, 150)),
        ("error", count("error"), RGBColor(90, 90, 90)),
    ];
    let rate = summary["satisfaction_rate"]["value"].as_f64();
    let ci = &summary["satisfaction_rate"]["wilson95"];
    let title = match (rate, ci[0].as_f64(), ci[1].as_f64()) {
        (Some(r), Some(a), Some(b)) => format!(
            "Satisfied {:.1} % of judged runs (95 % Wilson interval {:.1}–{:.1} %)",
            100.0 * r,
            100.0 * a,
            100.0 * b
        ),
        _ => "No run was judged".to_string(),
    };
    svg_of(|root| {
        let top = bars.iter().map(|b| b.1).fold(1.0, f64::max) * 1.15;
        let mut chart = ChartBuilder::on(root)
            .caption(&title, font(17.0))
            .margin(16)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..4.0, 0.0..top)
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("runs")
            .label_style(font(13.0))
            .draw()
            .map_err(|e| DrawError(e.to_string()))?;
        for (i, (name, n, color)) in bars.iter().enumerate() {
            let x = i as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.15, 0.0), (x + 0.85, *n)],
                    color.filled(),
                )))
                .map_err(|e| DrawError(e.to_string()))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{name}: {n}"),
                    (x + 0.2, n + top * 0.03),
                    font(13.0),
                )))
                .map_err(|e| DrawError(e.to_string()))?;
        }
        Ok(())
    })
}

/// A histogram of the judged runs' robustness, with the zero line.
pub fn robustness_svg(sample: &[SampleRun]) -> Result<String, DrawError> {
    let values: Vec<f64> = sample
        .iter()
        .filter(|r| r.judged && r.robustness.is_finite())
        .map(|r| r.robustness)
        .collect();
    svg_of(|root| {
        let (lo, hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo.is_finite() {
            (lo.min(0.0), hi.max(0.0))
        } else {
            (-1.0, 1.0)
        };
        let span = (hi - lo).max(1e-9);
        let bins = 30usize;
        let width = span / bins as f64;
        let mut counts = vec![0usize; bins];
        for v in &values {
            // Float checked: a finite ratio clamped into 0..bins.
            let i = (((v - lo) / width).floor().max(0.0) as usize).min(bins - 1);
            counts[i] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Robustness of {} judged runs (≥ 0: satisfied)",
                    values.len()
                ),
                font(17.0),
            )
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(lo..lo + span, 0.0..top)
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("robustness (the least h margin over the task)")
            .y_desc("runs")
            .label_style(font(13.0))
            .draw()
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let x0 = lo + i as f64 * width;
                let color = if x0 + width <= 0.0 { OBSTACLE } else { PATH };
                Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], color.mix(0.8).filled())
            }))
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), (0.0, top)],
                INK.stroke_width(2),
            )))
            .map_err(|e| DrawError(e.to_string()))?;
        Ok(())
    })
}

/// One drawn value against the run's robustness; satisfied runs green, violated red.
pub fn scatter_svg(column: &str, index: usize, sample: &[SampleRun]) -> Result<String, DrawError> {
    let points: Vec<(f64, f64, bool)> = sample
        .iter()
        .filter(|r| r.judged && r.robustness.is_finite())
        .filter_map(|r| {
            let v = *r.values.get(index)?;
            v.is_finite().then_some((v, r.robustness, r.satisfied))
        })
        .collect();
    svg_of(|root| {
        let range = |f: &dyn Fn(&(f64, f64, bool)) -> f64| {
            let (a, b) = points
                .iter()
                .map(f)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            if a.is_finite() {
                let pad = ((b - a) * 0.05).max(1e-6);
                (a - pad, b + pad)
            } else {
                (-1.0, 1.0)
            }
        };
        let (x0, x1) = range(&|p| p.0);
        let (y0, y1) = range(&|p| p.1);
        let (y0, y1) = (y0.min(0.0), y1.max(0.0));
        let mut chart = ChartBuilder::on(root)
            .caption(format!("{column} against robustness"), font(17.0))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(column)
            .y_desc("robustness")
            .label_style(font(13.0))
            .draw()
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x0, 0.0), (x1, 0.0)],
                INK.stroke_width(1),
            )))
            .map_err(|e| DrawError(e.to_string()))?;
        chart
            .draw_series(points.iter().map(|&(x, y, ok)| {
                let color = if ok { TARGET } else { OBSTACLE };
                Circle::new((x, y), 3, color.mix(0.75).filled())
            }))
            .map_err(|e| DrawError(e.to_string()))?;
        Ok(())
    })
}

/// File names of the value columns' figures: `vary-0.svg`, `vary-1.svg`, ...
fn scatter_name(i: usize) -> String {
    format!("vary-{i}.svg")
}

/// Writes `rate.svg`, `robustness.svg`, `vary-N.svg` for each value column and `sweep.html` into
/// `dir`.
pub fn write(dir: &Path, page: &SweepPage<'_>) -> Result<(), DrawError> {
    let io = |p: &Path, e: std::io::Error| DrawError(format!("cannot write {}: {e}", p.display()));
    let mut figures = vec![
        (
            "rate.svg".to_string(),
            "Outcomes".to_string(),
            rate_svg(page.summary)?,
        ),
        (
            "robustness.svg".to_string(),
            "Robustness".to_string(),
            robustness_svg(page.sample)?,
        ),
    ];
    for (i, c) in page.columns.iter().enumerate() {
        figures.push((scatter_name(i), c.clone(), scatter_svg(c, i, page.sample)?));
    }
    for (name, _, svg) in &figures {
        let p = dir.join(name);
        std::fs::write(&p, svg).map_err(|e| io(&p, e))?;
    }
    let p = dir.join("sweep.html");
    std::fs::write(&p, html(page, &figures)).map_err(|e| io(&p, e))?;
    Ok(())
}

/// The page: summary tables, the figures inline, the worst runs with their replay commands.
pub fn html(page: &SweepPage<'_>, figures: &[(String, String, String)]) -> String {
    let s = page.summary;
    let cell = |v: &Value| match v {
        Value::Null => "–".to_string(),
        Value::String(t) => escape(t),
        Value::Number(n) => n.as_f64().map_or_else(
            || n.to_string(),
            |x| {
                if x.fract() == 0.0 && x.abs() < 1e15 {
                    format!("{x:.0}")
                } else {
                    format!("{x:.4}")
                }
            },
        ),
        other => escape(&other.to_string()),
    };
    let mut rows = String::new();
    for key in [
        "runs",
        "satisfied",
        "violated",
        "invalid",
        "error",
        "runs_with_fallbacks",
        "runs_planned",
        "seed",
    ] {
        rows += &format!(
            "<tr><th>{key}</th><td data-key=\"{key}\">{}</td></tr>\n",
            cell(&s[key])
        );
    }
    let rate = &s["satisfaction_rate"];
    rows += &format!(
        "<tr><th>satisfaction rate</th><td data-key=\"rate\">{} (95 % Wilson interval {} – {})</td></tr>\n",
        cell(&rate["value"]),
        cell(&rate["wilson95"][0]),
        cell(&rate["wilson95"][1])
    );
    let c = &s["certified"];
    if !c.is_null() {
        rows += &format!(
            "<tr><th>certified plans (bcbf plan)</th><td data-key=\"certified\">{} (not found {}, infeasible {})</td></tr>\n",
            cell(&c["plan"]["certified"]),
            cell(&c["plan"]["not_found"]),
            cell(&c["plan"]["infeasible"])
        );
        for (key, what) in [
            ("satisfied_among_certified", "satisfied among certified"),
            (
                "always_violated_among_safety_certified",
                "Always violated among safety-certified",
            ),
        ] {
            let v = &c[key];
            rows += &format!(
                "<tr><th>{what}</th><td data-key=\"{key}\">{} of {} (95 % Wilson interval {} – {})</td></tr>\n",
                cell(&v["count"]),
                cell(&v["runs"]),
                cell(&v["wilson95"][0]),
                cell(&v["wilson95"][1])
            );
        }
    }
    rows += &format!(
        "<tr><th>step time (µs)</th><td>median {}, p99 {}, max {}</td></tr>\n",
        cell(&s["step_us"]["median"]),
        cell(&s["step_us"]["p99"]),
        cell(&s["step_us"]["max"])
    );
    let mut parts = String::new();
    for (key, what) in [
        ("always_violated", "Always part violated"),
        ("eventually_missed", "Eventually part missed"),
    ] {
        for p in s[key].as_array().into_iter().flatten() {
            parts += &format!(
                "<tr><td>{}</td><td>{what}</td><td>[{}, {}]</td><td>{}</td><td>{}</td></tr>\n",
                cell(&p["part"]),
                cell(&p["interval"][0]),
                cell(&p["interval"][1]),
                cell(&p["runs"]),
                cell(&p["worst_h"])
            );
        }
    }
    let mut fallbacks = String::new();
    for (k, v) in s["fallbacks"].as_object().into_iter().flatten() {
        fallbacks += &format!("<tr><th>{}</th><td>{}</td></tr>\n", escape(k), cell(v));
    }
    let mut worst = String::new();
    for w in s["worst_runs"].as_array().into_iter().flatten() {
        worst += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td><code>{}</code></td></tr>\n",
            cell(&w["run"]),
            cell(&w["status"]),
            cell(&w["robustness"]),
            cell(&w["replay"])
        );
    }
    let sample_note = if page.sampled_all {
        String::new()
    } else {
        format!(
            "<p class=\"note\">The figures show the first {} runs by number (independent draws, so a random sample); the counts are over every run.</p>",
            page.sample.len()
        )
    };
    let mut figs = String::new();
    for (name, caption, svg) in figures {
        figs += &format!(
            "<figure data-figure=\"{}\">{svg}<figcaption>{}</figcaption></figure>\n",
            escape(name),
            escape(caption)
        );
    }
    format!(
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>bcbf sweep — {title}</title>
<style>
body {{ font-family: "DejaVu Sans", sans-serif; margin: 24px; color: #1e1e1e; max-width: 1500px; }}
table {{ border-collapse: collapse; margin: 8px 0 20px; }}
th, td {{ border: 1px solid #ccc; padding: 4px 10px; text-align: left; }}
figure {{ display: inline-block; margin: 8px; }}
figure svg {{ max-width: 100%; height: auto; }}
code {{ background: #f3f3f3; padding: 1px 4px; }}
.note {{ color: #555; }}
</style></head>
<body>
<h1>Sweep: {title}</h1>
<h2>Summary</h2>
<table id="summary">{rows}</table>
<h2>Parts</h2>
<table id="parts"><tr><th>part</th><th>kind</th><th>window</th><th>runs</th><th>worst h</th></tr>{parts}</table>
<h2>Fallbacks (events over all runs)</h2>
<table id="fallbacks">{fallbacks}</table>
<h2>Figures</h2>
{sample_note}
<div id="figures">{figs}</div>
<h2>Worst runs</h2>
<p>Each command writes the run's scenario (every drawn value written in) and runs it with the full outputs and figures.</p>
<table id="worst"><tr><th>run</th><th>status</th><th>robustness</th><th>replay</th></tr>{worst}</table>
</body></html>
"#,
        title = escape(page.title),
    )
}
