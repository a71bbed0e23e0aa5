//! The four figures of a run, drawn with plotters on any backend (the tagged SVG backend and the
//! PNG bitmap backend draw the same thing).

pub mod barriers;
pub mod inputs;
pub mod workspace;

use crate::regions::Role;
use crate::RunData;
use bcbf::spec::Temporal;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// A drawing failure, as text (plotters' errors are generic over the backend).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DrawError(pub String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        DrawError(e.to_string())
    }
}

/// The result of drawing.
pub type DrawResult<T> = Result<T, DrawError>;

/// A drawing area of any backend.
pub type Area<DB> = DrawingArea<DB, Shift>;

/// Green of targets.
pub const TARGET: RGBColor = RGBColor(44, 160, 44);
/// Red of obstacles and constraints.
pub const OBSTACLE: RGBColor = RGBColor(214, 39, 40);
/// The robot's path.
pub const PATH: RGBColor = RGBColor(31, 119, 180);
/// The braking backup.
pub const BRAKE: RGBColor = RGBColor(127, 127, 127);
/// Text and axes.
pub const INK: RGBColor = RGBColor(30, 30, 30);

/// Colours of Eventually parts, in the order the parts come.
const EVENTUALLY: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
];
/// Colours of Always parts, in the order the parts come.
const ALWAYS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

/// A part's own colour (lines of its `h`, its backups): Eventually parts blue, orange, purple, …;
/// Always parts red, brown, pink.
pub fn part_color(data: &RunData<'_>, part: usize) -> RGBColor {
    let parts = data.task.parts();
    let op = parts[part].op;
    let rank = parts[..part].iter().filter(|p| p.op == op).count();
    match op {
        Temporal::Eventually => EVENTUALLY[rank % EVENTUALLY.len()],
        Temporal::Always => ALWAYS[rank % ALWAYS.len()],
    }
}

/// `#rrggbb`.
pub fn hex(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// The colour of a region's role.
pub fn role_color(role: Role) -> RGBColor {
    match role {
        Role::Target => TARGET,
        Role::Obstacle => OBSTACLE,
    }
}

/// A darker shade for text on a light fill.
pub fn darker(c: RGBColor) -> RGBColor {
    RGBColor(
        (c.0 as f64 * 0.6) as u8,
        (c.1 as f64 * 0.6) as u8,
        (c.2 as f64 * 0.6) as u8,
    )
}

/// The font family of every text (the bundled DejaVu Sans is registered under this name).
pub const FONT: &str = "sans-serif";

/// Text of `size` pixels in `color`, anchored at its centre.
pub fn centred(size: f64, color: RGBColor) -> TextStyle<'static> {
    text(size, color, Pos::new(HPos::Center, VPos::Center))
}

/// Text of `size` pixels in `color`, anchored at its left end's middle.
pub fn left(size: f64, color: RGBColor) -> TextStyle<'static> {
    text(size, color, Pos::new(HPos::Left, VPos::Center))
}

/// Text of `size` pixels in `color`, anchored at its right end's middle.
pub fn right(size: f64, color: RGBColor) -> TextStyle<'static> {
    text(size, color, Pos::new(HPos::Right, VPos::Center))
}

fn text(size: f64, color: RGBColor, pos: Pos) -> TextStyle<'static> {
    let mut style = TextStyle::from((FONT, size).into_font()).pos(pos);
    style.color = color.to_backend_color();
    style
}

/// A figure title drawn at the top of `area`; returns the area below it.
pub fn title<DB: DrawingBackend>(area: &Area<DB>, text: &str) -> DrawResult<Area<DB>> {
    Ok(area.titled(text, (FONT, 22).into_font().color(&INK))?)
}

/// A title line for a panel, drawn inside the top of `area`; returns the area below it.
pub fn panel_title<DB: DrawingBackend>(area: &Area<DB>, text: &str) -> DrawResult<Area<DB>> {
    Ok(area.titled(text, (FONT, 17).into_font().color(&INK))?)
}

/// The pixel mapping of a chart's plotting area: `pixel = a · value + b` on each axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelMap {
    /// Horizontal `(a, b)`.
    pub x: (f64, f64),
    /// Vertical `(a, b)` (`a < 0`: values grow upwards).
    pub y: (f64, f64),
}

impl PixelMap {
    /// The mapping of a 2-D cartesian chart, from its corners.
    pub fn of<DB: DrawingBackend>(
        chart: &ChartContext<
            '_,
            DB,
            Cartesian2d<
                plotters::coord::types::RangedCoordf64,
                plotters::coord::types::RangedCoordf64,
            >,
        >,
        view: &crate::geometry::View,
    ) -> PixelMap {
        let spec = chart.as_coord_spec();
        let p0 = spec.translate(&(view.x.0, view.y.0));
        let p1 = spec.translate(&(view.x.1, view.y.1));
        let ax = (p1.0 - p0.0) as f64 / (view.x.1 - view.x.0);
        let ay = (p1.1 - p0.1) as f64 / (view.y.1 - view.y.0);
        PixelMap {
            x: (ax, p0.0 as f64 - ax * view.x.0),
            y: (ay, p0.1 as f64 - ay * view.y.0),
        }
    }

    /// The pixel of a point.
    pub fn apply(&self, p: (f64, f64)) -> (f64, f64) {
        (self.x.0 * p.0 + self.x.1, self.y.0 * p.1 + self.y.1)
    }
}

/// A legend key: a line (dashed or not) or a filled patch.
#[derive(Debug, Clone, Copy)]
pub enum Key {
    /// A line of this colour and width; dashed when `true`.
    Line(RGBColor, u32, bool),
    /// A filled patch of this colour and opacity.
    Patch(RGBColor, f64),
}

/// Height of a legend row in pixels.
pub const LEGEND_ROW: u32 = 30;

/// A legend as one centred row of keys and texts, drawn across `area` (pixel coordinates).
pub fn legend_row<DB: DrawingBackend>(
    area: &Area<DB>,
    entries: &[(Key, String)],
) -> DrawResult<()> {
    let style = TextStyle::from((FONT, 15).into_font()).color(&INK);
    let (gap, key_w) = (28, 26);
    let widths: Vec<i32> = entries
        .iter()
        .map(|(_, t)| {
            area.estimate_text_size(t, &style)
                .map(|(w, _)| w as i32)
                .unwrap_or(8 * t.len() as i32)
        })
        .collect();
    let total: i32 =
        widths.iter().map(|w| w + key_w + 8).sum::<i32>() + gap * (entries.len() as i32 - 1).max(0);
    let (w, h) = area.dim_in_pixel();
    let mut x = ((w as i32 - total) / 2).max(4);
    let y = h as i32 / 2;
    for ((key, text), tw) in entries.iter().zip(&widths) {
        match *key {
            Key::Line(c, width, dashed) => {
                if dashed {
                    for k in 0..3 {
                        let x0 = x + k * 10;
                        area.draw(&PathElement::new(
                            vec![(x0, y), (x0 + 6, y)],
                            c.stroke_width(width),
                        ))?;
                    }
                } else {
                    area.draw(&PathElement::new(
                        vec![(x, y), (x + key_w, y)],
                        c.stroke_width(width),
                    ))?;
                }
            }
            Key::Patch(c, alpha) => {
                area.draw(&Rectangle::new(
                    [(x, y - 7), (x + key_w, y + 7)],
                    c.mix(alpha).filled(),
                ))?;
            }
        }
        area.draw(&Text::new(
            text.clone(),
            (x + key_w + 8, y),
            left(15.0, INK),
        ))?;
        x += key_w + 8 + tw + gap;
    }
    Ok(())
}

/// Text with a white halo, so it stays readable over lines and fills.
pub fn halo_text<DB: DrawingBackend, X, Y, CT>(
    chart: &mut ChartContext<'_, DB, CT>,
    text: &str,
    at: (X, Y),
    style: TextStyle<'static>,
) -> DrawResult<()>
where
    CT: plotters::coord::CoordTranslate<From = (X, Y)>,
    X: Clone + 'static,
    Y: Clone + 'static,
{
    let mut white = style.clone();
    white.color = WHITE.to_backend_color();
    let mut elements = Vec::new();
    for (dx, dy) in [
        (-2, 0),
        (2, 0),
        (0, -2),
        (0, 2),
        (-1, -1),
        (1, 1),
        (-1, 1),
        (1, -1),
    ] {
        elements.push(
            EmptyElement::at(at.clone()) + Text::new(text.to_string(), (dx, dy), white.clone()),
        );
    }
    elements.push(EmptyElement::at(at) + Text::new(text.to_string(), (0, 0), style));
    chart.draw_series(elements)?;
    Ok(())
}
