//! The inputs figure (the paper's Fig. 3): each input component against its reference over time,
//! with the input bounds, and shading over the control steps where the filter changed the input
//! (`|u − u_ref| > 1e-6` in any component).

use super::{
    left, legend_row, title, Area, DrawResult, Key, FONT, INK, LEGEND_ROW, OBSTACLE, PATH,
};
use crate::svg::Tag;
use crate::RunData;
use plotters::prelude::*;

/// Where the filter changed the input: `|uᵢ − u_refᵢ|` above this in some component.
pub const MODIFIED: f64 = 1e-6;

/// The reference's colour.
const REFERENCE: RGBColor = RGBColor(255, 127, 14);
/// The shading of modified steps.
const SHADE: RGBColor = RGBColor(250, 200, 60);

/// Pixel size of the figure for `m` inputs.
pub fn size(m: usize) -> (u32, u32) {
    (1000, 120 + 300 * m.max(1) as u32)
}

/// The time intervals `[t_k, t_{k+1}]` of consecutive control steps where the filter changed the
/// input, merged.
pub fn modified_intervals(data: &RunData<'_>) -> Vec<(f64, f64)> {
    let steps = &data.run.steps;
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        let changed =
            s.u.iter()
                .zip(&s.u_ref)
                .any(|(u, r)| (u - r).abs() > MODIFIED);
        if !changed {
            continue;
        }
        let end = steps.get(k + 1).map_or(data.run.final_time, |n| n.t);
        match out.last_mut() {
            Some(last) if (last.1 - s.t).abs() < 1e-12 => last.1 = end,
            _ => out.push((s.t, end)),
        }
    }
    out
}

/// Draws the inputs figure.
pub fn draw<DB: DrawingBackend>(root: &Area<DB>, data: &RunData<'_>, tag: &Tag) -> DrawResult<()> {
    root.fill(&WHITE)?;
    let m = data.run.input_names.len();
    let shaded = modified_intervals(data);
    let changed_steps = data
        .run
        .steps
        .iter()
        .filter(|s| {
            s.u.iter()
                .zip(&s.u_ref)
                .any(|(u, r)| (u - r).abs() > MODIFIED)
        })
        .count();
    let body = title(
        root,
        &format!(
            "Inputs against the reference — filter active at {changed_steps} of {} steps",
            data.run.steps.len()
        ),
    )?;
    let (keys, body) = body.split_vertically(LEGEND_ROW);
    legend_row(
        &keys,
        &[
            (
                Key::Line(PATH, 2, false),
                "u (filtered, applied)".to_string(),
            ),
            (
                Key::Line(REFERENCE, 2, true),
                "u_ref (reference)".to_string(),
            ),
            (Key::Line(OBSTACLE, 2, true), "input bounds".to_string()),
            (Key::Patch(SHADE, 0.45), "filter changed u".to_string()),
        ],
    )?;
    let t_end = data.run.final_time.max(1e-9);
    for (i, area) in body.split_evenly((m.max(1), 1)).iter().enumerate().take(m) {
        let name = &data.run.input_names[i];
        let (lo, hi) = (data.bounds.lower[i], data.bounds.upper[i]);
        let values = data
            .run
            .steps
            .iter()
            .flat_map(|s| [s.u[i], s.u_ref[i]])
            .chain([lo, hi])
            .filter(|v| v.is_finite());
        let (ymin, ymax) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let pad = ((ymax - ymin) * 0.08).max(0.1);
        let mut chart = ChartBuilder::on(area)
            .margin(14)
            .x_label_area_size(45)
            .y_label_area_size(62)
            .build_cartesian_2d(0.0..t_end, (ymin - pad)..(ymax + pad))?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(name.as_str())
            .label_style((FONT, 15).into_font().color(&INK))
            .axis_desc_style((FONT, 17).into_font().color(&INK))
            .bold_line_style(INK.mix(0.12))
            .light_line_style(INK.mix(0.04))
            .draw()?;
        tag.set(Some(format!("class=\"modified\" data-input=\"{}\"", i + 1)));
        chart.draw_series(shaded.iter().map(|&(a, b)| {
            Rectangle::new([(a, ymin - pad), (b, ymax + pad)], SHADE.mix(0.3).filled())
        }))?;
        tag.set(Some(format!("class=\"bounds\" data-input=\"{}\"", i + 1)));
        for bound in [lo, hi] {
            chart.draw_series(DashedLineSeries::new(
                vec![(0.0, bound), (t_end, bound)],
                8,
                6,
                OBSTACLE.stroke_width(2),
            ))?;
        }
        let series = |f: fn(&bcbf::sim::StepRecord, usize) -> f64| {
            data.run
                .steps
                .iter()
                .map(move |s| (s.t, f(s, i)))
                .collect::<Vec<_>>()
        };
        tag.set(Some(format!(
            "class=\"reference\" data-input=\"{}\"",
            i + 1
        )));
        chart.draw_series(DashedLineSeries::new(
            series(|s, i| s.u_ref[i]),
            10,
            5,
            REFERENCE.stroke_width(2),
        ))?;
        tag.set(Some(format!("class=\"input\" data-input=\"{}\"", i + 1)));
        chart.draw_series(LineSeries::new(series(|s, i| s.u[i]), PATH.stroke_width(2)))?;
        tag.set(None);
        if data.run.steps.is_empty() {
            chart.draw_series(std::iter::once(Text::new(
                "no control steps",
                (0.0, ymax),
                left(15.0, INK),
            )))?;
        }
    }
    root.present()?;
    Ok(())
}
