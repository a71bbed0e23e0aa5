//! The barriers figure: each part's `h_ψ` along the trajectory, and each Eventually backup's
//! terminal `h_ψ(x_K)` over time, with every part's window shaded in its colour and the zero line.

use super::{legend_row, part_color, title, Area, DrawResult, Key, FONT, INK, LEGEND_ROW};
use crate::regions::window_label;
use crate::svg::Tag;
use crate::RunData;
use bcbf::spec::Temporal;
use plotters::prelude::*;

/// Pixel size of the figure.
pub const SIZE: (u32, u32) = (1000, 850);

/// One curve: a part's points over time.
struct Curve {
    part: usize,
    points: Vec<(f64, f64)>,
}

/// Draws the barriers figure.
pub fn draw<DB: DrawingBackend>(root: &Area<DB>, data: &RunData<'_>, tag: &Tag) -> DrawResult<()> {
    root.fill(&WHITE)?;
    let body = title(
        root,
        "Barrier values — h ≥ 0 means the part's formula holds",
    )?;
    let parts = data.task.parts();
    let (keys, body) = body.split_vertically(LEGEND_ROW);
    let mut entries: Vec<(Key, String)> = parts
        .iter()
        .enumerate()
        .map(|(j, p)| {
            (
                Key::Line(part_color(data, j), 2, false),
                format!("part {} {} {}", j + 1, window_label(p), kind_word(p)),
            )
        })
        .collect();
    entries.push((Key::Patch(INK, 0.25), "bars, shading: windows".to_string()));
    legend_row(&keys, &entries)?;
    let panels = body.split_evenly((2, 1));
    let along: Vec<Curve> = (0..parts.len())
        .map(|j| Curve {
            part: j,
            points: data
                .run
                .steps
                .iter()
                .filter_map(|s| s.h.get(j).map(|&h| (s.t, h)))
                .filter(|p| p.1.is_finite())
                .collect(),
        })
        .collect();
    let terminal: Vec<Curve> = data
        .task
        .eventually_indices()
        .map(|j| Curve {
            part: j,
            points: data
                .run
                .steps
                .iter()
                .filter_map(|s| {
                    let h = s.terminal_h.iter().find(|(p, _)| *p == j)?.1;
                    h.is_finite().then_some((s.t, h))
                })
                .collect(),
        })
        .collect();
    panel(
        &panels[0],
        data,
        tag,
        &along,
        "h of each part along the trajectory",
        "h_ψ(x(t))",
        "along",
    )?;
    panel(
        &panels[1],
        data,
        tag,
        &terminal,
        "terminal h of each Eventually backup (h_ψ(x_K) ≥ 0: the backup reaches its target)",
        "h_ψ(x_K)",
        "terminal",
    )?;
    root.present()?;
    Ok(())
}

fn panel<DB: DrawingBackend>(
    area: &Area<DB>,
    data: &RunData<'_>,
    tag: &Tag,
    curves: &[Curve],
    heading: &str,
    y_desc: &str,
    kind: &str,
) -> DrawResult<()> {
    let area = area.titled(heading, (FONT, 16).into_font().color(&INK))?;
    let t_end = data.run.final_time.max(1e-9);
    let (lo, hi) = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .chain([0.0])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let pad = ((hi - lo) * 0.06).max(0.05);
    // Room at the top for one window bar per curve.
    let (y0, y1) = (lo - pad, hi + pad * (1.0 + 0.75 * curves.len() as f64));
    let mut chart = ChartBuilder::on(&area)
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_desc)
        .label_style((FONT, 15).into_font().color(&INK))
        .axis_desc_style((FONT, 17).into_font().color(&INK))
        .bold_line_style(INK.mix(0.12))
        .light_line_style(INK.mix(0.04))
        .draw()?;
    // Eventually windows shaded in the part's colour; every part's window as a bar along the top.
    let bar = (y1 - y0) * 0.025;
    for (row, c) in curves.iter().enumerate() {
        let part = &data.task.parts()[c.part];
        let color = part_color(data, c.part);
        let (a, b) = (part.a.min(t_end), part.b.min(t_end));
        tag.set(Some(format!(
            "class=\"window\" data-part=\"{}\" data-kind=\"{kind}\"",
            c.part + 1
        )));
        if part.op == Temporal::Eventually {
            chart.draw_series(std::iter::once(Rectangle::new(
                [(a, y0), (b, y1)],
                color.mix(0.07).filled(),
            )))?;
        }
        let top = y1 - bar * (1.5 * row as f64 + 0.5);
        chart.draw_series(std::iter::once(Rectangle::new(
            [(a, top - bar), (b, top)],
            color.mix(0.8).filled(),
        )))?;
    }
    tag.set(None);
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, 0.0), (t_end, 0.0)],
        INK.stroke_width(2),
    )))?;
    for c in curves {
        let color = part_color(data, c.part);
        tag.set(Some(format!(
            "class=\"barrier\" data-part=\"{}\" data-kind=\"{kind}\"",
            c.part + 1
        )));
        // A backup runs only part of the time: draw each run of consecutive steps separately.
        for run in split_gaps(&c.points, data) {
            chart.draw_series(LineSeries::new(run, color.stroke_width(2)))?;
        }
    }
    tag.set(None);
    if kind == "along" {
        for pv in data.verdict.parts.iter() {
            let Some(t) = pv.reach_time else { continue };
            let color = part_color(data, pv.part);
            tag.set(Some(format!(
                "class=\"reach\" data-part=\"{}\"",
                pv.part + 1
            )));
            chart.draw_series(std::iter::once(
                EmptyElement::at((t, 0.0))
                    + Circle::new((0, 0), 6, WHITE.filled())
                    + Circle::new((0, 0), 6, INK.stroke_width(2))
                    + Circle::new((0, 0), 3, color.filled()),
            ))?;
        }
        tag.set(None);
    }
    Ok(())
}

fn kind_word(part: &bcbf::spec::Part) -> &'static str {
    match part.op {
        Temporal::Always => "(always)",
        Temporal::Eventually => "(eventually)",
    }
}

/// Splits a curve where consecutive points are more than one and a half control periods apart.
fn split_gaps(points: &[(f64, f64)], data: &RunData<'_>) -> Vec<Vec<(f64, f64)>> {
    let steps = &data.run.steps;
    let dt = match steps.as_slice() {
        [a, b, ..] => b.t - a.t,
        _ => f64::INFINITY,
    };
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    for &p in points {
        match out.last_mut() {
            Some(run) if run.last().is_some_and(|q| p.0 - q.0 <= 1.5 * dt) => run.push(p),
            _ => out.push(vec![p]),
        }
    }
    out
}
