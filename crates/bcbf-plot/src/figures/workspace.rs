//! The workspace figures: the trajectory with the task's regions (the paper's Fig. 2a) and the
//! backup trajectories every k-th step (Fig. 2b).
//!
//! A model with a 2-D position gets one x–y panel; with a 3-D position two panels side by side in
//! the same file, x–y and x–z; with a 1-D position one panel of the position against time, where
//! each region is a band over its part's window.

use super::{
    centred, darker, halo_text, left, panel_title, part_color, right, role_color, title, Area,
    DrawResult, PixelMap, BRAKE, FONT, INK, PATH,
};
use crate::geometry::{clip_polyline, View};
use crate::regions::{self, Axis, Region, Skipped};
use crate::svg::{escape, Tag};
use crate::RunData;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// One panel: its axes, its visible rectangle and the regions drawn in it.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Horizontal axis.
    pub x: Axis,
    /// Vertical axis.
    pub y: Axis,
    /// Visible rectangle.
    pub view: View,
    /// The task's regions in this panel.
    pub regions: Vec<Region>,
    /// Predicates not drawn in this panel.
    pub skipped: Vec<Skipped>,
}

/// The panels of a workspace figure, computed once and drawn on every backend.
#[derive(Debug, Clone)]
pub struct Workspace {
    /// The panels, left to right.
    pub panels: Vec<Panel>,
    /// Pixel size of one panel.
    pub panel_size: (u32, u32),
}

/// Pixels of the figure title.
const TITLE_PX: u32 = 40;
/// Pixels of a panel title (3-D models only).
const PANEL_TITLE_PX: u32 = 28;
const MARGIN: u32 = 14;
const X_LABELS: u32 = 50;
const Y_LABELS: u32 = 62;

impl Workspace {
    /// The panels for the run's model, each view covering the path, every backup node and every
    /// bounded region, with equal scales on two position axes.
    pub fn new(data: &RunData<'_>) -> Workspace {
        let axes: Vec<(Axis, Axis)> = match data.position {
            [] => vec![],
            [p] => vec![(Axis::Time, Axis::State(*p))],
            [p, q] => vec![(Axis::State(*p), Axis::State(*q))],
            [p, q, r, ..] => vec![
                (Axis::State(*p), Axis::State(*q)),
                (Axis::State(*p), Axis::State(*r)),
            ],
        };
        let panel_size = match axes.len() {
            1 => (900, 760),
            _ => (720, 660),
        };
        let titled = u32::from(axes.len() > 1) * PANEL_TITLE_PX;
        let plot_px = (
            f64::from(panel_size.0 - Y_LABELS - 2 * MARGIN),
            f64::from(panel_size.1 - TITLE_PX - titled - X_LABELS - 2 * MARGIN),
        );
        let base = data.initial_state();
        let panels = axes
            .into_iter()
            .map(|(x, y)| {
                let view = panel_view(data, x, y, plot_px);
                let (regions, skipped) = regions::regions(data.task, x, y, &view, &base);
                Panel {
                    x,
                    y,
                    view,
                    regions,
                    skipped,
                }
            })
            .collect();
        Workspace { panels, panel_size }
    }

    /// Pixel size of the whole figure.
    pub fn size(&self) -> (u32, u32) {
        let n = self.panels.len().max(1) as u32;
        (self.panel_size.0 * n, self.panel_size.1)
    }
}

/// The value of an axis at a time and state.
pub fn axis_value(axis: Axis, t: f64, x: &[f64]) -> f64 {
    match axis {
        Axis::Time => t,
        Axis::State(i) => x[i],
    }
}

/// The axis's name with its unit.
pub fn axis_name(data: &RunData<'_>, axis: Axis) -> String {
    match axis {
        Axis::Time => "t [s]".to_string(),
        Axis::State(i) => data
            .run
            .state_names
            .get(i)
            .map_or_else(|| format!("x{i}"), |n| n.clone()),
    }
}

/// The path at every control step and the end, in panel coordinates.
pub fn path_points(data: &RunData<'_>, x: Axis, y: Axis) -> Vec<(f64, f64)> {
    let run = data.run;
    run.steps
        .iter()
        .map(|s| (s.t, s.x.as_slice()))
        .chain(std::iter::once((
            run.final_time,
            run.final_state.as_slice(),
        )))
        .filter(|(_, state)| !state.is_empty())
        .map(|(t, state)| (axis_value(x, t, state), axis_value(y, t, state)))
        .collect()
}

/// A backup's nodes in panel coordinates.
pub fn backup_points(
    data: &RunData<'_>,
    b: &bcbf::sim::BackupRecord,
    x: Axis,
    y: Axis,
) -> Vec<(f64, f64)> {
    let n = data.run.state_names.len().max(1);
    b.states
        .chunks(n)
        .enumerate()
        .map(|(k, s)| {
            let t = b.start_time + k as f64 * b.stage_dt;
            (axis_value(x, t, s), axis_value(y, t, s))
        })
        .collect()
}

fn panel_view(data: &RunData<'_>, x: Axis, y: Axis, plot_px: (f64, f64)) -> View {
    let mut points = path_points(data, x, y);
    for b in &data.run.backups {
        points.extend(backup_points(data, b, x, y));
    }
    let mut view = View::around(points).unwrap_or(View {
        x: (0.0, 1.0),
        y: (0.0, 1.0),
    });
    match (x, y) {
        (Axis::State(ix), Axis::State(iy)) => {
            if let Some(shapes) = regions::shape_extent(data.task, ix, iy) {
                view = view.union(&shapes);
            }
            let base = data.initial_state();
            if let Some(sets) = regions::contour_extent(data.task, ix, iy, &view, &base) {
                view = view.union(&sets);
            }
            view.padded(0.06).with_equal_aspect(plot_px.0, plot_px.1)
        }
        (Axis::Time, Axis::State(iy)) => {
            if let Some(range) = regions::interval_extent(data.task, iy) {
                view = view.union(&View {
                    x: view.x,
                    y: range,
                });
            }
            let padded = view.padded(0.06);
            View {
                x: (view.x.0, view.x.1),
                y: padded.y,
            }
        }
        _ => view.padded(0.06),
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn chart<'a, DB: DrawingBackend>(
    area: &'a Area<DB>,
    data: &RunData<'_>,
    panel: &Panel,
) -> DrawResult<Chart<'a, DB>> {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(
            panel.view.x.0..panel.view.x.1,
            panel.view.y.0..panel.view.y.1,
        )?;
    chart
        .configure_mesh()
        .x_desc(axis_name(data, panel.x))
        .y_desc(axis_name(data, panel.y))
        .label_style((FONT, 15).into_font().color(&INK))
        .axis_desc_style((FONT, 17).into_font().color(&INK))
        .bold_line_style(INK.mix(0.12))
        .light_line_style(INK.mix(0.04))
        .draw()?;
    Ok(chart)
}

/// The panel areas below the title, one per panel, each with its own title when there are two.
fn panel_areas<DB: DrawingBackend>(
    root: &Area<DB>,
    ws: &Workspace,
    data: &RunData<'_>,
    heading: &str,
) -> DrawResult<Vec<Area<DB>>> {
    root.fill(&WHITE)?;
    let body = title(root, heading)?;
    let areas = body.split_evenly((1, ws.panels.len().max(1)));
    if ws.panels.len() < 2 {
        return Ok(areas);
    }
    areas
        .iter()
        .zip(&ws.panels)
        .map(|(a, p)| {
            let name = format!(
                "{}–{} projection",
                axis_name(data, p.x),
                axis_name(data, p.y)
            );
            panel_title(a, &name)
        })
        .collect()
}

/// Fills and outlines every region of the panel, each in its own tagged group.
fn draw_regions<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    panel: &Panel,
    panel_index: usize,
    tag: &Tag,
    fill_alpha: f64,
) -> DrawResult<()> {
    for r in &panel.regions {
        tag.set(Some(region_tag(r, panel_index, "region")));
        let color = role_color(r.role);
        chart.draw_series(
            r.fill
                .iter()
                .map(|p| Polygon::new(p.clone(), color.mix(fill_alpha).filled())),
        )?;
        chart.draw_series(
            r.outline
                .iter()
                .map(|l| PathElement::new(l.clone(), color.stroke_width(2))),
        )?;
        tag.set(None);
    }
    Ok(())
}

fn region_tag(r: &Region, panel_index: usize, class: &str) -> String {
    format!(
        "class=\"{class} {role}\" data-part=\"{}\" data-predicate=\"{}\" data-role=\"{role}\" \
         data-label=\"{}\" data-method=\"{}\" data-panel=\"{panel_index}\"",
        r.part + 1,
        r.predicate + 1,
        escape(&r.label),
        r.method.name(),
        role = r.role.name(),
    )
}

/// Each region's window label, over everything else and with a halo.
fn draw_region_labels<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    panel: &Panel,
    panel_index: usize,
    tag: &Tag,
) -> DrawResult<()> {
    for r in panel
        .regions
        .iter()
        .filter(|r| panel.view.contains(r.anchor))
    {
        tag.set(Some(region_tag(r, panel_index, "region-label")));
        halo_text(
            chart,
            &r.label,
            r.anchor,
            centred(17.0, darker(role_color(r.role))),
        )?;
        tag.set(None);
    }
    Ok(())
}

/// A note listing the predicates this panel could not show.
fn draw_skipped<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    panel: &Panel,
) -> DrawResult<()> {
    if panel.skipped.is_empty() {
        return Ok(());
    }
    let text = panel
        .skipped
        .iter()
        .map(|s| {
            format!(
                "part {} predicate {}: {}",
                s.part + 1,
                s.predicate + 1,
                s.reason
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let v = &panel.view;
    let at = (
        v.x.0 + 0.01 * (v.x.1 - v.x.0),
        v.y.0 + 0.03 * (v.y.1 - v.y.0),
    );
    chart.draw_series(std::iter::once(Text::new(
        format!("not drawn: {text}"),
        at,
        left(13.0, INK),
    )))?;
    Ok(())
}

fn draw_path<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    points: &[(f64, f64)],
    view: &View,
    style: ShapeStyle,
    label: Option<&str>,
) -> DrawResult<()> {
    let pieces = clip_polyline(points, view);
    let series = chart.draw_series(pieces.into_iter().map(|l| PathElement::new(l, style)))?;
    if let Some(label) = label {
        series
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], style));
    }
    Ok(())
}

fn draw_legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> DrawResult<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(INK.mix(0.4))
        .label_font((FONT, 14).into_font().color(&INK))
        .draw()?;
    Ok(())
}

/// The position on a panel at a sample time (the monitor's reach times are sample times).
fn at_sample_time(data: &RunData<'_>, panel: &Panel, t: f64) -> Option<(f64, f64)> {
    let run = data.run;
    let n = run.state_names.len();
    let k = run
        .sample_times
        .iter()
        .position(|&s| (s - t).abs() <= 1e-12 * (1.0 + t.abs()))?;
    let x = run.samples.get(k * n..(k + 1) * n)?;
    Some((axis_value(panel.x, t, x), axis_value(panel.y, t, x)))
}

/// Draws the trajectory figure; returns the pixel mapping of each panel (the report's animation
/// draws over the first).
pub fn draw_trajectory<DB: DrawingBackend>(
    root: &Area<DB>,
    data: &RunData<'_>,
    ws: &Workspace,
    tag: &Tag,
) -> DrawResult<Vec<PixelMap>> {
    let heading = format!("Trajectory and task regions — {}", data.verdict_text());
    let areas = panel_areas(root, ws, data, &heading)?;
    let mut maps = Vec::new();
    for (k, (area, panel)) in areas.iter().zip(&ws.panels).enumerate() {
        let mut chart = chart(area, data, panel)?;
        draw_regions(&mut chart, panel, k, tag, 0.28)?;
        let path = path_points(data, panel.x, panel.y);
        tag.set(Some("class=\"path\"".into()));
        draw_path(
            &mut chart,
            &path,
            &panel.view,
            PATH.stroke_width(3),
            Some("path"),
        )?;
        tag.set(None);
        draw_region_labels(&mut chart, panel, k, tag)?;
        let reached: Vec<(f64, f64)> = data
            .verdict
            .parts
            .iter()
            .filter_map(|p| at_sample_time(data, panel, p.reach_time?))
            .collect();
        draw_start_and_end(&mut chart, &path, &reached, &panel.view)?;
        draw_reach_markers(&mut chart, data, panel, tag)?;
        draw_skipped(&mut chart, panel)?;
        legend_entries(&mut chart, panel)?;
        draw_legend(&mut chart)?;
        maps.push(PixelMap::of(&chart, &panel.view));
    }
    root.present()?;
    Ok(maps)
}

/// Legend entries for the region colours present in the panel.
fn legend_entries<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    panel: &Panel,
) -> DrawResult<()> {
    for (role, text) in [
        (regions::Role::Target, "target (F part): where it holds"),
        (regions::Role::Obstacle, "G part: where it is violated"),
    ] {
        if panel.regions.iter().any(|r| r.role == role) {
            let color = role_color(role);
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                .label(text)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 22, y + 6)], color.mix(0.4).filled())
                });
        }
    }
    Ok(())
}

fn draw_start_and_end<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    path: &[(f64, f64)],
    reached: &[(f64, f64)],
    view: &View,
) -> DrawResult<()> {
    let (Some(&start), Some(&end)) = (path.first(), path.last()) else {
        return Ok(());
    };
    chart
        .draw_series(std::iter::once(
            EmptyElement::at(start)
                + Rectangle::new([(-6, -6), (6, 6)], INK.filled())
                + Text::new("start", (10, -4), left(15.0, INK)),
        ))?
        .label("start")
        .legend(|(x, y)| Rectangle::new([(x + 5, y - 6), (x + 17, y + 6)], INK.filled()));
    // The end is often where the last target was reached: then that marker's label says it.
    let near = |p: &(f64, f64)| {
        ((p.0 - end.0) / (view.x.1 - view.x.0)).hypot((p.1 - end.1) / (view.y.1 - view.y.0)) < 0.03
    };
    let label = if reached.iter().any(near) { "" } else { "end" };
    chart.draw_series(std::iter::once(
        EmptyElement::at(end)
            + Circle::new((0, 0), 6, INK.stroke_width(2))
            + Text::new(label, (-10, 14), right(15.0, INK)),
    ))?;
    Ok(())
}

fn draw_reach_markers<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    data: &RunData<'_>,
    panel: &Panel,
    tag: &Tag,
) -> DrawResult<()> {
    let mut labelled = false;
    for pv in &data.verdict.parts {
        let Some(t) = pv.reach_time else { continue };
        let Some(p) = at_sample_time(data, panel, t) else {
            continue;
        };
        tag.set(Some(format!(
            "class=\"reach\" data-part=\"{}\" data-time=\"{t}\"",
            pv.part + 1
        )));
        let color = part_color(data, pv.part);
        let series = chart.draw_series(std::iter::once(
            EmptyElement::at(p)
                + Circle::new((0, 0), 8, WHITE.filled())
                + Circle::new((0, 0), 8, INK.stroke_width(2))
                + Circle::new((0, 0), 4, color.filled())
                + Text::new(format!("t = {t:.2} s"), (12, 10), left(16.0, INK)),
        ))?;
        if !labelled {
            series
                .label("reached (monitor's reach time)")
                .legend(move |(x, y)| {
                    EmptyElement::at((x + 11, y))
                        + Circle::new((0, 0), 7, INK.stroke_width(2))
                        + Circle::new((0, 0), 3, color.filled())
                });
            labelled = true;
        }
        tag.set(None);
    }
    Ok(())
}

/// Draws the backup figure: the backup trajectories at every `every`-th control step, coloured by
/// part (grey for the braking backup), over the regions and the path.
pub fn draw_backups<DB: DrawingBackend>(
    root: &Area<DB>,
    data: &RunData<'_>,
    ws: &Workspace,
    every: usize,
    tag: &Tag,
) -> DrawResult<()> {
    let every = every.max(1);
    let dt =
        data.run.steps.get(1).map_or(0.0, |s| s.t) - data.run.steps.first().map_or(0.0, |s| s.t);
    let heading = format!(
        "Backup trajectories every {every} steps ({:.3} s) — {}",
        every as f64 * dt,
        data.name
    );
    let areas = panel_areas(root, ws, data, &heading)?;
    for (k, (area, panel)) in areas.iter().zip(&ws.panels).enumerate() {
        let mut chart = chart(area, data, panel)?;
        draw_regions(&mut chart, panel, k, tag, 0.16)?;
        let mut seen: Vec<Option<usize>> = Vec::new();
        for b in data.run.backups.iter().filter(|b| b.step % every == 0) {
            let color = b.part.map_or(BRAKE, |p| part_color(data, p));
            let nodes = backup_points(data, b, panel.x, panel.y);
            tag.set(Some(format!(
                "class=\"backup\" data-part=\"{}\" data-step=\"{}\"",
                b.part
                    .map_or_else(|| "brake".to_string(), |p| (p + 1).to_string()),
                b.step
            )));
            let label = (!seen.contains(&b.part)).then(|| {
                seen.push(b.part);
                b.part.map_or_else(
                    || "braking backup".to_string(),
                    |p| {
                        format!(
                            "backup of part {} {}",
                            p + 1,
                            regions::window_label(&data.task.parts()[p])
                        )
                    },
                )
            });
            draw_path(
                &mut chart,
                &nodes,
                &panel.view,
                color.mix(0.7).stroke_width(1),
                label.as_deref(),
            )?;
            if let Some(&end) = nodes.last().filter(|p| panel.view.contains(**p)) {
                chart.draw_series(std::iter::once(Circle::new(end, 2, color.filled())))?;
            }
            tag.set(None);
        }
        let path = path_points(data, panel.x, panel.y);
        tag.set(Some("class=\"path\"".into()));
        draw_path(
            &mut chart,
            &path,
            &panel.view,
            INK.stroke_width(2),
            Some("path"),
        )?;
        tag.set(None);
        draw_region_labels(&mut chart, panel, k, tag)?;
        draw_skipped(&mut chart, panel)?;
        draw_legend(&mut chart)?;
    }
    root.present()?;
    Ok(())
}
