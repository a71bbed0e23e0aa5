//! The task's predicate regions as drawable shapes, for one panel of a figure.
//!
//! Convention (docs/report.md): a region is drawn for every predicate of every part, filled on the
//! side that matters for the part's role:
//!
//! - an **Eventually** part is a *target*: its predicate's **satisfying** set is filled green;
//! - an **Always** part is an *obstacle* or constraint: its predicate's **violating** set (where the
//!   robot must not be) is filled red.
//!
//! So an obstacle `‖p − c‖² ≥ r²` is a red disc, a keep-in box is red everywhere outside the box, a
//! half-plane constraint is the red half-plane beyond its line, and a target ball is a green disc.
//! Every region is outlined in its colour and labelled with its part's window, e.g. `F[0.2, 3]`.
//!
//! Balls, boxes and half-planes over the panel's components are drawn exactly. A ball or box over
//! more components than the panel shows (a 3-D ball in the x–z panel) is drawn as its projection
//! onto the panel; over only one of the panel's components it is a band. Any other predicate — a
//! half-plane whose normal has components off the panel, or a predicate kind without a known shape
//! — is drawn by contouring [`Predicate::value`] on a grid over the panel, with the state's other
//! components held at the run's initial state: the zero level set by marching squares, the filled
//! side as grid cells. A predicate over none of the panel's components cannot be drawn there and is
//! listed as skipped. In a panel of position against time (a model with one position component)
//! each region is a band over its part's window.

use crate::contour::{contour, fill_runs, filled_polygon, Grid, Point};
use crate::geometry::{self, clip_polygon, clip_polyline, View};
use bcbf::spec::{Part, Predicate, Shape, Side, Task, Temporal};

/// What a panel's axis shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Time (s).
    Time,
    /// A state component, by index.
    State(usize),
}

/// The role of a part's regions, which sets their colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An Eventually part: the satisfying set is drawn, in green.
    Target,
    /// An Always part: the violating set is drawn, in red.
    Obstacle,
}

impl Role {
    /// The role of a part.
    pub fn of(part: &Part) -> Role {
        match part.op {
            Temporal::Eventually => Role::Target,
            Temporal::Always => Role::Obstacle,
        }
    }

    /// `"target"` or `"obstacle"`.
    pub fn name(self) -> &'static str {
        match self {
            Role::Target => "target",
            Role::Obstacle => "obstacle",
        }
    }
}

/// How a region's outline was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The predicate's shape itself.
    Exact,
    /// The shape's projection onto the panel (it has components the panel does not show).
    Projection,
    /// Contouring the predicate's value on a grid.
    Contour,
}

impl Method {
    /// `"exact"`, `"projection"` or `"contour"`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Exact => "exact",
            Method::Projection => "projection",
            Method::Contour => "contour",
        }
    }
}

/// One predicate's region in one panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Index of the part in the task.
    pub part: usize,
    /// Index of the predicate in the part's conjunction.
    pub predicate: usize,
    /// Target or obstacle.
    pub role: Role,
    /// The part's operator and window, e.g. `F[0.2, 3]`.
    pub label: String,
    /// Filled polygons, already clipped to the view (even-odd rule).
    pub fill: Vec<Vec<Point>>,
    /// Boundary polylines, already clipped to the view.
    pub outline: Vec<Vec<Point>>,
    /// Where the label goes.
    pub anchor: Point,
    /// How the outline was obtained.
    pub method: Method,
}

/// A predicate that could not be drawn in a panel, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// Index of the part in the task.
    pub part: usize,
    /// Index of the predicate in the part's conjunction.
    pub predicate: usize,
    /// Why.
    pub reason: String,
}

/// The part's operator and window: `G[0, 6]`, `F[0.2, 3]`.
pub fn window_label(part: &Part) -> String {
    let op = match part.op {
        Temporal::Always => "G",
        Temporal::Eventually => "F",
    };
    format!("{op}[{}, {}]", part.a, part.b)
}

/// Samples per side of the contouring grid.
const CONTOUR_SAMPLES: usize = 121;
/// Vertices of a drawn circle.
const CIRCLE_VERTICES: usize = 128;

/// The regions of every predicate of `task` in the panel `(x, y)` over `view`; `base` is the state
/// the components off the panel are held at when contouring.
pub fn regions(
    task: &Task,
    x: Axis,
    y: Axis,
    view: &View,
    base: &[f64],
) -> (Vec<Region>, Vec<Skipped>) {
    let (mut drawn, mut skipped) = (Vec::new(), Vec::new());
    for (pi, part) in task.parts().iter().enumerate() {
        for (qi, predicate) in part.formula.literals().iter().enumerate() {
            let shape = match (x, y) {
                (Axis::State(ix), Axis::State(iy)) => {
                    plane_region(predicate, Role::of(part), ix, iy, view, base)
                }
                (Axis::Time, Axis::State(iy)) => {
                    band_region(predicate, Role::of(part), part, iy, view, base)
                }
                _ => Err("the panel does not show a state component".to_string()),
            };
            match shape {
                Ok(s) if !s.fill.is_empty() || !s.outline.is_empty() => drawn.push(Region {
                    part: pi,
                    predicate: qi,
                    role: Role::of(part),
                    label: window_label(part),
                    fill: s.fill,
                    outline: s.outline,
                    anchor: s.anchor,
                    method: s.method,
                }),
                Ok(_) => skipped.push(Skipped {
                    part: pi,
                    predicate: qi,
                    reason: "outside the visible area".into(),
                }),
                Err(reason) => skipped.push(Skipped {
                    part: pi,
                    predicate: qi,
                    reason,
                }),
            }
        }
    }
    (drawn, skipped)
}

/// Bounds of the bounded shapes (balls and boxes) over both panel components, so the view can
/// include every target and obstacle.
pub fn shape_extent(task: &Task, ix: usize, iy: usize) -> Option<View> {
    let mut points = Vec::new();
    for predicate in task.parts().iter().flat_map(|p| p.formula.literals()) {
        let idx = predicate.indices();
        let (Some(kx), Some(ky)) = (
            idx.iter().position(|&i| i == ix),
            idx.iter().position(|&i| i == iy),
        ) else {
            continue;
        };
        if let Shape::Ball { center, radius } = predicate.shape() {
            points.push((center[kx] - radius, center[ky] - radius));
            points.push((center[kx] + radius, center[ky] + radius));
        } else if let Shape::Box { lower, upper } = predicate.shape() {
            points.push((lower[kx], lower[ky]));
            points.push((upper[kx], upper[ky]));
        }
    }
    View::around(points)
}

/// Bounds of the filled sets of predicates without a known shape (expressions) over both panel
/// components, where such a set is bounded: found on a grid three times the size of `view`
/// around it, with the other components at `base`. A set reaching that grid's border is taken
/// as unbounded and left out.
pub fn contour_extent(
    task: &Task,
    ix: usize,
    iy: usize,
    view: &View,
    base: &[f64],
) -> Option<View> {
    let (w, h) = (view.x.1 - view.x.0, view.y.1 - view.y.0);
    let grid = Grid {
        x: (view.x.0 - w, view.x.1 + w),
        y: (view.y.0 - h, view.y.1 + h),
        nx: 91,
        ny: 91,
    };
    let mut out: Option<View> = None;
    for part in task.parts() {
        let satisfying = Role::of(part) == Role::Target;
        for predicate in part.formula.literals() {
            let known = matches!(predicate.shape(), Shape::Ball { .. } | Shape::Box { .. })
                || matches!(predicate.shape(), Shape::HalfPlane { .. });
            let idx = predicate.indices();
            if known || !(idx.contains(&ix) && idx.contains(&iy)) {
                continue;
            }
            let value = |p: &[f64]| {
                let mut x = base.to_vec();
                x[ix] = p[0];
                x[iy] = p[1];
                predicate.value(&x)
            };
            let cells = fill_runs(value, &grid, |h| (h >= 0.0) == satisfying);
            let Some(b) = View::around(cells.iter().flat_map(|r| [(r.x0, r.y0), (r.x1, r.y1)]))
            else {
                continue;
            };
            let touches =
                b.x.0 <= grid.x.0 || b.x.1 >= grid.x.1 || b.y.0 <= grid.y.0 || b.y.1 >= grid.y.1;
            if !touches {
                out = Some(out.map_or(b, |o| o.union(&b)));
            }
        }
    }
    out
}

/// Bounds of the bounded shapes over one component, as an interval.
pub fn interval_extent(task: &Task, i: usize) -> Option<(f64, f64)> {
    View::around(
        task.parts()
            .iter()
            .flat_map(|p| p.formula.literals())
            .filter_map(|q| {
                let k = q.indices().iter().position(|&j| j == i)?;
                if let Shape::Ball { center, radius } = q.shape() {
                    Some([(center[k] - radius, 0.0), (center[k] + radius, 0.0)])
                } else if let Shape::Box { lower, upper } = q.shape() {
                    Some([(lower[k], 0.0), (upper[k], 0.0)])
                } else {
                    None
                }
            })
            .flatten(),
    )
    .map(|v| v.x)
}

struct Drawn {
    fill: Vec<Vec<Point>>,
    outline: Vec<Vec<Point>>,
    anchor: Point,
    method: Method,
}

/// Whether the filled set is the shape's inside (else its outside).
fn fill_inside(role: Role, side: Side) -> bool {
    matches!(
        (role, side),
        (Role::Target, Side::Inside) | (Role::Obstacle, Side::Outside)
    )
}

fn plane_region(
    predicate: &Predicate,
    role: Role,
    ix: usize,
    iy: usize,
    view: &View,
    base: &[f64],
) -> Result<Drawn, String> {
    let idx = predicate.indices();
    let kx = idx.iter().position(|&i| i == ix);
    let ky = idx.iter().position(|&i| i == iy);
    if kx.is_none() && ky.is_none() {
        return Err(format!(
            "over ({}), not shown in this panel",
            predicate.components().join(", ")
        ));
    }
    let method = if idx.len() == usize::from(kx.is_some()) + usize::from(ky.is_some()) {
        Method::Exact
    } else {
        Method::Projection
    };
    // The extent of the view along an axis the shape does not constrain.
    let (far_x, far_y) = (
        (view.x.0 - 1.0, view.x.1 + 1.0),
        (view.y.0 - 1.0, view.y.1 + 1.0),
    );
    let convex: Option<Vec<Point>> = if let Shape::Ball { center, radius } = predicate.shape() {
        Some(match (kx, ky) {
            (Some(kx), Some(ky)) => {
                geometry::circle((center[kx], center[ky]), *radius, CIRCLE_VERTICES)
            }
            (Some(kx), None) => {
                geometry::rectangle((center[kx] - radius, center[kx] + radius), far_y)
            }
            (None, Some(ky)) => {
                geometry::rectangle(far_x, (center[ky] - radius, center[ky] + radius))
            }
            (None, None) => unreachable!("checked above"),
        })
    } else if let Shape::Box { lower, upper } = predicate.shape() {
        let along = |k: Option<usize>, far| k.map_or(far, |k| (lower[k], upper[k]));
        Some(geometry::rectangle(along(kx, far_x), along(ky, far_y)))
    } else {
        None
    };
    if let Some(shape) = convex {
        return Ok(convex_region(
            &shape,
            fill_inside(role, predicate.side()),
            view,
            method,
        ));
    }
    if let Shape::HalfPlane { normal, offset } = predicate.shape() {
        let in_panel = |k: usize| Some(k) == kx || Some(k) == ky;
        if (0..normal.len()).all(|k| in_panel(k) || normal[k] == 0.0) {
            let nx = kx.map_or(0.0, |k| normal[k]);
            let ny = ky.map_or(0.0, |k| normal[k]);
            // The drawn half-plane is n·q ≤ d when it is the shape's inside, else n·q ≥ d.
            let s = if fill_inside(role, predicate.side()) {
                1.0
            } else {
                -1.0
            };
            return Ok(half_plane_region((s * nx, s * ny), s * offset, view));
        }
    }
    Ok(contour_region(predicate, role, ix, iy, view, base))
}

/// A convex shape (a polygon) filled inside or outside, clipped to the view.
fn convex_region(shape: &[Point], inside: bool, view: &View, method: Method) -> Drawn {
    let visible = clip_polygon(shape, view);
    let mut closed = shape.to_vec();
    closed.push(shape[0]);
    let outline = clip_polyline(&closed, view);
    let fill = if inside {
        if visible.is_empty() {
            vec![]
        } else {
            vec![visible.clone()]
        }
    } else {
        vec![geometry::view_minus(view, &visible)]
    };
    let anchor = if inside {
        geometry::vertex_mean(&visible).unwrap_or((view.x.0, view.y.0))
    } else {
        outside_anchor(&visible, view)
    };
    Drawn {
        fill,
        outline,
        anchor,
        method,
    }
}

/// A label point in the view but outside a shape: beside it, in the larger free margin.
fn outside_anchor(visible: &[Point], view: &View) -> Point {
    let Some(bounds) = View::around(visible.iter().copied()) else {
        return ((view.x.0 + view.x.1) / 2.0, (view.y.0 + view.y.1) / 2.0);
    };
    let cx = (bounds.x.0 + bounds.x.1) / 2.0;
    let above = view.y.1 - bounds.y.1;
    let below = bounds.y.0 - view.y.0;
    if above >= below {
        (cx, (bounds.y.1 + view.y.1) / 2.0)
    } else {
        (cx, (bounds.y.0 + view.y.0) / 2.0)
    }
}

/// The half-plane `n·q ≤ d` clipped to the view, with its boundary line.
fn half_plane_region(n: Point, d: f64, view: &View) -> Drawn {
    let inside = |p: Point| n.0 * p.0 + n.1 * p.1 <= d;
    // Clip the view polygon by the half-plane (one Sutherland–Hodgman pass).
    let corners = view.corners();
    let mut fill = Vec::new();
    let mut line = Vec::new();
    for k in 0..4 {
        let (a, b) = (corners[(k + 3) % 4], corners[k]);
        let cross = || {
            let (fa, fb) = (n.0 * a.0 + n.1 * a.1 - d, n.0 * b.0 + n.1 * b.1 - d);
            let s = fa / (fa - fb);
            (a.0 + s * (b.0 - a.0), a.1 + s * (b.1 - a.1))
        };
        match (inside(a), inside(b)) {
            (true, true) => fill.push(b),
            (true, false) => {
                let c = cross();
                fill.push(c);
                line.push(c);
            }
            (false, true) => {
                let c = cross();
                fill.push(c);
                line.push(c);
                fill.push(b);
            }
            (false, false) => {}
        }
    }
    let anchor = geometry::vertex_mean(&fill).unwrap_or((view.x.0, view.y.0));
    Drawn {
        fill: if fill.len() >= 3 { vec![fill] } else { vec![] },
        outline: if line.len() == 2 { vec![line] } else { vec![] },
        anchor,
        method: Method::Exact,
    }
}

/// Any predicate: its zero level set by marching squares and its filled side as grid cells, with
/// the components off the panel held at `base`.
fn contour_region(
    predicate: &Predicate,
    role: Role,
    ix: usize,
    iy: usize,
    view: &View,
    base: &[f64],
) -> Drawn {
    let grid = Grid {
        x: view.x,
        y: view.y,
        nx: CONTOUR_SAMPLES,
        ny: CONTOUR_SAMPLES,
    };
    let value = |p: &[f64]| {
        let mut x = base.to_vec();
        x[ix] = p[0];
        x[iy] = p[1];
        predicate.value(&x)
    };
    let outline: Vec<Vec<Point>> = contour(value, &grid, 0.0)
        .iter()
        .flat_map(|l| clip_polyline(l, view))
        .collect();
    let satisfying = role == Role::Target;
    let polygon = filled_polygon(value, &grid, 0.0, satisfying);
    let anchor = fill_runs(value, &grid, |h| (h >= 0.0) == satisfying)
        .iter()
        .max_by(|a, b| (a.x1 - a.x0).total_cmp(&(b.x1 - b.x0)))
        .map_or((view.x.0, view.y.0), |r| {
            ((r.x0 + r.x1) / 2.0, (r.y0 + r.y1) / 2.0)
        });
    let fill = if polygon.len() >= 3 {
        vec![polygon]
    } else {
        vec![]
    };
    Drawn {
        fill,
        outline,
        anchor,
        method: Method::Contour,
    }
}

/// In a panel of component `iy` against time: the filled set of component values (sampled and
/// refined by bisection, so any predicate works) over the part's window.
fn band_region(
    predicate: &Predicate,
    role: Role,
    part: &Part,
    iy: usize,
    view: &View,
    base: &[f64],
) -> Result<Drawn, String> {
    if !predicate.indices().contains(&iy) {
        return Err(format!(
            "over ({}), not shown in this panel",
            predicate.components().join(", ")
        ));
    }
    let value = |q: f64| {
        let mut x = base.to_vec();
        x[iy] = q;
        predicate.value(&x)
    };
    let satisfying = role == Role::Target;
    let keep = |q: f64| (value(q) >= 0.0) == satisfying;
    let intervals = level_intervals(&keep, view.y, 400);
    let window = (part.a.max(view.x.0), part.b.min(view.x.1));
    let mut fill = Vec::new();
    let mut outline = Vec::new();
    for &(lo, hi) in &intervals {
        fill.push(geometry::rectangle(window, (lo, hi)));
        for edge in [lo, hi] {
            if edge > view.y.0 && edge < view.y.1 {
                outline.push(vec![(window.0, edge), (window.1, edge)]);
            }
        }
    }
    let anchor = intervals.first().map_or((window.0, view.y.0), |&(lo, hi)| {
        ((window.0 + window.1) / 2.0, (lo + hi) / 2.0)
    });
    let exact = predicate.indices().len() == 1;
    Ok(Drawn {
        fill,
        outline,
        anchor,
        method: if exact {
            Method::Exact
        } else {
            Method::Projection
        },
    })
}

/// The sub-intervals of `range` where `keep` holds, found on `n` samples and refined by bisection.
fn level_intervals(keep: &impl Fn(f64) -> bool, range: (f64, f64), n: usize) -> Vec<(f64, f64)> {
    let at = |k: usize| range.0 + (range.1 - range.0) * k as f64 / (n - 1) as f64;
    let edge = |a: f64, b: f64| {
        // keep(a) != keep(b): bisect to the switch.
        let (mut a, mut b, ka) = (a, b, keep(a));
        for _ in 0..50 {
            let m = (a + b) / 2.0;
            if keep(m) == ka {
                a = m;
            } else {
                b = m;
            }
        }
        (a + b) / 2.0
    };
    let mut out = Vec::new();
    let mut start = keep(range.0).then_some(range.0);
    for k in 1..n {
        let (a, b) = (at(k - 1), at(k));
        match (keep(a), keep(b), start) {
            (false, true, None) => start = Some(edge(a, b)),
            (true, false, Some(s)) => {
                out.push((s, edge(a, b)));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, range.1));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task() -> Task {
        let p = ["px", "py"];
        Task::builder(&["px", "py", "vx", "vy"])
            .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
            .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
            .always(0.0, 6.0, Predicate::half_plane(&p, &[0.0, 1.0], 7.0))
            .always(
                0.0,
                6.0,
                Predicate::box_inside(&p, &[-1.0, -1.0], &[9.0, 7.5]),
            )
            .always(0.0, 6.0, Predicate::half_plane(&["vx"], &[1.0], 3.0))
            .build()
            .expect("valid task")
    }

    const VIEW: View = View {
        x: (-2.0, 10.0),
        y: (-2.0, 8.0),
    };

    fn area(r: &Region) -> f64 {
        r.fill
            .iter()
            .map(|p| geometry::signed_area(p).abs() / 2.0)
            .sum()
    }

    #[test]
    fn each_shape_fills_the_side_its_role_names() {
        let (drawn, skipped) = regions(&task(), Axis::State(0), Axis::State(1), &VIEW, &[0.0; 4]);
        assert_eq!(drawn.len(), 4);
        assert_eq!(
            skipped.len(),
            1,
            "the velocity constraint is not in the x–y panel"
        );
        assert_eq!(skipped[0].part, 4);
        let disc = std::f64::consts::PI * 1.5 * 1.5;
        // Obstacle: the red disc (the violating set).
        assert_eq!(drawn[0].role, Role::Obstacle);
        assert!((area(&drawn[0]) - disc).abs() < 0.01, "{}", area(&drawn[0]));
        assert_eq!(drawn[0].label, "G[0, 6]");
        // Target: the green disc (the satisfying set), labelled with its window.
        assert_eq!(drawn[1].role, Role::Target);
        assert_eq!(drawn[1].label, "F[0.2, 3]");
        assert!((area(&drawn[1]) - std::f64::consts::PI).abs() < 0.01);
        // y ≤ 7 as a constraint: the band y ∈ [7, 8] of the view is forbidden.
        assert!((area(&drawn[2]) - 12.0).abs() < 1e-9, "{}", area(&drawn[2]));
        // Keep-in box: everything in the view outside the box.
        assert!((area(&drawn[3]) - (120.0 - 10.0 * 8.5)).abs() < 1e-9);
        assert!(drawn.iter().all(|r| r.method == Method::Exact));
    }

    #[test]
    fn contouring_draws_what_has_no_known_shape() {
        // A half-plane over (px, py, vx) with a velocity term: no exact 2-D shape, so contoured
        // at the base state's vx = 1: px + py + vx ≤ 4, i.e. px + py ≤ 3 — a line.
        let task = Task::builder(&["px", "py", "vx", "vy"])
            .eventually(
                0.0,
                1.0,
                Predicate::half_plane(&["px", "py", "vx"], &[1.0, 1.0, 1.0], 4.0),
            )
            .build()
            .expect("valid");
        let (drawn, _) = regions(
            &task,
            Axis::State(0),
            Axis::State(1),
            &VIEW,
            &[0.0, 0.0, 1.0, 0.0],
        );
        assert_eq!(drawn.len(), 1);
        assert_eq!(drawn[0].method, Method::Contour);
        for &(x, y) in drawn[0].outline.iter().flatten() {
            assert!((x + y - 3.0).abs() < 1e-6, "({x}, {y})");
        }
    }

    #[test]
    fn a_band_over_the_window_against_time() {
        let task = Task::builder(&["px", "vx"])
            .eventually(1.0, 2.0, Predicate::ball_inside(&["px"], &[3.0], 0.5))
            .build()
            .expect("valid");
        let view = View {
            x: (0.0, 4.0),
            y: (-1.0, 5.0),
        };
        let (drawn, _) = regions(&task, Axis::Time, Axis::State(0), &view, &[0.0, 0.0]);
        assert_eq!(drawn.len(), 1);
        let b = View::around(drawn[0].fill[0].iter().copied()).expect("points");
        assert_eq!(b.x, (1.0, 2.0));
        assert!(
            (b.y.0 - 2.5).abs() < 1e-9 && (b.y.1 - 3.5).abs() < 1e-9,
            "{b:?}"
        );
    }
}
