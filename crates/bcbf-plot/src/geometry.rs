//! Plane geometry for drawing: the visible rectangle, clipping of polygons and polylines to it,
//! circles as polygons, and a polygon with a hole (the rectangle minus a convex shape).
//!
//! plotters does not clip what it draws to a chart's plotting area, so everything that can reach
//! outside it is clipped here first.

use crate::contour::Point;

/// The visible data rectangle of a panel, `[x.0, x.1] × [y.0, y.1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Range of the horizontal axis.
    pub x: (f64, f64),
    /// Range of the vertical axis.
    pub y: (f64, f64),
}

impl View {
    /// The corners, counter-clockwise from the bottom left.
    pub fn corners(&self) -> Vec<Point> {
        vec![
            (self.x.0, self.y.0),
            (self.x.1, self.y.0),
            (self.x.1, self.y.1),
            (self.x.0, self.y.1),
        ]
    }

    /// Whether `p` lies in the closed rectangle.
    pub fn contains(&self, p: Point) -> bool {
        (self.x.0..=self.x.1).contains(&p.0) && (self.y.0..=self.y.1).contains(&p.1)
    }

    /// The smallest view containing both.
    pub fn union(&self, other: &View) -> View {
        View {
            x: (self.x.0.min(other.x.0), self.x.1.max(other.x.1)),
            y: (self.y.0.min(other.y.0), self.y.1.max(other.y.1)),
        }
    }

    /// The view grown by `fraction` of its size on every side (and to a non-zero size).
    pub fn padded(&self, fraction: f64) -> View {
        let grow = |(a, b): (f64, f64)| {
            let d = ((b - a) * fraction).max(1e-3 * (1.0 + a.abs().max(b.abs())));
            (a - d, b + d)
        };
        View {
            x: grow(self.x),
            y: grow(self.y),
        }
    }

    /// The view widened in one direction so that one data unit has the same length on both axes
    /// in a plotting area of `width × height` pixels.
    pub fn with_equal_aspect(&self, width: f64, height: f64) -> View {
        let (w, h) = (self.x.1 - self.x.0, self.y.1 - self.y.0);
        let (cx, cy) = ((self.x.0 + self.x.1) / 2.0, (self.y.0 + self.y.1) / 2.0);
        if w / h < width / height {
            let w = h * width / height;
            View {
                x: (cx - w / 2.0, cx + w / 2.0),
                y: self.y,
            }
        } else {
            let h = w * height / width;
            View {
                x: self.x,
                y: (cy - h / 2.0, cy + h / 2.0),
            }
        }
    }

    /// The smallest view containing the finite points, or `None` when there are none.
    pub fn around(points: impl IntoIterator<Item = Point>) -> Option<View> {
        let mut v: Option<View> = None;
        for p in points {
            if !(p.0.is_finite() && p.1.is_finite()) {
                continue;
            }
            let one = View {
                x: (p.0, p.0),
                y: (p.1, p.1),
            };
            v = Some(v.map_or(one, |v| v.union(&one)));
        }
        v
    }
}

/// The polygon clipped to the view (Sutherland–Hodgman against its four edges); empty when
/// nothing of it is visible.
pub fn clip_polygon(polygon: &[Point], view: &View) -> Vec<Point> {
    type Inside = fn(Point, &View) -> bool;
    type Cross = fn(Point, Point, &View) -> Point;
    let edges: [(Inside, Cross); 4] = [
        (|p, v| p.0 >= v.x.0, |a, b, v| at_x(a, b, v.x.0)),
        (|p, v| p.0 <= v.x.1, |a, b, v| at_x(a, b, v.x.1)),
        (|p, v| p.1 >= v.y.0, |a, b, v| at_y(a, b, v.y.0)),
        (|p, v| p.1 <= v.y.1, |a, b, v| at_y(a, b, v.y.1)),
    ];
    let mut out = polygon.to_vec();
    for (inside, cross) in edges {
        if out.is_empty() {
            break;
        }
        let input = std::mem::take(&mut out);
        for (k, &b) in input.iter().enumerate() {
            let a = input[(k + input.len() - 1) % input.len()];
            match (inside(a, view), inside(b, view)) {
                (true, true) => out.push(b),
                (true, false) => out.push(cross(a, b, view)),
                (false, true) => {
                    out.push(cross(a, b, view));
                    out.push(b);
                }
                (false, false) => {}
            }
        }
    }
    out
}

fn at_x(a: Point, b: Point, x: f64) -> Point {
    let s = (x - a.0) / (b.0 - a.0);
    (x, a.1 + s * (b.1 - a.1))
}

fn at_y(a: Point, b: Point, y: f64) -> Point {
    let s = (y - a.1) / (b.1 - a.1);
    (a.0 + s * (b.0 - a.0), y)
}

/// The visible pieces of a polyline (Liang–Barsky on each segment, joined where they connect).
pub fn clip_polyline(line: &[Point], view: &View) -> Vec<Vec<Point>> {
    let mut pieces: Vec<Vec<Point>> = Vec::new();
    let mut current: Vec<Point> = Vec::new();
    if line.len() == 1 && view.contains(line[0]) {
        return vec![line.to_vec()];
    }
    for w in line.windows(2) {
        match clip_segment(w[0], w[1], view) {
            Some((a, b)) => {
                if current.last() != Some(&a) {
                    if current.len() > 1 {
                        pieces.push(std::mem::take(&mut current));
                    }
                    current = vec![a];
                }
                current.push(b);
                if b != w[1] {
                    pieces.push(std::mem::take(&mut current));
                }
            }
            None => {
                if current.len() > 1 {
                    pieces.push(std::mem::take(&mut current));
                }
                current.clear();
            }
        }
    }
    if current.len() > 1 {
        pieces.push(current);
    }
    pieces
}

/// The visible part of the segment `a → b`.
fn clip_segment(a: Point, b: Point, view: &View) -> Option<(Point, Point)> {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, q) in [
        (-dx, a.0 - view.x.0),
        (dx, view.x.1 - a.0),
        (-dy, a.1 - view.y.0),
        (dy, view.y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let point = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((point(t0), point(t1)))
}

/// A circle as a closed polygon of `n` vertices (counter-clockwise, the first not repeated).
pub fn circle(center: Point, radius: f64, n: usize) -> Vec<Point> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            (center.0 + radius * a.cos(), center.1 + radius * a.sin())
        })
        .collect()
}

/// The rectangle `[x.0, x.1] × [y.0, y.1]` as a counter-clockwise polygon.
pub fn rectangle(x: (f64, f64), y: (f64, f64)) -> Vec<Point> {
    View { x, y }.corners()
}

/// The view minus a convex polygon lying inside it, as one polygon with a hole: the view's
/// boundary counter-clockwise, a cut to the hole, the hole clockwise and the cut back. Drawn with
/// the even-odd rule (or the non-zero rule, thanks to the opposite orientations) it fills exactly
/// the difference.
pub fn view_minus(view: &View, hole: &[Point]) -> Vec<Point> {
    let mut out = view.corners();
    if hole.len() < 3 {
        return out;
    }
    // Start the hole at its vertex nearest the view's first corner, so the cut is short.
    let start = out[0];
    let first = (0..hole.len())
        .min_by(|&i, &j| {
            let d = |p: Point| (p.0 - start.0).powi(2) + (p.1 - start.1).powi(2);
            d(hole[i]).total_cmp(&d(hole[j]))
        })
        .unwrap_or(0);
    let ccw = signed_area(hole) > 0.0;
    out.push(start);
    for k in 0..=hole.len() {
        let i = if ccw {
            (first + hole.len() - k % hole.len()) % hole.len()
        } else {
            (first + k) % hole.len()
        };
        out.push(hole[i]);
    }
    out
}

/// Twice the signed area (positive counter-clockwise).
pub fn signed_area(p: &[Point]) -> f64 {
    (0..p.len())
        .map(|k| {
            let (a, b) = (p[k], p[(k + 1) % p.len()]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum()
}

/// The centroid of a polygon's vertices (a label anchor; not the area centroid).
pub fn vertex_mean(p: &[Point]) -> Option<Point> {
    if p.is_empty() {
        return None;
    }
    let n = p.len() as f64;
    Some((
        p.iter().map(|q| q.0).sum::<f64>() / n,
        p.iter().map(|q| q.1).sum::<f64>() / n,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const VIEW: View = View {
        x: (0.0, 10.0),
        y: (0.0, 5.0),
    };

    #[test]
    fn a_polygon_partly_outside_is_cut_at_the_border() {
        let square = rectangle((-5.0, 5.0), (1.0, 2.0));
        let clipped = clip_polygon(&square, &VIEW);
        let area = signed_area(&clipped) / 2.0;
        assert!((area - 5.0).abs() < 1e-12, "area {area}");
        assert!(clipped.iter().all(|&p| VIEW.contains(p)));
        assert!(clip_polygon(&rectangle((20.0, 30.0), (1.0, 2.0)), &VIEW).is_empty());
    }

    #[test]
    fn a_polyline_leaving_and_reentering_gives_two_pieces() {
        let line = [(1.0, 1.0), (1.0, 8.0), (3.0, 8.0), (3.0, 1.0)];
        let pieces = clip_polyline(&line, &VIEW);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[0], vec![(1.0, 1.0), (1.0, 5.0)]);
        assert_eq!(pieces[1], vec![(3.0, 5.0), (3.0, 1.0)]);
        assert_eq!(clip_polyline(&line[..1], &VIEW).len(), 1);
    }

    #[test]
    fn view_minus_a_hole_has_the_difference_as_area() {
        let hole = rectangle((2.0, 4.0), (1.0, 3.0));
        let p = view_minus(&VIEW, &hole);
        assert!((signed_area(&p) / 2.0 - (50.0 - 4.0)).abs() < 1e-9);
        let cw: Vec<Point> = hole.iter().rev().copied().collect();
        assert!((signed_area(&view_minus(&VIEW, &cw)) / 2.0 - 46.0).abs() < 1e-9);
    }

    #[test]
    fn equal_aspect_widens_the_short_side() {
        let v = VIEW.with_equal_aspect(100.0, 100.0);
        assert_eq!(v.x, (0.0, 10.0));
        assert_eq!(v.y, (-2.5, 7.5));
    }
}
